use super::*;
use crate::decode::testing::fed;
use proptest::prelude::*;

/// wire-formats.md §9: SCALED_IMU, seq 0, sys 1, comp 1, t = 123456 ms, acc 12/-8/-1001 mG,
/// gyro 0/1/-2 mrad/s, mag 210/-35/410, as v1 and as v2 (temperature 0, truncated to 22).
const V1_SCALED: [u8; 30] = [
    0xFE, 0x16, 0x00, 0x01, 0x01, 0x1A, 0x40, 0xE2, 0x01, 0x00, 0x0C, 0x00, 0xF8, 0xFF, 0x17, 0xFC,
    0x00, 0x00, 0x01, 0x00, 0xFE, 0xFF, 0xD2, 0x00, 0xDD, 0xFF, 0x9A, 0x01, 0x34, 0x16,
];
const V2_SCALED: [u8; 34] = [
    0xFD, 0x16, 0x00, 0x00, 0x00, 0x01, 0x01, 0x1A, 0x00, 0x00, 0x40, 0xE2, 0x01, 0x00, 0x0C, 0x00,
    0xF8, 0xFF, 0x17, 0xFC, 0x00, 0x00, 0x01, 0x00, 0xFE, 0xFF, 0xD2, 0x00, 0xDD, 0xFF, 0x9A, 0x01,
    0xB7, 0x55,
];

/// A frame built here from the serialization guide, independently of the decoder's
/// framing: header, payload, CRC with CRC_EXTRA, optional signature bytes.
fn v2_frame(seq: u8, sys: u8, comp: u8, msgid: u32, payload: &[u8], signed: bool) -> Vec<u8> {
    let id = msgid.to_le_bytes();
    let mut f = vec![
        STX_V2,
        payload.len() as u8,
        if signed { IFLAG_SIGNED } else { 0 },
        0,
        seq,
        sys,
        comp,
        id[0],
        id[1],
        id[2],
    ];
    f.extend_from_slice(payload);
    let crc = crc_mcrf4xx(&f[1..], MavMessage::extra_crc(msgid));
    f.extend_from_slice(&crc.to_le_bytes());
    if signed {
        f.extend_from_slice(&[7; SIGNATURE_LEN]);
    }
    f
}

/// CRC-16/MCRF4XX written out (the guide's `crc_accumulate`), to check the crate's.
fn crc_mcrf4xx(data: &[u8], extra: u8) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in data.iter().chain(std::iter::once(&extra)) {
        let mut t = b ^ (crc & 0xFF) as u8;
        t ^= t << 4;
        crc = (crc >> 8) ^ ((t as u16) << 8) ^ ((t as u16) << 3) ^ ((t as u16) >> 4);
    }
    crc
}

fn raw_imu_payload(t_us: u64, acc: [i16; 3], id: u8, temp_cdeg: i16) -> Vec<u8> {
    let mut p = t_us.to_le_bytes().to_vec();
    for v in acc.iter().chain(&[5, -6, 7, 100, 200, 300]) {
        p.extend_from_slice(&v.to_le_bytes());
    }
    p.push(id);
    p.extend_from_slice(&temp_cdeg.to_le_bytes());
    // v2 truncation of trailing zeros (serialization guide, "Payload truncation").
    while p.len() > 1 && p.last() == Some(&0) {
        p.pop();
    }
    p
}

fn run(spec: &MavlinkSpec, bytes: &[u8]) -> (Vec<Frame>, DecodeStats) {
    let mut d = MavlinkDecoder::new(spec);
    let mut out = Vec::new();
    d.feed(bytes, &mut out);
    d.finish(&mut out);
    (out, d.stats().clone())
}

fn scaled() -> MavlinkSpec {
    MavlinkSpec::new(ImuMessage::ScaledImu)
}

#[test]
fn decode_mavlink_crc_is_mcrf4xx() {
    assert_eq!(::mavlink::calculate_crc(b"12345678", b'9'), 0x6F91);
    assert_eq!(crc_mcrf4xx(b"12345678", b'9'), 0x6F91);
    assert_eq!(MavMessage::extra_crc(27), 144);
    assert_eq!(MavMessage::extra_crc(26), 170);
    assert_eq!(MavMessage::extra_crc(105), 93);
    assert_eq!(MavMessage::extra_crc(116), 76);
    assert_eq!(MavMessage::extra_crc(129), 46);
}

