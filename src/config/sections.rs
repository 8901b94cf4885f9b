//! The tables of the file, as serde reads them, with their defaults.

use crate::decode::{Columns, TimeUnit};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    Text,
    Witmotion,
    /// MAVLink v1/v2 from a flight controller (`message` selects the IMU message).
    Mavlink,
    /// Xsens MTi MTData2.
    Xsens,
    /// VectorNav binary output (uncompensated acceleration).
    Vectornav,
    /// MicroStrain MIP, IMU data set 0x80.
    Mip,
}

impl Format {
    /// The IMU protocols: frames of varying length that carry their own time, so `rate_hz` is
    /// only a fallback and a file cannot be paced by frame count.
    pub fn is_imu_protocol(self) -> bool {
        matches!(
            self,
            Format::Mavlink | Format::Xsens | Format::Vectornav | Format::Mip
        )
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Parity {
    #[default]
    None,
    Odd,
    Even,
}

/// How fast `input.file` is replayed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Pace {
    /// As fast as the pipeline takes it.
    #[default]
    Fast,
    /// `rate_hz` lines (text) or 11-byte frames (WitMotion) per second: the frames' own
    /// timestamps are not used, that would mean decoding twice.
    Rate,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Input {
    /// Device path (`/dev/serial/by-id/…` survives re-enumeration), or `-` for stdin.
    #[serde(default)]
    pub port: Option<String>,
    /// USB identity, instead of `port`: the first port in `serialport::available_ports()` that
    /// matches, looked up again on every reconnect (the ttyUSB number may change).
    #[serde(default)]
    pub vid: Option<u16>,
    #[serde(default)]
    pub pid: Option<u16>,
    #[serde(default)]
    pub serial: Option<String>,
    /// A recorded log to replay instead of a port.
    #[serde(default)]
    pub file: Option<PathBuf>,
    /// A phone running phyphox with remote access on, instead of a port: `http://PHONE:8080`.
    #[serde(default)]
    pub phyphox: Option<String>,
    /// phyphox: seconds between two polls of the phone.
    #[serde(default)]
    pub poll_interval_s: Option<f64>,
    /// phyphox: a request the phone has not answered in this many seconds fails.
    #[serde(default)]
    pub phyphox_timeout_s: Option<f64>,
    /// phyphox: start the measurement (`/control?cmd=start`) when the phone is paused.
    #[serde(default)]
    pub autostart: bool,
    #[serde(default)]
    pub pace: Pace,
    /// File or stdin: exit when the input ends (after the last pose is saved).
    #[serde(default = "yes")]
    pub exit_on_eof: bool,
    #[serde(default = "default_baud")]
    pub baud: u32,
    #[serde(default = "default_data_bits")]
    pub data_bits: u8,
    #[serde(default)]
    pub parity: Parity,
    #[serde(default = "default_stop_bits")]
    pub stop_bits: u8,
    /// TIOCEXCL plus flock: a second program opening the port would steal bytes.
    #[serde(default = "yes")]
    pub exclusive: bool,
    /// Longest wait between reopen attempts after an unplug (seconds, ≤ 1).
    #[serde(default = "default_reconnect_max_s")]
    pub reconnect_max_s: f64,
    /// Not needed with `phyphox` (its samples are structured).
    #[serde(default = "default_format")]
    pub format: Format,
    #[serde(default)]
    pub columns: Option<Columns>,
    #[serde(default)]
    pub rate_hz: Option<f64>,
    #[serde(default)]
    pub time_unit: Option<TimeUnit>,
    #[serde(default)]
    pub label: Option<String>,
    /// Text streams: a regex whose first group is the unit's identity, e.g. `^# id: (\\S+)`.
    #[serde(default)]
    pub id_line: Option<String>,
    /// MAVLink: the IMU message calibrated (`raw_imu`, `scaled_imu`, `scaled_imu2`,
    /// `scaled_imu3`, `highres_imu`).
    #[serde(default)]
    pub message: Option<crate::decode::ImuMessage>,
    /// MAVLink: only this IMU instance (RAW_IMU's and HIGHRES_IMU's `id`).
    #[serde(default)]
    pub instance: Option<u8>,
    /// MAVLink: only frames from this system id (the vehicle).
    #[serde(default)]
    pub sysid: Option<u8>,
    /// MAVLink: only frames from this component id (1 = the autopilot).
    #[serde(default)]
    pub compid: Option<u8>,
    /// MAVLink on a port: ask the flight controller for `message` at `rate_hz` (default
    /// 100 Hz) with a GCS heartbeat and `MAV_CMD_SET_MESSAGE_INTERVAL`, on connecting and every
    /// few seconds (default `true`). `false` keeps the link read-only (a telemetry splitter
    /// that another GCS drives).
    #[serde(default)]
    pub request_stream: Option<bool>,
}

/// The rate a flight controller is asked to stream the IMU message at, without `rate_hz`.
pub const DEFAULT_STREAM_HZ: f64 = 100.0;

/// Every key at its serde default, as an `[input]` table with no keys gives.
impl Default for Input {
    fn default() -> Self {
        toml::from_str("").unwrap_or_else(|_| unreachable!("every key of [input] has a default"))
    }
}

/// Every key at its serde default, as an `[output]` table with no keys gives.
impl Default for Output {
    fn default() -> Self {
        toml::from_str("").unwrap_or_else(|_| unreachable!("every key of [output] has a default"))
    }
}

fn yes() -> bool {
    true
}
fn default_format() -> Format {
    Format::Text
}
fn default_baud() -> u32 {
    115_200
}
fn default_data_bits() -> u8 {
    8
}
fn default_stop_bits() -> u8 {
    1
}
/// Half a second: a replugged device is back in use within ~0.5 s (a person replugging
/// expects it within a second), and two opens a second on a missing path cost nothing.
pub fn default_reconnect_max_s() -> f64 {
    0.5
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Fit {
    /// Gravity in m/s². Give either this or `latitude_deg` (+ `height_m`), or neither for
    /// standard gravity.
    #[serde(default)]
    pub g: Option<f64>,
    #[serde(default)]
    pub latitude_deg: Option<f64>,
    #[serde(default)]
    pub height_m: Option<f64>,
    #[serde(default)]
    pub min_poses: Option<usize>,
    #[serde(default)]
    pub outlier_sigma: Option<f64>,
    #[serde(default)]
    pub folds: Option<usize>,
    #[serde(default)]
    pub max_iterations: Option<u32>,
    /// Warn when the poses' temperatures span more than this (°C); default 5.
    #[serde(default)]
    pub max_temp_span_c: Option<f64>,
    /// Fit the thermal model with every refit once the poses' temperatures allow it (a rig
    /// whose unit warms over the day; docs/thermal.md). Default off.
    #[serde(default)]
    pub thermal: Option<bool>,
    /// A thermal model measured before (a document with a `thermal` section, or the section
    /// alone), applied to every pose: the nine parameters then hold at its reference
    /// temperature. Read when the configuration is (at start and on SIGHUP).
    #[serde(default)]
    pub thermal_model: Option<PathBuf>,
    /// [`Fit::thermal_model`] as read and checked.
    #[serde(skip)]
    pub thermal_model_loaded: Option<Box<crate::thermal::ThermalModel>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Output {
    /// The parameters, JSON or TOML by extension (`.toml` → TOML).
    #[serde(default)]
    pub file: Option<PathBuf>,
    /// Unix socket serving the event stream (JSON lines).
    #[serde(default)]
    pub socket: Option<PathBuf>,
    /// TCP address serving the same stream, e.g. `127.0.0.1:2947`.
    #[serde(default)]
    pub tcp: Option<String>,
    /// Lines queued per client before a client that does not read is dropped.
    #[serde(default = "default_client_queue")]
    pub client_queue: usize,
    /// How many suggestions a `status` line carries in `next`, best first (26: every one).
    /// The full list is 1.8–4 KB per status; a rig or a dashboard acts on the first.
    #[serde(default = "default_status_next")]
    pub status_next: usize,
    /// Serve `tcp` on an address other than loopback. The event stream has no authentication,
    /// so exposing it takes this explicit `true`; the daemon warns at start when it is used.
    #[serde(default)]
    pub allow_remote: bool,
    /// One parameters document per unit, `<dir>/<device>.json`.
    #[serde(default)]
    pub dir: Option<PathBuf>,
}

/// Lines queued per socket client (`[output] client_queue`).
pub fn default_client_queue() -> usize {
    1024
}

fn default_status_next() -> usize {
    3
}

/// Where the daemon keeps its poses; empty (no `[state]` table) only for a session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct State {
    pub path: PathBuf,
}

/// Who reads the file: the daemon needs all of it, a guided session only what describes the
/// device and the calibration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Use {
    /// `run`, `check-config`: `[input]` with a source and `[state]` are required.
    Daemon,
    /// `session --config`: `[input]`'s source may come from `--port`/`--phyphox` (applied
    /// before the checks), and `[state]`, which a session does not keep, may be left out.
    Session,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Record {
    pub path: PathBuf,
    /// Rotate when the file exceeds this many bytes.
    #[serde(default = "default_record_max_bytes")]
    pub max_bytes: u64,
    /// Rotated files kept (`path.1` … `path.N`).
    #[serde(default = "default_record_keep")]
    pub keep: u32,
}

fn default_record_max_bytes() -> u64 {
    64 << 20
}
fn default_record_keep() -> u32 {
    4
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Log {
    /// error, warn, info, debug or trace.
    #[serde(default = "default_level")]
    pub level: String,
}

impl Default for Log {
    fn default() -> Self {
        Log {
            level: default_level(),
        }
    }
}

fn default_level() -> String {
    "info".into()
}
