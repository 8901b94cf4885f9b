//! The weighted solver: each pose's weight from the noise of its mean and the common model
//! error, Levenberg–Marquardt, and the weights renewed from the solution until they stand
//! still; the covariance of the free parameters.

use super::lm::{Problem, M9};
use super::residual::Linearisation;
use crate::model::Params;
use crate::pose::Pose;

/// Each pose's noise variance: the variance of its residual from the variance of its mean
/// (var/n), propagated through the current calibration, and the floor under it.
pub(super) fn noise_variances(lin: &Linearisation, poses: &[&Pose]) -> (Vec<f64>, f64) {
    let raw: Vec<f64> = poses.iter().map(|p| residual_variance(lin, p)).collect();
    let floor = variance_floor(&raw);
    (raw.iter().map(|&v| floored(v, floor)).collect(), floor)
}

/// A quantised, perfectly quiet axis has zero variance: each pose's variance is floored at a
/// millionth of the median of the positive ones, so that no pose can take all the weight.
pub(super) fn variance_floor(raw: &[f64]) -> f64 {
    let mut sorted: Vec<f64> = raw
        .iter()
        .copied()
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    sorted.sort_by(f64::total_cmp);
    sorted.get(sorted.len() / 2).copied().unwrap_or(1.0) * 1e-6
}

/// Variance of one pose's residual `|a| − g` from the variance of its mean.
pub(super) fn residual_variance(lin: &Linearisation, p: &Pose) -> f64 {
    variance_from_grad(&lin.pose_magnitude_and_grad(p).1, &p.var_of_mean())
}

/// The residual's variance from the variance of the mean (per axis) and the residual's
/// gradient: `∂r/∂x = Mᵀu = −∂r/∂s`, so the offset part of the gradient carries the noise.
#[inline]
pub(super) fn variance_from_grad(grad: &[f64; 9], var_of_mean: &[f64; 3]) -> f64 {
    grad[0] * grad[0] * var_of_mean[0]
        + grad[1] * grad[1] * var_of_mean[1]
        + grad[2] * grad[2] * var_of_mean[2]
}

/// A residual variance, floored (see [`noise_variances`]); a non-finite one is the floor.
#[inline]
pub(super) fn floored(v: f64, floor: f64) -> f64 {
    if v.is_finite() {
        v.max(floor)
    } else {
        floor
    }
}

/// The weight 1/σ of a pose's residual: its noise variance plus the common model-error
/// variance.
#[inline]
pub(super) fn weight_of(noise_var: f64, model_var: f64) -> f64 {
    1.0 / (noise_var + model_var).max(1e-300).sqrt()
}

/// The common model-error variance `τ²` (units of `g`, squared) of a set of residuals `r` with
/// noise variances `v` and `dof` degrees of freedom: the root of `Σ r²/(v + τ²) = dof`, i.e. the
/// variance that makes the reduced χ² one (Paule–Mandel), and zero when the noise alone already
/// explains the residuals (`Σ r²/v ≤ dof`).
///
/// Why a common additive term, and why estimate it: real sensors miss the nine-parameter model
/// (nonlinearity, temperature, a hold that was not quite still) by far more than the noise of a
/// long hold's mean. Weighting by that noise alone lets a few long, quiet poses dominate a fit
/// whose error they do not share; an additive term the same for every pose turns the weights
/// towards equal exactly as far as the data show misfit, and not at all when they show none.
pub(super) fn model_variance(r: &[f64], v: &[f64], dof: f64) -> f64 {
    if !(dof >= 1.0) {
        return 0.0;
    }
    let f = |t: f64| -> (f64, f64) {
        let mut s = 0.0;
        let mut ds = 0.0;
        for (ri, vi) in r.iter().zip(v) {
            let q = ri * ri / (vi + t);
            s += q;
            ds += q / (vi + t);
        }
        (s - dof, ds)
    };
    let (f0, _) = f(0.0);
    if !(f0 > 0.0) {
        return 0.0;
    }
    // `Σ r²/(v + τ²)` is convex and decreasing in τ², so Newton from zero approaches the root
    // from below without overshooting.
    let mut t = 0.0;
    for _ in 0..200 {
        let (fv, ds) = f(t);
        if !(fv > 0.0 && ds > 0.0) {
            break;
        }
        let next = t + fv / ds;
        if !next.is_finite() || next - t <= 1e-12 * next {
            t = if next.is_finite() { next } else { t };
            break;
        }
        t = next;
    }
    t
}

/// A converged weighted fit: the solution, its normal equations and the weights they were
/// formed with.
pub(super) struct WeightedFit {
    /// The solution as solved, which `jtj` belongs to (a flipped scale flips the sign of its
    /// Jacobian column); [`WeightedFit::params`] is what is reported.
    pub(super) solved: Params,
    /// Weighted sum of squared residuals, with the weights below.
    pub(super) chi2: f64,
    pub(super) jtj: M9,
    /// Per pose: 1/σ of its residual, `1/√(noise_var + model_var)`.
    pub(super) weights: Vec<f64>,
    /// Per pose: the noise variance of its residual (floored, see [`noise_variances`]).
    pub(super) noise_var: Vec<f64>,
    /// The common model-error variance the weights include (see [`model_variance`]).
    pub(super) model_var: f64,
    pub(super) iterations: u32,
    pub(super) converged: bool,
}