#[test]
fn decode_mavlink_wire_formats_test_vectors() {
    for bytes in [&V1_SCALED[..], &V2_SCALED[..]] {
        let (f, st) = run(&scaled(), bytes);
        assert_eq!(st.frames, 1, "{st:?}");
        assert_eq!(st.errors(), 0);
        assert_eq!(f[0].t_s, 123.456);
        assert_eq!(f[0].raw, [12.0, -8.0, -1001.0]);
        assert_eq!(f[0].gyro_rad_s, Some([0.0, 0.001, -0.002]));
        assert_eq!(f[0].temp_c, None);
    }
    // The same vector is built by the independent encoder above.
    let mut p = 123456u32.to_le_bytes().to_vec();
    for v in [12i16, -8, -1001, 0, 1, -2, 210, -35, 410] {
        p.extend_from_slice(&v.to_le_bytes());
    }
    assert_eq!(v2_frame(0, 1, 1, 26, &p, false), V2_SCALED);
    // A v1 frame shorter than the base length is malformed, not zeros.
    let mut short = V1_SCALED[..6].to_vec();
    short[1] = 4;
    short.extend_from_slice(&V1_SCALED[6..10]);
    let crc = crc_mcrf4xx(&short[1..], 170);
    short.extend_from_slice(&crc.to_le_bytes());
    let (f, st) = run(&scaled(), &short);
    assert!(f.is_empty());
    assert_eq!(st.bad_field_count, 1, "{st:?}");
    // RAW_IMU does not pick SCALED_IMU frames.
    let (f, st) = run(&MavlinkSpec::default(), &V1_SCALED);
    assert!(f.is_empty());
    assert_eq!((st.other_frames, st.errors()), (1, 0));
}

#[test]
fn decode_mavlink_raw_imu_extensions_and_filters() {
    let mut s = Vec::new();
    s.extend(v2_frame(
        0,
        1,
        1,
        27,
        &raw_imu_payload(1_000_000, [10, -20, -4000], 0, 2534),
        false,
    ));
    s.extend(v2_frame(
        1,
        1,
        1,
        27,
        &raw_imu_payload(1_010_000, [11, -21, -4001], 1, 0),
        false,
    ));
    s.extend(v2_frame(
        2,
        2,
        1,
        27,
        &raw_imu_payload(1_020_000, [12, -22, -4002], 0, -150),
        true,
    ));
    let (f, st) = run(&MavlinkSpec::default(), &s);
    assert_eq!(st.frames, 3);
    assert_eq!(st.errors(), 0);
    assert_eq!(f[0].raw, [10.0, -20.0, -4000.0]);
    assert_eq!(f[0].temp_c, Some(25.34));
    assert_eq!(f[0].gyro_rad_s, None);
    assert_eq!(f[0].t_s, 1.0);
    assert_eq!(f[1].temp_c, None, "0 cdegC means no temperature");
    assert_eq!(f[2].temp_c, Some(-1.5));
    assert_eq!(f[2].t_s, 1.02);

    let spec = MavlinkSpec {
        id: Some(1),
        ..MavlinkSpec::default()
    };
    let (f, st) = run(&spec, &s);
    assert_eq!((st.frames, st.other_frames), (1, 2));
    assert_eq!(f[0].raw[0], 11.0);
    let spec = MavlinkSpec {
        sysid: Some(2),
        ..MavlinkSpec::default()
    };
    let (f, st) = run(&spec, &s);
    assert_eq!((st.frames, st.other_frames), (1, 2));
    assert_eq!(f[0].raw[0], 12.0);
    let spec = MavlinkSpec {
        compid: Some(9),
        ..MavlinkSpec::default()
    };
    assert_eq!(run(&spec, &s).1.frames, 0);
}

#[test]
fn decode_mavlink_bad_crc_flags_garbage_and_resync() {
    let good = v2_frame(0, 1, 1, 26, &V2_SCALED[10..32], false);
    let mut bad = good.clone();
    bad[14] ^= 0x40; // payload byte: the CRC must fail
    let mut s = vec![0x00, 0x55, 0x12]; // 3 garbage bytes
    s.extend_from_slice(&bad);
    s.extend_from_slice(&good);
    // Unknown incompatibility flag 0x04: the start byte is garbage, the rest too.
    let mut flagged = good.clone();
    flagged[2] = 0x04;
    s.extend_from_slice(&flagged);
    s.extend_from_slice(&V1_SCALED);
    s.extend_from_slice(&good[..9]); // truncated at the end
    let (f, st) = run(&scaled(), &s);
    assert_eq!(f.len(), 2, "{st:?}");
    assert_eq!(st.bad_checksum, 1);
    // The bad frame's 33 bytes after its start byte, all of the flagged frame, 9 at the end.
    assert_eq!(st.garbage_bytes, 3 + 33 + 34 + 9);
    assert!(
        st.first_error
            .as_deref()
            .is_some_and(|e| e.starts_with("byte 3:")),
        "{st:?}"
    );
    // Byte by byte gives the same.
    let bytes: Vec<&[u8]> = s.chunks(1).collect();
    assert_eq!(fed(MavlinkDecoder::new(&scaled()), &bytes), (f, st));
}

