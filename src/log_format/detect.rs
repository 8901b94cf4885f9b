//! Which decoder a log needs: the IMU protocols and WitMotion by their checksummed frames, the
//! phone apps by their headers (and their gravity-free exports refused), other sensors'
//! exports refused, and plain text handed to [`super::plain_text`].

use std::path::Path;

use super::plain_text::{guess_text, is_data_line, role_of, text_lines};
use super::{Detected, FormatArg, LogError, Units};
use crate::decode::csvhead::header_matches;
use crate::decode::{decoder_for, Columns, FormatSpec, Profile, Refusal, TextSpec};
use crate::frame::Frame;

/// `--format` applied: `auto` detects; a named format is taken as given, but the refusals
/// (gravity removed) are still checked, because naming the app does not make its
/// gravity-free export usable.
pub fn resolve(path: &Path, head: &[u8], arg: FormatArg) -> Result<Detected, LogError> {
    let file = path.display().to_string();
    let d = match arg {
        FormatArg::Auto => return detect(path, head),
        FormatArg::Text => {
            let lines = text_lines(head);
            guess_text(&lines).ok_or_else(|| LogError::Unrecognised {
                file: file.clone(),
                why: "no lines of 3 or more numbers".into(),
            })?
        }
        FormatArg::ImuTk => Detected {
            spec: FormatSpec::Text(TextSpec::new(columns("t,x,y,z"))),
            description: "imu_tk t x y z text".into(),
            units: Units::Unknown,
            gravity_hint: None,
        },
        FormatArg::WitMotion => witmotion(),
        FormatArg::Phyphox => phone(FormatSpec::Phyphox, "phyphox CSV"),
        FormatArg::SensorLogger => phone(FormatSpec::SensorLogger, "Sensor Logger CSV"),
        FormatArg::PhysicsToolbox => phone(FormatSpec::PhysicsToolbox, "Physics Toolbox CSV"),
        FormatArg::Mavlink => imu_protocol("mavlink"),
        FormatArg::Xsens => imu_protocol("xsens"),
        FormatArg::Vectornav => imu_protocol("vectornav"),
        FormatArg::Mip => imu_protocol("mip"),
    };
    check_refusals(path, head, &d.spec).map_err(|reason| LogError::Refused { file, reason })?;
    Ok(d)
}

/// Recognises the format of `path` from its name and `head` (its first bytes).
pub fn detect(path: &Path, head: &[u8]) -> Result<Detected, LogError> {
    let file = path.display().to_string();
    let refused = |reason| LogError::Refused {
        file: file.clone(),
        reason,
    };
    let unrecognised = |why: &str| LogError::Unrecognised {
        file: file.clone(),
        why: why.to_string(),
    };
    if head.is_empty() {
        return Err(unrecognised("the file is empty"));
    }
    // Checksummed frames (several of them) say which protocol it is better than any sign.
    if let Some(p) = crate::decode::sniff(head).filter(|p| *p != "text" && *p != "witmotion") {
        return Ok(imu_protocol(p));
    }
    if looks_witmotion(head) {
        return Ok(witmotion());
    }
    let printable = head
        .iter()
        .filter(|&&b| {
            b.is_ascii_graphic() || matches!(b, b' ' | b'\t' | b'\r' | b'\n') || b >= 0x80
        })
        .count();
    if (printable as f64) < 0.95 * head.len() as f64 {
        return Err(unrecognised(
            "binary data without valid WitMotion 0x55 0x51 frames",
        ));
    }
    let lines = text_lines(head);
    if is_nmea(&lines) {
        return Err(LogError::NotAccelerometer {
            file: file.clone(),
            what: "NMEA 0183 sentences ($GPGGA, $GNRMC, …) from a GPS receiver; is this the \
                   IMU's log (or port)? A flight controller's GPS often sits on the next USB port"
                .to_string(),
        });
    }
    // A header is a header only with data under it: prose that mentions a gyroscope (a
    // recording folder's README) is not a gyroscope export.
    let has_data = lines.iter().any(|l| is_data_line(l));
    for line in lines.iter().take_while(|l| !is_data_line(l)) {
        if let Some(what) = other_sensor_header(line).filter(|_| has_data) {
            return Err(LogError::NotAccelerometer {
                file: file.clone(),
                what: what.to_string(),
            });
        }
        let phones: [(Profile, FormatSpec); 3] = [
            (Profile::Phyphox, FormatSpec::Phyphox),
            (Profile::SensorLogger, FormatSpec::SensorLogger),
            (Profile::PhysicsToolbox, FormatSpec::PhysicsToolbox),
        ];
        for (profile, spec) in phones {
            let is_sl = matches!(profile, Profile::SensorLogger);
            match header_matches(&profile, line.as_bytes()) {
                Err(r) => return Err(refused(r)),
                // Plain `x,y,z` headers are common; Sensor Logger's has `seconds_elapsed`.
                Ok(true) if !is_sl || line.contains("seconds_elapsed") => {
                    check_refusals(path, head, &spec).map_err(refused)?;
                    return Ok(describe_phone(path, spec, line));
                }
                Ok(_) => {}
            }
        }
    }
    guess_text(&lines)
        .ok_or_else(|| unrecognised("no header of a known app and no lines of 3 or more numbers"))
}

