//! The daemon's configuration file (`accelcal run --config FILE`, `accelcal check-config FILE`).
//!
//! TOML, every table `deny_unknown_fields`: a misspelt key on a rig that runs for months must
//! fail at start, not silently fall back to a default. Errors name the file, line, column and
//! key path, because the person reading them is editing `/etc/accelcal/rig1.toml` over ssh.
//! `config/accelcal.toml` documents every key.

use crate::decode::{Columns, FormatSpec, TextSpec, TimeUnit};
use crate::fit::FitOptions;
use crate::model::Gravity;
use crate::pipeline::{CoreConfig, Targets};
use crate::poses::PoseSetConfig;
use crate::still::StillConfig;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Required by the daemon ([`Use::Daemon`]); a session may take its source from a flag.
    #[serde(default)]
    pub input: Input,
    #[serde(default)]
    pub still: StillConfig,
    #[serde(default)]
    pub poses: PoseSetConfig,
    #[serde(default)]
    pub fit: Fit,
    #[serde(default)]
    pub targets: Targets,
    #[serde(default)]
    pub output: Output,
    /// Required by the daemon ([`Use::Daemon`]); a session keeps no state.
    #[serde(default)]
    pub state: State,
    #[serde(default)]
    pub record: Option<Record>,
    #[serde(default)]
    pub log: Log,
    #[serde(default)]
    pub accept: Option<crate::accept::AcceptLimits>,
    #[serde(default)]
    pub archive: Option<crate::archive::ArchiveConfig>,
    /// The instance this file configures: its file name without `.toml` (`rig1` for
    /// `/etc/accelcal/rig1.toml`, also when that is a symbolic link to a shared template, as
    /// systemd's `accelcal@rig1` reads it). `{instance}` in a path or name stands for it.
    #[serde(skip)]
    pub instance: String,
    /// Publish to an MQTT broker (`accelcal collect`, `accelcal fleet` read it).
    #[serde(default)]
    pub mqtt: Option<crate::mqtt::MqttConfig>,
    /// Prometheus metrics: an HTTP listener and/or a textfile.
    #[serde(default)]
    pub metrics: Option<crate::metrics::MetricsConfig>,
}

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

/// Where the bytes come from, resolved from `[input]`.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    Port(PathBuf),
    Usb {
        vid: u16,
        pid: u16,
        serial: Option<String>,
    },
    File(PathBuf),
    Stdin,
    /// A phone running phyphox (`[input] phyphox = URL`).
    Phyphox(String),
}

impl Source {
    /// The identity stored with the poses: the same physical sensor must be behind it.
    pub fn identity(&self) -> String {
        match self {
            Source::Port(p) => format!("port:{}", p.display()),
            Source::Usb { vid, pid, serial } => format!(
                "usb:{vid:04x}:{pid:04x}{}",
                serial.as_ref().map(|s| format!(":{s}")).unwrap_or_default()
            ),
            Source::File(p) => format!("file:{}", p.display()),
            Source::Stdin => "stdin".into(),
            Source::Phyphox(url) => format!("phyphox:{url}"),
        }
    }
}

/// A configuration error with its place in the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigError {
    pub file: PathBuf,
    /// 1-based; 0 when the error has no place (an unreadable file).
    pub line: usize,
    pub column: usize,
    pub key: String,
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line == 0 {
            write!(f, "{}: {}", self.file.display(), self.message)
        } else if self.key.is_empty() {
            write!(
                f,
                "{}:{}:{}: {}",
                self.file.display(),
                self.line,
                self.column,
                self.message
            )
        } else {
            write!(
                f,
                "{}:{}:{}: `{}`: {}",
                self.file.display(),
                self.line,
                self.column,
                self.key,
                self.message
            )
        }
    }
}

impl std::error::Error for ConfigError {}

/// 1-based line and column (in characters) of a byte offset.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let mut o = offset;
    while !text.is_char_boundary(o) {
        o -= 1;
    }
    let before = &text[..o];
    let line = before.matches('\n').count() + 1;
    let start = before.rfind('\n').map(|i| i + 1).unwrap_or(0);
    (line, before[start..].chars().count() + 1)
}

/// Byte offset of a `[table]` header, for errors about a key that is missing from it.
fn table_offset(text: &str, table: &str) -> Option<usize> {
    let mut off = 0;
    for line in text.split_inclusive('\n') {
        let t = line.trim();
        if let Some(rest) = t.strip_prefix('[') {
            if let Some(name) = rest.split(']').next() {
                if name.trim() == table {
                    return Some(off + (line.len() - line.trim_start().len()));
                }
            }
        }
        off += line.len();
    }
    None
}

/// The key path toml recorded for an error. toml keeps it private and prints it only when it
/// has no source text to show, so render a copy without the source.
fn toml_key_path(e: &toml::de::Error) -> Option<String> {
    let mut bare = e.clone();
    bare.set_input(None);
    let s = bare.to_string();
    let line = s.lines().rev().find(|l| l.starts_with("in `"))?;
    Some(
        line.trim_start_matches("in `")
            .trim_end_matches('`')
            .to_string(),
    )
}

