//! MicroStrain MIP decoder; byte 0 picks the fallback rate (including unusable ones), byte 1 the
//! second chunking.
#![no_main]
use accelcal_core::decode::FormatSpec;
use libfuzzer_sys::fuzz_target;

const RATES: [Option<f64>; 5] = [None, Some(400.0), Some(0.0), Some(-1.0), Some(f64::NAN)];

fuzz_target!(|data: &[u8]| {
    let [a, b, rest @ ..] = data else { return };
    let spec = FormatSpec::Mip {
        rate_hz: RATES[*a as usize % RATES.len()],
    };
    accelcal_fuzz::check_decoder(&spec, rest, *b);
    // Every frame needs a whole 0x80 packet with scaled accel (20 bytes at least), and time never goes back.
    let (frames, _) = accelcal_fuzz::decode(&spec, rest, usize::MAX);
    assert!(frames.len() * 20 <= rest.len());
    assert!(
        frames.windows(2).all(|w| w[1].t_s > w[0].t_s),
        "time went backwards"
    );
});
