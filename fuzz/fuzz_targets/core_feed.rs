//! The whole core (decoder → stillness → poses → fit) on arbitrary bytes. Byte 0 picks the
//! format, byte 1 the chunk length; the events and counters must not depend on the chunking.
#![no_main]
use accelcal_core::decode::{Columns, DecodeStats, FormatSpec, TextSpec};
use accelcal_core::pipeline::{Core, CoreConfig, Event};
use libfuzzer_sys::fuzz_target;

fn run(cfg: &CoreConfig, data: &[u8], chunk: usize) -> (String, String) {
    let mut core = Core::new(cfg.clone());
    let mut events = Vec::new();
    for c in data.chunks(chunk.max(1)) {
        core.feed_into(c, &mut events);
    }
    events.extend(core.finish());
    let _ = core.status();
    // A status's decoder counters and input hints are snapshots that may include the rest of
    // the chunk being processed (documented on `Status::decode` and `Status::hints`);
    // everything else must match.
    for e in &mut events {
        if let Event::Status(s) = e {
            s.decode = DecodeStats::default();
            s.hints.clear();
        }
    }
    // Debug strings compare NaN equal to NaN, which is what "same output" means here.
    (format!("{events:?}"), format!("{:?}", core.decode_stats()))
}

fuzz_target!(|data: &[u8]| {
    let [a, rest @ ..] = data else { return };
    let format = match a % 4 {
        0 => FormatSpec::Text(TextSpec::new(
            Columns::parse("t,x,y,z").unwrap_or_else(|_| unreachable!()),
        )),
        1 => FormatSpec::Text(TextSpec::new(
            Columns::parse("x,y,z").unwrap_or_else(|_| unreachable!()),
        )),
        2 => FormatSpec::witmotion(),
        _ => FormatSpec::Phyphox,
    };
    let cfg = CoreConfig {
        format,
        ..CoreConfig::default()
    };
    let chunk = 1 + (*a as usize >> 2) * 17;
    let whole = run(&cfg, rest, usize::MAX);
    let split = run(&cfg, rest, chunk);
    assert_eq!(whole, split, "core output depends on {chunk}-byte chunking");
});
