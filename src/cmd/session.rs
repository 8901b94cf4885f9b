//! `accelcal session`: a guided calibration on a live port (see [`crate::session`]).

use crate::cmd::fit::gravity_from;
use crate::config::{Config, Format as WireFormat, Source, Use};
use crate::decode::Columns;
use crate::io::serial::InputSpec;
use crate::session::{Display, SessionOptions};
use std::io::IsTerminal;
use std::os::unix::fs::FileTypeExt;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Where the parameters go when neither `--output` nor `[output] file` says.
const DEFAULT_OUTPUT: &str = "accelcal-calibration.json";

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The daemon's configuration file (`accelcal run --config`), checked the same way: the
    /// session takes `[input]`, `[still]`, `[poses]`, `[fit]`, `[targets]`, `[accept]` and
    /// `[output] file`, `socket`, `client_queue` from it; `[state]` may be left out. The flags
    /// below override it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The device: a serial port or pty (reopened after an unplug), or a log file (the session
    /// ends at its end) [default: `[input]` of --config].
    #[arg(long, value_name = "PATH")]
    pub port: Option<PathBuf>,
    /// A phone running phyphox ("Acceleration with g", remote access on) instead of a port:
    /// the address the app shows, e.g. `http://192.168.1.23:8080`.
    #[arg(long, value_name = "URL", conflicts_with = "port")]
    pub phyphox: Option<String>,
    /// With --phyphox: seconds between two polls of the phone [default: 0.1].
    #[arg(long, value_name = "S", requires = "phyphox")]
    pub poll_interval_s: Option<f64>,
    /// With --phyphox: start the measurement on the phone when it is paused.
    #[arg(long, requires = "phyphox")]
    pub autostart: bool,
    /// text | witmotion [default: text].
    #[arg(long)]
    pub format: Option<String>,
    /// Field map for text, e.g. `t,x,y,z` or `x,y,z,_,_,_` (`_` skips a field) [default: t,x,y,z].
    #[arg(long, value_name = "SPEC")]
    pub columns: Option<String>,
    /// Sample rate for streams without a time column (Hz).
    #[arg(long, value_name = "HZ")]
    pub rate: Option<f64>,
    /// [default: 115200]
    #[arg(long, value_name = "N")]
    pub baud: Option<u32>,
    /// Where the parameters go (JSON, or TOML by extension); written only once the targets are
    /// met, atomically, and re-read before it is reported as saved
    /// [default: `[output] file`, else accelcal-calibration.json].
    #[arg(long, value_name = "FILE")]
    pub output: Option<PathBuf>,
    /// Also serve the protocol (JSON lines: core events, `next` requests, `end`) on this Unix
    /// socket: for a rig, a GUI, or `accelcal simulate --follow`.
    #[arg(long, value_name = "PATH")]
    pub socket: Option<PathBuf>,
    /// Lines queued per socket client before a client that does not read is dropped (the
    /// daemon's `[output] client_queue`) [default: 1024].
    #[arg(long, value_name = "N")]
    pub client_queue: Option<usize>,
    /// JSON lines on stdout instead of the text screen.
    #[arg(long)]
    pub json: bool,
    /// Local gravity (m/s²) [default: `[fit]` of --config, else 9.80665].
    #[arg(long, value_name = "G")]
    pub g: Option<f64>,
}

/// A path named on the command line is relative to the working directory; relative paths in
/// a configuration file are joined to the file's directory afterwards, so a flag's path given
/// with a file is made absolute first (and kept as typed without one, as the screen says it).
fn flag_path(p: &Path, with_file: bool) -> PathBuf {
    if with_file {
        std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf())
    } else {
        p.to_path_buf()
    }
}

