use super::*;

#[test]
fn decode_columns_parse_and_display() {
    for s in ["t,x,y,z", "x,y,z,_,_,_", "x,y,z", "_,z,t,y,x"] {
        let c = Columns::parse(s).expect("valid");
        assert_eq!(c.to_string(), s);
    }
    let c = Columns::parse(" t , x,y ,z ").expect("valid");
    assert_eq!(c.to_string(), "t,x,y,z");
    assert_eq!(c.field_count(), 4);
    assert!(c.has_time());
    assert!(!Columns::parse("x,y,z,_").expect("valid").has_time());
    let t = Columns::parse("t,x,y,z,temp").expect("valid");
    assert!(t.has_temp() && t.to_string() == "t,x,y,z,temp");
    assert!(!t.has_gyro());
    for s in [
        "t,x,y,z,temp,gx,gy,gz",
        "gz,gy,gx,x,y,z",
        "x,y,z,_,gx,gy,gz,_",
    ] {
        let c = Columns::parse(s).expect("valid");
        assert!(c.has_gyro(), "{s}");
        assert_eq!(c.to_string(), s);
    }
}

#[test]
fn decode_columns_gyro_is_all_three_or_none() {
    let e = |s: &str| Columns::parse(s).expect_err("invalid").to_string();
    assert_eq!(
        e("t,x,y,z,gx"),
        "`gy` is missing; gx, gy and gz come all three or none"
    );
    assert_eq!(
        e("t,x,y,z,gx,gy"),
        "`gz` is missing; gx, gy and gz come all three or none"
    );
    assert_eq!(
        e("x,y,z,gz,gy"),
        "`gx` is missing; gx, gy and gz come all three or none"
    );
    assert_eq!(e("x,y,z,gx,gy,gz,gx"), "`gx` appears twice");
    // The accelerometer's axes are checked first: a gyro is no substitute for them.
    assert_eq!(
        e("t,gx,gy,gz"),
        "`x` is missing; x, y and z are each required once"
    );
    assert_eq!(
        e("x,y,z,wx"),
        "unknown field `wx`, expected t, x, y, z, temp, gx, gy, gz or _"
    );
}

#[test]
fn decode_gyro_unit_forms_and_errors() {
    use std::f64::consts::PI;
    for (s, want) in [
        ("rad/s", GyroUnit::RadS),
        (" RAD/S ", GyroUnit::RadS),
        ("deg/s", GyroUnit::DegS),
        ("dps", GyroUnit::DegS),
        ("°/s", GyroUnit::DegS),
        ("131 lsb/(deg/s)", GyroUnit::CountsPerDegS(131.0)),
        ("131 LSB/(°/s)", GyroUnit::CountsPerDegS(131.0)),
        ("16.4 lsb/dps", GyroUnit::CountsPerDegS(16.4)),
        ("65.5 counts/(deg/s)", GyroUnit::CountsPerDegS(65.5)),
        ("4800 lsb/(rad/s)", GyroUnit::CountsPerRadS(4800.0)),
    ] {
        assert_eq!(GyroUnit::parse(s), Ok(want), "{s}");
        // What it prints reads back as itself.
        assert_eq!(GyroUnit::parse(&want.to_string()), Ok(want), "{s}");
    }
    assert_eq!(GyroUnit::DegS.rad_s_per_unit(), PI / 180.0);
    let mpu = GyroUnit::CountsPerDegS(131.0).rad_s_per_unit();
    assert!((131.0 * mpu - 1f64.to_radians()).abs() < 1e-18);
    assert_eq!(
        GyroUnit::CountsPerRadS(4800.0).rad_s_per_unit(),
        1.0 / 4800.0
    );
    let e = |s: &str| GyroUnit::parse(s).expect_err("invalid").to_string();
    assert_eq!(
        e("rpm"),
        "unknown gyro unit `rpm`, expected rad/s, deg/s or raw counts as e.g. `131 lsb/(deg/s)`"
    );
    assert_eq!(
        e("131 lsb/(rev/s)"),
        "unknown gyro unit `131 lsb/(rev/s)`, expected rad/s, deg/s or raw counts as e.g. `131 lsb/(deg/s)`"
    );
    assert_eq!(
        e("0 lsb/(deg/s)"),
        "gyro sensitivity in `0 lsb/(deg/s)` must be a positive number of counts"
    );
    assert_eq!(
        e("lsb/(deg/s)"),
        "gyro sensitivity in `lsb/(deg/s)` must be a positive number of counts"
    );
    assert!(GyroUnit::parse("-131 lsb/dps").is_err());
    assert!(GyroUnit::parse("nan lsb/dps").is_err());
}

