//! The log on stderr, for `run` and the other long-running commands: human lines by default
//! (journald adds its own timestamps), or one JSON object per line (`--log-format json`) for a
//! lab that ships logs to a collector, each with `timestamp`, `level`, `fields` (the message
//! and its key-value pairs, as in the text form).

use std::io::IsTerminal;

/// How log lines look.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LogFormat {
    /// `2026-12-24T01:18:17.120912Z  INFO fit published state="converged" poses=16`.
    #[default]
    Text,
    /// `{"timestamp":"…","level":"INFO","fields":{"message":"fit published","state":"converged","poses":16}}`.
    Json,
}

/// Installs the subscriber (a second call is ignored).
pub fn init(level: tracing::Level, format: LogFormat) {
    let b = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_max_level(level)
        .with_target(false);
    let _ = match format {
        LogFormat::Text => b.with_ansi(std::io::stderr().is_terminal()).try_init(),
        LogFormat::Json => b.json().with_ansi(false).try_init(),
    };
}
