//! The MAVLink decoder against a second implementation: `tests/data/mavlink_pymavlink.bin` was
//! encoded by pymavlink (v1 and v2, RAW_IMU with id and temperature, SCALED_IMU2, HIGHRES_IMU,
//! heartbeat, attitude, a signed frame, a corrupted CRC, garbage), and
//! `tests/data/mavlink_pymavlink.json` holds what pymavlink's fields say a decoder must read.
//! Regenerated with `python3 scripts/mavlink_pymavlink.py crates/accelcal-core/tests/data`
//! (pymavlink 2.4.50); see that script.

use accelcal_core::decode::mavlink::stream_request;
use accelcal_core::decode::{decoder_for, FormatSpec, MavlinkSpec};
use accelcal_core::frame::Frame;
use serde::Deserialize;

const BYTES: &[u8] = include_bytes!("data/mavlink_pymavlink.bin");
const EXPECTED: &str = include_str!("data/mavlink_pymavlink.json");

#[derive(Deserialize)]
struct Doc {
    bytes: usize,
    valid_frames: u64,
    cases: Vec<Case>,
    stream_request_raw_imu_100hz_seq7_hex: String,
}

#[derive(Deserialize)]
struct Case {
    spec: MavlinkSpec,
    frames: Vec<Frame>,
    stats: Stats,
}

#[derive(Deserialize)]
struct Stats {
    frames: u64,
    other_frames: u64,
    bad_checksum: u64,
    garbage_bytes: u64,
}

fn doc() -> Doc {
    serde_json::from_str(EXPECTED).expect("fixture JSON")
}

fn decode(spec: &MavlinkSpec, chunk: usize) -> (Vec<Frame>, accelcal_core::decode::DecodeStats) {
    let mut d = decoder_for(&FormatSpec::Mavlink(spec.clone()));
    let mut out = Vec::new();
    for c in BYTES.chunks(chunk) {
        d.feed(c, &mut out);
    }
    d.finish(&mut out);
    (out, d.stats().clone())
}

#[test]
fn mavlink_pymavlink_fixture_decodes_bit_for_bit() {
    let doc = doc();
    assert_eq!(doc.bytes, BYTES.len());
    assert_eq!(doc.cases.len(), 5);
    for case in &doc.cases {
        let (frames, st) = decode(&case.spec, BYTES.len());
        let what = format!("{:?}", case.spec);
        assert_eq!(frames.len(), case.frames.len(), "{what}: {st:?}");
        for (got, want) in frames.iter().zip(&case.frames) {
            // Exact equality of every f64: integers, cdegC/100, ms/1e3, µs/1e6 and f32→f64 are
            // each one correctly rounded operation on both sides.
            assert_eq!(
                got.t_s.to_bits(),
                want.t_s.to_bits(),
                "{what}: {got:?} {want:?}"
            );
            for k in 0..3 {
                assert_eq!(
                    got.raw[k].to_bits(),
                    want.raw[k].to_bits(),
                    "{what}: {got:?}"
                );
            }
            assert_eq!(
                got.temp_c.map(f64::to_bits),
                want.temp_c.map(f64::to_bits),
                "{what}: {got:?} {want:?}"
            );
            assert_eq!(
                got.gyro_rad_s.map(|g| g.map(f64::to_bits)),
                want.gyro_rad_s.map(|g| g.map(f64::to_bits)),
                "{what}: {got:?} {want:?}"
            );
        }
        assert_eq!(st.frames, case.stats.frames, "{what}");
        assert_eq!(st.other_frames, case.stats.other_frames, "{what}");
        assert_eq!(st.bad_checksum, case.stats.bad_checksum, "{what}");
        assert_eq!(st.garbage_bytes, case.stats.garbage_bytes, "{what}");
        assert_eq!(st.frames + st.other_frames, doc.valid_frames, "{what}");
        // Any chunking reads the same.
        for chunk in [1, 7, 64] {
            assert_eq!(
                decode(&case.spec, chunk),
                (frames.clone(), st.clone()),
                "{what}"
            );
        }
    }
}

#[test]
fn mavlink_pymavlink_fixture_covers_what_it_claims() {
    let doc = doc();
    let raw = &doc.cases[0];
    // The RAW_IMU extension temperature, also from pymavlink's v1 frame (which keeps the
    // extension bytes), and both instances.
    assert!(raw.frames.iter().any(|f| f.temp_c == Some(25.34)));
    assert!(raw.frames.iter().any(|f| f.temp_c == Some(24.5)));
    assert_eq!(doc.cases[1].frames.len(), 1);
    assert!(doc.cases[2].frames.is_empty());
    let hr = &doc.cases[4];
    assert!(hr.frames.iter().all(|f| f.gyro_rad_s.is_some()));
    // 0.1 as f32 is not 0.1: the comparison really is of the f32 on the wire.
    assert_eq!(hr.frames[0].raw[0], 0.1f32 as f64);
    assert_ne!(hr.frames[0].raw[0], 0.1);
    // The signed frame and the v1 frames sit between STX bytes in the fixture.
    assert!(BYTES.iter().filter(|&&b| b == 0xFE).count() >= 2);
    assert_eq!(raw.stats.bad_checksum, 1);
}

#[test]
fn mavlink_stream_request_matches_pymavlink() {
    let doc = doc();
    let want: Vec<u8> = (0..doc.stream_request_raw_imu_100hz_seq7_hex.len() / 2)
        .map(|i| {
            u8::from_str_radix(
                &doc.stream_request_raw_imu_100hz_seq7_hex[2 * i..2 * i + 2],
                16,
            )
            .expect("hex")
        })
        .collect();
    assert_eq!(stream_request(&MavlinkSpec::default(), 100.0, 7), want);
}