/// toml's and serde's message, with the fix named where it can be: the closest known key for
/// an unknown one (edit distance, as cargo and clap suggest), the key a "duplicate key" is
/// about (toml's message leaves it out; the span points at it).
fn explain(msg: &str, text: &str, span: Option<std::ops::Range<usize>>) -> String {
    if let Some(unknown) = quoted_field(msg, "unknown field ") {
        let known: Vec<&str> = msg
            .split_once("expected one of ")
            .or_else(|| msg.split_once("expected "))
            .map(|(_, list)| list.split(", ").map(|k| k.trim_matches('`')).collect())
            .unwrap_or_default();
        return match closest_key(&unknown, &known) {
            Some(k) => format!("unknown key `{unknown}`; did you mean `{k}`?"),
            None if known.is_empty() => format!("unknown key `{unknown}`"),
            None => format!(
                "unknown key `{unknown}`; this table takes {}",
                known
                    .iter()
                    .map(|k| format!("`{k}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
    }
    if msg.starts_with("duplicate key") && !msg.contains('`') {
        let key = span
            .and_then(|s| text.get(s.start..))
            .map(|rest| {
                rest.chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_' || *c == '-')
                    .collect::<String>()
            })
            .filter(|k| !k.is_empty());
        if let Some(k) = key {
            return format!("duplicate key `{k}`: it is set twice; keep one");
        }
    }
    msg.to_string()
}

/// The known key nearest to `unknown`, when near enough to be what was meant: a Damerau
/// edit distance of at most a third of its length (`buad` → `baud`, `poses_max` is not
/// `max_poses`), or the same words in another order.
fn closest_key<'a>(unknown: &str, known: &[&'a str]) -> Option<&'a str> {
    let words = |s: &str| {
        let mut w: Vec<String> = s.split('_').map(str::to_lowercase).collect();
        w.sort();
        w
    };
    let lower = unknown.to_lowercase();
    known
        .iter()
        .map(|k| (strsim::damerau_levenshtein(&lower, k), *k))
        .filter(|(d, _)| *d <= (unknown.chars().count() / 3).max(1))
        .min_by_key(|(d, _)| *d)
        .map(|(_, k)| k)
        .or_else(|| known.iter().copied().find(|k| words(k) == words(unknown)))
}

/// The field a serde "unknown field `x`" / "missing field `x`" message is about.
fn quoted_field(msg: &str, prefix: &str) -> Option<String> {
    let rest = msg.strip_prefix(prefix)?.strip_prefix('`')?;
    Some(rest.split('`').next()?.to_string())
}

impl ConfigError {
    /// An error about `key` found only when the configuration is used (a port already taken),
    /// placed at the key's line in `file` as a parse error would be (line 0 when the file
    /// cannot be read again or does not show the key).
    pub fn at_key(file: &Path, key: &str, message: String) -> ConfigError {
        let text = std::fs::read_to_string(file).unwrap_or_default();
        let (line, column) = find_key(&text, key)
            .map(|o| line_col(&text, o))
            .unwrap_or((0, 0));
        ConfigError {
            file: file.to_path_buf(),
            line,
            column,
            key: key.to_string(),
            message: if line == 0 {
                format!("{key}: {message}")
            } else {
                message
            },
        }
    }
}

impl Config {
    /// Read, parse and validate; relative paths become relative to the file's directory.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        Self::load_as(path, Use::Daemon, |_| {})
    }

    /// [`Config::load`] for `user`, with `adjust` (the command line's overrides) applied to
    /// the parsed values before the checks, so that a bad value from either is refused the
    /// same way (a key the file does not hold is named without a line).
    pub fn load_as(
        path: &Path,
        user: Use,
        adjust: impl FnOnce(&mut Config),
    ) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            file: path.to_path_buf(),
            line: 0,
            column: 0,
            key: String::new(),
            message: e.to_string(),
        })?;
        let base = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        Self::parse_as(&text, path, base, user, adjust)
    }

    /// Parse `text` as if read from `file`; relative paths are joined to `base`.
    pub fn parse(text: &str, file: &Path, base: &Path) -> Result<Config, ConfigError> {
        Self::parse_as(text, file, base, Use::Daemon, |_| {})
    }

    /// [`Config::parse`] for `user`, `adjust` applied before the checks (see
    /// [`Config::load_as`]).
    pub fn parse_as(
        text: &str,
        file: &Path,
        base: &Path,
        user: Use,
        adjust: impl FnOnce(&mut Config),
    ) -> Result<Config, ConfigError> {
        let err_at = |offset: usize, key: String, message: String| {
            let (line, column) = line_col(text, offset);
            ConfigError {
                file: file.to_path_buf(),
                line,
                column,
                key,
                message,
            }
        };
        let mut cfg: Config = toml::from_str(text).map_err(|e| {
            let msg = e.message().trim().to_string();
            let mut key = toml_key_path(&e).unwrap_or_default();
            if let Some(f) = quoted_field(&msg, "unknown field ") {
                if !key.ends_with(&f) {
                    key = if key.is_empty() {
                        f
                    } else {
                        format!("{key}.{f}")
                    };
                }
            }
            if let Some(f) = quoted_field(&msg, "missing field ") {
                key = if key.is_empty() {
                    f
                } else {
                    format!("{key}.{f}")
                };
            }
            let offset = e.span().map(|s| s.start).unwrap_or(0);
            if key.is_empty() && msg.starts_with("duplicate key") {
                key = explain(&msg, text, e.span())
                    .split('`')
                    .nth(1)
                    .unwrap_or_default()
                    .to_string();
            }
            let msg = explain(&msg, text, e.span());
            err_at(offset, key, msg)
        })?;
        adjust(&mut cfg);
        if user == Use::Daemon && cfg.state.path.as_os_str().is_empty() {
            let (line, column) = line_col(text, table_offset(text, "state").unwrap_or(0));
            return Err(ConfigError {
                file: file.to_path_buf(),
                line,
                column,
                key: "state".into(),
                message: "missing: a [state] table with `path`, the file where the daemon keeps \
                          its poses across restarts"
                    .into(),
            });
        }
        cfg.instance = instance_of(file);
        cfg.expand_instance().map_err(|(key, message)| {
            let offset = find_key(text, &key).unwrap_or(0);
            err_at(offset, key, message)
        })?;
        cfg.validate().map_err(|(key, message)| {
            let table = key.split('.').next().unwrap_or("");
            let offset = find_key(text, &key)
                .or_else(|| table_offset(text, table))
                .unwrap_or(0);
            err_at(offset, key, message)
        })?;
        cfg.resolve_paths(base);
        cfg.check_collisions().map_err(|(key, message)| {
            let offset = find_key(text, &key).unwrap_or(0);
            err_at(offset, key, message)
        })?;
        Ok(cfg)
    }

    /// A configuration built in code instead of read from a file (`demo`, `replay`): every key
    /// at the default a file that leaves it out gets — serde's own defaults, so the two cannot
    /// drift — with `input` empty and the state at `state_path`. Set what the command needs on
    /// the typed fields, then pass it through [`Config::checked`], the checks a file gets.
    pub fn built(state_path: PathBuf) -> anyhow::Result<Config> {
        let defaults = serde_json::json!({
            "input": {},
            "output": {},
            "state": { "path": state_path },
        });
        Ok(serde_json::from_value(defaults)?)
    }

    /// The checks [`Config::parse`] applies to a file, for a configuration built in code:
    /// ranges, collisions, relative paths joined to `base`. `origin` stands where a file name
    /// would in the error (`replay arguments: fit.min_poses: …`), as there is no line to name.
    pub fn checked(mut self, origin: &str, base: &Path) -> Result<Config, ConfigError> {
        let err = |(key, message): (String, String)| ConfigError {
            file: PathBuf::from(origin),
            line: 0,
            column: 0,
            message: format!("{key}: {message}"),
            key,
        };
        self.expand_instance().map_err(err)?;
        self.validate().map_err(err)?;
        self.resolve_paths(base);
        self.check_collisions().map_err(err)?;
        Ok(self)
    }

    /// Checks serde cannot express. Returns the key path and what is wrong.
    fn validate(&self) -> Result<(), (String, String)> {
        let i = &self.input;
        let n = [
            i.port.is_some(),
            i.vid.is_some() || i.pid.is_some(),
            i.file.is_some(),
            i.phyphox.is_some(),
        ]
        .iter()
        .filter(|b| **b)
        .count();
        if n == 0 {
            return Err((
                "input.port".into(),
                "missing: give `port` (a device path or \"-\" for stdin), `vid` and `pid`, `file`, \
                 or `phyphox`"
                    .into(),
            ));
        }
        if n > 1 {
            return Err((
                "input.port".into(),
                "give only one of `port`, `vid`/`pid`, `file` and `phyphox`".into(),
            ));
        }
        if i.vid.is_some() != i.pid.is_some() {
            let k = if i.vid.is_none() { "vid" } else { "pid" };
            return Err((
                format!("input.{k}"),
                "missing: `vid` and `pid` go together".into(),
            ));
        }
        if i.serial.is_some() && i.vid.is_none() {
            return Err((
                "input.serial".into(),
                "`serial` needs `vid` and `pid`".into(),
            ));
        }
        if i.baud == 0 {
            return Err(("input.baud".into(), "must be > 0".into()));
        }
        if !(5..=8).contains(&i.data_bits) {
            return Err(("input.data_bits".into(), "must be 5, 6, 7 or 8".into()));
        }
        if !(1..=2).contains(&i.stop_bits) {
            return Err(("input.stop_bits".into(), "must be 1 or 2".into()));
        }
        if !(i.reconnect_max_s.is_finite() && i.reconnect_max_s > 0.0 && i.reconnect_max_s <= 1.0) {
            return Err((
                "input.reconnect_max_s".into(),
                "must be > 0 and ≤ 1 (seconds)".into(),
            ));
        }
        if let Some(r) = i.rate_hz {
            if !(r.is_finite() && r > 0.0) {
                return Err(("input.rate_hz".into(), "must be > 0".into()));
            }
        }
        if let Some(e) = crate::io::phyphox::validate_input(i) {
            return Err(e);
        }
        match i.format {
            Format::Text if i.phyphox.is_some() => {}
            Format::Text => {
                if i.columns.is_none() {
                    return Err((
                        "input.columns".into(),
                        "missing: text input needs a column map, e.g. \"t,x,y,z\"".into(),
                    ));
                }
            }
            Format::Witmotion
            | Format::Mavlink
            | Format::Xsens
            | Format::Vectornav
            | Format::Mip => {
                // `columns` is tolerated (the daemon warns): it is among the keys every text
                // config has, and a rig switching format keeps its file otherwise intact.
                for (k, set) in [
                    ("time_unit", i.time_unit.is_some()),
                    ("label", i.label.is_some()),
                ] {
                    if set {
                        return Err((format!("input.{k}"), "only for format = \"text\"".into()));
                    }
                }
            }
        }
        if i.format != Format::Mavlink {
            for (k, set) in [
                ("message", i.message.is_some()),
                ("instance", i.instance.is_some()),
                ("sysid", i.sysid.is_some()),
                ("compid", i.compid.is_some()),
                ("request_stream", i.request_stream.is_some()),
            ] {
                if set {
                    return Err((format!("input.{k}"), "only for format = \"mavlink\"".into()));
                }
            }
        }
        if i.pace == Pace::Rate && i.format.is_imu_protocol() {
            return Err((
                "input.pace".into(),
                "pace = \"rate\" is for text and WitMotion; the IMU protocols' frames vary in \
                 length (use pace = \"fast\")"
                    .into(),
            ));
        }
        if i.pace == Pace::Rate && i.rate_hz.is_none() {
            return Err((
                "input.pace".into(),
                "pace = \"rate\" needs `rate_hz`".into(),
            ));
        }
        self.check_ranges()?;
        self.still
            .validate()
            .map_err(|m| ("still".to_string(), m))?;
        let f = &self.fit;
        if f.g.is_some() && f.latitude_deg.is_some() {
            return Err((
                "fit.g".into(),
                "give either `g` or `latitude_deg`, not both".into(),
            ));
        }
        if f.height_m.is_some() && f.latitude_deg.is_none() {
            return Err(("fit.height_m".into(), "needs `latitude_deg`".into()));
        }
        if let Some(g) = f.g {
            if !(g.is_finite() && (5.0..=15.0).contains(&g)) {
                return Err(("fit.g".into(), format!("{g} m/s² is not a plausible g")));
            }
        }
        if let Some(l) = f.latitude_deg {
            if !(l.is_finite() && (-90.0..=90.0).contains(&l)) {
                return Err(("fit.latitude_deg".into(), "must be within ±90".into()));
            }
        }
        if self.output.client_queue == 0 {
            return Err(("output.client_queue".into(), "must be > 0".into()));
        }
        if let Some(t) = &self.output.tcp {
            if t.parse::<std::net::SocketAddr>().is_err() {
                return Err((
                    "output.tcp".into(),
                    format!("`{t}` is not an address like 127.0.0.1:2947"),
                ));
            }
        }
        if let Some(r) = &self.record {
            if r.max_bytes == 0 {
                return Err(("record.max_bytes".into(), "must be > 0".into()));
            }
        }
        if !matches!(
            self.log.level.as_str(),
            "error" | "warn" | "info" | "debug" | "trace"
        ) {
            return Err((
                "log.level".into(),
                "must be error, warn, info, debug or trace".into(),
            ));
        }
        crate::rig::validate_config(self)?;
        if let Some(m) = &self.mqtt {
            m.check()?;
            int("mqtt.queue", m.queue as u64, 16, 1_000_000, " events")?;
            real(
                "mqtt.keep_alive_s",
                m.keep_alive_s,
                Closed(5.0),
                3600.0,
                " s",
            )?;
            real(
                "mqtt.reconnect_max_s",
                m.reconnect_max_s,
                Closed(0.1),
                600.0,
                " s",
            )?;
        }
        if let Some(m) = &self.metrics {
            m.check()?;
        }
        if let Some(a) = &self.archive {
            a.check()?;
        }
        Ok(())
    }

    /// The range of every numeric key (the README's configuration table lists them). A value
    /// outside is a typo or a trap: a negative σ target always counts as met, `folds = 0` has
    /// no held-out check, `client_queue = 1` drops every client at the first fit and `1e11`
    /// never drops a stalled one, NaN passes every comparison.
    fn check_ranges(&self) -> Result<(), (String, String)> {
        let i = &self.input;
        int("input.baud", i.baud.into(), 1, 4_000_000, "")?;
        if let Some(r) = i.rate_hz {
            real("input.rate_hz", r, Open(0.0), 100_000.0, " Hz")?;
        }
        let s = &self.still;
        real("still.window_s", s.window_s, Open(0.0), 60.0, " s")?;
        real("still.min_hold_s", s.min_hold_s, Closed(0.0), 600.0, " s")?;
        real("still.k", s.k, Open(0.0), 1e6, "")?;
        if let Some(a) = s.abs_threshold {
            real("still.abs_threshold", a, Open(0.0), f64::MAX, " raw units²")?;
        }
        real("still.trim_s", s.trim_s, Closed(0.0), 60.0, " s")?;
        let p = &self.poses;
        real("poses.merge_deg", p.merge_deg, Closed(0.0), 90.0, "°")?;
        real("poses.same_deg", p.same_deg, Closed(0.0), 90.0, "°")?;
        real("poses.cover_deg", p.cover_deg, Open(0.0), 90.0, "°")?;
        if p.max_poses != 0 {
            let lo = self.min_poses().max(10) as u64;
            int(
                "poses.max_poses",
                p.max_poses as u64,
                lo,
                100_000,
                " (0 for no cap; at least fit.min_poses)",
            )?;
        }
        let f = &self.fit;
        if let Some(h) = f.height_m {
            real("fit.height_m", h, Closed(-1_000.0), 20_000.0, " m")?;
        }
        if let Some(n) = f.min_poses {
            int(
                "fit.min_poses",
                n as u64,
                10,
                100_000,
                " (the fit needs 10)",
            )?;
        }
        if let Some(o) = f.outlier_sigma {
            real("fit.outlier_sigma", o, Closed(1.0), 100.0, "")?;
        }
        if let Some(k) = f.folds {
            int("fit.folds", k as u64, 2, 1_000, "")?;
        }
        if let Some(m) = f.max_iterations {
            int("fit.max_iterations", m.into(), 1, 100_000, "")?;
        }
        if let Some(t) = f.max_temp_span_c {
            real("fit.max_temp_span_c", t, Open(0.0), 1_000.0, " °C")?;
        }
        let t = &self.targets;
        real(
            "targets.sigma_offset_ms2",
            t.sigma_offset_ms2,
            Open(0.0),
            10.0,
            " m/s²",
        )?;
        real(
            "targets.sigma_scale_rel",
            t.sigma_scale_rel,
            Open(0.0),
            1.0,
            "",
        )?;
        real(
            "targets.sigma_angle_deg",
            t.sigma_angle_deg,
            Open(0.0),
            90.0,
            "°",
        )?;
        real("targets.holdout_rel", t.holdout_rel, Open(0.0), 1.0, "")?;
        let o = &self.output;
        int(
            "output.client_queue",
            o.client_queue as u64,
            16,
            1_000_000,
            " lines",
        )?;
        int(
            "output.status_next",
            o.status_next as u64,
            0,
            26,
            " suggestions (26: all)",
        )?;
        if let Some(a) = o
            .tcp
            .as_deref()
            .and_then(|t| t.parse::<std::net::SocketAddr>().ok())
        {
            if !a.ip().is_loopback() && !o.allow_remote {
                return Err((
                    "output.tcp".into(),
                    format!(
                        "{a} is not a loopback address; the event stream has no authentication: \
                         use 127.0.0.1, or set `allow_remote = true` in [output]"
                    ),
                ));
            }
        }
        if let Some(r) = &self.record {
            int("record.max_bytes", r.max_bytes, 4096, 1 << 40, " bytes")?;
            int("record.keep", r.keep.into(), 0, 1_000, "")?;
        }
        Ok(())
    }

    /// Two keys naming one file would overwrite each other: the state with the parameters
    /// (after a kill -9 the poses are gone), or the recording appended to the file being
    /// replayed and read back. Checked on the resolved paths.
    fn check_collisions(&self) -> Result<(), (String, String)> {
        let mut files: Vec<(&str, &Path)> = Vec::new();
        if let Some(f) = &self.input.file {
            files.push(("input.file", f));
        }
        if let Some(f) = &self.output.file {
            files.push(("output.file", f));
        }
        if !self.state.path.as_os_str().is_empty() {
            files.push(("state.path", &self.state.path));
        }
        if let Some(r) = &self.record {
            files.push(("record.path", &r.path));
        }
        if let Some(t) = self.metrics.as_ref().and_then(|m| m.textfile.as_ref()) {
            files.push(("metrics.textfile", t));
        }
        if let Some(p) = self.archive.as_ref().and_then(|a| a.path.as_ref()) {
            files.push(("archive.path", p));
        }
        for (k, (key, path)) in files.iter().enumerate() {
            if let Some((first, _)) = files[..k].iter().find(|(_, p)| same_file(p, path)) {
                return Err((
                    key.to_string(),
                    format!("{} is also {first}: give each its own file", path.display()),
                ));
            }
        }
        Ok(())
    }

    /// Replace `{instance}` in every path and name that may carry it, so that one template
    /// serves every rig on a machine (`/var/lib/accelcal/{instance}/state.json`).
    fn expand_instance(&mut self) -> Result<(), (String, String)> {
        const PLACEHOLDER: &str = "{instance}";
        let instance = self.instance.clone();
        let valid = !instance.is_empty()
            && instance
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
            && !instance.starts_with('.');
        // The keys whose value uses the placeholder when the file name cannot stand for it.
        let mut bad: Vec<&str> = Vec::new();
        let mut text = |key: &'static str, v: &mut String| {
            if v.contains(PLACEHOLDER) {
                if valid {
                    *v = v.replace(PLACEHOLDER, &instance);
                } else {
                    bad.push(key);
                }
            }
        };
        fn path_text(p: &mut PathBuf, f: &mut dyn FnMut(&mut String)) {
            if let Some(s) = p.to_str() {
                let mut s = s.to_string();
                f(&mut s);
                *p = PathBuf::from(s);
            }
        }
        if let Some(p) = self.input.port.as_mut() {
            text("input.port", p);
        }
        if let Some(p) = self.input.file.as_mut() {
            path_text(p, &mut |s| text("input.file", s));
        }
        if let Some(p) = self.output.file.as_mut() {
            path_text(p, &mut |s| text("output.file", s));
        }
        if let Some(p) = self.output.socket.as_mut() {
            path_text(p, &mut |s| text("output.socket", s));
        }
        if let Some(p) = self.output.dir.as_mut() {
            path_text(p, &mut |s| text("output.dir", s));
        }
        path_text(&mut self.state.path, &mut |s| text("state.path", s));
        if let Some(r) = self.record.as_mut() {
            path_text(&mut r.path, &mut |s| text("record.path", s));
        }
        if let Some(a) = self.archive.as_mut() {
            if let Some(p) = a.path.as_mut() {
                path_text(p, &mut |s| text("archive.path", s));
            }
            if let Some(r) = a.rig.as_mut() {
                text("archive.rig", r);
            }
        }
        let first_bad = bad.first().map(|k| k.to_string());
        match first_bad {
            Some(key) => Err((
                key,
                format!(
                    "uses {{instance}}, but this file's name ({instance:?}) is not a usable \
                     instance name: name the file after the rig, e.g. rig1.toml"
                ),
            )),
            None => Ok(()),
        }
    }

    fn resolve_paths(&mut self, base: &Path) {
        let fix = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        };
        if let Some(p) = self.input.port.as_mut() {
            if p != "-" && Path::new(p).is_relative() {
                *p = base.join(&*p).display().to_string();
            }
        }
        if let Some(p) = self.input.file.as_mut() {
            fix(p);
        }
        if let Some(p) = self.output.file.as_mut() {
            fix(p);
        }
        if let Some(p) = self.output.socket.as_mut() {
            fix(p);
        }
        if !self.state.path.as_os_str().is_empty() {
            fix(&mut self.state.path);
        }
        if let Some(r) = self.record.as_mut() {
            fix(&mut r.path);
        }
        crate::rig::resolve_paths(self, base);
        if let Some(m) = self.mqtt.as_mut() {
            m.resolve_paths(base);
        }
        if let Some(m) = self.metrics.as_mut() {
            m.resolve_paths(base);
        }
    }

    /// `[input]`'s MAVLink selection (message, instance, system, component).
    pub fn mavlink_spec(&self) -> crate::decode::MavlinkSpec {
        let i = &self.input;
        crate::decode::MavlinkSpec {
            message: i.message.unwrap_or_default(),
            id: i.instance,
            sysid: i.sysid,
            compid: i.compid,
        }
    }

    /// What the input task asks a flight controller for, if anything: MAVLink on a port with
    /// `request_stream` not off; the message and the rate (`rate_hz`, else 100 Hz).
    pub fn stream_request(&self) -> Option<(crate::decode::MavlinkSpec, f64)> {
        let i = &self.input;
        let on_port = matches!(self.source(), Source::Port(_) | Source::Usb { .. });
        (i.format == Format::Mavlink && on_port && i.request_stream.unwrap_or(true))
            .then(|| (self.mavlink_spec(), i.rate_hz.unwrap_or(DEFAULT_STREAM_HZ)))
    }

    pub fn source(&self) -> Source {
        let i = &self.input;
        if let Some(url) = &i.phyphox {
            Source::Phyphox(url.trim_end_matches('/').to_string())
        } else if let Some(f) = &i.file {
            Source::File(f.clone())
        } else if let (Some(vid), Some(pid)) = (i.vid, i.pid) {
            Source::Usb {
                vid,
                pid,
                serial: i.serial.clone(),
            }
        } else {
            match i.port.as_deref() {
                Some("-") | None => Source::Stdin,
                Some(p) => Source::Port(PathBuf::from(p)),
            }
        }
    }

    pub fn format(&self) -> FormatSpec {
        let i = &self.input;
        match i.format {
            Format::Witmotion => FormatSpec::WitMotion {
                rate_hz: i.rate_hz.unwrap_or(crate::decode::DEFAULT_RATE_HZ),
            },
            Format::Mavlink => FormatSpec::Mavlink(self.mavlink_spec()),
            Format::Xsens => FormatSpec::Xsens { rate_hz: i.rate_hz },
            Format::Vectornav => FormatSpec::Vectornav { rate_hz: i.rate_hz },
            Format::Mip => FormatSpec::Mip { rate_hz: i.rate_hz },
            Format::Text => {
                let cols = i.columns.clone().unwrap_or_else(|| {
                    Columns::parse("t,x,y,z").unwrap_or_else(|_| unreachable!())
                });
                let mut t = TextSpec::new(cols);
                t.rate_hz = i.rate_hz;
                t.time_unit = i.time_unit.unwrap_or_default();
                t.label = i.label.clone();
                FormatSpec::Text(t)
            }
        }
    }

    pub fn gravity(&self) -> Gravity {
        match (self.fit.g, self.fit.latitude_deg) {
            (Some(g), _) => Gravity::Given { g },
            (None, Some(lat)) => Gravity::Location {
                latitude_deg: lat,
                height_m: self.fit.height_m.unwrap_or(0.0),
            },
            (None, None) => Gravity::Standard,
        }
    }

    pub fn fit_options(&self) -> FitOptions {
        let d = FitOptions::default();
        FitOptions {
            g: self.gravity().value(),
            outlier_sigma: self.fit.outlier_sigma.unwrap_or(d.outlier_sigma),
            folds: self.fit.folds.unwrap_or(d.folds),
            max_iterations: self.fit.max_iterations.unwrap_or(d.max_iterations),
            ..d
        }
    }

    pub fn min_poses(&self) -> usize {
        self.fit
            .min_poses
            .unwrap_or_else(|| CoreConfig::default().min_poses)
    }

    pub fn core_config(&self) -> CoreConfig {
        CoreConfig {
            format: self.format(),
            still: self.still.clone(),
            poses: self.poses.clone(),
            fit: self.fit_options(),
            min_poses: self.min_poses(),
            targets: self.targets.clone(),
            g_source: self.gravity().describe(),
            accept: self.accept.clone(),
            max_temp_span_c: self
                .fit
                .max_temp_span_c
                .unwrap_or_else(|| CoreConfig::default().max_temp_span_c),
            // A daemon takes the stream as it comes; time windows are for `fit` on a log.
            window: Default::default(),
        }
    }
}

