use super::*;
use crate::decode::{decoder_for, FormatSpec, GyroUnit, TextSpec, TimeUnit};
use proptest::prelude::*;
use std::path::Path;

/// A phyphox "Acceleration with g" export in one of the five CSV variants (the same
/// sample file the core's CSV decoder tests use).
fn phyphox_sample(sep: char, comma_decimal: bool) -> String {
    include_str!("../../crates/accelcal-core/src/decode/phyphox_sample.csv")
        .lines()
        .map(|line| {
            let cells: Vec<String> = line
                .split(',')
                .map(|c| {
                    if comma_decimal {
                        c.replace('.', ",")
                    } else {
                        c.to_string()
                    }
                })
                .collect();
            cells.join(&sep.to_string()) + "\n"
        })
        .collect()
}

/// A recording and its head (the bytes `detect` looks at); see [`crate::testdata`] for
/// what happens when it is missing.
fn shared(path: &str) -> Option<(std::path::PathBuf, Vec<u8>)> {
    let p = crate::testdata::recording(path)?;
    let head = read_head(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    Some((p, head))
}

/// The detected spec reads the whole file without a single bad line.
fn assert_decodes(p: &Path, d: &Detected, frames: u64) {
    let bytes = std::fs::read(p).expect("read");
    let mut dec = decoder_for(&d.spec);
    let mut out = Vec::new();
    dec.feed(&bytes, &mut out);
    dec.finish(&mut out);
    assert_eq!(dec.stats().frames, frames, "{:?}", dec.stats());
    assert_eq!(dec.stats().errors(), 0, "{:?}", dec.stats());
}

fn text_spec(d: &Detected) -> &TextSpec {
    match &d.spec {
        FormatSpec::Text(t) => t,
        other => panic!("not text: {other:?}"),
    }
}

#[test]
fn detect_xsens_acc_mat_is_imu_tk_text() {
    let Some((p, head)) = shared("imu_tk/xsens_acc.mat") else {
        return;
    };
    let d = detect(&p, &head).expect("detected");
    let t = text_spec(&d);
    assert_eq!(t.columns.to_string(), "t,x,y,z");
    assert_eq!(t.time_unit, TimeUnit::S);
    assert_eq!(d.units, Units::Counts);
    assert_decodes(&p, &d, 51_175);
    assert!(
        d.description.starts_with("imu_tk t x y z text"),
        "{}",
        d.description
    );
}

#[test]
fn detect_tomisuarez_csv_six_ints_rate_from_metadata() {
    let Some((p, head)) = shared("mpu6050-tomisuarez/example_data_calibration.csv") else {
        return;
    };
    let d = detect(&p, &head).expect("detected");
    let t = text_spec(&d);
    assert_eq!(t.columns.to_string(), "x,y,z,_,_,_");
    assert_eq!(t.rate_hz, Some(100.0));
    // 10,250 lines: 4 metadata, 1 header, 10,245 rows (the folder README rounds to 10,244).
    assert_decodes(&p, &d, 10_245);
    assert_eq!(d.units, Units::Counts);
    assert!(
        d.description.contains("rate 100 Hz from metadata"),
        "{}",
        d.description
    );
}

#[test]
fn detect_phyphox_variants_and_linear_refusal() {
    for (sep, comma) in [
        (',', false),
        ('\t', false),
        (';', false),
        ('\t', true),
        (';', true),
    ] {
        let s = phyphox_sample(sep, comma);
        let d = detect(Path::new("Raw Data.csv"), s.as_bytes()).expect("detected");
        assert_eq!(d.spec, FormatSpec::Phyphox, "{sep:?} {comma}");
        assert_eq!(d.gravity_hint, Some(crate::model::STANDARD_GRAVITY));
    }
    let lin = "\"Time (s)\";\"Linear Acceleration x (m/s^2)\";\"Linear Acceleration y (m/s^2)\";\"Linear Acceleration z (m/s^2)\"\n1,0;0,1;0,2;0,3\n";
    let e = detect(Path::new("Raw Data.csv"), lin.as_bytes()).expect_err("refused");
    let msg = e.to_string();
    assert!(
        msg.starts_with("Raw Data.csv: this is phyphox's Acceleration (without g)"),
        "{msg}"
    );
    assert!(!msg.contains('\n'));
    // phyphox's own Accelerometer.csv (simple experiments) includes g: the name alone
    // refuses only Sensor Logger's file.
    let s = phyphox_sample(',', false);
    let d = detect(Path::new("Accelerometer.csv"), s.as_bytes()).expect("phyphox");
    assert_eq!(d.spec, FormatSpec::Phyphox);
    // Naming the format does not bypass the refusal.
    let e = resolve(Path::new("x.csv"), lin.as_bytes(), FormatArg::Phyphox).expect_err("refused");
    assert!(matches!(e, LogError::Refused { .. }), "{e}");
}

fn sensor_logger(g: f64) -> String {
    let mut s = "time,seconds_elapsed,z,y,x\n".to_string();
    for i in 0..50 {
        let t = 1_700_000_000_000_000_000u64 + i * 10_000_000;
        s += &format!(
            "{t},{},{},0.01,-0.02\n",
            i as f64 * 0.01,
            g + 0.01 * (i % 3) as f64
        );
    }
    s
}

#[test]
fn detect_sensor_logger_total_and_refusals() {
    let total = sensor_logger(9.81);
    let d = detect(Path::new("TotalAcceleration.csv"), total.as_bytes()).expect("ok");
    assert_eq!(d.spec, FormatSpec::SensorLogger);
    let d = detect(Path::new("AccelerometerUncalibrated.csv"), total.as_bytes()).expect("ok");
    assert_eq!(d.spec, FormatSpec::SensorLogger);
    // By name, even with gravity-like data.
    let e = detect(Path::new("/tmp/Accelerometer.csv"), total.as_bytes()).expect_err("name");
    let msg = e.to_string();
    assert!(msg.starts_with("/tmp/Accelerometer.csv: "), "{msg}");
    assert!(
        msg.contains("use TotalAcceleration.csv or AccelerometerUncalibrated.csv"),
        "{msg}"
    );
    // By the data, when the file was renamed.
    let user = sensor_logger(0.0);
    let e = detect(Path::new("session3.csv"), user.as_bytes()).expect_err("data");
    assert!(e.to_string().contains("median |a| = 0.0"), "{e}");
    let e =
        resolve(Path::new("s.csv"), user.as_bytes(), FormatArg::SensorLogger).expect_err("data");
    assert!(matches!(e, LogError::Refused { .. }));
    // iOS uncalibrated in g is not mistaken for gravity-free data.
    let g_units = sensor_logger(1.0);
    assert!(detect(
        Path::new("AccelerometerUncalibrated.csv"),
        g_units.as_bytes()
    )
    .is_ok());
}

#[test]
fn detect_refuses_other_sensors_exports() {
    // phyphox "Location (GPS)", "Gyroscope", "Magnetometer": the same Raw Data.csv name.
    let gps = "\"Time (s)\",\"Latitude (°)\",\"Longitude (°)\",\"Altitude (m)\",\"Altitude WGS84 (m)\",\"Speed (m/s)\",\"Direction (°)\",\"Distance (km)\",\"Horizontal Accuracy (m)\",\"Vertical Accuracy (m)\",\"Satellites\"\n\
               1.0E0,5.07786E1,6.06122E0,2.1E2,2.6E2,0.0E0,0.0E0,0.0E0,4.0E0,3.0E0,1.2E1\n\
               2.0E0,5.07786E1,6.06122E0,2.1E2,2.6E2,0.0E0,0.0E0,0.0E0,4.0E0,3.0E0,1.2E1\n";
    let e = detect(Path::new("Raw Data.csv"), gps.as_bytes()).expect_err("GPS");
    let msg = e.to_string();
    assert!(
        msg.starts_with("Raw Data.csv: not an accelerometer log: a GPS (location) export"),
        "{msg}"
    );
    let gyro = "\"Time (s)\",\"Gyroscope x (rad/s)\",\"Gyroscope y (rad/s)\",\"Gyroscope z (rad/s)\",\"Absolute (rad/s)\"\n1.0E-2,1.0E-3,2.0E-3,3.0E-3,4.0E-3\n";
    let e = detect(Path::new("Raw Data.csv"), gyro.as_bytes()).expect_err("gyro");
    assert!(e.to_string().contains("a gyroscope export"), "{e}");
    let mag = "\"Time (s)\",\"Magnetic field x (µT)\",\"Magnetic field y (µT)\",\"Magnetic field z (µT)\",\"Absolute field (µT)\"\n1.0E-2,1.0E1,2.0E1,3.0E1,4.0E1\n";
    let e = detect(Path::new("Raw Data.csv"), mag.as_bytes()).expect_err("mag");
    assert!(e.to_string().contains("a magnetometer export"), "{e}");
    // A GPS receiver's NMEA sentences (a flight controller's GPS port) are named as such.
    let nmea = "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n\
                $GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A\r\n";
    let e = detect(Path::new("gps.log"), nmea.repeat(20).as_bytes()).expect_err("NMEA");
    assert!(
        e.to_string()
            .starts_with("gps.log: not an accelerometer log: NMEA 0183 sentences"),
        "{e}"
    );
    // Prose that mentions a gyroscope (a recording folder's README) is prose.
    let prose = b"This folder holds the gyro and accelerometer recordings.\nSee the paper.\n";
    let e = detect(Path::new("README.md"), prose).expect_err("prose");
    assert!(e.to_string().contains("cannot tell the format"), "{e}");
    // A lone CR ends a line, as in the daemon's own recording of such a device.
    let cr = b"0.00,0.1,0.2,9.8\r0.01,0.1,0.2,9.8\r0.02,0.1,0.2,9.8\r0.03,0.1,0.2,9.8\r";
    let d = detect(Path::new("cr.log"), cr).expect("CR-only text");
    assert!(d.description.contains("t,x,y,z"), "{}", d.description);
    // A logger with gyro and accelerometer columns is an accelerometer log.
    let both =
        b"time_ms,gyro_x,gyro_y,gyro_z,ax,ay,az\n0,1,2,3,0.1,0.2,9.8\n10,1,2,3,0.1,0.2,9.8\n";
    let d = detect(Path::new("a.csv"), both).expect("accelerometer columns");
    assert_eq!(text_spec(&d).columns.to_string(), "t,_,_,_,x,y,z");
}

#[test]
fn detect_physics_toolbox() {
    let s = "time,gFx,gFy,gFz,TgF\n0.01,0.01,0.02,1.0,1.0\n0.02,0.01,0.02,1.0,1.0\n";
    let d = detect(Path::new("sensor.csv"), s.as_bytes()).expect("ok");
    assert_eq!(d.spec, FormatSpec::PhysicsToolbox);
    assert_eq!(d.units, Units::G);
}

fn wit_frame(ty: u8, d: [i16; 4]) -> Vec<u8> {
    let mut f = vec![0x55, ty];
    for v in d {
        f.extend_from_slice(&v.to_le_bytes());
    }
    let sum = f.iter().fold(0u8, |a, &b| a.wrapping_add(b));
    f.push(sum);
    f
}

#[test]
fn detect_witmotion_binary_even_mid_frame() {
    assert_eq!(
        wit_frame(0x51, [28, -45, 2049, 2534]),
        [0x55, 0x51, 0x1C, 0x00, 0xD3, 0xFF, 0x01, 0x08, 0xE6, 0x09, 0x8C]
    );
    let mut s = vec![0x12, 0x34, 0x56];
    for _ in 0..20 {
        s.extend(wit_frame(0x51, [28, -45, 2049, 2534]));
        s.extend(wit_frame(0x52, [1, 2, 3, 2534]));
        s.extend(wit_frame(0x53, [100, -200, 16384, 0]));
    }
    let d = detect(Path::new("capture.raw"), &s).expect("ok");
    assert_eq!(d.spec, FormatSpec::witmotion());
    // Random binary is refused, not read as text.
    let junk: Vec<u8> = (0..2000u32)
        .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
        .collect();
    assert!(matches!(
        detect(Path::new("x.bin"), &junk),
        Err(LogError::Unrecognised { .. })
    ));
}

#[test]
fn detect_plain_text_by_count_and_header() {
    let d = detect(Path::new("a.txt"), b"0.01 0.02 9.81\n0.02 0.01 9.80\n").expect("ok");
    assert_eq!(text_spec(&d).columns.to_string(), "x,y,z");
    assert_eq!(d.units, Units::MetresPerSecond2);
    let s = b"1000,12,-40,16400\n1010,11,-41,16390\n1020,12,-40,16401\n";
    let d = detect(Path::new("a.csv"), s).expect("ok");
    let t = text_spec(&d);
    assert_eq!(t.columns.to_string(), "t,x,y,z");
    assert_eq!(t.time_unit, TimeUnit::Ms);
    let s = b"a/g:\t12\t-40\t16400\t1\t2\t3\na/g:\t11\t-41\t16390\t1\t2\t3\n";
    let d = detect(Path::new("a.log"), s).expect("ok");
    assert_eq!(text_spec(&d).columns.to_string(), "x,y,z,_,_,_");
    let s = b"# logger v2\ntime_ms,gx,gy,gz,ax,ay,az\n0,1,2,3,0.1,0.2,9.8\n10,1,2,3,0.1,0.2,9.8\n";
    let d = detect(Path::new("a.csv"), s).expect("ok");
    let t = text_spec(&d);
    assert_eq!(t.columns.to_string(), "t,_,_,_,x,y,z");
    assert_eq!(t.time_unit, TimeUnit::Ms);
    assert!(detect(Path::new("e.csv"), b"").is_err());
    assert!(detect(Path::new("e.csv"), b"hello\nworld\n").is_err());
}

#[test]
fn detect_format_arg_parsing() {
    for n in FormatArg::NAMES {
        let a = parse_format_arg(n).expect("valid");
        assert_eq!(a.to_string(), n);
    }
    assert_eq!(
        parse_format_arg("Sensor_Logger").ok(),
        Some(FormatArg::SensorLogger)
    );
    let e = parse_format_arg("xml").expect_err("bad");
    assert!(e.to_string().contains("unknown format `xml`"));
    let d = resolve(Path::new("x"), b"", FormatArg::ImuTk).expect("forced");
    assert_eq!(text_spec(&d).columns.to_string(), "t,x,y,z");
    // --rate applies only where the stream has no time.
    assert_eq!(text_spec(&d.with_rate(Some(50.0))).rate_hz, None);
    let d = resolve(Path::new("x"), b"", FormatArg::WitMotion).expect("forced");
    assert_eq!(
        d.with_rate(Some(200.0)).spec,
        FormatSpec::WitMotion { rate_hz: 200.0 }
    );
    let d = detect(Path::new("a"), b"1 2 3\n4 5 6\n").expect("text");
    assert_eq!(text_spec(&d.with_rate(Some(50.0))).rate_hz, Some(50.0));
}

proptest! {
    #[test]
    fn detect_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let _ = detect(Path::new("f"), &bytes);
        for a in FormatArg::NAMES {
            if let Ok(a) = parse_format_arg(a) {
                let _ = resolve(Path::new("Accelerometer.csv"), &bytes, a);
            }
        }
    }
}

