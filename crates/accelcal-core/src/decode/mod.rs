//! Incremental frame decoders: bytes from a port or a file in, [`Frame`]s out.
//!
//! Decoders are fed arbitrary chunks (a serial read returns whatever the UART had), so every
//! decoder keeps only the unfinished tail of the previous chunk and must produce exactly the same
//! frames and counters however the stream is split. Bad input is counted, never fatal: a daemon
//! on a noisy cable has to keep going and tell the user *what kind* of junk it is seeing.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::frame::Frame;

pub mod csvhead;
pub mod mavlink;
#[cfg(test)]
mod testing;
pub mod text;
pub mod witmotion;

// Vendor IMU protocols (binary, self-timed).
pub mod mip;
pub mod vectornav;
mod vendor;
pub mod xsens;

pub use csvhead::{CsvHeaderDecoder, CsvHeaderSpec, Profile, Refusal};
pub use mavlink::{ImuMessage, MavlinkDecoder, MavlinkSpec};
pub use mip::MipDecoder;
pub use text::TextDecoder;
pub use vectornav::VectornavDecoder;
pub use witmotion::WitMotionDecoder;
pub use xsens::XsensDecoder;

/// Rate assumed when neither the configuration nor the stream says otherwise: the most common
/// output rate of the sketches and modules we target.
pub const DEFAULT_RATE_HZ: f64 = 100.0;

/// Longest text line kept. Real lines are < 200 bytes; the limit bounds memory when a binary
/// stream is read as text by mistake.
pub const MAX_LINE: usize = 4096;

/// Which wire format and how to read it.
///
/// Internally tagged by `format` so the daemon's TOML can embed it flat:
/// `format = "text"`, `columns = "t,x,y,z"`, `rate_hz = 100.0` (or `format = "witmotion"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "format", rename_all = "lowercase")]
pub enum FormatSpec {
    /// Delimited text lines with a field map (`t,x,y,z`).
    Text(TextSpec),
    /// WitMotion frames carry no per-sample time, so the output rate configured on the device
    /// (register RRATE) is needed to give samples a time.
    WitMotion {
        /// The device's output rate (Hz), which gives each sample its time.
        #[serde(default = "default_rate_hz")]
        rate_hz: f64,
    },
    /// phyphox CSV export (`Raw Data.csv` of "Acceleration with g", or `Accelerometer.csv`),
    /// any of its five separator/decimal variants; m/s², time in s.
    Phyphox,
    /// Sensor Logger `TotalAcceleration.csv` / `AccelerometerUncalibrated.csv`, read by header
    /// name (`time,seconds_elapsed,z,y,x`).
    #[serde(rename = "sensor-logger", alias = "sensorlogger")]
    SensorLogger,
    /// Physics Toolbox Sensor Suite (`time,gFx,gFy,gFz,…`), in g.
    #[serde(rename = "physics-toolbox", alias = "physicstoolbox")]
    PhysicsToolbox,
    /// Any CSV whose header names the x, y, z (and t) columns.
    #[serde(rename = "csv-header", alias = "csvheader")]
    CsvHeader(CsvHeaderSpec),
    /// MAVLink v1/v2 from a flight controller: one IMU message (`message = "raw_imu"`,
    /// `"scaled_imu"`, `"scaled_imu2"`, `"scaled_imu3"` or `"highres_imu"`), timed by its own
    /// time field. Most of these are already calibrated by the autopilot
    /// ([`mavlink::is_calibrated_stream`]).
    Mavlink(MavlinkSpec),
    // Vendor IMU protocols: each frame carries the device's own time; `rate_hz` is only the
    // fallback for frames without one.
    /// Xsens MTi MTData2 (Xbus): m/s² (or raw ADC counts), rad/s, °C, SampleTimeFine.
    Xsens {
        /// Output rate (Hz), used only when frames carry no time.
        #[serde(default)]
        rate_hz: Option<f64>,
    },
    /// VectorNav binary output: uncompensated m/s², rad/s, °C, TimeStartup.
    Vectornav {
        /// Output rate (Hz), used only when frames carry no time.
        #[serde(default)]
        rate_hz: Option<f64>,
    },
    /// MicroStrain MIP, IMU data set 0x80: scaled accel in g, rad/s, reference time.
    Mip {
        /// Output rate (Hz), used only when frames carry no time.
        #[serde(default)]
        rate_hz: Option<f64>,
    },
}

