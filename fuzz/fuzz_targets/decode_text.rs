//! Text decoder with several column maps, labels, time units and rates (byte 0 picks them,
//! byte 1 the second chunking).
#![no_main]
use accelcal_core::decode::{Columns, FormatSpec, TextSpec, TimeUnit};
use libfuzzer_sys::fuzz_target;

const MAPS: [&str; 6] = [
    "t,x,y,z",
    "x,y,z",
    "x,y,z,_,_,_",
    "_,z,t,y,x",
    "t,_,x,y,z",
    "t,x,y,z,_",
];
const UNITS: [TimeUnit; 4] = [TimeUnit::S, TimeUnit::Ms, TimeUnit::Us, TimeUnit::Ns];
const RATES: [Option<f64>; 4] = [None, Some(100.0), Some(0.0), Some(f64::NAN)];

fuzz_target!(|data: &[u8]| {
    let [a, b, rest @ ..] = data else { return };
    let Ok(columns) = Columns::parse(MAPS[*a as usize % MAPS.len()]) else {
        return;
    };
    let mut spec = TextSpec::new(columns);
    spec.time_unit = UNITS[(*a as usize / 8) % 4];
    spec.rate_hz = RATES[(*a as usize / 32) % 4];
    if a & 0x80 != 0 {
        spec.label = Some("a/g:".into());
    }
    accelcal_fuzz::check_decoder(&FormatSpec::Text(spec), rest, *b);
});
