//! The parameters-document loader, JSON or TOML (low bit of byte 0). A document that parses
//! must survive its own writer: what `fit --json` writes, `compare` must read back.
#![no_main]
use accelcal::params_doc::ParamsDoc;
use accelcal::params_file::ParamsDocFile;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let [a, rest @ ..] = data else { return };
    let Ok(text) = std::str::from_utf8(rest) else {
        return;
    };
    let is_toml = a & 1 == 1;
    let Ok(doc) = ParamsDoc::parse(text, is_toml) else {
        return;
    };
    let _ = doc.params();
    // TOML can hold NaN/inf, JSON cannot: round-trip each through the writer that can.
    let has_non_finite = format!("{doc:?}").contains("NaN") || format!("{doc:?}").contains("inf");
    if !has_non_finite {
        let back = ParamsDoc::parse(&doc.to_json(), false).expect("own JSON reads back");
        assert_eq!(format!("{back:?}"), format!("{doc:?}"));
    }
    let back = ParamsDoc::parse(&doc.to_toml(), true).expect("own TOML reads back");
    assert_eq!(format!("{back:?}"), format!("{doc:?}"));
});