/// Byte offset of `key = …` for a dotted path `table.key`, inside that table.
/// The lower end of a range: excluded (`(0, …]`) or included (`[0, …]`).
#[derive(Clone, Copy)]
enum Low {
    Open(f64),
    Closed(f64),
}
use Low::{Closed, Open};

/// `v` within the range, and a real number (NaN and infinities fail).
/// The instance a configuration file is for: its name without the `.toml` extension, taken
/// from the path as given (a symbolic link keeps its own name).
fn instance_of(file: &Path) -> String {
    file.file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or_default()
        .to_string()
}

fn real(key: &str, v: f64, lo: Low, hi: f64, unit: &str) -> Result<(), (String, String)> {
    let (ok_lo, lo_text) = match lo {
        Open(l) => (v > l, format!("({l}")),
        Closed(l) => (v >= l, format!("[{l}")),
    };
    if v.is_finite() && ok_lo && v <= hi {
        return Ok(());
    }
    let hi_text = if hi == f64::MAX {
        "∞)".to_string()
    } else {
        format!("{hi}]")
    };
    Err((
        key.to_string(),
        format!("{v} is outside {lo_text}, {hi_text}{unit}"),
    ))
}

fn int(key: &str, v: u64, lo: u64, hi: u64, note: &str) -> Result<(), (String, String)> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err((key.to_string(), format!("{v} is outside {lo}..={hi}{note}")))
    }
}

