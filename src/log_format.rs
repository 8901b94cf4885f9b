//! Which decoder a log file needs, from its name and its first few KB.
//!
//! Users hand `accelcal fit` whatever they have: a phone export, an imu_tk matrix, a serial
//! capture, the daemon's own raw recording (which is just the device's bytes, so it is detected
//! like any capture of that device). Asking them to name the format would fail exactly the
//! users who do not know it, so the common cases are recognised, and every guess is described
//! in words (`Detected::description`) so a wrong one is visible in the report.
//!
//! Order matters: binary before text (a WitMotion stream can contain printable runs), named
//! headers before field counting (a header is stronger evidence than a count), and refusals
//! (gravity removed) as soon as their evidence is seen.

use std::fmt;
use std::io::Read;
use std::path::Path;
use std::str::FromStr;

use crate::decode::csvhead::header_matches;
use crate::decode::{decoder_for, Columns, FormatSpec, Profile, Refusal, TextSpec, TimeUnit};
use crate::frame::Frame;

/// How much of a file detection reads: enough for metadata, a header and ~100 data lines.
pub const HEAD_BYTES: usize = 16 * 1024;

/// A log that cannot be used, said on one line with the file it concerns (the `fit` command
/// prints `accelcal: <this>`).
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error("{file}: {reason}")]
    Refused { file: String, reason: Refusal },
    #[error("{file}: cannot tell the format ({why}); pass --format text|witmotion|phyphox|sensor-logger|physics-toolbox|imu-tk")]
    Unrecognised { file: String, why: String },
    #[error("{file}: {error}")]
    Io { file: String, error: std::io::Error },
    #[error("{file}: not an accelerometer log: {what}")]
    NotAccelerometer { file: String, what: String },
    #[error("unknown format `{0}`; expected auto, text, witmotion, phyphox, sensor-logger, physics-toolbox or imu-tk")]
    BadFormatArg(String),
}

/// The unit the raw readings are in, as far as the format or the data tell.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Units {
    MetresPerSecond2,
    /// Multiples of standard gravity (WitMotion after its fixed ×16/32768, Physics Toolbox).
    G,
    /// Integer ADC counts; the scale is what the fit is for.
    Counts,
    Unknown,
}

impl Units {
    fn words(self) -> &'static str {
        match self {
            Units::MetresPerSecond2 => "m/s²",
            Units::G => "g",
            Units::Counts => "raw counts",
            Units::Unknown => "unknown units",
        }
    }
}

/// What detection decided.
#[derive(Debug, Clone, PartialEq)]
pub struct Detected {
    pub spec: FormatSpec,
    /// For the report and the log line, e.g. "imu_tk t x y z text (raw counts)".
    pub description: String,
    pub units: Units,
    /// The raw magnitude of 1 g at rest when the unit fixes it (9.80665 for m/s², 1 for g):
    /// lets the fit start from, and sanity-check against, the nominal scale. `None` for counts.
    pub gravity_hint: Option<f64>,
}

impl Detected {
    /// Applies `--rate` (Hz) where the format has no time of its own: text without a `t`
    /// column and WitMotion. Formats with timestamps ignore it, since the stream's own times
    /// are better than a nominal rate.
    pub fn with_rate(mut self, rate_hz: Option<f64>) -> Self {
        let Some(r) = rate_hz.filter(|r| r.is_finite() && *r > 0.0) else {
            return self;
        };
        match &mut self.spec {
            FormatSpec::Text(t) if !t.columns.has_time() => {
                t.rate_hz = Some(r);
                self.description.push_str(&format!(", rate {r} Hz given"));
            }
            FormatSpec::WitMotion { rate_hz } => {
                *rate_hz = r;
                self.description = self
                    .description
                    .replace("100 Hz assumed", &format!("{r} Hz given"));
            }
            _ => {}
        }
        self
    }
}

/// The `--format` argument.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FormatArg {
    Auto,
    Text,
    WitMotion,
    Phyphox,
    SensorLogger,
    PhysicsToolbox,
    ImuTk,
    /// MAVLink RAW_IMU (the other IMU messages through a config's `message`).
    Mavlink,
    Xsens,
    Vectornav,
    Mip,
}

impl FormatArg {
    pub const NAMES: [&'static str; 11] = [
        "auto",
        "text",
        "witmotion",
        "phyphox",
        "sensor-logger",
        "physics-toolbox",
        "imu-tk",
        "mavlink",
        "xsens",
        "vectornav",
        "mip",
    ];
}