impl FormatSpec {
    /// WitMotion at [`DEFAULT_RATE_HZ`].
    pub fn witmotion() -> Self {
        FormatSpec::WitMotion {
            rate_hz: DEFAULT_RATE_HZ,
        }
    }
}

fn default_rate_hz() -> f64 {
    DEFAULT_RATE_HZ
}

/// How to read delimited text lines.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TextSpec {
    /// Role of each field, e.g. `"t,x,y,z"` or `"x,y,z,_,_,_"`.
    pub columns: Columns,
    /// Nominal rate for streams without a `t` column. `None`: use `Fs,<n>` (or `rate`, `rate_hz`,
    /// `sample_rate`) metadata seen before the first frame, else [`DEFAULT_RATE_HZ`]. A value that
    /// is not finite and positive is treated as `None`, because a decoder cannot fail.
    #[serde(default)]
    pub rate_hz: Option<f64>,
    /// Unit of the `t` column.
    #[serde(default)]
    pub time_unit: TimeUnit,
    /// Fixed leading label to strip, e.g. `"a/g:"` (i2cdevlib `MPU6050_raw`). Independently of
    /// it, one leading non-numeric token is stripped when the rest has exactly the expected
    /// number of fields.
    #[serde(default)]
    pub label: Option<String>,
    /// Unit of the `gx,gy,gz` columns (rad/s unless given); ignored without them. Left out of
    /// the serialized spec when it is the default, so specs written before gyros read and
    /// write back unchanged.
    #[serde(default, skip_serializing_if = "GyroUnit::is_default")]
    pub gyro_unit: GyroUnit,
}

impl TextSpec {
    /// Defaults for everything but the column map.
    pub fn new(columns: Columns) -> Self {
        TextSpec {
            columns,
            rate_hz: None,
            time_unit: TimeUnit::default(),
            label: None,
            gyro_unit: GyroUnit::default(),
        }
    }
}

/// Unit of a text stream's gyro columns: what one unit of the printed number is in rad/s.
///
/// One setting carries both the unit and, for raw counts, the sensitivity, because the two are
/// one fact about the wire (and a scale that could be given beside a unit could contradict
/// it). Written as the user reads it off the source:
/// - `"rad/s"` (the default): phone apps (Sensor Logger, phyphox), ROS `Imu` dumps;
/// - `"deg/s"` (or `"dps"`, `"°/s"`): most driver libraries' converted output;
/// - `"131 lsb/(deg/s)"`: raw counts at the datasheet's sensitivity, here an MPU-6050 at
///   ±250 °/s (65.5, 32.8, 16.4 at ±500…±2000 °/s); `"4800 lsb/(rad/s)"` when the scale is
///   known per rad/s. Counts must be signed (zero rate reads 0): an offset-binary gyro's
///   mid-scale would be reported as part of its bias.
///
/// The gyro is not calibrated here (still holds measure its bias only, never its scale), so a
/// wrong sensitivity scales the reported bias by the same factor and nothing else.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub enum GyroUnit {
    /// Radians per second.
    #[default]
    RadS,
    /// Degrees per second.
    DegS,
    /// Raw counts, this many per °/s (a datasheet's "LSB/(°/s)").
    CountsPerDegS(f64),
    /// Raw counts, this many per rad/s.
    CountsPerRadS(f64),
}