/// The same file: the same place once `.`, `..` and symbolic links are resolved (for a file
/// that does not exist yet, through its directory), or the same inode (a hard link).
fn same_file(a: &Path, b: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    if a == b || resolved(a) == resolved(b) {
        return true;
    }
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
        _ => false,
    }
}

/// `p` with its directory resolved by the filesystem where it exists, and `.`/`..` removed
/// by hand where it does not (`sub/../state.json` is `state.json` whether or not `sub` exists).
fn resolved(p: &Path) -> PathBuf {
    use std::path::Component;
    if let Ok(c) = std::fs::canonicalize(p) {
        return c;
    }
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                if !out.pop() {
                    out.push("..");
                }
            }
            other => out.push(other.as_os_str()),
        }
    }
    match (out.parent(), out.file_name()) {
        (Some(dir), Some(name)) => match std::fs::canonicalize(if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        }) {
            Ok(d) => d.join(name),
            Err(_) => out,
        },
        _ => out,
    }
}

fn find_key(text: &str, path: &str) -> Option<usize> {
    let (table, key) = path.rsplit_once('.')?;
    let mut off = 0;
    let mut current = String::new();
    for line in text.split_inclusive('\n') {
        let t = line.trim_start();
        let indent = line.len() - t.len();
        if let Some(rest) = t.strip_prefix('[') {
            current = rest.split(']').next().unwrap_or("").trim().to_string();
        } else if current == table {
            if let Some((k, _)) = t.split_once('=') {
                if k.trim() == key {
                    return Some(off + indent);
                }
            }
        }
        off += line.len();
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
[input]
port = "tty0"
baud = 115200
format = "text"
columns = "t,x,y,z"
rate_hz = 100.0

[fit]
g = 9.81
min_poses = 12

[output]
file = "params.json"
socket = "/run/accelcal/s.sock"

[state]
path = "state.json"
"#;

    fn parse(t: &str) -> Result<Config, ConfigError> {
        Config::parse(t, Path::new("/etc/a.toml"), Path::new("/etc"))
    }

    #[test]
    fn config_paths_that_are_one_file_are_refused_however_spelled() {
        let d = tempfile::tempdir().expect("tempdir");
        let at = |t: &str| {
            Config::parse(t, &d.path().join("a.toml"), d.path())
                .err()
                .map(|e| e.to_string())
        };
        let base = "[input]\nport = \"tty0\"\nformat = \"text\"\ncolumns = \"t,x,y,z\"\n\
                    [state]\npath = \"state.json\"\n";
        // The archive on the state file.
        let e = at(&format!("{base}[archive]\npath = \"state.json\"\n")).expect("refused");
        assert!(
            e.contains("archive.path") && e.contains("is also state.path"),
            "{e}"
        );
        // Through a directory that does not exist yet.
        let e = at(&format!("{base}[output]\nfile = \"sub/../state.json\"\n")).expect("refused");
        assert!(e.contains("output.file") && e.contains("state.path"), "{e}");
        // A hard link to the recording's input.
        std::fs::write(d.path().join("in.log"), "0,0,0,9.8\n").expect("write");
        std::fs::hard_link(d.path().join("in.log"), d.path().join("rec.log")).expect("link");
        let file_in = "[input]\nfile = \"in.log\"\nformat = \"text\"\ncolumns = \"t,x,y,z\"\n\
                       [state]\npath = \"state.json\"\n[record]\npath = \"rec.log\"\n";
        let e = at(file_in).expect("refused");
        assert!(e.contains("record.path") && e.contains("input.file"), "{e}");
        assert_eq!(
            at(&format!("{base}[archive]\npath = \"archive.sqlite\"\n")),
            None
        );
    }

    #[test]
    fn config_good_resolves_paths_and_maps() {
        let c = parse(GOOD).expect("good");
        assert_eq!(c.source(), Source::Port(PathBuf::from("/etc/tty0")));
        assert_eq!(
            c.output.file.as_deref(),
            Some(Path::new("/etc/params.json"))
        );
        assert_eq!(
            c.output.socket.as_deref(),
            Some(Path::new("/run/accelcal/s.sock"))
        );
        assert_eq!(c.state.path, PathBuf::from("/etc/state.json"));
        let cc = c.core_config();
        assert_eq!(cc.fit.g, 9.81);
        assert_eq!(cc.min_poses, 12);
    }

    #[test]
    fn config_instance_is_the_file_name_in_every_path() {
        let t = GOOD
            .replace("\"tty0\"", "\"/dev/accelcal-{instance}\"")
            .replace(
                "\"params.json\"",
                "\"/var/lib/accelcal/{instance}/params.json\"",
            )
            .replace(
                "/run/accelcal/s.sock",
                "/run/accelcal/{instance}/events.sock",
            )
            .replace("\"state.json\"", "\"{instance}/state.json\"");
        let c = Config::parse(
            &t,
            Path::new("/etc/accelcal/rig2.toml"),
            Path::new("/etc/accelcal"),
        )
        .expect("good");
        assert_eq!(c.instance, "rig2");
        assert_eq!(
            c.source(),
            Source::Port(PathBuf::from("/dev/accelcal-rig2"))
        );
        assert_eq!(
            c.output.file.as_deref(),
            Some(Path::new("/var/lib/accelcal/rig2/params.json"))
        );
        assert_eq!(
            c.output.socket.as_deref(),
            Some(Path::new("/run/accelcal/rig2/events.sock"))
        );
        assert_eq!(c.state.path, PathBuf::from("/etc/accelcal/rig2/state.json"));
        // A file name that cannot name an instance is refused where the placeholder is used…
        let e = Config::parse(&t, Path::new("/etc/my rig.toml"), Path::new("/etc")).unwrap_err();
        assert_eq!(e.key, "input.port");
        assert!(e.message.contains("not a usable instance name"), "{e}");
        assert_eq!((e.line, e.column), (3, 1));
        // …and is fine where it is not.
        assert!(Config::parse(GOOD, Path::new("/etc/my rig.toml"), Path::new("/etc")).is_ok());
    }

    #[test]
    fn config_errors_name_place_and_key() {
        let e = parse(&GOOD.replace("baud = 115200", "baud = 115200\nbogus = 1")).unwrap_err();
        assert_eq!(
            (e.line, e.column, e.key.as_str()),
            (5, 1, "input.bogus"),
            "{e}"
        );
        let e = parse(&GOOD.replace("baud = 115200", "baud = \"fast\"")).unwrap_err();
        assert_eq!(
            (e.line, e.column, e.key.as_str()),
            (4, 8, "input.baud"),
            "{e}"
        );
        let e = parse(&GOOD.replace("port = \"tty0\"\n", "")).unwrap_err();
        assert_eq!(
            (e.line, e.column, e.key.as_str()),
            (2, 1, "input.port"),
            "{e}"
        );
        let e = parse(&GOOD.replace("[state]\npath = \"state.json\"", "")).unwrap_err();
        assert_eq!(e.key, "state", "{e}");
        let e = parse(&GOOD.replace("t,x,y,z", "t,x,x,z")).unwrap_err();
        assert_eq!((e.line, e.key.as_str()), (6, "input.columns"), "{e}");
    }

    #[test]
    fn config_line_col_counts_characters() {
        assert_eq!(line_col("a\nbé=1", 5), (2, 3));
        assert_eq!(line_col("", 3), (1, 1));
    }
}

#[cfg(test)]
mod example {
    use super::*;

    const EXAMPLE: &str = include_str!("../config/accelcal.toml");

    #[test]
    fn config_example_parses_and_shows_every_key() {
        let c = Config::parse(
            EXAMPLE,
            Path::new("config/accelcal.toml"),
            Path::new("config"),
        )
        .expect("the example parses");
        assert!(matches!(c.source(), Source::Port(_)));
        // Every key of every table, set or commented out.
        let keys = [
            "port",
            "vid",
            "pid",
            "serial",
            "file",
            "phyphox",
            "poll_interval_s",
            "phyphox_timeout_s",
            "autostart",
            "pace",
            "exit_on_eof",
            "baud",
            "data_bits",
            "parity",
            "stop_bits",
            "exclusive",
            "reconnect_max_s",
            "format",
            "columns",
            "rate_hz",
            "time_unit",
            "label",
            "window_s",
            "min_hold_s",
            "k",
            "abs_threshold",
            "trim_s",
            "merge_deg",
            "same_deg",
            "cover_deg",
            "detect_swap",
            "max_poses",
            "g",
            "latitude_deg",
            "height_m",
            "min_poses",
            "outlier_sigma",
            "folds",
            "max_iterations",
            "max_temp_span_c",
            "sigma_offset_ms2",
            "sigma_scale_rel",
            "sigma_angle_deg",
            "holdout_rel",
            "socket",
            "tcp",
            "client_queue",
            "status_next",
            "allow_remote",
            "path",
            "max_bytes",
            "keep",
            "level",
            "url",
            "client_id",
            "site",
            "rig",
            "topic_prefix",
            "username",
            "password_file",
            "events",
            "queue",
            "keep_alive_s",
            "listen",
            "textfile",
            "textfile_interval_s",
        ];
        for k in keys {
            let shown = EXAMPLE.lines().any(|l| {
                let l = l.trim_start_matches('#').trim_start();
                l.split('=').next().map(str::trim) == Some(k)
            });
            assert!(shown, "config/accelcal.toml does not show `{k}`");
        }
        // And the struct has no key the list above forgot.
        let toml = toml::to_string(&c).expect("serialises");
        for line in toml.lines() {
            if let Some((k, _)) = line.split_once(" = ") {
                assert!(keys.contains(&k.trim()), "key `{k}` missing from the list");
            }
        }
    }
}