/// Check the flags that are values of their own (the configuration's checks cannot name a
/// line for them), so a bad one is refused as the flag it is.
fn check_flags(a: &Args) -> anyhow::Result<Option<Columns>> {
    if let Some(r) = a.rate {
        if !(r.is_finite() && r > 0.0) {
            anyhow::bail!("--rate {r}: expected a positive number of Hz");
        }
    }
    if a.client_queue == Some(0) {
        anyhow::bail!("--client-queue 0: expected at least 1 line");
    }
    if let Some(p) = a.poll_interval_s {
        if !(p.is_finite() && p > 0.0 && p <= 10.0) {
            anyhow::bail!("--poll-interval-s {p}: expected > 0 and ≤ 10 seconds");
        }
    }
    if let Some(url) = &a.phyphox {
        if !url.starts_with("http://") {
            anyhow::bail!(
                "--phyphox {url:?}: expected the address phyphox shows, e.g. http://192.168.1.23:8080"
            );
        }
    }
    if a.g.is_some() {
        gravity_from(a.g, None, None)?;
    }
    match a.format.as_deref() {
        None | Some("text") => {}
        Some("witmotion") if a.columns.is_some() => {
            anyhow::bail!("--columns is for text streams, not witmotion")
        }
        Some("witmotion") => {}
        Some(other) => anyhow::bail!("--format {other:?}: expected text or witmotion"),
    }
    a.columns
        .as_deref()
        .map(|spec| Columns::parse(spec).map_err(|e| anyhow::anyhow!("--columns {spec:?}: {e}")))
        .transpose()
}

/// The flags as overrides of the configuration (a file's, or the defaults).
fn apply_flags(c: &mut Config, a: &Args, columns: Option<Columns>) {
    let with_file = a.config.is_some();
    let from_cwd = |p: &Path| flag_path(p, with_file);
    let i = &mut c.input;
    let new_source = a.port.is_some() || a.phyphox.is_some();
    if new_source {
        i.port = None;
        i.vid = None;
        i.pid = None;
        i.serial = None;
        i.file = None;
        i.phyphox = None;
    }
    if let Some(p) = &a.port {
        // A log (a regular file or a FIFO) is read once; anything else is a port, waited for
        // if it does not exist yet and reopened after unplugs.
        let is_log = std::fs::metadata(p).is_ok_and(|m| !m.file_type().is_char_device());
        if is_log {
            i.file = Some(from_cwd(p));
        } else {
            i.port = Some(from_cwd(p).display().to_string());
        }
    }
    if let Some(url) = &a.phyphox {
        i.phyphox = Some(url.clone());
        i.poll_interval_s = Some(a.poll_interval_s.unwrap_or(0.1));
        i.autostart = a.autostart;
    }
    match a.format.as_deref() {
        Some("witmotion") => i.format = WireFormat::Witmotion,
        Some(_) => i.format = WireFormat::Text,
        None => {}
    }
    if columns.is_some() {
        i.columns = columns;
    }
    if i.format == WireFormat::Text && i.phyphox.is_none() && i.columns.is_none() {
        i.columns = Columns::parse("t,x,y,z").ok();
    }
    if a.rate.is_some() {
        i.rate_hz = a.rate;
    }
    if let Some(b) = a.baud {
        i.baud = b;
    }
    if let Some(o) = &a.output {
        c.output.file = Some(from_cwd(o));
    }
    if c.output.file.is_none() {
        c.output.file = Some(from_cwd(Path::new(DEFAULT_OUTPUT)));
    }
    if let Some(s) = &a.socket {
        c.output.socket = Some(from_cwd(s));
    }
    if let Some(q) = a.client_queue {
        c.output.client_queue = q;
    }
    if let Some(g) = a.g {
        c.fit.g = Some(g);
        c.fit.latitude_deg = None;
        c.fit.height_m = None;
    }
}