#[test]
fn decode_mavlink_frame_inside_torn_frame_found() {
    // A start byte whose frame is cut short by a real frame: one byte is lost per failure,
    // so the real frame inside it is still decoded.
    let mut s = vec![0xFE, 0x16, 0x00, 0x01];
    s.extend_from_slice(&V1_SCALED);
    s.extend_from_slice(&V2_SCALED);
    let (f, st) = run(&scaled(), &s);
    assert_eq!(f.len(), 2, "{st:?}");
    assert_eq!(st.bad_checksum, 1);
    assert_eq!(st.garbage_bytes, 3);
    // A claimed 255-byte frame at the very end does not hide the complete one inside it.
    let mut s = vec![0xFD, 0xFF, 0x00];
    s.extend_from_slice(&V2_SCALED);
    let (f, st) = run(&scaled(), &s);
    assert_eq!(f.len(), 1, "{st:?}");
    assert_eq!(st.garbage_bytes, 3);
}

#[test]
fn decode_mavlink_unknown_messages_need_a_start_byte_after_them() {
    // 0x2A0042 is not in common.xml: its CRC cannot be checked.
    let odd = v2_frame(0, 1, 1, 0x2A_0042, &[1, 2, 3], false);
    let mut s = odd.clone();
    s.extend_from_slice(&V2_SCALED);
    s.extend_from_slice(&odd); // last in the stream: taken as well
    let (f, st) = run(&scaled(), &s);
    assert_eq!(f.len(), 1);
    assert_eq!((st.other_frames, st.errors()), (2, 0), "{st:?}");
    // Followed by noise: not a frame, its bytes are garbage and the next frame is found.
    let mut s = odd.clone();
    s.push(0x00);
    s.extend_from_slice(&V2_SCALED);
    let (f, st) = run(&scaled(), &s);
    assert_eq!(f.len(), 1);
    assert_eq!(st.other_frames, 0);
    assert_eq!(st.garbage_bytes, odd.len() as u64 + 1);
}

#[test]
fn decode_mavlink_highres_imu_units_and_non_finite() {
    let mut p = 5_000_000u64.to_le_bytes().to_vec();
    let vals: [f32; 13] = [
        0.25, -0.5, -9.80665, 0.01, -0.02, 0.03, 0.2, 0.1, 0.4, 1013.25, 0.0, 12.5, 31.75,
    ];
    for v in vals {
        p.extend_from_slice(&v.to_le_bytes());
    }
    p.extend_from_slice(&0x1fffu16.to_le_bytes());
    p.push(0); // id 0: truncated away
    let mut s = v2_frame(0, 1, 1, 105, &p[..62], false);
    let mut nan = p.clone();
    nan[8..12].copy_from_slice(&f32::NAN.to_le_bytes());
    s.extend(v2_frame(1, 1, 1, 105, &nan[..62], false));
    let (f, st) = run(&MavlinkSpec::new(ImuMessage::HighresImu), &s);
    assert_eq!(f.len(), 1);
    assert_eq!(st.non_finite, 1);
    assert_eq!(f[0].raw, [0.25, -0.5, -9.80665f32 as f64]);
    assert_eq!(
        f[0].gyro_rad_s,
        Some([0.01f32 as f64, -0.02f32 as f64, 0.03f32 as f64])
    );
    assert_eq!(f[0].temp_c, Some(31.75));
    assert_eq!(f[0].t_s, 5.0);
}