/// Why a gyro unit was rejected; the message is shown to the user as is.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum GyroUnitError {
    /// Not one of the forms [`GyroUnit`] reads.
    #[error(
        "unknown gyro unit `{0}`, expected rad/s, deg/s or raw counts as e.g. `131 lsb/(deg/s)`"
    )]
    Unknown(String),
    /// Counts with a sensitivity that is not a positive number.
    #[error("gyro sensitivity in `{0}` must be a positive number of counts")]
    Sensitivity(String),
}

impl GyroUnit {
    /// rad/s per unit of the printed number.
    pub fn rad_s_per_unit(self) -> f64 {
        match self {
            GyroUnit::RadS => 1.0,
            GyroUnit::DegS => std::f64::consts::PI / 180.0,
            GyroUnit::CountsPerDegS(k) => std::f64::consts::PI / 180.0 / k,
            GyroUnit::CountsPerRadS(k) => 1.0 / k,
        }
    }

    fn is_default(&self) -> bool {
        *self == GyroUnit::RadS
    }

    /// Reads `rad/s`, `deg/s` (`dps`, `°/s`), `<k> lsb/(deg/s)` or `<k> lsb/(rad/s)` (`counts`
    /// for `lsb`, blanks, case and the parentheses free).
    pub fn parse(spec: &str) -> Result<GyroUnit, GyroUnitError> {
        let norm: String = spec
            .chars()
            .filter(|c| !c.is_whitespace() && *c != '(' && *c != ')')
            .collect::<String>()
            .to_lowercase()
            .replace("°/s", "deg/s")
            .replace("dps", "deg/s")
            .replace("counts", "lsb");
        match norm.as_str() {
            "rad/s" => return Ok(GyroUnit::RadS),
            "deg/s" => return Ok(GyroUnit::DegS),
            _ => {}
        }
        let unknown = || GyroUnitError::Unknown(spec.trim().to_string());
        let Some((k, per)) = norm.split_once("lsb/") else {
            return Err(unknown());
        };
        let make = match per {
            "deg/s" => GyroUnit::CountsPerDegS,
            "rad/s" => GyroUnit::CountsPerRadS,
            _ => return Err(unknown()),
        };
        match k.parse::<f64>() {
            Ok(k) if k.is_finite() && k > 0.0 => Ok(make(k)),
            _ => Err(GyroUnitError::Sensitivity(spec.trim().to_string())),
        }
    }
}

impl FromStr for GyroUnit {
    type Err = GyroUnitError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        GyroUnit::parse(s)
    }
}

impl fmt::Display for GyroUnit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GyroUnit::RadS => f.write_str("rad/s"),
            GyroUnit::DegS => f.write_str("deg/s"),
            GyroUnit::CountsPerDegS(k) => write!(f, "{k} lsb/(deg/s)"),
            GyroUnit::CountsPerRadS(k) => write!(f, "{k} lsb/(rad/s)"),
        }
    }
}

/// Serialized as the string the user writes in the config, like [`Columns`].
impl Serialize for GyroUnit {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for GyroUnit {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        GyroUnit::parse(&s).map_err(serde::de::Error::custom)
    }
}

/// Unit of a text stream's time column.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TimeUnit {
    /// Seconds.
    #[default]
    S,
    /// Milliseconds.
    Ms,
    /// Microseconds.
    Us,
    /// Nanoseconds.
    Ns,
}

impl TimeUnit {
    /// Divisor to seconds. A division (not a multiplication by 1e-3…) keeps `t_ms / 1000`
    /// correctly rounded.
    pub fn per_second(self) -> f64 {
        match self {
            TimeUnit::S => 1.0,
            TimeUnit::Ms => 1e3,
            TimeUnit::Us => 1e6,
            TimeUnit::Ns => 1e9,
        }
    }
}

