//! Header-named CSV decoder: phyphox, Sensor Logger, Physics Toolbox and a named header
//! (byte 0 picks), byte 1 the second chunking.
#![no_main]
use accelcal_core::decode::{CsvHeaderSpec, FormatSpec, TimeUnit};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let [a, b, rest @ ..] = data else { return };
    let spec = match a % 5 {
        0 => FormatSpec::Phyphox,
        1 => FormatSpec::SensorLogger,
        2 => FormatSpec::PhysicsToolbox,
        3 => FormatSpec::CsvHeader(CsvHeaderSpec {
            x: "ax".into(),
            y: "ay".into(),
            z: "az".into(),
            t: Some("t".into()),
            time_unit: TimeUnit::Ms,
            rate_hz: None,
        }),
        _ => FormatSpec::CsvHeader(CsvHeaderSpec {
            x: "x".into(),
            y: "y".into(),
            z: "z".into(),
            t: None,
            time_unit: TimeUnit::S,
            rate_hz: Some(f64::NAN),
        }),
    };
    accelcal_fuzz::check_decoder(&spec, rest, *b);
});