impl WeightedFit {
    /// The solution with its scales made positive, as reported.
    pub(super) fn params(&self) -> Params {
        self.solved.with_positive_scales()
    }
}

/// Rounds of "weights, then LM" at most; the weights depend on the calibration only weakly, so
/// two or three nearly always settle them.
const WEIGHT_ROUNDS: usize = 8;

/// A change of a noise variance by this fraction of a pose's total variance (0.1 % of its
/// weight) renews the weights: the poses' directions moved.
const NOISE_VAR_MOVED: f64 = 2e-3;

/// A change of the model-error variance by this fraction of the smallest total variance
/// (0.01 % of the largest weight) renews the weights. Tighter than [`NOISE_VAR_MOVED`]: σ
/// scales with it directly.
const MODEL_VAR_MOVED: f64 = 2e-4;

/// One weighted fit from `start`: weights from the start, LM, then the weights again from the
/// solution — the noise variances through the poses' new directions, the model-error variance
/// from the new residuals — and LM again until the weights stand still. `model_var` is where
/// the model-error variance starts (a warm start passes the last one).
pub(super) fn solve(
    poses: &[&Pose],
    g: f64,
    start: Params,
    free: [bool; 9],
    max_iter: u32,
    model_var: f64,
) -> Option<WeightedFit> {
    let dof = poses.len() as f64 - free.iter().filter(|f| **f).count() as f64;
    let mut model_var = model_var.max(0.0);
    let (mut noise_var, _) = noise_variances(&Linearisation::new(&start)?, poses);
    let mut params = start;
    let mut iterations = 0;
    let mut round = 0;
    loop {
        round += 1;
        let w: Vec<f64> = noise_var.iter().map(|&v| weight_of(v, model_var)).collect();
        let prob = Problem {
            poses,
            weights: &w,
            g,
            free,
        };
        let s = prob.solve(params, max_iter)?;
        iterations += s.iterations;
        // One pass at the solution: residuals and noise variances (the same gradient).
        let lin = Linearisation::new(&s.params)?;
        let (r, raw): (Vec<f64>, Vec<f64>) = poses
            .iter()
            .map(|p| {
                let (m, grad) = lin.pose_magnitude_and_grad(p);
                (m - g, variance_from_grad(&grad, &p.var_of_mean()))
            })
            .unzip();
        let floor2 = variance_floor(&raw);
        let nv2: Vec<f64> = raw.iter().map(|&v| floored(v, floor2)).collect();
        let mv2 = model_variance(&r, &nv2, dof);
        let noise_moved = noise_var
            .iter()
            .zip(&nv2)
            .any(|(a, b)| (a - b).abs() > NOISE_VAR_MOVED * (a + model_var));
        let smallest = nv2.iter().copied().fold(f64::INFINITY, f64::min) + model_var.max(mv2);
        let model_moved = (mv2 - model_var).abs() > MODEL_VAR_MOVED * smallest;
        if !(noise_moved || model_moved) || round >= WEIGHT_ROUNDS {
            return Some(WeightedFit {
                solved: s.params,
                chi2: s.chi2,
                jtj: s.jtj,
                weights: w,
                noise_var,
                model_var,
                iterations,
                converged: s.converged,
            });
        }
        (params, noise_var, model_var) = (s.params, nv2, mv2);
    }
}

/// Inverse of the free block of `JᵀJ` (pinned parameters get zero variance).
pub(super) fn covariance(jtj: &M9, free: [bool; 9]) -> Option<M9> {
    let mut a = *jtj;
    for k in 0..9 {
        if !free[k] {
            for j in 0..9 {
                a[(k, j)] = 0.0;
                a[(j, k)] = 0.0;
            }
            a[(k, k)] = 1.0;
        }
    }
    let d = nalgebra::SVector::<f64, 9>::from_fn(|k, _| 1.0 / a[(k, k)].max(1e-300).sqrt());
    let scaled = M9::from_fn(|i, j| a[(i, j)] * d[i] * d[j]);
    let inv = scaled.cholesky()?.inverse();
    let mut cov = M9::from_fn(|i, j| inv[(i, j)] * d[i] * d[j]);
    for k in 0..9 {
        if !free[k] {
            for j in 0..9 {
                cov[(k, j)] = 0.0;
                cov[(j, k)] = 0.0;
            }
        }
    }
    Some(cov)
}

pub(super) const ALL_FREE: [bool; 9] = [true; 9];
pub(super) const SIX_FREE: [bool; 9] = [true, true, true, true, true, true, false, false, false];
