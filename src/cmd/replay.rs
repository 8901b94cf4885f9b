//! `accelcal replay FILE --socket PATH`: a recording through the real daemon, for testing a
//! rig's consumers (dashboards, the session protocol, a motorised fixture) without hardware.

use crate::config::Config;
use crate::decode::FormatSpec;
use anyhow::{bail, Context};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The recording (text or WitMotion bytes, e.g. the daemon's own `[record]` files).
    pub file: PathBuf,
    /// Serve the event stream (JSON lines) on this Unix socket.
    #[arg(long)]
    pub socket: Option<PathBuf>,
    /// Also write the parameters file (JSON, or TOML by extension).
    #[arg(long)]
    pub output: Option<PathBuf>,
    /// `rate`: at the recording's nominal rate (lines or frames per second); `fast`: as fast as
    /// the consumers read.
    #[arg(long, default_value = "rate")]
    pub pace: String,
    /// Field map for text recordings (default: detected).
    #[arg(long)]
    pub columns: Option<String>,
    /// Nominal rate (Hz) for pacing and for logs without time.
    #[arg(long)]
    pub rate: Option<f64>,
    /// Local gravity (m/s²).
    #[arg(long)]
    pub g: Option<f64>,
    /// Refit once this many poses are in the set (as `fit`, at least 10).
    #[arg(long, default_value_t = 10)]
    pub min_poses: usize,
    /// Start reading the recording at once instead of waiting for the first socket client.
    #[arg(long)]
    pub no_wait: bool,
    /// How long to wait for the first client before reading anyway (s).
    #[arg(long, default_value_t = 30.0, value_name = "S")]
    pub wait_timeout_s: f64,
    /// Print what was replayed as JSON at the end (frames, poses, the published state).
    #[arg(long)]
    pub json: bool,
}

/// What the daemon is told to read: the recording's format by the daemon's name for it, the
/// text columns and the rate.
struct Recording {
    format: &'static str,
    columns: Option<String>,
    rate: Option<f64>,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    if a.socket.is_none() && a.output.is_none() {
        bail!("give --socket PATH (or --output FILE): a replay with no consumer does nothing");
    }
    let pace = match a.pace.as_str() {
        "rate" | "fast" => a.pace.clone(),
        other => bail!("--pace {other:?}: expected rate or fast"),
    };
    if !(a.wait_timeout_s.is_finite() && a.wait_timeout_s >= 0.0) {
        bail!(
            "--wait-timeout-s {}: expected seconds ≥ 0",
            a.wait_timeout_s
        );
    }
    // With only --output there is no client to wait for.
    let wait = (!a.no_wait && a.socket.is_some())
        .then(|| std::time::Duration::from_secs_f64(a.wait_timeout_s));
    let recording = recording(&a)?;
    let file = std::fs::canonicalize(&a.file).with_context(|| a.file.display().to_string())?;
    // A replay starts fresh and keeps nothing: its state lives only as long as the run.
    let state = std::env::temp_dir().join(format!("accelcal-replay-{}.json", std::process::id()));
    let mut cfg = Config::built(state.clone())?;
    cfg.input.file = Some(file);
    cfg.input.pace = if pace == "fast" {
        crate::config::Pace::Fast
    } else {
        crate::config::Pace::Rate
    };
    set_input_format(&mut cfg, &a, recording, &pace)?;
    cfg.fit.min_poses = Some(a.min_poses);
    cfg.fit.g = a.g;
    cfg.output.socket = a.socket.clone();
    cfg.output.file = a.output.clone();
    let here = std::env::current_dir()?;
    let cfg = cfg.checked("replay arguments", &here)?;
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_max_level(tracing::Level::INFO)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .try_init();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let result = rt.block_on(crate::daemon::run(
        cfg,
        crate::daemon::Options {
            config_path: None,
            fresh: true,
            signals: true,
            shutdown: None,
            wait_for_client: wait,
        },
    ));
    let _ = std::fs::remove_file(&state);
    let _ = std::fs::remove_file(state.with_extension("json.lock"));
    print_summary(&a, &result?)?;
    Ok(ExitCode::SUCCESS)
}

/// The recording as `--columns` gives it, else as detected: text and the streams the daemon
/// reads; a phone export is refused (it is for `fit`).
fn recording(a: &Args) -> anyhow::Result<Recording> {
    let head = crate::log_format::read_head(&a.file)?;
    let (format, columns, rate) = match &a.columns {
        Some(c) => ("text", Some(c.clone()), a.rate),
        None => match crate::log_format::detect(&a.file, &head)?.with_rate(a.rate).spec {
            FormatSpec::Text(t) => ("text", Some(t.columns.to_string()), t.rate_hz.or(a.rate)),
            FormatSpec::WitMotion { rate_hz } => ("witmotion", None, Some(rate_hz)),
            FormatSpec::Mavlink(_) => ("mavlink", None, a.rate),
            FormatSpec::Xsens { .. } => ("xsens", None, a.rate),
            FormatSpec::Vectornav { .. } => ("vectornav", None, a.rate),
            FormatSpec::Mip { .. } => ("mip", None, a.rate),
            other => bail!(
                "{}: replay runs the daemon, which reads text and WitMotion streams; this is {other:?} (use `accelcal fit`)",
                a.file.display()
            ),
        },
    };
    Ok(Recording {
        format,
        columns,
        rate,
    })
}

/// The daemon's `[input]` format, columns and rate for the recording. IMU protocols' frames
/// vary in length and carry their own time, so they replay only with `--pace fast`.
fn set_input_format(
    cfg: &mut Config,
    a: &Args,
    recording: Recording,
    pace: &str,
) -> anyhow::Result<()> {
    let Recording {
        format,
        columns,
        rate,
    } = recording;
    let protocol = match format {
        "witmotion" => Some(crate::config::Format::Witmotion),
        "mavlink" => Some(crate::config::Format::Mavlink),
        "xsens" => Some(crate::config::Format::Xsens),
        "vectornav" => Some(crate::config::Format::Vectornav),
        "mip" => Some(crate::config::Format::Mip),
        _ => None,
    };
    if let Some(p) = protocol {
        cfg.input.format = p;
        if p.is_imu_protocol() && pace != "fast" {
            bail!(
                "{}: {format} frames carry their own time and vary in length; replay them with --pace fast",
                a.file.display()
            );
        }
    } else {
        cfg.input.format = crate::config::Format::Text;
        if let Some(c) = columns {
            cfg.input.columns = Some(
                crate::decode::Columns::parse(&c)
                    .map_err(|e| anyhow::anyhow!("--columns {c:?}: {e}"))?,
            );
        }
    }
    cfg.input.rate_hz = Some(rate.unwrap_or(crate::decode::DEFAULT_RATE_HZ));
    Ok(())
}

/// What was replayed: the daemon's summary as JSON (with the file), or one line.
fn print_summary(a: &Args, summary: &crate::daemon::RunSummary) -> anyhow::Result<()> {
    if a.json {
        let mut v = serde_json::to_value(summary)?;
        v["file"] = serde_json::Value::String(a.file.display().to_string());
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!(
            "{}: {} frames, {}, {}{}",
            a.file.display(),
            summary.frames,
            crate::fit::plural(summary.poses, "pose"),
            summary.state,
            summary
                .refused
                .as_deref()
                .filter(|_| summary.params.is_none())
                .map(|r| format!(" ({r})"))
                .unwrap_or_default()
        );
    }
    Ok(())
}