/// Most lines are NMEA 0183 sentences: `$`, a talker and a sentence name (`GPGGA`, `GNRMC`),
/// comma-separated fields and a `*hh` checksum. A GPS receiver's stream, which no accelerometer
/// format resembles.
fn is_nmea(lines: &[String]) -> bool {
    let sentence = |l: &String| {
        let b = l.trim().as_bytes();
        b.len() > 9
            && b[0] == b'$'
            && b[1..6].iter().all(u8::is_ascii_uppercase)
            && b[6] == b','
            && b[b.len() - 3] == b'*'
    };
    let n = lines.iter().filter(|l| !l.trim().is_empty()).count();
    n > 0 && lines.iter().filter(|l| sentence(l)).count() * 2 > n
}

/// A header naming another sensor's columns and no acceleration column: a phone app's GPS,
/// gyroscope or magnetometer export (phyphox writes each sensor's `Raw Data.csv` alike), which
/// field counting would otherwise take for `t,x,y,z`.
fn other_sensor_header(line: &str) -> Option<&'static str> {
    let l = line.to_lowercase();
    // Names are quoted and may hold spaces ("Gyroscope x (rad/s)"): split on the separator only.
    let names: Vec<&str> = if line.contains([',', ';', '\t']) {
        line.split([',', ';', '\t']).collect()
    } else {
        line.split_whitespace().collect()
    };
    let has_accel_column = names
        .iter()
        .any(|f| matches!(role_of(f.trim().trim_matches('"')), Some('x' | 'y' | 'z')))
        || l.contains("accel");
    if has_accel_column {
        return None;
    }
    if l.contains("latitude") && l.contains("longitude") {
        Some("a GPS (location) export: its columns are latitude, longitude and altitude; record \"Acceleration with g\" instead")
    } else if l.contains("gyro") || l.contains("rad/s") {
        Some("a gyroscope export (rad/s): record \"Acceleration with g\" instead")
    } else if l.contains("magnetic") || l.contains("µt") {
        Some("a magnetometer export (µT): record \"Acceleration with g\" instead")
    } else {
        None
    }
}

/// Only called with literals, never with input.
fn columns(literal: &str) -> Columns {
    Columns::parse(literal).expect("valid literal column map")
}

/// An IMU protocol by its `sniff` name: every frame carries the device's own time and unit.
fn imu_protocol(name: &str) -> Detected {
    use crate::decode::MavlinkSpec;
    let (spec, description, units) = match name {
        "mavlink" => (
            FormatSpec::Mavlink(MavlinkSpec::default()),
            "MAVLink RAW_IMU (checked frames), raw counts, time from time_usec",
            Units::Counts,
        ),
        "xsens" => (
            FormatSpec::Xsens { rate_hz: None },
            "Xsens MTData2 (checked frames), m/s², time from SampleTimeFine",
            Units::MetresPerSecond2,
        ),
        "vectornav" => (
            FormatSpec::Vectornav { rate_hz: None },
            "VectorNav binary output (checked frames), uncompensated m/s², time from TimeStartup",
            Units::MetresPerSecond2,
        ),
        _ => (
            FormatSpec::Mip { rate_hz: None },
            "MicroStrain MIP IMU set 0x80 (checked frames), g, time from the device",
            Units::G,
        ),
    };
    Detected {
        spec,
        description: description.into(),
        units,
        gravity_hint: None,
    }
}

