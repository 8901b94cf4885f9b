//! `accelcal compare`: an estimate against the truth (for simulations and regression tests).

use crate::compare::{compare_with, DEFAULT_MAX_ERROR_REL};
use crate::params_doc::ParamsDoc;
use crate::params_file::ParamsDocFile;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The true parameters (e.g. `simulate --truth`).
    pub truth: PathBuf,
    /// The estimate (e.g. `fit --json`); its `sigma` gives the error in σ.
    pub estimate: PathBuf,
    /// Largest |error|/σ that passes. Without σ a parameter passes only if it is equal.
    #[arg(long, default_value_t = 4.0)]
    pub max_sigma: f64,
    /// Largest worst-case `||a| − g|` over all directions that passes, in % of g. Checked
    /// whatever σ says: σ inflated by a misfit cannot pass a wrong calibration.
    #[arg(long, default_value_t = 100.0 * DEFAULT_MAX_ERROR_REL)]
    pub max_error: f64,
    /// Print one JSON object (per-parameter error, error/σ, worst-case |a| error, verdict) instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Compare the parameters as they stand at this temperature (°C), where a document carries
    /// a thermal model [default: the estimate's reference temperature].
    #[arg(long, value_name = "C")]
    pub temp_c: Option<f64>,
}

/// Exit 0 when every parameter is within `--max-sigma` σ and the worst-case error of `|a|`
/// within `--max-error` % of g, 1 otherwise, 2 on bad input.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    if !(a.max_sigma.is_finite() && a.max_sigma > 0.0) {
        anyhow::bail!("--max-sigma must be positive, got {}", a.max_sigma);
    }
    if !(a.max_error.is_finite() && a.max_error > 0.0) {
        anyhow::bail!("--max-error must be a positive % of g, got {}", a.max_error);
    }
    let mut truth = ParamsDoc::load(&a.truth)?;
    let mut est = ParamsDoc::load(&a.estimate)?;
    if let Some((t, e, at_c)) = crate::compare::at_temperature(&truth, &est, a.temp_c) {
        eprintln!("note: both documents evaluated at {at_c:.2} °C (thermal model)");
        (truth, est) = (t, e);
    }
    let c = compare_with(&truth, &est, a.max_sigma, a.max_error / 100.0)
        .map_err(|e| anyhow::anyhow!("cannot compare: {e}"))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&c.to_json())?);
    } else {
        print!("{}", c.to_text());
    }
    Ok(if c.passed() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