/// A header naming gyro and temperature columns maps them (`gx,gy,gz`, `temp`) when it names
/// the rate's unit; without a unit the rate is left out and the description says how to name
/// it; a rate named on two axes only is not a rate.
#[test]
fn detect_gyro_and_temperature_columns_from_a_header() {
    let rows = "0.00,0.1,0.2,9.8,24.5,0.01,-0.02,0.003\n0.01,0.1,0.2,9.8,24.5,0.01,-0.02,0.003\n";
    let with = |header: &str| {
        let text = format!("{header}\n{rows}{rows}");
        detect(Path::new("imu.csv"), text.as_bytes()).expect("detected")
    };
    let d = with("t,ax,ay,az,temp_c,gx_rad_s,gy_rad_s,gz_rad_s");
    let s = text_spec(&d);
    assert_eq!(
        s.columns.to_string(),
        "t,x,y,z,temp,gx,gy,gz",
        "{}",
        d.description
    );
    assert_eq!(s.gyro_unit, GyroUnit::RadS);
    assert!(d.description.contains("gyro in rad/s"), "{}", d.description);
    let d = with("time,accX,accY,accZ,temperature,gyroX_dps,gyroY_dps,gyroZ_dps");
    assert_eq!(text_spec(&d).columns.to_string(), "t,x,y,z,temp,gx,gy,gz");
    assert_eq!(text_spec(&d).gyro_unit, GyroUnit::DegS);
    let d = with("t,ax,ay,az,temp,gx,gy,gz");
    assert_eq!(text_spec(&d).columns.to_string(), "t,x,y,z,temp,_,_,_");
    assert!(
        d.description.contains("name no unit: left out"),
        "{}",
        d.description
    );
    let d = with("t,ax,ay,az,temp,gx_rad_s,gy_rad_s,other");
    assert_eq!(text_spec(&d).columns.to_string(), "t,x,y,z,temp,_,_,_");
    // Decoded: the rate in rad/s whichever unit the header named.
    let text = format!("t,ax,ay,az,temp,gx_dps,gy_dps,gz_dps\n{rows}");
    let d = detect(Path::new("imu.csv"), text.as_bytes()).expect("detected");
    let mut dec = decoder_for(&d.spec);
    let mut frames = Vec::new();
    dec.feed(text.as_bytes(), &mut frames);
    dec.finish(&mut frames);
    let g = frames[0].gyro_rad_s.expect("a rate");
    assert!((g[0] - 0.01f64.to_radians()).abs() < 1e-15, "{g:?}");
    assert_eq!(frames[0].temp_c, Some(24.5));
}