/// What one text field means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Role {
    /// Time.
    T,
    /// The x reading.
    X,
    /// The y reading.
    Y,
    /// The z reading.
    Z,
    /// The sensor's temperature (°C): most boards report their die temperature, and the
    /// largest remaining error of a MEMS accelerometer is its temperature dependence.
    Temp,
    /// The gyroscope's x rate, in [`TextSpec::gyro_unit`]: at rest it reads the gyro's bias,
    /// which every still hold then measures for free.
    Gx,
    /// The gyroscope's y rate.
    Gy,
    /// The gyroscope's z rate.
    Gz,
    /// Present on the wire, ignored (counters, magnetometer, a gyro not wanted…).
    Skip,
}

impl Role {
    fn symbol(self) -> &'static str {
        match self {
            Role::T => "t",
            Role::X => "x",
            Role::Y => "y",
            Role::Z => "z",
            Role::Temp => "temp",
            Role::Gx => "gx",
            Role::Gy => "gy",
            Role::Gz => "gz",
            Role::Skip => "_",
        }
    }
}

/// The field map of a text line. Always holds x, y and z exactly once, t and temp at most once,
/// and gx, gy, gz all three once or none, so decoders never have to handle a map that cannot
/// produce a frame (a gyro with one axis missing is no angular rate).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Columns {
    roles: Vec<Role>,
}

/// Why a column map was rejected; the message is shown to the user as is.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ColumnsError {
    /// The map is blank.
    #[error("no columns given, expected e.g. `t,x,y,z`")]
    Empty,
    /// A field (1-based) between commas is empty.
    #[error("field {0} is empty, expected t, x, y, z, temp, gx, gy, gz or _")]
    EmptyField(usize),
    /// A field is not one of t, x, y, z, temp, gx, gy, gz, _.
    #[error("unknown field `{0}`, expected t, x, y, z, temp, gx, gy, gz or _")]
    Unknown(String),
    /// A role appears twice.
    #[error("`{0}` appears twice")]
    Duplicate(&'static str),
    /// One of x, y, z is absent.
    #[error("`{0}` is missing; x, y and z are each required once")]
    Missing(&'static str),
    /// Some but not all of gx, gy, gz: the first one absent.
    #[error("`{0}` is missing; gx, gy and gz come all three or none")]
    MissingGyro(&'static str),
}

impl Columns {
    /// Parses a comma-separated role list such as `"t,x,y,z"` (blanks around names allowed).
    pub fn parse(spec: &str) -> Result<Columns, ColumnsError> {
        if spec.trim().is_empty() {
            return Err(ColumnsError::Empty);
        }
        let mut roles = Vec::new();
        for (i, name) in spec.split(',').map(str::trim).enumerate() {
            let role = match name {
                "t" => Role::T,
                "x" => Role::X,
                "y" => Role::Y,
                "z" => Role::Z,
                "temp" => Role::Temp,
                "gx" => Role::Gx,
                "gy" => Role::Gy,
                "gz" => Role::Gz,
                "_" => Role::Skip,
                "" => return Err(ColumnsError::EmptyField(i + 1)),
                other => return Err(ColumnsError::Unknown(other.to_string())),
            };
            if role != Role::Skip && roles.contains(&role) {
                return Err(ColumnsError::Duplicate(role.symbol()));
            }
            roles.push(role);
        }
        for need in [Role::X, Role::Y, Role::Z] {
            if !roles.contains(&need) {
                return Err(ColumnsError::Missing(need.symbol()));
            }
        }
        let gyro = [Role::Gx, Role::Gy, Role::Gz];
        if gyro.iter().any(|g| roles.contains(g)) {
            if let Some(absent) = gyro.iter().find(|g| !roles.contains(g)) {
                return Err(ColumnsError::MissingGyro(absent.symbol()));
            }
        }
        Ok(Columns { roles })
    }

    /// Number of fields a data line must have.
    pub fn field_count(&self) -> usize {
        self.roles.len()
    }

    /// Whether the lines carry a time field.
    pub fn has_time(&self) -> bool {
        self.roles.contains(&Role::T)
    }

    /// Whether the lines carry a temperature field (°C).
    pub fn has_temp(&self) -> bool {
        self.roles.contains(&Role::Temp)
    }

    /// Whether the lines carry a gyroscope (gx, gy and gz: [`Columns::parse`] admits all three
    /// or none).
    pub fn has_gyro(&self) -> bool {
        self.roles.contains(&Role::Gx)
    }

    /// The role of each field, in line order.
    pub fn roles(&self) -> &[Role] {
        &self.roles
    }
}

impl FromStr for Columns {
    type Err = ColumnsError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Columns::parse(s)
    }
}

impl fmt::Display for Columns {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, r) in self.roles.iter().enumerate() {
            if i > 0 {
                f.write_str(",")?;
            }
            write!(f, "{}", r.symbol())?;
        }
        Ok(())
    }
}