#[test]
fn decode_columns_errors_say_what_is_wrong() {
    let e = |s: &str| Columns::parse(s).expect_err("invalid").to_string();
    assert_eq!(e("x,x,y,z"), "`x` appears twice");
    assert_eq!(e("t,t,x,y,z"), "`t` appears twice");
    assert_eq!(
        e("x,y,q"),
        "unknown field `q`, expected t, x, y, z, temp, gx, gy, gz or _"
    );
    assert_eq!(e("t,x,y,z,temp,temp"), "`temp` appears twice");
    assert_eq!(
        e("x,y"),
        "`z` is missing; x, y and z are each required once"
    );
    assert_eq!(e(""), "no columns given, expected e.g. `t,x,y,z`");
    assert_eq!(
        e("x,,y,z"),
        "field 2 is empty, expected t, x, y, z, temp, gx, gy, gz or _"
    );
}

#[test]
fn decode_spec_serde_flat_toml() {
    let spec: FormatSpec =
        toml::from_str("format = \"text\"\ncolumns = \"t,x,y,z\"\nrate_hz = 100.0\n")
            .expect("toml");
    let mut want = TextSpec::new(Columns::parse("t,x,y,z").expect("valid"));
    want.rate_hz = Some(100.0);
    assert_eq!(spec, FormatSpec::Text(want.clone()));
    let back = toml::to_string(&spec).expect("ser");
    assert_eq!(toml::from_str::<FormatSpec>(&back).expect("de"), spec);

    let spec: FormatSpec = toml::from_str(
        "format = \"text\"\ncolumns = \"x,y,z,_,_,_\"\ntime_unit = \"ms\"\nlabel = \"a/g:\"\n",
    )
    .expect("toml");
    let FormatSpec::Text(t) = spec else {
        panic!("not text")
    };
    assert_eq!(t.time_unit, TimeUnit::Ms);
    assert_eq!(t.label.as_deref(), Some("a/g:"));
    assert_eq!(t.rate_hz, None);

    let w: FormatSpec = toml::from_str("format = \"witmotion\"\n").expect("toml");
    assert_eq!(w, FormatSpec::witmotion());
    let w: FormatSpec = toml::from_str("format = \"witmotion\"\nrate_hz = 200.0\n").expect("toml");
    assert_eq!(w, FormatSpec::WitMotion { rate_hz: 200.0 });

    let bad = toml::from_str::<FormatSpec>("format = \"text\"\ncolumns = \"x,x,y,z\"\n")
        .expect_err("dup");
    assert!(bad.to_string().contains("`x` appears twice"), "{bad}");

    // The gyro unit: absent means rad/s and is not written back; given, it round-trips.
    let FormatSpec::Text(t) =
        toml::from_str::<FormatSpec>("format = \"text\"\ncolumns = \"t,x,y,z,gx,gy,gz\"\n")
            .expect("toml")
    else {
        panic!("not text")
    };
    assert_eq!(t.gyro_unit, GyroUnit::RadS);
    assert!(!toml::to_string(&FormatSpec::Text(t))
        .expect("ser")
        .contains("gyro"));
    let spec: FormatSpec = toml::from_str(
        "format = \"text\"\ncolumns = \"x,y,z,temp,gx,gy,gz\"\ngyro_unit = \"131 lsb/(deg/s)\"\n",
    )
    .expect("toml");
    let FormatSpec::Text(t) = &spec else {
        panic!("not text")
    };
    assert_eq!(t.gyro_unit, GyroUnit::CountsPerDegS(131.0));
    let back = toml::to_string(&spec).expect("ser");
    assert_eq!(toml::from_str::<FormatSpec>(&back).expect("de"), spec);
    let bad = toml::from_str::<FormatSpec>(
        "format = \"text\"\ncolumns = \"x,y,z,gx,gy,gz\"\ngyro_unit = \"rpm\"\n",
    )
    .expect_err("unit");
    assert!(bad.to_string().contains("unknown gyro unit `rpm`"), "{bad}");
    let bad = toml::from_str::<FormatSpec>("format = \"text\"\ncolumns = \"x,y,z,gx,gy\"\n")
        .expect_err("partial");
    assert!(bad.to_string().contains("`gz` is missing"), "{bad}");
}

