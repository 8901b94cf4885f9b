//! `accelcal session`: a guided calibration on a live port (see [`crate::session`]).

use crate::cmd::fit::gravity_from;
use crate::decode::{Columns, FormatSpec, TextSpec, DEFAULT_RATE_HZ};
use crate::pipeline::CoreConfig;
use crate::session::{Display, SessionOptions};
use anyhow::Context;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Core settings (TOML: `format`, `still`, `poses`, `fit`, `min_poses`, `targets`,
    /// `g_source`); the flags below override it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The device: a serial port or pty (reopened after an unplug), or a log file (the session
    /// ends at its end).
    #[arg(long, value_name = "PATH", required_unless_present = "phyphox")]
    pub port: Option<PathBuf>,
    /// A phone running phyphox ("Acceleration with g", remote access on) instead of a port:
    /// the address the app shows, e.g. `http://192.168.1.23:8080`.
    #[arg(long, value_name = "URL", conflicts_with = "port")]
    pub phyphox: Option<String>,
    /// With --phyphox: seconds between two polls of the phone.
    #[arg(long, value_name = "S", default_value_t = 0.1, requires = "phyphox")]
    pub poll_interval_s: f64,
    /// With --phyphox: start the measurement on the phone when it is paused.
    #[arg(long, requires = "phyphox")]
    pub autostart: bool,
    /// text | witmotion.
    #[arg(long, default_value = "text")]
    pub format: String,
    /// Field map for text, e.g. `t,x,y,z` or `x,y,z,_,_,_` (`_` skips a field).
    #[arg(long, value_name = "SPEC")]
    pub columns: Option<String>,
    /// Sample rate for streams without a time column (Hz).
    #[arg(long, value_name = "HZ")]
    pub rate: Option<f64>,
    #[arg(long, value_name = "N", default_value_t = 115_200)]
    pub baud: u32,
    /// Where the parameters go (JSON, or TOML by extension); written only once the targets are
    /// met, atomically, and re-read before it is reported as saved.
    #[arg(long, value_name = "FILE", default_value = "accelcal-calibration.json")]
    pub output: PathBuf,
    /// Also serve the protocol (JSON lines: core events, `next` requests, `end`) on this Unix
    /// socket: for a rig, a GUI, or `accelcal simulate --follow`.
    #[arg(long, value_name = "PATH")]
    pub socket: Option<PathBuf>,
    /// Lines queued per socket client before a client that does not read is dropped (the
    /// daemon's `[output] client_queue`).
    #[arg(long, value_name = "N", default_value_t = crate::config::default_client_queue())]
    pub client_queue: usize,
    /// JSON lines on stdout instead of the text screen.
    #[arg(long)]
    pub json: bool,
    /// Local gravity (m/s²) [default: 9.80665].
    #[arg(long, value_name = "G")]
    pub g: Option<f64>,
}

/// A live port cannot be sniffed like a log (nothing to look at before the person starts), so
/// the format is named.
fn live_format(
    format: &str,
    columns: Option<&str>,
    rate: Option<f64>,
) -> anyhow::Result<FormatSpec> {
    if let Some(r) = rate {
        if !(r.is_finite() && r > 0.0) {
            anyhow::bail!("--rate {r}: expected a positive number of Hz");
        }
    }
    match format {
        "text" => {
            let spec = columns.unwrap_or("t,x,y,z");
            let cols =
                Columns::parse(spec).map_err(|e| anyhow::anyhow!("--columns {spec:?}: {e}"))?;
            Ok(FormatSpec::Text(TextSpec {
                rate_hz: rate,
                ..TextSpec::new(cols)
            }))
        }
        "witmotion" => {
            if columns.is_some() {
                anyhow::bail!("--columns is for text streams, not witmotion");
            }
            Ok(FormatSpec::WitMotion {
                rate_hz: rate.unwrap_or(DEFAULT_RATE_HZ),
            })
        }
        other => anyhow::bail!("--format {other:?}: expected text or witmotion"),
    }
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let mut cfg = match &a.config {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str::<CoreConfig>(&text).with_context(|| p.display().to_string())?
        }
        None => CoreConfig::default(),
    };
    if a.config.is_none() || a.columns.is_some() || a.rate.is_some() || a.format != "text" {
        cfg.format = live_format(&a.format, a.columns.as_deref(), a.rate)?;
    }
    if a.g.is_some() || a.config.is_none() {
        let gravity = gravity_from(a.g, None, None)?;
        cfg.fit.g = gravity.value();
        cfg.g_source = gravity.describe();
    }
    if let Err(e) = cfg.still.validate() {
        anyhow::bail!("still settings: {e}");
    }
    if a.client_queue == 0 {
        anyhow::bail!("--client-queue 0: expected at least 1 line");
    }
    let display = if a.json {
        Display::Json
    } else if std::io::stdout().is_terminal() {
        Display::Tty
    } else {
        Display::Plain
    };
    let phyphox = match &a.phyphox {
        Some(url) => {
            let p = a.poll_interval_s;
            if !(p.is_finite() && p > 0.0 && p <= 10.0) {
                anyhow::bail!("--poll-interval-s {p}: expected > 0 and ≤ 10 seconds");
            }
            if !url.starts_with("http://") {
                anyhow::bail!(
                    "--phyphox {url:?}: expected the address phyphox shows, e.g. http://192.168.1.23:8080"
                );
            }
            let mut spec = crate::io::phyphox::PhoneSpec::new(url);
            spec.poll_interval = std::time::Duration::from_secs_f64(p);
            spec.autostart = a.autostart;
            Some(spec)
        }
        None => None,
    };
    crate::session::run(
        cfg,
        SessionOptions {
            port: a.port.unwrap_or_default(),
            phyphox,
            baud: a.baud,
            output: a.output,
            socket: a.socket,
            client_queue: a.client_queue,
            display,
        },
    )
}