#[test]
fn decode_mavlink_time_never_goes_back() {
    let t = [1_000u32, 1_020, 1_040, 30, 50, 50, 70];
    let mut s = Vec::new();
    for (i, ms) in t.iter().enumerate() {
        let mut p = ms.to_le_bytes().to_vec();
        p.extend_from_slice(&[1; 18]);
        s.extend(v2_frame(i as u8, 1, 1, 26, &p, false));
    }
    let (f, st) = run(&scaled(), &s);
    assert_eq!(st.frames, 7);
    let ts: Vec<f64> = f.iter().map(|f| f.t_s).collect();
    assert_eq!(&ts[..3], &[1.0, 1.02, 1.04]);
    // The reboot (1040 → 30 ms) continues one period on; the repeat likewise.
    let want = [1.0, 1.02, 1.04, 1.06, 1.08, 1.10, 1.12];
    for (a, b) in ts.iter().zip(want) {
        assert!((a - b).abs() < 1e-9, "{ts:?}");
    }
    assert!(ts.windows(2).all(|w| w[1] > w[0]), "{ts:?}");
}

#[test]
fn decode_mavlink_spec_serde_toml() {
    let spec: super::super::FormatSpec =
        toml::from_str("format = \"mavlink\"\nmessage = \"scaled_imu2\"\n").expect("toml");
    assert_eq!(
        spec,
        super::super::FormatSpec::Mavlink(MavlinkSpec::new(ImuMessage::ScaledImu2))
    );
    let spec: super::super::FormatSpec = toml::from_str("format = \"mavlink\"\n").expect("toml");
    assert_eq!(
        spec,
        super::super::FormatSpec::Mavlink(MavlinkSpec::new(ImuMessage::RawImu))
    );
    let spec: super::super::FormatSpec = toml::from_str(
        "format = \"mavlink\"\nmessage = \"highres_imu\"\ninstance = 1\nsysid = 1\ncompid = 1\n",
    )
    .expect("toml");
    let want = super::super::FormatSpec::Mavlink(MavlinkSpec {
        message: ImuMessage::HighresImu,
        id: Some(1),
        sysid: Some(1),
        compid: Some(1),
    });
    assert_eq!(spec, want);
    let back = toml::to_string(&spec).expect("ser");
    assert_eq!(
        toml::from_str::<super::super::FormatSpec>(&back).expect("de"),
        want
    );
    let bad = toml::from_str::<super::super::FormatSpec>(
        "format = \"mavlink\"\nmessage = \"attitude\"\n",
    );
    assert!(bad.is_err());
    assert!(!is_calibrated_stream(&MavlinkSpec::default()));
    assert!(is_calibrated_stream(&MavlinkSpec::new(
        ImuMessage::ScaledImu3
    )));
}

#[test]
fn decode_mavlink_requests_are_valid_frames() {
    let hb = gcs_heartbeat(7);
    assert_eq!(&hb[..10], &[0xFD, 9, 0, 0, 7, 255, 190, 0, 0, 0]);
    let cmd = set_message_interval(8, 1, 1, 27, 10_000);
    let both = stream_request(&MavlinkSpec::default(), 100.0, 7);
    assert_eq!(both, [hb.clone(), cmd.clone()].concat());
    let mut d = MavlinkDecoder::new(&MavlinkSpec::default());
    let mut out = Vec::new();
    d.feed(&both, &mut out);
    d.finish(&mut out);
    assert_eq!(d.checked_frames(), 2);
    assert_eq!((d.stats().other_frames, d.stats().errors()), (2, 0));
    let payload = &cmd[10..10 + cmd[1] as usize];
    let Ok(MavMessage::COMMAND_LONG(c)) = MavMessage::parse(MavlinkVersion::V2, 76, payload) else {
        panic!("not a COMMAND_LONG")
    };
    assert_eq!(c.command, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL);
    assert_eq!((c.param1, c.param2), (27.0, 10_000.0));
    assert_eq!((c.target_system, c.target_component), (1, 1));
}

#[test]
fn decode_mavlink_sniffed_from_three_checked_frames() {
    use super::super::sniff;
    let mut s = b"\x00\x01".to_vec();
    for _ in 0..3 {
        s.extend_from_slice(&V2_SCALED);
    }
    assert_eq!(sniff(&s), Some("mavlink"));
    assert_ne!(sniff(&s[..2 + 2 * 34]), Some("mavlink"));
    // Noise full of start bytes is not MAVLink.
    let mut x: u32 = 1;
    let noise: Vec<u8> = (0..4096)
        .map(|i| {
            x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            if i % 7 == 0 {
                STX_V2
            } else {
                (x >> 24) as u8
            }
        })
        .collect();
    assert_ne!(sniff(&noise), Some("mavlink"));
    // WitMotion and text are still told apart as before.
    let wit: Vec<u8> = (0..20)
        .flat_map(|_| {
            [
                0x55, 0x51, 0x1C, 0x00, 0xD3, 0xFF, 0x01, 0x08, 0xE6, 0x09, 0x8C,
            ]
        })
        .collect();
    assert_eq!(sniff(&wit), Some("witmotion"));
    assert_eq!(sniff(&b"1,2,3\n".repeat(20)), Some("text"));
}

