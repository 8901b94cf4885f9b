//! Outlier screening: fit, drop the pose whose studentised residual is furthest beyond
//! `outlier_sigma` robust σ, refit, until none is left.

use super::lm::M9;
use super::residual::Linearisation;
use super::weighted::{covariance, solve, WeightedFit, ALL_FREE};
use super::{missing_faces, nominal_direction, FitError, FitOptions, MIN_POSES};
use crate::model::Params;
use crate::params_doc::Rejected;
use crate::pose::Pose;

/// The median of χ²₁: `t² = r²/((v + τ²)(1 − h))` of a clean pose has this median.
const CHI2_1_MEDIAN: f64 = 0.454_936_423_119_572_8;

/// [`model_variance`] from the median instead of the sum: the `τ²` at which the median of the
/// squared studentised residuals `r²/((v + τ²)(1 − h))` is that of χ²₁. One gross outlier moves
/// a sum without bound but a median not at all, so this is the scale the outlier screen measures
/// residuals against; the fit itself uses the efficient estimate once the outliers are gone.
fn robust_model_variance(r: &[f64], v: &[f64], one_minus_h: &[f64]) -> f64 {
    let median_t2 = |t: f64| -> f64 {
        let mut q: Vec<f64> = r
            .iter()
            .zip(v)
            .zip(one_minus_h)
            .map(|((ri, vi), c)| ri * ri / ((vi + t) * c))
            .collect();
        let mid = q.len() / 2;
        *q.select_nth_unstable_by(mid, f64::total_cmp).1
    };
    if r.is_empty() || !(median_t2(0.0) > CHI2_1_MEDIAN) {
        return 0.0;
    }
    // Bracket: at `hi` every t² is at most the target.
    let mut hi = r
        .iter()
        .zip(one_minus_h)
        .map(|(ri, c)| ri * ri / (c * CHI2_1_MEDIAN))
        .fold(0.0, f64::max);
    let mut lo = 0.0;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if median_t2(mid) > CHI2_1_MEDIAN {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-9 * hi {
            break;
        }
    }
    hi
}

/// The screened fit of `all` from `start`: the weighted fit of the poses kept, their indices
/// into `all`, and the poses left out with why. At most down to [`MIN_POSES`] poses: below
/// that nothing would be left to measure a residual against.
pub(super) fn screened_fit(
    all: &[Pose],
    opts: &FitOptions,
    start: Params,
) -> Result<(WeightedFit, Vec<usize>, Vec<Rejected>), FitError> {
    let g = opts.g;
    let mut used: Vec<usize> = (0..all.len()).collect();
    let mut rejected: Vec<Rejected> = Vec::new();
    let mut start = start;
    let mut model_var = 0.0;
    loop {
        let ps: Vec<&Pose> = used.iter().map(|&i| &all[i]).collect();
        let core =
            solve(&ps, g, start, ALL_FREE, opts.max_iterations, model_var).ok_or_else(|| {
                FitError::Degenerate {
                    detail: "the solver left the model's domain".into(),
                    missing: missing_faces(&ps, &nominal_direction),
                }
            })?;
        start = core.params();
        if used.len() <= MIN_POSES {
            return Ok((core, used, rejected));
        }
        let (Some(cov), Some(lin)) = (
            covariance(&core.jtj, ALL_FREE),
            Linearisation::new(&core.params()),
        ) else {
            return Ok((core, used, rejected));
        };
        let Some((k, t, robust, tau2)) = worst_residual(&ps, g, &core, &cov, &lin) else {
            return Ok((core, used, rejected));
        };
        if !(t.abs() > opts.outlier_sigma * robust) {
            return Ok((core, used, rejected));
        }
        let idx = used.remove(k);
        let resid = lin.pose_magnitude(&all[idx]) - g;
        rejected.push(Rejected {
            pose: idx,
            reason: format!(
                "outlier: |a| − g = {resid:+.3e} m/s², {:.1} robust σ (limit {})",
                t.abs() / robust,
                opts.outlier_sigma
            ),
        });
        // The outlier inflated the model error it was fitted with: start again from the
        // robust one.
        model_var = tau2;
    }
}

/// The pose with the largest studentised residual `r / √((v + τ²)(1 − h))` (`h` the leverage,
/// so a pose that drags the fit towards itself is still seen): its index, that residual, the
/// robust σ of all of them (1.4826 × their median absolute value, never below 1), and the
/// median-based model-error variance `τ²` they were measured against — an outlier inflates the
/// fit's own `τ²` (a sum of squares) until it hides behind it, but cannot move a median.
fn worst_residual(
    ps: &[&Pose],
    g: f64,
    core: &WeightedFit,
    cov: &M9,
    lin: &Linearisation,
) -> Option<(usize, f64, f64, f64)> {
    let mut r = Vec::with_capacity(ps.len());
    let mut one_minus_h = Vec::with_capacity(ps.len());
    for (k, p) in ps.iter().enumerate() {
        let (n, grad) = lin.pose_magnitude_and_grad(p);
        let j = nalgebra::SVector::<f64, 9>::from(grad) * core.weights[k];
        let h = (j.transpose() * cov * j)[0].clamp(0.0, 0.999_999);
        r.push(n - g);
        one_minus_h.push(1.0 - h);
    }
    let tau2 = robust_model_variance(&r, &core.noise_var, &one_minus_h);
    let t: Vec<f64> = (0..ps.len())
        .map(|k| r[k] / ((core.noise_var[k] + tau2) * one_minus_h[k]).sqrt())
        .collect();
    let mut abs: Vec<f64> = t.iter().map(|v| v.abs()).collect();
    abs.sort_by(f64::total_cmp);
    let mad = *abs.get(abs.len() / 2)?;
    // The robust σ never goes below 1: the variances already say what noise and model error
    // give, and perfect synthetic data must not make every pose an outlier.
    let robust = (1.4826 * mad).max(1.0);
    let (k, v) = t
        .iter()
        .copied()
        .enumerate()
        .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))?;
    Some((k, v, robust, tau2))
}
