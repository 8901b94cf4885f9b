//! `accelcal bound`: the seed's error estimate, computed exactly.

use crate::model::{skew_error_bound, STANDARD_GRAVITY};
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Largest deviation of any axis angle from 90°, in degrees.
    #[arg(long)]
    pub max_skew_deg: f64,
    /// Gravity (m/s²).
    #[arg(long, default_value_t = STANDARD_GRAVITY)]
    pub g: f64,
    /// Integration time for the position error (s).
    #[arg(long, default_value_t = 10.0)]
    pub time_s: f64,
    /// Print one JSON object (`schema`, the bound in m/s² and % of g, the position error) instead of the lines.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    if !(a.max_skew_deg.is_finite() && a.max_skew_deg >= 0.0 && a.max_skew_deg < 30.0) {
        anyhow::bail!(
            "--max-skew-deg must be between 0 and 30 degrees, got {}",
            a.max_skew_deg
        );
    }
    if !(a.g.is_finite() && a.g > 0.0) {
        anyhow::bail!("--g must be a positive number of m/s², got {}", a.g);
    }
    let b = skew_error_bound(a.max_skew_deg.to_radians(), a.g);
    let pos_m = 0.5 * b.error * a.time_s * a.time_s;
    let worst_deg = b.cosines.map(|c| c.acos().to_degrees());
    if a.json {
        let v = serde_json::json!({
            "schema": "accelcal.bound/1",
            "max_skew_deg": a.max_skew_deg,
            "g": a.g,
            "max_error": b.error,
            "max_relative_error": b.error / a.g,
            "worst_angles_deg": { "phi": worst_deg[0], "psi": worst_deg[1], "theta": worst_deg[2] },
            "time_s": a.time_s,
            "position_error_m": pos_m,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!(
            "ignoring non-orthogonality within ±{}° of 90° costs at most {:.4} m/s² of |a| ({:.3} % of g = {})",
            a.max_skew_deg,
            b.error,
            100.0 * b.error / a.g,
            a.g
        );
        println!(
            "worst case: φ = {:.2}°, ψ = {:.2}°, θ = {:.2}°",
            worst_deg[0], worst_deg[1], worst_deg[2]
        );
        println!(
            "integrated twice over {} s that is a position error of {:.2} m (½·Δa·t²)",
            a.time_s, pos_m
        );
    }
    Ok(ExitCode::SUCCESS)
}
