//! Where to hold the device next: the expected worth of a pose in a direction for the current
//! fit, and the order of the first requests before there is one.

use super::chol;
use super::lm::{self, M9};
use super::residual::Linearisation;
use super::FitResult;
use crate::model::Params;

/// What one more pose held with up-direction `d` is worth: the expected drop of
/// `Σ_k (σ_k / t_k)²`, the parameters' variances in units of their targets `t` (parameter
/// units, seed order). With `Σ` the current covariance, `j` the residual's gradient at the
/// reading such a pose would give and `v` the variance of a pose's residual, adding the pose
/// turns `Σ` into `Σ − Σj(Σj)ᵀ/(v + jᵀΣj)`, so the drop is `‖T⁻¹Σj‖² / (v + jᵀΣj)`.
///
/// Why not the plain information gain `½·ln(1 + jᵀΣj/v)` (the shrinking of the uncertainty
/// volume): it is blind to the targets. Measured on the simulator, it asks for corners that
/// pin the angles while the offsets and scales — the σ that decide "done" — wait; its first
/// twelve poses left the worst σ/target at 0.171 where the fixed faces-then-edges sweep had
/// 0.144 (`tests/it/session.rs`). Weighting by the targets asks for what the targets need.
fn target_gain(cov: &M9, v: f64, j: &lm::V9, t: &[f64; 9]) -> f64 {
    let cj = cov * j;
    let den = v + j.dot(&cj);
    if !(den > 0.0) {
        return 0.0;
    }
    let num: f64 = (0..9).map(|k| (cj[k] / t[k]).powi(2)).sum();
    if num.is_finite() {
        num / den
    } else {
        0.0
    }
}

/// [`target_gain`] of a pose at each of `dirs` for the current fit; `targets` are the σ
/// targets in parameter units (seed order). The guided session asks for the largest.
pub fn expected_gain(fit: &FitResult, dirs: &[[f64; 3]], targets: &[f64; 9]) -> Vec<f64> {
    let Some(lin) = Linearisation::new(&fit.params) else {
        return vec![0.0; dirs.len()];
    };
    // σ² of a typical pose's residual: the fit's own residual variance.
    let v = (fit.rms_residual * fit.rms_residual).max(1e-300);
    let cov = M9::from_fn(|i, j| fit.covariance[i][j]);
    dirs.iter()
        .map(|d| {
            let a = [d[0] * fit.g, d[1] * fit.g, d[2] * fit.g];
            let Ok(raw) = fit.params.invert(a) else {
                return 0.0;
            };
            let (_, grad) = lin.magnitude_and_grad(&raw);
            target_gain(&cov, v, &lm::V9::from(grad), targets)
        })
        .collect()
}

/// The order in which to ask for `dirs` before there is any fit, most useful first, for an
/// ideal sensor (no offset, unit scales, right angles, g = 1) and targets relative to it
/// (`targets_rel`: offsets in units of g, scales relative, angles in rad).
///
/// Built backwards: from all of `dirs`, repeatedly drop the direction whose loss raises the
/// worst σ/target least, down to ten; those ten (in the given order) come first, then the
/// dropped ones, last dropped first. Why not a forward greedy from nothing: below nine poses
/// the covariance does not exist, a ridge has to stand in for it, and the ridge makes an edge
/// and a corner look alike — the forward sets were measurably worse than the fixed
/// faces-then-edges order (worst σ/target at twelve poses 2350 against 1985 per unit noise).
/// This order's twelve (+X, +Y, +Z and nine edges) reach 1464, six faces and six corners
/// 1621; its first ten already determine all nine parameters (1994), where the fixed order's
/// first ten (six faces, four x–y edges) do not. Only directions matter, so this is computed
/// once per set of targets.
pub fn design_order(dirs: &[[f64; 3]], targets_rel: &[f64; 9]) -> Vec<usize> {
    let Some(lin) = Linearisation::new(&Params::identity()) else {
        return (0..dirs.len()).collect();
    };
    let js: Vec<lm::V9> = dirs
        .iter()
        .map(|d| lm::V9::from(lin.magnitude_and_grad(d).1))
        .collect();
    // Worst and sum of (σ/target)² of the kept set less one direction, per unit pose noise
    // (∞ if singular): the kept set's matrix less one rank-one term.
    let score = |a: &M9, without: &lm::V9| -> (f64, f64) {
        let mut a = *a;
        a.ger(-1.0, without, without, 1.0);
        match chol::Chol9::new(&a) {
            Some(c) => {
                let d = c.inverse_diagonal();
                let r: [f64; 9] = std::array::from_fn(|k| d[k] / (targets_rel[k] * targets_rel[k]));
                (r.iter().fold(0.0, |m: f64, v| m.max(*v)), r.iter().sum())
            }
            None => (f64::INFINITY, f64::INFINITY),
        }
    };
    let mut kept: Vec<usize> = (0..dirs.len()).collect();
    let mut a = M9::zeros();
    for j in &js {
        a.ger(1.0, j, j, 1.0);
    }
    let mut dropped: Vec<usize> = Vec::new();
    while kept.len() > 10 {
        let best = (0..kept.len())
            .map(|q| (q, score(&a, &js[kept[q]])))
            .min_by(|x, y| x.1 .0.total_cmp(&y.1 .0).then(x.1 .1.total_cmp(&y.1 .1)));
        let Some((q, _)) = best else { break };
        let i = kept.remove(q);
        a.ger(-1.0, &js[i], &js[i], 1.0);
        dropped.push(i);
    }
    kept.extend(dropped.iter().rev());
    kept
}