/// The session's configuration: `--config` read and checked as the daemon reads it (errors
/// are `file:line:column: key: what`), or the defaults; the flags applied on top, before the
/// checks.
pub fn session_config(a: &Args) -> anyhow::Result<Config> {
    let columns = check_flags(a)?;
    let cfg = match &a.config {
        Some(p) => Config::load_as(p, Use::Session, |c| apply_flags(c, a, columns))?,
        None => {
            if a.port.is_none() && a.phyphox.is_none() {
                anyhow::bail!("give --port PATH (or --phyphox URL), or --config with an [input]");
            }
            let mut c = Config::built(PathBuf::new())?;
            apply_flags(&mut c, a, columns);
            c.checked("session arguments", Path::new(""))?
        }
    };
    if matches!(cfg.source(), Source::Stdin) {
        anyhow::bail!(
            "the session reads keys from the terminal, so not the device from stdin: give \
             --port PATH, or a port or file in [input]"
        );
    }
    Ok(cfg)
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let cfg = session_config(&a)?;
    let display = if a.json {
        Display::Json
    } else if std::io::stdout().is_terminal() {
        Display::Tty
    } else {
        Display::Plain
    };
    let output = cfg
        .output
        .file
        .clone()
        .unwrap_or_else(|| PathBuf::from(DEFAULT_OUTPUT));
    crate::session::run(
        cfg.core_config(),
        SessionOptions {
            input: InputSpec::from_config(&cfg),
            output,
            socket: cfg.output.socket.clone(),
            client_queue: cfg.output.client_queue,
            display,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn args(v: &[&str]) -> Args {
        Cli::try_parse_from(std::iter::once("session").chain(v.iter().copied()))
            .unwrap()
            .args
    }

    #[test]
    fn a_log_is_read_once_and_a_missing_path_is_a_port_to_wait_for() {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("a.log");
        std::fs::write(&log, "0,0,0,1\n").unwrap();
        let c = session_config(&args(&[
            "--port",
            log.to_str().unwrap(),
            "--format",
            "witmotion",
        ]))
        .unwrap();
        let spec = InputSpec::from_config(&c);
        assert_eq!(spec.source, Source::File(log));
        assert_eq!(spec.format, WireFormat::Witmotion);
        let missing = dir.path().join("ttyACM0");
        let c = session_config(&args(&["--port", missing.to_str().unwrap()])).unwrap();
        let spec = InputSpec::from_config(&c);
        assert_eq!(spec.source, Source::Port(missing));
        assert!(spec.reconnect_max <= std::time::Duration::from_secs(1));
    }

    #[test]
    fn the_daemon_file_is_read_with_its_checks_and_the_flags_override_it() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = dir.path().join("rig.toml");
        std::fs::write(
            &cfg,
            "[input]\nport = \"/dev/ttyUSB7\"\nbaud = 9600\nrate_hz = 50.0\n\
             columns = \"x,y,z\"\n\n[output]\nfile = \"cal.json\"\n\n[state]\npath = \"s.json\"\n",
        )
        .unwrap();
        let c = session_config(&args(&["--config", cfg.to_str().unwrap()])).unwrap();
        assert_eq!(c.input.baud, 9600);
        assert_eq!(c.output.file, Some(dir.path().join("cal.json")));
        assert_eq!(
            InputSpec::from_config(&c).source,
            Source::Port("/dev/ttyUSB7".into())
        );
        let c = session_config(&args(&[
            "--config",
            cfg.to_str().unwrap(),
            "--baud",
            "115200",
            "--port",
            "ttyX",
        ]))
        .unwrap();
        assert_eq!(c.input.baud, 115_200);
        assert_eq!(
            InputSpec::from_config(&c).source,
            Source::Port(std::path::absolute("ttyX").unwrap())
        );
        // A session file needs no [state]; a bad key is named with its place.
        std::fs::write(
            &cfg,
            "[input]\nport = \"/dev/ttyUSB7\"\n\n[still]\nk = -3\n",
        )
        .unwrap();
        let e = session_config(&args(&["--config", cfg.to_str().unwrap()]))
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with(&format!("{}:5:1: `still.k`", cfg.display())),
            "{e}"
        );
    }
}
