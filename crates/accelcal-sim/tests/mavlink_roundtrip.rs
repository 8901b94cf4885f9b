//! The simulator's MAVLink output read back by the core's decoder. The encoder (encode.rs) is
//! written from wire-formats.md §4 independently of the decoder, so a round trip that agrees
//! value for value checks both against the same document.

use accelcal_core::decode::{decoder_for, FormatSpec, MavlinkSpec};
use accelcal_core::frame::Frame;
use accelcal_sim::device::Units;
use accelcal_sim::encode::Format;
use accelcal_sim::faults::FaultConfig;
use accelcal_sim::script::ScriptSpec;
use accelcal_sim::{SimConfig, SimSample, Simulator, Temperature};

fn config(faults: FaultConfig) -> SimConfig {
    SimConfig {
        seed: 11,
        units: Units::Counts,
        format: Format::Mavlink,
        script: ScriptSpec::Spread {
            poses: 6,
            hold_s: 1.0,
        },
        temperature: Temperature {
            start_c: 24.0,
            drift_c_per_min: 3.0,
            text_column: false,
        },
        faults,
        ..SimConfig::default()
    }
}

fn simulate(cfg: SimConfig) -> (Vec<u8>, Vec<SimSample>, Simulator) {
    let mut sim = Simulator::new(cfg).expect("valid config");
    let mut bytes = Vec::new();
    let mut samples = Vec::new();
    while let Some(c) = sim.next_chunk() {
        bytes.extend_from_slice(&c.bytes);
        samples.extend(c.sample);
    }
    (bytes, samples, sim)
}

fn decode(bytes: &[u8]) -> (Vec<Frame>, accelcal_core::decode::DecodeStats) {
    let mut d = decoder_for(&FormatSpec::Mavlink(MavlinkSpec::default()));
    let mut out = Vec::new();
    for c in bytes.chunks(97) {
        d.feed(c, &mut out);
    }
    d.finish(&mut out);
    (out, d.stats().clone())
}

#[test]
fn mavlink_simulate_decode_gives_the_same_values() {
    let (bytes, samples, sim) = simulate(config(FaultConfig::default()));
    let (frames, st) = decode(&bytes);
    assert!(samples.len() > 500, "{}", samples.len());
    assert_eq!(frames.len(), samples.len());
    assert_eq!(st.errors(), 0, "{st:?}");
    // One heartbeat a second of stream time (at k = 0, 100, 200, … at 100 Hz).
    let heartbeats = samples.len().div_ceil(100) as u64;
    assert_eq!(st.other_frames, heartbeats);
    for (f, s) in frames.iter().zip(&samples) {
        assert_eq!(f.raw, s.raw, "sample {}", s.index);
        assert_eq!(f.temp_c, s.temp_c, "sample {}", s.index);
        // k/100 and round(k/100·1e6)/1e6 are the same double at 100 Hz.
        assert_eq!(f.t_s, s.t_s, "sample {}", s.index);
        assert_eq!(f.gyro_rad_s, None);
    }
    // Signed counts around zero, a 1 g axis near 4060 counts: within int16, never saturated.
    let max = samples
        .iter()
        .flat_map(|s| s.raw)
        .fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(max > 3000.0 && max < 10000.0, "{max}");
    assert!(sim.truth().params.offset.iter().all(|o| o.abs() <= 2000.0));
    // The temperature drifts (3 °C/min) and is sent to 0.01 °C.
    let t0 = samples[0].temp_c.expect("temperature");
    let t1 = samples[samples.len() - 1].temp_c.expect("temperature");
    assert!(t1 > t0);
    // Sequence numbers count every frame, heartbeats included.
    assert_eq!(bytes[4], 0);
    assert_eq!(bytes[21 + 4], 1);
}

#[test]
fn mavlink_simulate_with_faults_never_decodes_a_wrong_value() {
    let faults = FaultConfig {
        // Garbage lands *between* genuine bytes, so a 41-byte frame survives a garbage rate r
        // with probability (1 − r)^41: 2 % would lose 57 % of the frames.
        garbage_rate: 0.002,
        drop_rate: 0.0005,
        corrupt_rate: 0.05,
        ..FaultConfig::default()
    };
    let (bytes, samples, sim) = simulate(config(faults));
    let (frames, st) = decode(&bytes);
    let fs = sim.stats();
    eprintln!(
        "decoded {} of {} samples; {st:?}; {fs:?}",
        frames.len(),
        samples.len()
    );
    assert!(
        fs.corrupted_records > 10 && fs.garbage_bytes > 100,
        "{fs:?}"
    );
    assert!(st.bad_checksum > 0 && st.garbage_bytes > 0, "{st:?}");
    // Most frames survive; every decoded one is exactly a sample that was sent.
    assert!(
        frames.len() * 10 >= samples.len() * 8,
        "{} of {}",
        frames.len(),
        samples.len()
    );
    let mut i = 0;
    for f in &frames {
        while i < samples.len() && samples[i].t_s < f.t_s {
            i += 1;
        }
        let s = samples.get(i).expect("a sample at the frame's time");
        assert_eq!((f.t_s, f.raw, f.temp_c), (s.t_s, s.raw, s.temp_c));
    }
}

#[test]
fn mavlink_simulate_needs_counts() {
    let mut cfg = config(FaultConfig::default());
    cfg.units = Units::Ms2;
    let e = Simulator::new(cfg).expect_err("m/s² on RAW_IMU");
    assert!(e.to_string().contains("units counts"), "{e}");
}
