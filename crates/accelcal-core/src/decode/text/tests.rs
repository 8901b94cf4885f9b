use super::super::{Columns, TimeUnit};
use super::*;
use proptest::prelude::*;

fn spec(cols: &str) -> TextSpec {
    TextSpec::new(Columns::parse(cols).expect("valid columns"))
}

fn run(spec: &TextSpec, input: &[u8]) -> (Vec<Frame>, DecodeStats, Option<f64>) {
    let mut d = TextDecoder::new(spec);
    let mut out = Vec::new();
    d.feed(input, &mut out);
    d.finish(&mut out);
    (out, d.stats().clone(), d.metadata_rate_hz())
}

#[test]
fn decode_text_lone_cr_ends_a_line_and_crlf_counts_once() {
    let lf = b"0.00,1,2,3\n0.01,4,5,6\n0.02,7,8,9\n";
    let cr = b"0.00,1,2,3\r0.01,4,5,6\r0.02,7,8,9\r";
    let crlf = b"0.00,1,2,3\r\n0.01,4,5,6\r\n0.02,7,8,9\r\n";
    let (want, want_st, _) = run(&spec("t,x,y,z"), lf);
    assert_eq!(want.len(), 3);
    for input in [&cr[..], &crlf[..]] {
        let (f, st, _) = run(&spec("t,x,y,z"), input);
        assert_eq!(f, want, "{:?}", String::from_utf8_lossy(input));
        assert_eq!(st, want_st, "{:?}", String::from_utf8_lossy(input));
        // Split at every byte: a CR LF pair across chunks is still one terminator.
        for cut in 0..input.len() {
            let mut d = TextDecoder::new(&spec("t,x,y,z"));
            let mut out = Vec::new();
            d.feed(&input[..cut], &mut out);
            d.feed(&input[cut..], &mut out);
            d.finish(&mut out);
            assert_eq!(out, want, "cut {cut}");
            assert_eq!(d.stats(), &want_st, "cut {cut}");
        }
    }
}

#[test]
fn decode_text_crlf_and_separators() {
    let input = b"1,2,3\r\n4;5;6\r\n 7\t8   9\r\n10 , 11 ,12\r\n13,14,15";
    let (f, st, _) = run(&spec("x,y,z"), input);
    assert_eq!(st.frames, 5, "{st:?}");
    assert_eq!(st.errors(), 0);
    assert_eq!(f[2].raw, [7.0, 8.0, 9.0]);
    assert_eq!(f[3].raw, [10.0, 11.0, 12.0]);
    assert_eq!(f[4].raw, [13.0, 14.0, 15.0]);
    assert_eq!(f[4].t_s, 0.04);
}

#[test]
fn decode_text_i2cdevlib_label() {
    let input = b"Initializing I2C devices...\r\nTesting device connections...\r\n\
MPU6050 connection successful\r\n\
a/g:\t-1204\t312\t16001\t-12\t7\t3\r\n\
a/g:\t-1200\t310\t16010\t-11\t6\t2\r\n";
    let mut s = spec("x,y,z,_,_,_");
    s.label = Some("a/g:".into());
    let (f, st, _) = run(&s, input);
    assert_eq!(st.frames, 2);
    assert_eq!(st.skipped_lines, 3);
    assert_eq!(st.errors(), 0);
    assert_eq!(f[0].raw, [-1204.0, 312.0, 16001.0]);
    // Without the configured label, the one-token auto-strip does the same.
    let (f2, st2, _) = run(&spec("x,y,z,_,_,_"), input);
    assert_eq!(f2, f);
    assert_eq!(st2, st);
}

#[test]
fn decode_text_each_bad_kind_counted() {
    let mut input = Vec::new();
    input.extend_from_slice(b"# comment\n\nax,ay,az\nFs,200\n");
    input.extend_from_slice(b"1,2\n"); // too few
    input.extend_from_slice(b"1,2,3,4\n"); // too many (no `_` in the map)
    input.extend_from_slice(b"1,2,\n"); // trailing comma: empty third field
    input.extend_from_slice(b"1,abc,3\n"); // bad number
    input.extend_from_slice(b"1,2.5.1,3\n"); // bad number
    input.extend_from_slice(b"1,,3\n"); // empty field
    input.extend_from_slice(b"NaN,2,3\n"); // non-finite
    input.extend_from_slice(b"1,inf,3\n"); // non-finite
    input.extend_from_slice(b"1,1e400,3\n"); // overflows to inf
    input.extend_from_slice(&vec![b'7'; MAX_LINE + 10]);
    input.extend_from_slice(b"\n");
    input.extend_from_slice(b"1,2,3\n");
    let (f, st, meta) = run(&spec("x,y,z"), &input);
    assert_eq!(
        st,
        DecodeStats {
            frames: 1,
            skipped_lines: 4,
            bad_field_count: 2,
            bad_number: 4,
            non_finite: 3,
            overlong_line: 1,
            first_error: Some("line 5: wrong number of fields".into()),
            ..DecodeStats::default()
        }
    );
    assert_eq!(meta, Some(200.0));
    assert_eq!(f[0].raw, [1.0, 2.0, 3.0]);
    assert_eq!(f[0].t_s, 0.0);
}

