//! `accelcal run --config FILE`: the daemon (see [`crate::daemon`]).

use crate::config::Config;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The configuration file (TOML; see config/accelcal.toml).
    #[arg(long, short)]
    pub config: PathBuf,
    /// Start over: ignore and overwrite the saved poses.
    #[arg(long)]
    pub fresh: bool,
    /// Log lines on stderr as text (default) or one JSON object per line.
    #[arg(long, value_enum, default_value_t)]
    pub log_format: crate::stderr_log::LogFormat,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let cfg = Config::load(&a.config)?;
    let level = match cfg.log.level.as_str() {
        "error" => tracing::Level::ERROR,
        "warn" => tracing::Level::WARN,
        "debug" => tracing::Level::DEBUG,
        "trace" => tracing::Level::TRACE,
        _ => tracing::Level::INFO,
    };
    // Under systemd stderr goes to the journal, which adds its own timestamps.
    crate::stderr_log::init(level, a.log_format);
    // One thread: the pipeline is one task and the load is a few kB/s; a second worker would
    // only cost memory. File writes go to tokio's blocking pool, the recording to a thread.
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .max_blocking_threads(4)
        .build()?;
    let result = rt.block_on(crate::daemon::run(
        cfg,
        crate::daemon::Options {
            config_path: Some(a.config),
            fresh: a.fresh,
            signals: true,
            shutdown: None,
            wait_for_client: None,
        },
    ));
    // A stdin reader blocked in read(2) cannot be cancelled; do not wait for it.
    rt.shutdown_timeout(std::time::Duration::from_millis(200));
    match result {
        Ok(_) => Ok(ExitCode::SUCCESS),
        // It ran, but what it captured is not all on disk: exit 1, not the 2 of a start-up
        // refusal (the unit does not restart on 2).
        Err(e) if e.is::<crate::daemon::NotSaved>() => {
            eprintln!("accelcal: {e}");
            Ok(ExitCode::FAILURE)
        }
        Err(e) => Err(e),
    }
}