#[test]
fn decode_spec_vendor_formats_flat_toml_and_sniff() {
    for (name, spec) in [
        ("xsens", FormatSpec::Xsens { rate_hz: None }),
        ("vectornav", FormatSpec::Vectornav { rate_hz: None }),
        ("mip", FormatSpec::Mip { rate_hz: None }),
    ] {
        let de: FormatSpec = toml::from_str(&format!("format = \"{name}\"\n")).expect("toml");
        assert_eq!(de, spec);
        let with: FormatSpec =
            toml::from_str(&format!("format = \"{name}\"\nrate_hz = 400.0\n")).expect("toml");
        let back = toml::to_string(&with).expect("ser");
        assert!(back.contains("rate_hz = 400.0"), "{back}");
        assert_eq!(toml::from_str::<FormatSpec>(&back).expect("de"), with);
    }
    // Sniffing: repeated frames of each protocol (Xsens MTData2 with one
    // PacketCounter item; MIP empty 0x01 packets; VectorNav common-group Imu frames).
    let xs: Vec<u8> = [0xFA, 0xFF, 0x36, 0x05, 0x10, 0x20, 0x02, 0x04, 0xD2, 0xBE].repeat(8);
    assert_eq!(sniff(&xs), Some("xsens"));
    let mip: Vec<u8> = [0x75, 0x65, 0x01, 0x00, 0xDB, 0x05].repeat(12);
    assert_eq!(sniff(&mip), Some("mip"));
    let mut vn = vec![0xFA, 0x01, 0x00, 0x02];
    vn.extend([0u8; 24]);
    let crc = vectornav::crc16(&vn[1..]);
    vn.extend(crc.to_be_bytes());
    assert_eq!(sniff(&vn.repeat(3)), Some("vectornav"));
    // Neither WitMotion nor text streams are taken for vendor frames.
    let wit: Vec<u8> = [
        0x55, 0x51, 0x1C, 0x00, 0xD3, 0xFF, 0x01, 0x08, 0xE6, 0x09, 0x8C,
    ]
    .repeat(10);
    assert_eq!(sniff(&wit), Some("witmotion"));
    assert_eq!(sniff(&b"0.01,1.0,2.0,9.8\r\n".repeat(6)), Some("text"));
}

#[test]
fn decode_stats_errors_and_json() {
    let s = DecodeStats {
        frames: 10,
        skipped_lines: 3,
        bad_field_count: 1,
        bad_number: 2,
        non_finite: 3,
        overlong_line: 4,
        bad_checksum: 5,
        garbage_bytes: 6,
        other_frames: 7,
        first_error: None,
    };
    assert_eq!(s.errors(), 21);
    let j = serde_json::to_string(&s).expect("json");
    assert!(j.contains("\"bad_checksum\":5"), "{j}");
}
