//! Simulate → decode for the vendor IMU formats: the simulator's encoders and the core's
//! decoders are written separately from the makers' layouts, so agreement here means both read
//! the documents the same way (each side is also checked against independent frames in its own
//! unit tests).

use accelcal_core::decode::{decoder_for, DecodeStats, FormatSpec};
use accelcal_core::frame::Frame;
use accelcal_sim::device::Units;
use accelcal_sim::encode::Format;
use accelcal_sim::faults::FaultConfig;
use accelcal_sim::script::ScriptSpec;
use accelcal_sim::{SimConfig, SimSample, Simulator, WITMOTION_EXTRA_EVERY};

fn config(format: Format, units: Units, faults: FaultConfig) -> SimConfig {
    SimConfig {
        seed: 11,
        units,
        format,
        rate_hz: 100.0,
        script: ScriptSpec::Spread {
            poses: 3,
            hold_s: 1.0,
        },
        faults,
        ..SimConfig::default()
    }
}

fn spec(format: Format) -> FormatSpec {
    match format {
        Format::Xsens => FormatSpec::Xsens { rate_hz: None },
        Format::Vectornav => FormatSpec::Vectornav { rate_hz: None },
        Format::Mip => FormatSpec::Mip { rate_hz: None },
        other => panic!("not a vendor format: {other:?}"),
    }
}

fn simulate(cfg: SimConfig) -> (Vec<u8>, Vec<SimSample>) {
    simulate_with_bias(cfg).0
}

/// The stream, its samples, and the simulated gyro's true bias (rad/s).
fn simulate_with_bias(cfg: SimConfig) -> ((Vec<u8>, Vec<SimSample>), [f64; 3]) {
    let mut sim = Simulator::new(cfg).expect("valid config");
    let bias = sim
        .truth()
        .gyro_bias_rad_s
        .expect("a vendor IMU has a gyro");
    let (mut bytes, mut samples) = (Vec::new(), Vec::new());
    while let Some(c) = sim.next_chunk() {
        bytes.extend_from_slice(&c.bytes);
        samples.extend(c.sample);
    }
    ((bytes, samples), bias)
}

fn decode(format: Format, bytes: &[u8], chunk: usize) -> (Vec<Frame>, DecodeStats) {
    let mut d = decoder_for(&spec(format));
    let mut out = Vec::new();
    for c in bytes.chunks(chunk) {
        d.feed(c, &mut out);
    }
    d.finish(&mut out);
    (out, d.stats().clone())
}

const FORMATS: [(Format, Units); 3] = [
    (Format::Xsens, Units::Ms2),
    (Format::Vectornav, Units::Ms2),
    (Format::Mip, Units::G),
];

#[test]
fn vendor_roundtrip_same_values_time_and_gyro() {
    for (format, units) in FORMATS {
        let ((bytes, samples), bias) =
            simulate_with_bias(config(format, units, FaultConfig::default()));
        assert!(samples.len() > 300, "{format:?}: {} samples", samples.len());
        let (frames, st) = decode(format, &bytes, 4096);
        assert_eq!(st.errors(), 0, "{format:?}: {st:?}");
        assert_eq!(frames.len(), samples.len(), "{format:?}");
        let extra = if format == Format::Mip {
            samples.len() as u64 / WITMOTION_EXTRA_EVERY
        } else {
            0
        };
        assert_eq!(st.other_frames, extra, "{format:?}");
        let mut moved = false;
        for (f, s) in frames.iter().zip(&samples) {
            assert_eq!(f.raw, s.raw, "{format:?} sample {}", s.index);
            assert_eq!(f.t_s, s.t_s, "{format:?} sample {}", s.index);
            assert_eq!(f.gyro_rad_s, s.gyro_rad_s, "{format:?} sample {}", s.index);
            let g = f.gyro_rad_s.expect("gyro");
            moved |= g.iter().zip(bias).any(|(a, b)| (a - b).abs() > 1e-2);
            match (format, f.temp_c, s.temp_c) {
                (Format::Mip, None, _) => {}
                (_, Some(a), Some(b)) => assert!((a - b).abs() < 1e-5, "{a} {b}"),
                other => panic!("temperature {other:?}"),
            }
        }
        assert!(moved, "{format:?}: the gyro never saw a move");
        // Readings in the device's unit: about 1 g, or 9.8 m/s².
        let m = frames[0].raw.iter().map(|v| v * v).sum::<f64>().sqrt();
        let want = if units == Units::G { 1.0 } else { 9.8 };
        assert!((m / want - 1.0).abs() < 0.1, "{format:?}: |raw| = {m}");
        // Byte by byte gives the same.
        let (f1, st1) = decode(format, &bytes[..bytes.len().min(5000)], 1);
        let (fw, stw) = decode(format, &bytes[..bytes.len().min(5000)], 4096);
        assert_eq!((f1, st1), (fw, stw), "{format:?}");
    }
}