fn stream() -> Vec<u8> {
    let mut s = vec![0x00, 0xFD, 0x01];
    s.extend_from_slice(&V1_SCALED);
    s.extend(v2_frame(3, 1, 1, 0, &[0, 0, 0, 0, 2, 3, 81, 4, 3], false)); // HEARTBEAT
    let mut bad = V2_SCALED;
    bad[20] ^= 1;
    s.extend_from_slice(&bad);
    s.extend(v2_frame(4, 1, 1, 26, &V2_SCALED[10..32], true));
    s.extend(v2_frame(5, 1, 1, 0x2A_0042, &[9; 4], false));
    s.extend_from_slice(&V2_SCALED);
    s.extend_from_slice(&[0x55, 0x03, 0xFE, 0x16]);
    s
}

#[test]
fn decode_mavlink_all_two_splits_of_small_stream() {
    let s = stream();
    let whole = run(&scaled(), &s);
    assert_eq!(whole.1.frames, 3, "{:?}", whole.1);
    assert_eq!(whole.1.other_frames, 2, "{:?}", whole.1);
    assert_eq!(whole.1.bad_checksum, 1, "{:?}", whole.1);
    for a in 0..=s.len() {
        for b in a..=s.len() {
            let mut d = MavlinkDecoder::new(&scaled());
            let mut out = Vec::new();
            d.feed(&s[..a], &mut out);
            d.feed(&s[a..b], &mut out);
            d.feed(&s[b..], &mut out);
            d.finish(&mut out);
            assert_eq!((&out, d.stats()), (&whole.0, &whole.1), "split {a} {b}");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// Any chunking of any stream (real frames, damaged frames, noise) gives the same
    /// frames and counters as feeding it whole, and never panics.
    #[test]
    fn decode_mavlink_split_invariant(
        parts in proptest::collection::vec(
            prop_oneof![
                Just(0u8), Just(1), Just(2), Just(3), Just(4)
            ].prop_flat_map(|k| (Just(k), proptest::collection::vec(any::<u8>(), 0..40))),
            0..24),
        cuts in proptest::collection::vec(any::<prop::sample::Index>(), 0..12),
    ) {
        let mut s = Vec::new();
        for (k, junk) in &parts {
            match k {
                0 => s.extend_from_slice(&V1_SCALED),
                1 => s.extend(v2_frame(1, 1, 1, 26, &V2_SCALED[10..32], junk.len() % 2 == 0)),
                2 => s.extend_from_slice(junk),
                3 => {
                    let mut f = V2_SCALED.to_vec();
                    if let Some(&b) = junk.first() {
                        let i = b as usize % f.len();
                        f[i] ^= 0x5A;
                    }
                    s.extend(f);
                }
                _ => {
                    let mut f = V1_SCALED.to_vec();
                    f.truncate(junk.len() % f.len());
                    s.extend(f);
                }
            }
        }
        let whole = run(&scaled(), &s);
        let mut at: Vec<usize> = cuts.iter().map(|c| c.index(s.len() + 1)).collect();
        at.sort_unstable();
        let mut d = MavlinkDecoder::new(&scaled());
        let mut out = Vec::new();
        let mut prev = 0;
        for c in at {
            d.feed(&s[prev..c], &mut out);
            prev = c;
        }
        d.feed(&s[prev..], &mut out);
        d.finish(&mut out);
        prop_assert_eq!(&out, &whole.0);
        prop_assert_eq!(d.stats(), &whole.1);
        prop_assert!(d.carry_len == 0);
        prop_assert!(out.windows(2).all(|w| w[1].t_s > w[0].t_s));
        // A frame takes at least 30 bytes of input (the shortest one in the mix).
        prop_assert!(whole.1.frames as usize * 30 <= s.len());
    }

    #[test]
    fn decode_mavlink_never_panics_on_noise(
        bytes in proptest::collection::vec(
            prop_oneof![Just(0xFDu8), Just(0xFE), Just(0x00), any::<u8>()], 0..700),
    ) {
        let (f, st) = run(&MavlinkSpec::default(), &bytes);
        prop_assert!(f.len() as u64 == st.frames);
        prop_assert!(st.garbage_bytes as usize <= bytes.len());
    }
}