#[test]
fn decode_text_overlong_is_bounded_and_counted_once() {
    let mut d = TextDecoder::new(&spec("x,y,z"));
    let mut out = Vec::new();
    for _ in 0..1000 {
        d.feed(&[b'1'; 1000], &mut out);
        assert!(d.carry.capacity() <= 2 * MAX_LINE + 1024);
    }
    d.feed(b"9\n1,2,3\n", &mut out);
    d.finish(&mut out);
    assert_eq!(d.stats().overlong_line, 1);
    assert_eq!(out.len(), 1);
    // A line of exactly MAX_LINE bytes is still a line (here a bad one).
    let mut l = vec![b' '; MAX_LINE - 5];
    l.extend_from_slice(b"1,2,3\n");
    let (f, st, _) = run(&spec("x,y,z"), &l);
    assert_eq!((f.len(), st.overlong_line), (1, 0));
}

#[test]
fn decode_text_partial_line_waits_for_newline() {
    let mut d = TextDecoder::new(&spec("t,x,y,z"));
    let mut out = Vec::new();
    d.feed(b"0.5,1,2,3\n1.0,4,5", &mut out);
    assert_eq!(out.len(), 1);
    d.feed(b",6", &mut out);
    assert_eq!(out.len(), 1);
    // A CR ends the line (a CR-only stream is not one endless line); the LF of the
    // CR LF pair, arriving in the next chunk, is not a second (empty) line.
    d.feed(b"\r", &mut out);
    assert_eq!(out.len(), 2);
    d.feed(b"\n", &mut out);
    assert_eq!(out.len(), 2);
    assert_eq!(d.stats().skipped_lines, 0);
    assert_eq!(out[1].raw, [4.0, 5.0, 6.0]);
    assert_eq!(out[1].t_s, 1.0);
    d.feed(b"1.5,7,8,9", &mut out);
    d.finish(&mut out);
    assert_eq!(out.len(), 3);
    assert_eq!(out[2].t_s, 1.5);
}

/// `gx,gy,gz` become the frame's angular rate in rad/s, whatever the column order and unit;
/// without them a frame has none.
#[test]
fn decode_text_gyro_columns() {
    use super::super::GyroUnit;
    let (f, st, _) = run(
        &spec("t,x,y,z,temp,gx,gy,gz"),
        b"0.01,1,2,3,24.5,0.01,-0.02,0.5\r\n0.02,1,2,3,24.5,0,0,-1e-3\r\n",
    );
    assert_eq!(st.errors(), 0);
    assert_eq!(f[0].raw, [1.0, 2.0, 3.0]);
    assert_eq!(f[0].temp_c, Some(24.5));
    assert_eq!(f[0].gyro_rad_s, Some([0.01, -0.02, 0.5]));
    assert_eq!(f[1].gyro_rad_s, Some([0.0, 0.0, -1e-3]));
    // Any order, skipped fields between.
    let (f, _, _) = run(&spec("gz,_,gx,x,y,z,gy"), b"3 9 1 10 20 30 2\n");
    assert_eq!(f[0].raw, [10.0, 20.0, 30.0]);
    assert_eq!(f[0].gyro_rad_s, Some([1.0, 2.0, 3.0]));
    assert_eq!(f[0].temp_c, None);
    // deg/s and MPU-6050 counts (131 per °/s at ±250 °/s).
    let mut s = spec("x,y,z,gx,gy,gz");
    s.gyro_unit = GyroUnit::DegS;
    let (f, _, _) = run(&s, b"0,0,1,90,-180,0\n");
    assert_eq!(
        f[0].gyro_rad_s,
        Some([std::f64::consts::FRAC_PI_2, -std::f64::consts::PI, 0.0])
    );
    s.gyro_unit = GyroUnit::CountsPerDegS(131.0);
    s.label = Some("a/g:".into());
    let (f, st, _) = run(&s, b"a/g:\t-1204\t312\t16001\t131\t-262\t0\r\n");
    assert_eq!(st.frames, 1);
    let g = f[0].gyro_rad_s.expect("gyro");
    assert!((g[0] - 1f64.to_radians()).abs() < 1e-15, "{g:?}");
    assert!((g[1] + 2f64.to_radians()).abs() < 1e-15, "{g:?}");
    assert_eq!(g[2], 0.0);
    // The same lines with the gyro fields skipped: same readings, no rate.
    let (f, _, _) = run(&spec("x,y,z,_,_,_"), b"0,0,1,90,-180,0\n");
    assert_eq!((f[0].raw, f[0].gyro_rad_s), ([0.0, 0.0, 1.0], None));
}

