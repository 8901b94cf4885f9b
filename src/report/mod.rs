//! A one-page HTML report of a calibration — or of a log that could not be calibrated: the
//! verdict first, then the parameters in raw and physical units, every pose, the stream with
//! its holds, where the poses were, how much the calibration helped and how well it predicts
//! poses it did not see.
//!
//! Every figure on the page is computed by the core (`magnitude`, `poses` coverage and
//! direction names, `timeline`, the fit and its event); this module only lays them out. The
//! page is self-contained (inline SVG, inline CSS, no scripts, no external assets) so it can be
//! mailed or opened on a lab machine without network. The plots are SVG from `plotters`
//! without a font backend: text is emitted as `<text>` and the browser lays it out.
//!
//! This module holds what the page is made from and where it is written; `page` lays the
//! page out in reading order, `tables` renders its tables and `plots` its figures.

mod page;
mod plots;
mod tables;

use std::io;
use std::path::{Path, PathBuf};

use crate::decode::{DecodeStats, FormatSpec};
use crate::fit::FitResult;
use crate::pipeline::{FitEvent, TimeWindow};
use crate::pose::Pose;
use crate::poses::PoseSetConfig;
use crate::timeline::{Hold, MagnitudeTrace, TracePoint};

pub use page::render_report;

/// Context the core does not know.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReportInfo {
    /// Page heading; "accelcal calibration report" when empty.
    pub title: String,
    /// The log file or device the poses came from.
    pub source: String,
    /// The detected/declared format in words (`Detected::description`).
    pub format: String,
    /// Where `g` came from.
    pub g_source: String,
    /// The decoder's counters.
    pub stats: Option<DecodeStats>,
    /// Program and version, e.g. "accelcal 0.1.0".
    pub generated_by: String,
}

/// How the run ended.
#[derive(Debug, Clone, Copy)]
pub enum FitOutcome<'a> {
    /// A calibration was published.
    Fitted {
        /// The fit.
        fit: &'a FitResult,
        /// The event that published it (state, unmet targets, acceptance verdict).
        event: &'a FitEvent,
    },
    /// No calibration: why, in the core's words.
    Refused {
        /// The refusal.
        reason: &'a str,
    },
}

/// Everything the page shows, as the core computed it.
#[derive(Debug, Clone, Copy)]
pub struct ReportData<'a> {
    /// Fitted or refused.
    pub outcome: FitOutcome<'a>,
    /// The pose set (`fit.used` and `fit.rejected` index into it).
    pub poses: &'a [Pose],
    /// The pose set's angles (coverage).
    pub pose_cfg: &'a PoseSetConfig,
    /// Every hold of the stream and what became of it.
    pub holds: &'a [Hold],
    /// `|raw|` over the stream.
    pub trace: &'a [TracePoint],
}

/// Writes `dir/index.html` (creating `dir`) and returns its path.
pub fn write_report(dir: &Path, data: &ReportData, info: &ReportInfo) -> io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let html = render_report(data, info)?;
    let path = dir.join("index.html");
    std::fs::write(&path, html)?;
    Ok(path)
}

/// `|raw|` of the files as the core's decoder reads them (a second pass, so `fit` keeps its
/// constant memory without `--report`), within the time window.
pub fn trace_files(
    files: &[PathBuf],
    spec: &FormatSpec,
    window: TimeWindow,
) -> io::Result<MagnitudeTrace> {
    let mut trace = MagnitudeTrace::new(600);
    for path in files {
        crate::log_format::for_each_frame(path, spec, window, |fr| trace.push(fr))?;
    }
    Ok(trace)
}

/// Percent of g, the CLI's style: `0.0124 %`.
fn pct(rel: f64) -> String {
    if rel.is_finite() {
        format!("{:.4} %", 100.0 * rel)
    } else {
        "not computed".into()
    }
}

/// Text made safe for HTML, in element content and in quoted attributes alike.
fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            _ => o.push(c),
        }
    }
    o
}

#[cfg(test)]
mod tests;
