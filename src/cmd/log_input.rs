//! The flags that say how to read a log file, where two commands mean the same by them.

use std::path::Path;

use crate::decode::{Columns, FormatSpec, TextSpec};
use crate::log_format::{Detected, FormatArg};

/// `--format`, `--columns` and `--rate` of `fit` and `noise`: the same types, defaults and
/// meaning in both (`--columns` makes the log a text log at `--rate`; without it `--format`
/// names the format or detection finds it, and `--rate` is the rate of a log without time).
/// A command may reword a flag's help for its own logs with `mut_arg` (`noise` names the gyro
/// columns).
///
/// Not shared, because the flags mean something else there: `thermal` takes no `--rate` (its
/// soak log must carry time); `replay` has no `--format` and its `--rate` also paces the
/// bytes it writes; `session`'s `--format`, `--columns` and `--rate` are strings and values
/// that override its configuration file's keys (`--config`), checked with them, not a log's.
#[derive(clap::Args, Debug)]
pub struct LogInput {
    /// auto (by name and content) | text | witmotion | phyphox | sensor-logger | physics-toolbox | imu-tk | mavlink | xsens | vectornav | mip.
    #[arg(long, default_value = "auto", value_parser = crate::log_format::parse_format_arg)]
    pub format: FormatArg,
    /// Field map for text logs, e.g. `t,x,y,z` or `x,y,z,_,_,_` (`_` skips a field).
    #[arg(long)]
    pub columns: Option<String>,
    /// Nominal sample rate for logs without a time column (Hz). Default: the log's `Fs,` line, else 100.
    #[arg(long)]
    pub rate: Option<f64>,
}

impl LogInput {
    /// `--columns` as a text log at `--rate`, if given.
    pub fn columns_spec(&self) -> anyhow::Result<Option<FormatSpec>> {
        let Some(c) = &self.columns else {
            return Ok(None);
        };
        let cols = Columns::parse(c).map_err(|e| anyhow::anyhow!("--columns {c:?}: {e}"))?;
        Ok(Some(FormatSpec::Text(TextSpec {
            rate_hz: self.rate,
            ..TextSpec::new(cols)
        })))
    }

    /// The format `--format` names or detection finds in `head` (the start of `path`), at
    /// `--rate` where the log has no time.
    pub fn resolve(&self, path: &Path, head: &[u8]) -> anyhow::Result<Detected> {
        Ok(crate::log_format::resolve(path, head, self.format)?.with_rate(self.rate))
    }
}