impl fmt::Display for FormatArg {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let i = match self {
            FormatArg::Auto => 0,
            FormatArg::Text => 1,
            FormatArg::WitMotion => 2,
            FormatArg::Phyphox => 3,
            FormatArg::SensorLogger => 4,
            FormatArg::PhysicsToolbox => 5,
            FormatArg::ImuTk => 6,
            FormatArg::Mavlink => 7,
            FormatArg::Xsens => 8,
            FormatArg::Vectornav => 9,
            FormatArg::Mip => 10,
        };
        f.write_str(FormatArg::NAMES[i])
    }
}

impl FromStr for FormatArg {
    type Err = LogError;
    fn from_str(s: &str) -> Result<Self, LogError> {
        parse_format_arg(s)
    }
}

/// Parses `--format` (case-insensitive; `_` and `-` interchangeable). Usable as a clap
/// `value_parser`.
pub fn parse_format_arg(s: &str) -> Result<FormatArg, LogError> {
    let norm = s.trim().to_ascii_lowercase().replace('_', "-");
    Ok(match norm.as_str() {
        "auto" => FormatArg::Auto,
        "text" | "csv" => FormatArg::Text,
        "witmotion" | "wit" => FormatArg::WitMotion,
        "phyphox" => FormatArg::Phyphox,
        "sensor-logger" | "sensorlogger" => FormatArg::SensorLogger,
        "physics-toolbox" | "physicstoolbox" => FormatArg::PhysicsToolbox,
        "imu-tk" | "imutk" => FormatArg::ImuTk,
        "mavlink" => FormatArg::Mavlink,
        "xsens" | "mtdata2" => FormatArg::Xsens,
        "vectornav" | "vn" => FormatArg::Vectornav,
        "mip" | "microstrain" => FormatArg::Mip,
        _ => return Err(LogError::BadFormatArg(s.to_string())),
    })
}

/// Every frame of the log at `path` within `window`, in order, as the core's decoder reads it
/// 64 KiB at a time (constant memory): the second passes of `fit --report` and `noise`. Returns
/// the decoder, for its counters and refusal.
pub fn for_each_frame(
    path: &Path,
    spec: &FormatSpec,
    window: crate::pipeline::TimeWindow,
    mut each: impl FnMut(&Frame),
) -> std::io::Result<Box<dyn crate::decode::Decoder>> {
    let mut dec = decoder_for(spec);
    let mut f = std::fs::File::open(path)?;
    let mut buf = vec![0u8; 64 * 1024];
    let mut frames = Vec::new();
    loop {
        let n = f.read(&mut buf)?;
        frames.clear();
        if n == 0 {
            dec.finish(&mut frames);
        } else {
            dec.feed(&buf[..n], &mut frames);
        }
        frames
            .iter()
            .filter(|fr| window.contains(fr.t_s))
            .for_each(&mut each);
        if n == 0 {
            return Ok(dec);
        }
    }
}

/// Reads the first [`HEAD_BYTES`] of a file for [`detect`].
pub fn read_head(path: &Path) -> Result<Vec<u8>, LogError> {
    let io = |error| LogError::Io {
        file: path.display().to_string(),
        error,
    };
    let f = std::fs::File::open(path).map_err(io)?;
    let mut head = Vec::with_capacity(HEAD_BYTES);
    f.take(HEAD_BYTES as u64)
        .read_to_end(&mut head)
        .map_err(io)?;
    Ok(head)
}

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

/// The complete lines of `head`, trimmed (a cut last line is dropped when others exist).
fn text_lines(head: &[u8]) -> Vec<String> {
    let text = String::from_utf8_lossy(head);
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    // A lone CR ends a line too, as in the core's text decoder (old Mac and some serial
    // terminals' logs, and the daemon's own recording of such a device).
    let mut lines: Vec<&str> = text.split(['\n', '\r']).collect();
    if lines.len() > 1 && !text.ends_with(['\n', '\r']) {
        lines.pop();
    }
    lines
        .into_iter()
        .map(|l| l.trim().to_string())
        .filter(|l| !l.is_empty())
        .collect()
}

fn split_fields(s: &str) -> Vec<&str> {
    s.split([',', ';', ' ', '\t'])
        .filter(|f| !f.is_empty())
        .collect()
}

fn is_number(f: &str) -> bool {
    f.parse::<f64>().is_ok()
}