#[test]
fn vendor_roundtrip_through_line_faults() {
    for (format, units) in FORMATS {
        let faults = FaultConfig {
            garbage_rate: 0.002,
            corrupt_rate: 0.02,
            drop_rate: 0.0005,
            unplug_every_s: Some(2.0),
            unplug_s: 0.5,
            ..FaultConfig::default()
        };
        let (bytes, samples) = simulate(config(format, units, faults));
        let (frames, st) = decode(format, &bytes, 61);
        assert!(st.bad_checksum > 0, "{format:?}: {st:?}");
        assert!(st.garbage_bytes > 0, "{format:?}: {st:?}");
        // Most samples come through (a stray byte inside a frame costs that frame), each exactly as
        // sent, at its own time.
        let sent: std::collections::HashMap<u64, &SimSample> =
            samples.iter().map(|s| (s.t_s.to_bits(), s)).collect();
        let exact = frames
            .iter()
            .filter(|f| sent.get(&f.t_s.to_bits()).is_some_and(|s| s.raw == f.raw))
            .count();
        assert!(
            frames.len() as f64 > 0.8 * samples.len() as f64,
            "{format:?}: {} of {}",
            frames.len(),
            samples.len()
        );
        assert!(
            exact as f64 >= 0.98 * frames.len() as f64,
            "{format:?}: {exact}"
        );
        // Time never goes backwards, across unplugs included.
        assert!(frames.windows(2).all(|w| w[1].t_s > w[0].t_s), "{format:?}");
        let gap = frames
            .windows(2)
            .map(|w| w[1].t_s - w[0].t_s)
            .fold(0.0, f64::max);
        assert!(
            gap > 0.4,
            "{format:?}: the unplug is a gap in time, got {gap}"
        );
    }
}

#[test]
fn vendor_formats_refuse_the_wrong_units() {
    for (format, wrong) in [
        (Format::Xsens, Units::G),
        (Format::Vectornav, Units::Counts),
        (Format::Mip, Units::Ms2),
    ] {
        let e = Simulator::new(config(format, wrong, FaultConfig::default())).expect_err("refused");
        assert!(e.to_string().contains("use units"), "{e}");
    }
}

/// WitMotion with a simulated gyro: a `0x52` after every `0x51`, and the decoder gives each
/// acceleration the rate of its own burst, exactly the one the simulator recorded.
#[test]
fn witmotion_roundtrip_gyro_from_the_rate_frames() {
    let mut cfg = config(Format::Witmotion, Units::G, FaultConfig::default());
    cfg.gyro.text_columns = true;
    let ((bytes, samples), bias) = simulate_with_bias(cfg);
    let mut d = decoder_for(&FormatSpec::WitMotion { rate_hz: 100.0 });
    let mut frames = Vec::new();
    for c in bytes.chunks(7) {
        d.feed(c, &mut frames);
    }
    d.finish(&mut frames);
    assert_eq!(d.stats().errors(), 0, "{:?}", d.stats());
    assert_eq!(frames.len(), samples.len());
    for (f, s) in frames.iter().zip(&samples) {
        assert_eq!(f.raw, s.raw, "sample {}", s.index);
        assert_eq!(f.gyro_rad_s, s.gyro_rad_s, "sample {}", s.index);
    }
    // At rest the rate is the bias, within the noise and one int16 step (2000/32768 °/s).
    let still = samples.iter().filter(|s| s.hold.is_some()).count();
    assert!(still > 100, "{still} still samples");
    let step = (2000.0f64 / 32768.0).to_radians();
    for (f, s) in frames
        .iter()
        .zip(&samples)
        .filter(|(_, s)| s.hold.is_some())
    {
        let g = f.gyro_rad_s.expect("a rate");
        for i in 0..3 {
            assert!(
                (g[i] - bias[i]).abs() < 6e-3 + step,
                "sample {}: {g:?}",
                s.index
            );
        }
    }
}
