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
//!
//! This module holds what detection decides and the `--format` argument; `detect` recognises
//! binary protocols and the phone apps' exports, `plain_text` maps the columns of numeric
//! text, and `reading` reads a log's head and its frames.

mod detect;
mod plain_text;
mod reading;

use std::fmt;
use std::str::FromStr;

use crate::decode::{FormatSpec, Refusal};

pub use detect::{detect, resolve};
pub use reading::{for_each_frame, read_head};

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

#[cfg(test)]
mod tests;