/// The numeric fields of a data line, after one leading label token (`a/g:`) if there is one.
fn data_fields(line: &str) -> Option<Vec<&str>> {
    if line.starts_with('#') {
        return None;
    }
    let mut f = split_fields(line);
    if f.first().is_some_and(|t| !is_number(t)) {
        f.remove(0);
    }
    (f.len() >= 3 && f.iter().all(|t| is_number(t))).then_some(f)
}

fn is_data_line(line: &str) -> bool {
    data_fields(line).is_some()
}

/// What a header name says a column is.
fn role_of(name: &str) -> Option<char> {
    let n: String = name
        .to_ascii_lowercase()
        .chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .collect();
    let n = n.as_str();
    for (axis, c) in [("x", 'x'), ("y", 'y'), ("z", 'z')] {
        let hit = [
            "",
            "a",
            "acc",
            "accel",
            "acceleration",
            "accelerometer",
            "raw",
            "rawacc",
            "gf",
        ]
        .iter()
        .any(|p| n == format!("{p}{axis}"));
        if hit {
            return Some(c);
        }
    }
    if [
        "t",
        "time",
        "timestamp",
        "ts",
        "seconds",
        "elapsed",
        "tms",
        "timems",
        "timeus",
        "millis",
        "micros",
        "ms",
        "us",
    ]
    .contains(&n)
    {
        return Some('t');
    }
    None
}

fn time_unit_of_name(name: &str) -> Option<TimeUnit> {
    let n: String = name
        .to_ascii_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric())
        .collect();
    let ends = |s: &[&str]| s.iter().any(|x| n.ends_with(x));
    if ends(&["ms", "millis", "milliseconds"]) {
        Some(TimeUnit::Ms)
    } else if ends(&["us", "µs", "micros", "microseconds"]) {
        Some(TimeUnit::Us)
    } else if ends(&["ns", "nanos", "nanoseconds"]) {
        Some(TimeUnit::Ns)
    } else {
        None
    }
}

/// Seconds, ms, µs or ns from the median time step: sample rates between 2 Hz and 2 kHz give
/// disjoint step ranges in each unit.
fn time_unit_of_steps(ts: &[f64]) -> TimeUnit {
    let mut d: Vec<f64> = ts
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| *d > 0.0 && d.is_finite())
        .collect();
    d.sort_by(f64::total_cmp);
    match d.get(d.len() / 2) {
        Some(&m) if m >= 5e5 => TimeUnit::Ns,
        Some(&m) if m >= 500.0 => TimeUnit::Us,
        Some(&m) if m >= 0.5 => TimeUnit::Ms,
        _ => TimeUnit::S,
    }
}