/// A bad gyro field costs the line, counted like a bad reading: a frame with a made-up
/// rate would bias the hold's gyro mean.
#[test]
fn decode_text_gyro_bad_fields_are_counted() {
    let input = b"1,2,3,0.1,0.2\n1,2,3,0.1,abc,0.3\n1,2,3,nan,0.2,0.3\n1,2,3,0.1,0.2,0.3\n";
    let (f, st, _) = run(&spec("x,y,z,gx,gy,gz"), input);
    assert_eq!(f.len(), 1);
    assert_eq!(f[0].gyro_rad_s, Some([0.1, 0.2, 0.3]));
    assert_eq!(
        (st.bad_field_count, st.bad_number, st.non_finite),
        (1, 1, 1),
        "{st:?}"
    );
    assert_eq!(
        st.first_error.as_deref(),
        Some("line 1: wrong number of fields")
    );
}

#[test]
fn decode_text_time_units() {
    for (u, want) in [
        (TimeUnit::S, 1500.0),
        (TimeUnit::Ms, 1.5),
        (TimeUnit::Us, 1.5e-3),
        (TimeUnit::Ns, 1.5e-6),
    ] {
        let mut s = spec("t,x,y,z");
        s.time_unit = u;
        let (f, _, _) = run(&s, b"1500 1 2 3\n");
        assert_eq!(f[0].t_s, want, "{u:?}");
    }
}

#[test]
fn decode_text_index_counts_valid_frames_only() {
    let (f, _, _) = run(&spec("x,y,z"), b"1,2,3\nbad,line\n1,x,3\n4,5,6\n");
    assert_eq!(f.len(), 2);
    assert_eq!(f[1].t_s, 0.01);
}

#[test]
fn decode_text_metadata_after_first_frame_ignored() {
    let (f, _, meta) = run(&spec("x,y,z"), b"1,2,3\nFs,10\n4,5,6\n");
    assert_eq!(meta, None);
    assert_eq!(f[1].t_s, 0.01);
}

#[test]
fn decode_text_number_forms() {
    for (txt, want) in [
        ("0", 0.0),
        ("-0", -0.0),
        ("+5", 5.0),
        ("5.", 5.0),
        (".5", 0.5),
        ("-.5", -0.5),
        ("9.806650000E0", 9.80665),
        ("-1.234567890E-2", -0.0123456789),
        ("3.3108000e+04", 33108.0),
        ("0.000123", 0.000123),
        ("12345678901234567890123", 12345678901234567890123.0),
        ("1e-300", 1e-300),
        ("0.1", 0.1),
    ] {
        let (v, end) = parse_number(txt.as_bytes(), 0);
        assert_eq!(v, Some(want), "{txt}");
        assert_eq!(end, txt.len());
        assert_eq!(v.map(f64::to_bits), Some(want.to_bits()), "{txt} sign");
    }
    for bad in [
        "", "-", ".", "e5", "1e", "1e+", "1.2.3", "12abc", "--1", "0x10",
    ] {
        assert_eq!(parse_number(bad.as_bytes(), 0).0, None, "{bad}");
    }
    assert!(parse_number(b"nan", 0).0.is_some_and(f64::is_nan));
    assert_eq!(parse_number(b"-inf", 0).0, Some(f64::NEG_INFINITY));
}

proptest! {
    #[test]
    fn decode_text_parse_number_matches_std(
        s in "[+-]?[0-9]{0,22}(\\.[0-9]{0,22})?([eE][+-]?[0-9]{1,3})?"
    ) {
        let std = s.parse::<f64>().ok();
        let (mine, end) = parse_number(s.as_bytes(), 0);
        prop_assert_eq!(mine.map(f64::to_bits), std.map(f64::to_bits), "{}", s);
        prop_assert_eq!(end, s.len());
    }

    #[test]
    fn decode_text_parse_number_roundtrips_f64(v in any::<f64>().prop_filter("finite", |v| v.is_finite()), p in 0usize..10) {
        for s in [format!("{v}"), format!("{v:e}"), format!("{v:.p$}"), format!("{v:.p$e}")] {
            let (mine, _) = parse_number(s.as_bytes(), 0);
            prop_assert_eq!(mine.map(f64::to_bits), s.parse::<f64>().ok().map(f64::to_bits), "{}", s);
        }
    }
}
