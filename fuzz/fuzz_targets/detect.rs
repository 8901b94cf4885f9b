//! Log-format auto-detection on an arbitrary file name and head. Byte 0 is the name length;
//! whatever is detected must then decode the same head without panicking.
#![no_main]
use accelcal::decode::{decoder_for, FormatSpec};
use accelcal::log_format::{detect, parse_format_arg, resolve, FormatArg, HEAD_BYTES};
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let [n, sel, rest @ ..] = data else { return };
    let n = (*n as usize % 48).min(rest.len());
    let (name, head) = rest.split_at(n);
    let head = &head[..head.len().min(HEAD_BYTES)];
    let name = String::from_utf8_lossy(name);
    let path = Path::new(name.as_ref());
    let decode = |spec: &FormatSpec| {
        let mut d = decoder_for(spec);
        let mut out = Vec::new();
        d.feed(head, &mut out);
        d.finish(&mut out);
    };
    if let Ok(d) = detect(path, head) {
        assert!(!d.description.is_empty());
        decode(&d.spec);
    }
    let arg = FormatArg::NAMES[*sel as usize % FormatArg::NAMES.len()];
    let arg: FormatArg = parse_format_arg(arg).unwrap_or_else(|_| unreachable!());
    if let Ok(d) = resolve(path, head, arg) {
        decode(&d.spec);
    }
});