/// Plain numeric text: the column map from a header when its names say it, else from the
/// field count (3 → x,y,z; first column increasing → t,x,y,z,…; else x,y,z,_,…).
fn guess_text(lines: &[String]) -> Option<Detected> {
    let data: Vec<Vec<&str>> = lines.iter().filter_map(|l| data_fields(l)).collect();
    if data.is_empty() {
        return None;
    }
    let mut counts = std::collections::BTreeMap::<usize, usize>::new();
    for d in &data {
        *counts.entry(d.len()).or_default() += 1;
    }
    let (&n, _) = counts.iter().max_by_key(|(k, c)| (**c, **k))?;
    let rows: Vec<Vec<f64>> = data
        .iter()
        .filter(|d| d.len() == n)
        .map(|d| d.iter().filter_map(|t| t.parse().ok()).collect())
        .collect();
    let first_data = lines.iter().position(|l| is_data_line(l)).unwrap_or(0);
    let pre = &lines[..first_data];

    // Metadata rate (`Fs,100`) before the data.
    let rate = pre.iter().find_map(|l| {
        let f = split_fields(l);
        match f.as_slice() {
            [k, v]
                if ["fs", "rate", "rate_hz", "sample_rate"]
                    .contains(&k.trim_end_matches([':', '=']).to_ascii_lowercase().as_str()) =>
            {
                v.parse::<f64>().ok().filter(|r| r.is_finite() && *r > 0.0)
            }
            _ => None,
        }
    });

    // A header right before the data, with names we understand.
    let header = pre.last().map(|h| split_fields(h)).filter(|h| h.len() == n);
    let mut roles: Option<Vec<char>> = header.as_ref().and_then(|h| {
        let r: Vec<char> = h.iter().map(|name| role_of(name).unwrap_or('_')).collect();
        let once = |c| r.iter().filter(|&&x| x == c).count() == 1;
        (once('x') && once('y') && once('z') && r.iter().filter(|&&x| x == 't').count() <= 1)
            .then_some(r)
    });
    let from_header = roles.is_some();
    let col = |k: usize| {
        rows.iter()
            .filter_map(|r| r.get(k).copied())
            .collect::<Vec<f64>>()
    };
    let increasing =
        |v: &[f64]| v.len() >= 2 && v.windows(2).all(|w| w[1] >= w[0]) && v.last() > v.first();
    if roles.is_none() {
        let mut r = if n == 3 {
            vec!['x', 'y', 'z']
        } else if increasing(&col(0)) {
            vec!['t', 'x', 'y', 'z']
        } else {
            vec!['x', 'y', 'z']
        };
        r.resize(n, '_');
        roles = Some(r);
    }
    let roles = roles?;
    let col_str: Vec<String> = roles.iter().map(|c| c.to_string()).collect();
    let cols = Columns::parse(&col_str.join(",")).ok()?;

    let t_idx = roles.iter().position(|&c| c == 't');
    let time_unit = t_idx
        .map(|k| {
            header
                .as_ref()
                .and_then(|h| h.get(k))
                .and_then(|name| time_unit_of_name(name))
                .unwrap_or_else(|| time_unit_of_steps(&col(k)))
        })
        .unwrap_or_default();

    // Units from the data.
    let xyz: Vec<usize> = ['x', 'y', 'z']
        .iter()
        .filter_map(|c| roles.iter().position(|r| r == c))
        .collect();
    let mut norms: Vec<f64> = rows
        .iter()
        .map(|r| {
            xyz.iter()
                .map(|&k| r.get(k).map_or(0.0, |v| v * v))
                .sum::<f64>()
                .sqrt()
        })
        .collect();
    norms.sort_by(f64::total_cmp);
    let median = norms.get(norms.len() / 2).copied().unwrap_or(0.0);
    let integral = rows.iter().all(|r| {
        xyz.iter()
            .all(|&k| r.get(k).is_some_and(|v| v.fract() == 0.0))
    });
    let (units, gravity_hint) = if (0.7..1.3).contains(&median) {
        (Units::G, Some(1.0))
    } else if (7.0..13.0).contains(&median) {
        (
            Units::MetresPerSecond2,
            Some(crate::model::STANDARD_GRAVITY),
        )
    } else if integral {
        (Units::Counts, None)
    } else {
        (Units::Unknown, None)
    };

    let ws_exp = data
        .iter()
        .all(|d| d.iter().all(|t| t.contains(['e', 'E'])))
        && lines
            .iter()
            .filter(|l| is_data_line(l))
            .all(|l| !l.contains([',', ';']));
    let tokens_int = data
        .iter()
        .all(|d| d.iter().all(|t| t.parse::<i64>().is_ok()));
    let mut description = if ws_exp && n == 4 && t_idx == Some(0) && !from_header {
        "imu_tk t x y z text".to_string()
    } else if n == 6 && tokens_int && !from_header && t_idx.is_none() {
        format!("text {cols} (6 integers: an MPU-6050 sketch's ax,ay,az,gx,gy,gz)")
    } else if from_header {
        format!("text {cols} (from the header)")
    } else {
        format!("text {cols} ({n} fields)")
    };
    description.push_str(&format!(" ({})", units.words()));
    if t_idx.is_some() && time_unit != TimeUnit::S {
        description.push_str(&format!(", time in {time_unit:?}").to_lowercase());
    }
    if let (None, Some(r)) = (t_idx, rate) {
        description.push_str(&format!(", rate {r} Hz from metadata"));
    }
    let mut spec = TextSpec::new(cols);
    spec.time_unit = time_unit;
    spec.rate_hz = if t_idx.is_none() { rate } else { None };
    Some(Detected {
        spec: FormatSpec::Text(spec),
        description,
        units,
        gravity_hint,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A phyphox "Acceleration with g" export in one of the five CSV variants (the same
    /// sample file the core's CSV decoder tests use).
    fn phyphox_sample(sep: char, comma_decimal: bool) -> String {
        include_str!("../crates/accelcal-core/src/decode/phyphox_sample.csv")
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
        let e =
            resolve(Path::new("x.csv"), lin.as_bytes(), FormatArg::Phyphox).expect_err("refused");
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
        let e = resolve(Path::new("s.csv"), user.as_bytes(), FormatArg::SensorLogger)
            .expect_err("data");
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
        let s =
            b"# logger v2\ntime_ms,gx,gy,gz,ax,ay,az\n0,1,2,3,0.1,0.2,9.8\n10,1,2,3,0.1,0.2,9.8\n";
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
}