/// Serialized as the same string the user writes in the config, not as a list of roles.
impl Serialize for Columns {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for Columns {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        Columns::parse(&s).map_err(serde::de::Error::custom)
    }
}

/// Counters per kind of bad or skipped input, so a status event can say *why* frames are
/// missing (wrong column map, wrong baud rate, noisy cable…) instead of just "no data".
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct DecodeStats {
    /// Frames emitted.
    pub frames: u64,
    /// Headers, comments, banners, metadata and blank lines: expected, not errors.
    pub skipped_lines: u64,
    /// Data-like line with the wrong number of fields.
    pub bad_field_count: u64,
    /// Data-like line with a field that is not a number.
    pub bad_number: u64,
    /// Data-like line with NaN or infinity in a used field.
    pub non_finite: u64,
    /// Line over [`MAX_LINE`] bytes, counted once and discarded.
    pub overlong_line: u64,
    /// Binary frame (WitMotion, MAVLink) with a wrong checksum.
    pub bad_checksum: u64,
    /// Binary-stream bytes dropped while searching for a frame header.
    pub garbage_bytes: u64,
    /// Valid binary frames of other types (WitMotion gyro and angle, MAVLink heartbeats and
    /// every message but the configured one): expected, not errors.
    pub other_frames: u64,
    /// Where the first bad input was, e.g. "line 1234: not a number", so a user can look.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_error: Option<String>,
}

impl DecodeStats {
    /// Sum of the kinds that indicate a problem (everything except frames, skipped lines and
    /// other frame types).
    pub fn errors(&self) -> u64 {
        self.bad_field_count
            + self.bad_number
            + self.non_finite
            + self.overlong_line
            + self.bad_checksum
            + self.garbage_bytes
    }
}

/// An incremental decoder. Feeding a stream in any split must give the same frames and stats as
/// feeding it whole, so callers can pass whatever a read returned.
pub trait Decoder: Send {
    /// Feed any chunk; append the frames completed so far. Never panics on any bytes.
    fn feed(&mut self, bytes: &[u8], out: &mut Vec<Frame>);
    /// End of stream: a final line without newline is decoded (a text log's last line often
    /// lacks one); a truncated binary frame is counted as garbage.
    fn finish(&mut self, out: &mut Vec<Frame>);
    /// The counters so far (frames, and every kind of bad input skipped).
    fn stats(&self) -> &DecodeStats;
    /// Rate picked up from metadata (`Fs,100`) if any — the fit report mentions it.
    fn metadata_rate_hz(&self) -> Option<f64> {
        None
    }
    /// Set when the stream turned out to be data that cannot calibrate (gravity removed): the
    /// decoder then emits nothing, and the caller reports this instead of "too few poses".
    fn refusal(&self) -> Option<Refusal> {
        None
    }
}

