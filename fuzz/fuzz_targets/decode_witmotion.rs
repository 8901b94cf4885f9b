//! WitMotion binary decoder; byte 0 picks the rate (including unusable ones), byte 1 the
//! second chunking.
#![no_main]
use accelcal_core::decode::FormatSpec;
use libfuzzer_sys::fuzz_target;

const RATES: [f64; 5] = [100.0, 200.0, 0.0, -1.0, f64::NAN];

fuzz_target!(|data: &[u8]| {
    let [a, b, rest @ ..] = data else { return };
    let spec = FormatSpec::WitMotion {
        rate_hz: RATES[*a as usize % RATES.len()],
    };
    accelcal_fuzz::check_decoder(&spec, rest, *b);
    // Every frame needs 11 bytes of input.
    let (frames, _) = accelcal_fuzz::decode(&spec, rest, usize::MAX);
    assert!(frames.len() * 11 <= rest.len());
});