fn witmotion() -> Detected {
    Detected {
        spec: FormatSpec::witmotion(),
        description: "WitMotion binary (0x55 0x51 frames), g; no time on the wire, 100 Hz assumed"
            .into(),
        units: Units::G,
        gravity_hint: Some(1.0),
    }
}

fn phone(spec: FormatSpec, what: &str) -> Detected {
    let (units, hint) = match spec {
        FormatSpec::PhysicsToolbox => (Units::G, 1.0),
        _ => (Units::MetresPerSecond2, crate::model::STANDARD_GRAVITY),
    };
    Detected {
        spec,
        description: format!("{what}, {}", units.words()),
        units,
        gravity_hint: Some(hint),
    }
}

fn describe_phone(path: &Path, spec: FormatSpec, header: &str) -> Detected {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let sep = if header.contains('\t') {
        "TAB"
    } else if header.contains(';') {
        "';'"
    } else {
        "','"
    };
    let what = match spec {
        FormatSpec::Phyphox => {
            format!("phyphox CSV `{name}` (Acceleration with g), {sep} separator")
        }
        FormatSpec::SensorLogger => format!("Sensor Logger `{name}` (read by header name)"),
        _ => format!("Physics Toolbox CSV `{name}`"),
    };
    let mut d = phone(spec, &what);
    if matches!(d.spec, FormatSpec::SensorLogger)
        && name.to_ascii_lowercase().contains("uncalibrated")
    {
        // iOS writes the uncalibrated file in g unless "Standardise Units & Frames" is on.
        d.description
            .push_str(" (iOS uncalibrated exports may be in g: the fit is unit-agnostic)");
    }
    d
}

/// Refusals that need the file name or the data, not just a header: Sensor Logger's
/// `Accelerometer.csv` shares its header with `TotalAcceleration.csv`.
fn check_refusals(path: &Path, head: &[u8], spec: &FormatSpec) -> Result<(), Refusal> {
    let mut dec = decoder_for(spec);
    let mut frames: Vec<Frame> = Vec::new();
    dec.feed(head, &mut frames);
    if let Some(r) = dec.refusal() {
        return Err(r);
    }
    if !matches!(spec, FormatSpec::SensorLogger) {
        return Ok(());
    }
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let median = median_norm(&frames);
    if name == "accelerometer.csv" {
        return Err(Refusal::SensorLoggerUserAcceleration { median_abs: median });
    }
    if name == "gravity.csv" {
        return Err(Refusal::SensorLoggerGravity);
    }
    // At rest |a| is ≈ 9.8 (m/s²) or ≈ 1 (g, iOS uncalibrated); gravity-free user acceleration
    // is ≈ 0 whenever the phone is still, which is most of a calibration session.
    match median {
        Some(m) if frames.len() >= 5 && m < 0.5 => Err(Refusal::SensorLoggerUserAcceleration {
            median_abs: Some(m),
        }),
        _ => Ok(()),
    }
}

fn median_norm(frames: &[Frame]) -> Option<f64> {
    let mut n: Vec<f64> = frames
        .iter()
        .map(|f| f.raw.iter().map(|v| v * v).sum::<f64>().sqrt())
        .filter(|v| v.is_finite())
        .collect();
    n.sort_by(f64::total_cmp);
    n.get(n.len() / 2).copied()
}

/// Enough well-checksummed frames that text cannot be the explanation: two accelerometer
/// frames, and valid frames covering a third of the bytes (a capture may start mid-frame or
/// hold other frame types).
fn looks_witmotion(head: &[u8]) -> bool {
    let mut i = 0;
    let (mut acc, mut valid) = (0usize, 0usize);
    while i + 11 <= head.len() {
        let f = &head[i..i + 11];
        let sum = f[..10].iter().fold(0u8, |a, &b| a.wrapping_add(b));
        if f[0] == 0x55 && (0x50..=0x5F).contains(&f[1]) && sum == f[10] {
            valid += 1;
            if f[1] == 0x51 {
                acc += 1;
            }
            i += 11;
        } else {
            i += 1;
        }
    }
    acc >= 2 && valid * 11 * 3 >= head.len()
}