/// What undecodable bytes look like: `"mavlink"` when they hold several MAVLink frames with a
/// right CRC, `"xsens"`, `"vectornav"` or `"mip"` when that decoder finds checksum-valid frames
/// in them, `"witmotion"` when 0x55 frame headers recur the way WitMotion's 11-byte frames
/// place them, `"text"` when they are printable lines, else `None`. For the hint that the
/// configured `format` is the wrong one.
pub fn sniff(bytes: &[u8]) -> Option<&'static str> {
    if bytes.len() < 64 {
        return None;
    }
    // Three CRC-16 checks passing by chance in line noise is a 2⁻⁴⁸ event: several checked
    // frames are proof, whatever else is in the bytes.
    let mut mav = MavlinkDecoder::new(&MavlinkSpec::default());
    mav.feed(bytes, &mut Vec::new());
    if mav.checked_frames() >= MAVLINK_SNIFF_FRAMES {
        return Some("mavlink");
    }
    if let Some(v) = sniff_vendor(bytes) {
        return Some(v);
    }
    let headers = bytes
        .windows(2)
        .filter(|w| w[0] == 0x55 && (0x50..=0x5f).contains(&w[1]))
        .count();
    if headers * 11 * 2 >= bytes.len() {
        return Some("witmotion");
    }
    let printable = bytes
        .iter()
        .filter(|&&b| b == b'\n' || b == b'\r' || b == b'\t' || (0x20..0x7f).contains(&b))
        .count();
    let lines = bytes.iter().filter(|&&b| b == b'\n' || b == b'\r').count();
    (printable * 100 >= bytes.len() * 95 && lines >= 2).then_some("text")
}

/// CRC-checked MAVLink frames [`sniff`] needs to call bytes MAVLink.
const MAVLINK_SNIFF_FRAMES: u64 = 3;
/// The vendor protocol whose decoder finds at least two checksum-valid frames in `bytes` (for
/// VectorNav, whose unknown-size frames are found by CRC alone, two accelerometer frames), and
/// more valid frames than bad checksums. Two sync bytes and a checksum make that very unlikely
/// by chance.
fn sniff_vendor(bytes: &[u8]) -> Option<&'static str> {
    let try_one = |mut d: Box<dyn Decoder>, strict: bool| {
        let mut out = Vec::new();
        d.feed(bytes, &mut out);
        let s = d.stats();
        let valid = if strict {
            s.frames
        } else {
            s.frames + s.other_frames
        };
        valid >= 2 && valid > s.bad_checksum
    };
    if try_one(Box::new(XsensDecoder::new(None)), false) {
        Some("xsens")
    } else if try_one(Box::new(MipDecoder::new(None)), false) {
        Some("mip")
    } else if try_one(Box::new(VectornavDecoder::new(None)), true) {
        Some("vectornav")
    } else {
        None
    }
}

/// Builds the decoder for a spec.
pub fn decoder_for(spec: &FormatSpec) -> Box<dyn Decoder> {
    match spec {
        FormatSpec::Text(t) => Box::new(TextDecoder::new(t)),
        FormatSpec::WitMotion { rate_hz } => Box::new(WitMotionDecoder::new(*rate_hz)),
        FormatSpec::Phyphox => Box::new(CsvHeaderDecoder::new(Profile::Phyphox)),
        FormatSpec::SensorLogger => Box::new(CsvHeaderDecoder::new(Profile::SensorLogger)),
        FormatSpec::PhysicsToolbox => Box::new(CsvHeaderDecoder::new(Profile::PhysicsToolbox)),
        FormatSpec::CsvHeader(s) => Box::new(CsvHeaderDecoder::new(Profile::Named(s.clone()))),
        FormatSpec::Mavlink(s) => Box::new(MavlinkDecoder::new(s)),
        FormatSpec::Xsens { rate_hz } => Box::new(XsensDecoder::new(*rate_hz)),
        FormatSpec::Vectornav { rate_hz } => Box::new(VectornavDecoder::new(*rate_hz)),
        FormatSpec::Mip { rate_hz } => Box::new(MipDecoder::new(*rate_hz)),
    }
}

/// A usable rate or `None`: a zero, negative or NaN rate would give every frame the same or a
/// meaningless time.
pub(crate) fn valid_rate(r: f64) -> Option<f64> {
    (r.is_finite() && r > 0.0).then_some(r)
}

#[cfg(test)]
mod tests;
