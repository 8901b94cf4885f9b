//! Least squares on `|a| = g`: the closed-form start, Levenberg–Marquardt, honest σ, held-out
//! error, outlier rejection, the reduced six-parameter model and the refusal of degenerate
//! pose sets.
//!
//! Everything here is a pure function of the poses: no clock, no I/O, deterministic. The
//! streaming core calls [`fit`] after every pose change (warm-started); `accelcal fit` calls it
//! once at the end of a log.

mod chol;
mod init;
mod lm;
mod refit;
mod residual;

pub use init::InitError;
pub use refit::Refit;

use crate::model::Params;
use crate::params_doc::{Angles, Holdout, ParamsDoc, Rejected, Sigma, SixParam};
use crate::pose::Pose;
use lm::{Problem, M9};
use nalgebra::Vector3;
use residual::Linearisation;
use serde::{Deserialize, Serialize};

/// Tuning of the fit. Defaults suit a hand-held session; a rig may tighten the targets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FitOptions {
    /// Gravity (m/s²) that `|a|` must equal.
    pub g: f64,
    /// A pose whose studentised residual exceeds this many robust σ is excluded.
    pub outlier_sigma: f64,
    /// Folds of the held-out check (the seed fitted 20 and checked 7); capped at the pose count.
    pub folds: usize,
    /// Iteration cap of the damped solver.
    pub max_iterations: u32,
    /// A fit whose σ exceeds these is refused as ill-conditioned: offset σ in units of g's
    /// raw reading (`σ_s / b / g`), scale σ relative (`σ_b / b`), angle σ in degrees.
    pub max_sigma_offset_rel: f64,
    /// Largest relative σ of a scale (`σ_b / b`) before the fit is refused.
    pub max_sigma_scale_rel: f64,
    /// Largest σ of an axis angle (degrees) before the fit is refused.
    pub max_sigma_angle_deg: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            g: crate::model::STANDARD_GRAVITY,
            outlier_sigma: 5.0,
            folds: 10,
            max_iterations: 100,
            max_sigma_offset_rel: 0.02,
            max_sigma_scale_rel: 0.02,
            max_sigma_angle_deg: 10.0,
        }
    }
}

/// The fewest poses the fit accepts: nine parameters, plus one degree of freedom so that the
/// residual variance — and with it every σ — can be measured at all.
pub const MIN_POSES: usize = 10;

/// A pose set that cannot be calibrated, with what the user must do about it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    /// Fewer poses than the nine parameters need.
    #[error("{} of the {need} needed for a first fit: add {} in new orientations{}", plural(*.have, "usable pose"), plural(.need.saturating_sub(*.have), "more"), faces_suffix(.missing, ", first"))]
    TooFewPoses {
        /// Usable poses offered.
        have: usize,
        /// Poses needed.
        need: usize,
        /// Orientations that would help, in words.
        missing: Vec<String>,
    },
    /// The poses do not determine every parameter (all in a plane, a cone…).
    #[error("the poses do not pin down the calibration ({detail}){}", faces_suffix(.missing, "; add poses"))]
    Degenerate {
        /// Which combination is undetermined, in words.
        detail: String,
        /// Orientations that would help, in words.
        missing: Vec<String>,
    },
    /// The pose with this index has a non-finite mean.
    #[error("a pose reading is not a finite number (pose {0})")]
    NonFinite(usize),
}

impl FitError {
    /// The orientations that would fix the set (empty when the problem is something else).
    pub fn missing(&self) -> &[String] {
        match self {
            FitError::TooFewPoses { missing, .. } | FitError::Degenerate { missing, .. } => missing,
            FitError::NonFinite(_) => &[],
        }
    }
}

/// `1 usable pose`, `9 usable poses`; `1 more`, `9 more` (a count word never takes a plural).
pub fn plural(n: usize, what: &str) -> String {
    if n == 1 || what.ends_with("more") {
        format!("{n} {what}")
    } else {
        format!("{n} {what}s")
    }
}

/// `, first with +X, −X and −Z up (no pose within 60° of them yet)`: the faces a pose set
/// lacks, said once (the faces come from [`missing_faces`], "… near up"; other hints as given).
fn faces_suffix(missing: &[String], lead: &str) -> String {
    if missing.is_empty() {
        return String::new();
    }
    let faces: Vec<&str> = missing
        .iter()
        .filter_map(|m| m.strip_suffix(" near up"))
        .collect();
    if faces.len() != missing.len() {
        return format!("{lead}: {}", missing.join(", "));
    }
    let list = match faces.as_slice() {
        [one] => one.to_string(),
        [rest @ .., last] => format!("{} and {last}", rest.join(", ")),
        [] => String::new(),
    };
    format!("{lead} with {list} up (no pose within 60° of them yet)")
}

/// A calibration and its quality.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FitResult {
    /// The calibration.
    pub params: Params,
    /// 1-σ of the nine parameters, seed order.
    pub sigma: [f64; 9],
    /// Covariance of the nine parameters (seed order), σ² scaled by the residual variance.
    #[serde(skip)]
    pub covariance: [[f64; 9]; 9],
    /// The `g` (m/s²) the fit made `|a|` equal.
    pub g: f64,
    /// Indices (into the offered slice) of the poses the fit used.
    pub used: Vec<usize>,
    /// Offered poses left out as outliers, and why.
    pub rejected: Vec<Rejected>,
    /// `|a| − g` per used pose (m/s²).
    pub residuals: Vec<f64>,
    /// `|a| − g` per used pose before calibration, i.e. with the raw readings taken as m/s²
    /// after removing only the nominal scale — for the before/after comparison.
    pub rms_residual: f64,
    /// Largest `| |a| − g | / g` over the used poses.
    pub max_relative_error: f64,
    /// k-fold held-out `| |a| − g | / g` (NaN when no fold could train on 9 poses).
    pub holdout: Holdout,
    /// RMS of `|a| − g` (m/s²) of the six-parameter fit (NaN when it did not solve).
    pub six_param_rms_residual: f64,
    /// The six-parameter (orthogonal axes) calibration of the same poses.
    pub six_param: Params,
    /// |angle − 90°| / σ per angle.
    pub skew_z: [f64; 3],
    /// Whether any angle is more than 3 σ from 90°: the skew parameters are worth fitting.
    pub skew_significant: bool,
    /// Reduced χ² against the poses' own noise alone (`Σ r²/v / (n − 9)`): ≫ 1 means the model
    /// or the poses carry errors beyond sample noise (temperature, misfit, a bad hold).
    pub reduced_chi2: f64,
    /// The common model-error σ (m/s², the unit of `g`) estimated from the data and added to
    /// every pose's noise in the weights and σ; zero when the noise explains the residuals.
    pub model_error: f64,
    /// Degrees of freedom of the residual variance, `n − 9`.
    pub dof: usize,
    /// Solver iterations of the main fit.
    pub iterations: u32,
    /// The solver met its convergence test (not merely ran out of iterations).
    pub converged: bool,
}

impl FitResult {
    /// The parameters document (`fit --json` schema). A figure that is not a finite number is
    /// left out and named in [`ParamsDoc::unavailable`] with why, so that the document always
    /// reads back.
    pub fn to_doc(&self, g_source: &str) -> ParamsDoc {
        let mut d = ParamsDoc::from_params(&self.params, self.g, g_source);
        let mut why = |key: &str, reason: &str| {
            d.unavailable.insert(key.to_string(), reason.to_string());
        };
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        let sigma = finite(&self.sigma).then(|| Sigma::from_array(&self.sigma));
        if sigma.is_none() {
            why(
                "sigma",
                "the poses do not determine every parameter's uncertainty",
            );
        }
        let rms = self.rms_residual.is_finite().then_some(self.rms_residual);
        let max = self
            .max_relative_error
            .is_finite()
            .then_some(self.max_relative_error);
        if rms.is_none() || max.is_none() {
            why(
                "residual",
                "the calibration gives no finite |a| for some pose",
            );
        }
        let holdout = finite(&[self.holdout.rms, self.holdout.max]).then_some(self.holdout);
        if holdout.is_none() {
            why(
                "holdout",
                "no fold left 9 poses to train on (needs ≥ 3 folds, or more poses), or none solved",
            );
        }
        let six_param = self.six_param_rms_residual.is_finite().then_some(SixParam {
            rms_residual: self.six_param_rms_residual,
        });
        if six_param.is_none() {
            why(
                "six_param",
                "the six-parameter model did not solve on these poses",
            );
        }
        d.sigma = sigma;
        d.poses = self.used.len();
        d.rejected = self.rejected.clone();
        d.rms_residual = rms;
        d.max_relative_error = max;
        d.holdout_relative_error = holdout;
        d.six_param = six_param;
        d.skew_significant = Some(self.skew_significant);
        d
    }

    /// σ to hold against targets: [`Self::sigma`] widened by [`t_widening`] for the degrees of
    /// freedom its residual variance was measured with. A fit of ten poses must not meet a
    /// target on a σ that one unlucky degree of freedom could be hiding a misfit behind.
    pub fn sigma_for_targets(&self) -> [f64; 9] {
        let k = t_widening(self.dof);
        self.sigma.map(|s| s * k)
    }

    /// The axis angles, by their seed names.
    pub fn angles(&self) -> Angles {
        Angles {
            phi: self.params.phi_rad,
            psi: self.params.psi_rad,
            theta: self.params.theta_rad,
        }
    }
}

/// Each pose's noise variance: the variance of its residual from the variance of its mean
/// (var/n), propagated through the current calibration, and the floor under it.
fn noise_variances(lin: &Linearisation, poses: &[&Pose]) -> (Vec<f64>, f64) {
    let raw: Vec<f64> = poses.iter().map(|p| residual_variance(lin, p)).collect();
    let floor = variance_floor(&raw);
    (raw.iter().map(|&v| floored(v, floor)).collect(), floor)
}

/// A quantised, perfectly quiet axis has zero variance: each pose's variance is floored at a
/// millionth of the median of the positive ones, so that no pose can take all the weight.
fn variance_floor(raw: &[f64]) -> f64 {
    let mut sorted: Vec<f64> = raw
        .iter()
        .copied()
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    sorted.sort_by(f64::total_cmp);
    sorted.get(sorted.len() / 2).copied().unwrap_or(1.0) * 1e-6
}

/// Variance of one pose's residual `|a| − g` from the variance of its mean.
fn residual_variance(lin: &Linearisation, p: &Pose) -> f64 {
    variance_from_grad(&lin.magnitude_and_grad(&p.mean).1, &p.var_of_mean())
}

/// The residual's variance from the variance of the mean (per axis) and the residual's
/// gradient: `∂r/∂x = Mᵀu = −∂r/∂s`, so the offset part of the gradient carries the noise.
#[inline]
fn variance_from_grad(grad: &[f64; 9], var_of_mean: &[f64; 3]) -> f64 {
    grad[0] * grad[0] * var_of_mean[0]
        + grad[1] * grad[1] * var_of_mean[1]
        + grad[2] * grad[2] * var_of_mean[2]
}

/// A residual variance, floored (see [`noise_variances`]); a non-finite one is the floor.
#[inline]
fn floored(v: f64, floor: f64) -> f64 {
    if v.is_finite() {
        v.max(floor)
    } else {
        floor
    }
}

/// The weight 1/σ of a pose's residual: its noise variance plus the common model-error
/// variance.
#[inline]
fn weight_of(noise_var: f64, model_var: f64) -> f64 {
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
pub(crate) fn model_variance(r: &[f64], v: &[f64], dof: f64) -> f64 {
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

struct Core {
    /// The solution as solved, which `jtj` and `jtr` belong to (a flipped scale flips the
    /// sign of its Jacobian column); [`Core::params`] is what is reported.
    solved: Params,
    /// Weighted sum of squared residuals, with the weights below.
    chi2: f64,
    jtj: M9,
    jtr: lm::V9,
    /// Per pose: 1/σ of its residual, `1/√(noise_var + model_var)`.
    weights: Vec<f64>,
    /// Per pose: the noise variance of its residual (floored, see [`noise_variances`]).
    noise_var: Vec<f64>,
    /// Floor of a pose's noise variance.
    var_floor: f64,
    /// The common model-error variance the weights include (see [`model_variance`]).
    model_var: f64,
    iterations: u32,
    converged: bool,
}

impl Core {
    /// The solution with its scales made positive, as reported.
    fn params(&self) -> Params {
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
fn solve(
    poses: &[&Pose],
    g: f64,
    start: Params,
    free: [bool; 9],
    max_iter: u32,
    model_var: f64,
) -> Option<Core> {
    let dof = poses.len() as f64 - free.iter().filter(|f| **f).count() as f64;
    let mut model_var = model_var.max(0.0);
    let (mut noise_var, mut floor) = noise_variances(&Linearisation::new(&start)?, poses);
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
                let (m, grad) = lin.magnitude_and_grad(&p.mean);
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
            return Some(Core {
                solved: s.params,
                chi2: s.chi2,
                jtj: s.jtj,
                jtr: s.jtr,
                weights: w,
                noise_var,
                var_floor: floor,
                model_var,
                iterations,
                converged: s.converged,
            });
        }
        (params, noise_var, floor, model_var) = (s.params, nv2, floor2, mv2);
    }
}

/// The covariance `cov` (from the model: every pose's variance `v + τ²`), widened per
/// parameter where the residuals say more: the sandwich `A⁻¹(Σ ρ²/(1 − h)·jjᵀ)A⁻¹` (HC2; `A⁻¹`
/// the unscaled inverse, `ρ` and `j` the weighted residual and gradient, `h` the leverage).
///
/// Why: a real misfit is a function of direction, not a random error of the same size
/// everywhere — a cross-axis nonlinearity is zero along the axes and largest at the corners,
/// exactly where the poses that pin the angles are. A common `τ²` then averages it out of
/// those parameters' σ (measured on the simulator: RMS of error/σ 1.3 and 5 % of fits beyond
/// 4 σ at 18–40 poses). The sandwich sees where the residuals are; it is unbiased, but noisy
/// with few poses, so it only ever widens: with pure noise the model's σ stands.
fn heteroscedastic_widening(ps: &[&Pose], g: f64, core: &Core, a_inv: &M9, cov: &M9) -> M9 {
    let Some(lin) = Linearisation::new(&core.solved) else {
        return *cov;
    };
    let mut meat = M9::zeros();
    for (k, p) in ps.iter().enumerate() {
        let (m, grad) = lin.magnitude_and_grad(&p.mean);
        let w = core.weights[k];
        let j = lm::V9::from(grad) * w;
        let rho = (m - g) * w;
        let h = (j.transpose() * a_inv * j)[0].clamp(0.0, 0.999_999);
        meat.ger(rho * rho / (1.0 - h), &j, &j, 1.0);
    }
    let hc = a_inv * meat * a_inv;
    let d = lm::V9::from_fn(|k, _| {
        let r = hc[(k, k)] / cov[(k, k)];
        if r.is_finite() {
            r.max(1.0).sqrt()
        } else {
            1.0
        }
    });
    M9::from_fn(|i, j| cov[(i, j)] * d[i] * d[j])
}

/// Inverse of the free block of `JᵀJ` (pinned parameters get zero variance).
fn covariance(jtj: &M9, free: [bool; 9]) -> Option<M9> {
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

const ALL_FREE: [bool; 9] = [true; 9];
const SIX_FREE: [bool; 9] = [true, true, true, true, true, true, false, false, false];

/// The six faces (as up-directions) with no pose within 60°: what a user must add. Directions
/// come from `dir` (the current calibration, or the nominal one before any fit).
pub fn missing_faces(poses: &[&Pose], dir: &dyn Fn([f64; 3]) -> [f64; 3]) -> Vec<String> {
    let faces: [([f64; 3], &str); 6] = [
        ([1.0, 0.0, 0.0], "+X"),
        ([-1.0, 0.0, 0.0], "−X"),
        ([0.0, 1.0, 0.0], "+Y"),
        ([0.0, -1.0, 0.0], "−Y"),
        ([0.0, 0.0, 1.0], "+Z"),
        ([0.0, 0.0, -1.0], "−Z"),
    ];
    let cos_lim = 60f64.to_radians().cos();
    let dirs: Vec<[f64; 3]> = poses.iter().map(|p| dir(p.mean)).collect();
    faces
        .iter()
        .filter(|(f, _)| {
            !dirs
                .iter()
                .any(|d| f[0] * d[0] + f[1] * d[1] + f[2] * d[2] >= cos_lim)
        })
        .map(|(_, name)| format!("{name} near up"))
        .collect()
}

pub use crate::poses::nominal_direction;

/// Up-directions by a calibration, the nominal direction without one (or for an invalid
/// geometry). The calibration matrix is computed once, not per reading.
pub fn direction_with(params: Option<&Params>) -> impl Fn([f64; 3]) -> [f64; 3] + 'static {
    let cal = params.and_then(|p| p.calibration().ok());
    move |raw| match &cal {
        Some(c) => {
            let a = Vector3::from(c.apply(raw));
            let n = a.norm();
            if n > 0.0 && n.is_finite() {
                [a[0] / n, a[1] / n, a[2] / n]
            } else {
                [0.0; 3]
            }
        }
        None => nominal_direction(raw),
    }
}

/// Just the nine parameters and their σ: closed-form start (unless `warm`), weighted LM,
/// covariance. No outlier screening, hold-out or six-parameter comparison — this is the part
/// that runs on every refit and the part the benchmarks compare with other solvers.
pub fn calibrate(poses: &[Pose], g: f64, warm: Option<&Params>) -> Option<(Params, [f64; 9])> {
    let ps: Vec<&Pose> = poses.iter().collect();
    if ps.len() < MIN_POSES {
        return None;
    }
    let core = solve(&ps, g, start_for(&ps, g, warm)?, ALL_FREE, 100, 0.0)?;
    Some((core.params(), sigma_of(&core.jtj, core.chi2, ps.len())?))
}

/// The warm start if it is a valid geometry, else the closed-form ellipsoid.
fn start_for(ps: &[&Pose], g: f64, warm: Option<&Params>) -> Option<Params> {
    match warm.filter(|w| Linearisation::new(w).is_some()) {
        Some(w) => Some(*w),
        None => init::ellipsoid(ps, g).ok(),
    }
}

/// 1-σ of the nine parameters: `(JᵀWJ)⁻¹` scaled by the reduced χ², never below one
/// (see [`sigma_scale`]).
fn sigma_of(jtj: &M9, chi2: f64, n: usize) -> Option<[f64; 9]> {
    let dof = n.checked_sub(9).filter(|d| *d > 0)? as f64;
    let s2 = sigma_scale(chi2, dof);
    let var = chol::Chol9::new(jtj)?.inverse_diagonal();
    Some(var.map(|v| (v * s2).max(0.0).sqrt()))
}

/// The factor on `(JᵀWJ)⁻¹`: the reduced χ², floored at one. The weights already hold what the
/// poses' noise and the model error measured from the data give; a reduced χ² below one is
/// luck (with ten poses, one degree of freedom, it is below 0.1 one time in four) and must not
/// shrink σ below what the noise alone implies.
pub(crate) fn sigma_scale(chi2: f64, dof: f64) -> f64 {
    (chi2 / dof).max(1.0)
}

/// How much wider σ must be drawn for the same 68.3 % coverage when the variance it is
/// scaled by is itself estimated from `dof` degrees of freedom: the Student-t quantile of
/// 0.841 over the normal one (1.84 at one degree of freedom, 1.20 at three, 1.05 at ten,
/// → 1). Infinite without any degree of freedom.
pub fn t_widening(dof: usize) -> f64 {
    use statrs::distribution::{ContinuousCDF, StudentsT};
    if dof == 0 {
        return f64::INFINITY;
    }
    let p = 0.841_344_746_068_542_9; // Φ(1)
    StudentsT::new(0.0, 1.0, dof as f64).map_or(f64::INFINITY, |t| t.inverse_cdf(p))
}

/// Calibrate from pose means. `warm` (the previous solution) skips the closed-form start.
pub fn fit(all: &[Pose], opts: &FitOptions, warm: Option<&Params>) -> Result<FitResult, FitError> {
    for (i, p) in all.iter().enumerate() {
        if p.mean.iter().chain(p.var.iter()).any(|v| !v.is_finite()) {
            return Err(FitError::NonFinite(i));
        }
    }
    let g = opts.g;
    let mut used: Vec<usize> = (0..all.len()).collect();
    let mut rejected: Vec<Rejected> = Vec::new();
    let too_few = |idx: &[usize], start: Option<&Params>| {
        let ps: Vec<&Pose> = idx.iter().map(|&i| &all[i]).collect();
        let missing = missing_faces(&ps, &direction_with(start));
        FitError::TooFewPoses {
            have: idx.len(),
            need: MIN_POSES,
            missing,
        }
    };
    if used.len() < MIN_POSES {
        return Err(too_few(&used, warm));
    }

    let poses_of = |idx: &[usize]| -> Vec<&Pose> { idx.iter().map(|&i| &all[i]).collect() };
    let start = match warm.filter(|w| Linearisation::new(w).is_some()) {
        Some(w) => *w,
        None => {
            let ps = poses_of(&used);
            init::ellipsoid(&ps, g).map_err(|e| FitError::Degenerate {
                detail: e.to_string(),
                missing: missing_faces(&ps, &nominal_direction),
            })?
        }
    };

    // Fit, then drop the worst outlier (if any) and refit, until none is left.
    let mut core;
    let mut start = start;
    let mut model_var = 0.0;
    loop {
        let ps = poses_of(&used);
        core = solve(&ps, g, start, ALL_FREE, opts.max_iterations, model_var).ok_or_else(|| {
            FitError::Degenerate {
                detail: "the solver left the model's domain".into(),
                missing: missing_faces(&ps, &nominal_direction),
            }
        })?;
        start = core.params();
        if used.len() <= MIN_POSES {
            break;
        }
        let Some(cov) = covariance(&core.jtj, ALL_FREE) else {
            break;
        };
        let Some(lin) = Linearisation::new(&core.params()) else {
            break;
        };
        // Studentised residuals: r / √((v + τ²)(1 − h)), h the leverage, so a pose that drags
        // the fit towards itself is still seen. The model-error variance τ² they are measured
        // against is the median-based one: an outlier inflates the fit's own τ² (a sum of
        // squares) until it hides behind it, but cannot move a median.
        let mut r = Vec::with_capacity(ps.len());
        let mut one_minus_h = Vec::with_capacity(ps.len());
        for (k, p) in ps.iter().enumerate() {
            let (n, grad) = lin.magnitude_and_grad(&p.mean);
            let w = core.weights[k];
            let j = nalgebra::SVector::<f64, 9>::from(grad) * w;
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
        let mad = abs[abs.len() / 2];
        // The robust σ never goes below 1: the variances already say what noise and model
        // error give, and perfect synthetic data must not make every pose an outlier.
        let robust = (1.4826 * mad).max(1.0);
        let worst = t
            .iter()
            .copied()
            .enumerate()
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()));
        match worst {
            Some((k, v)) if v.abs() > opts.outlier_sigma * robust => {
                let idx = used.remove(k);
                let resid = lin.magnitude(&all[idx].mean) - g;
                rejected.push(Rejected {
                    pose: idx,
                    reason: format!(
                        "outlier: |a| − g = {resid:+.3e} m/s², {:.1} robust σ (limit {})",
                        v.abs() / robust,
                        opts.outlier_sigma
                    ),
                });
                // The outlier inflated the model error it was fitted with: start again from
                // the robust one.
                model_var = tau2;
            }
            _ => break,
        }
    }

    let ps = poses_of(&used);
    let n = ps.len();
    let dof = (n - 9) as f64;
    let p = &core.params();
    let dir_now = direction_with(Some(p));
    let unscaled = covariance(&core.jtj, ALL_FREE).ok_or_else(|| FitError::Degenerate {
        detail: "the Jacobian is singular".into(),
        missing: missing_faces(&ps, &dir_now),
    })?;
    let cov = heteroscedastic_widening(
        &ps,
        g,
        &core,
        &unscaled,
        &(unscaled * sigma_scale(core.chi2, dof)),
    );
    let sigma: [f64; 9] = std::array::from_fn(|k| cov[(k, k)].max(0.0).sqrt());

    // Ill-conditioned: some parameter is barely constrained. Say which, and which
    // orientations would constrain it.
    let mut loose: Vec<String> = Vec::new();
    for i in 0..3 {
        if sigma[i] / p.scale[i] / g > opts.max_sigma_offset_rel {
            loose.push(format!("offset s{}", i + 1));
        }
        if sigma[3 + i] / p.scale[i] > opts.max_sigma_scale_rel {
            loose.push(format!("scale b{}", i + 1));
        }
        if sigma[6 + i].to_degrees() > opts.max_sigma_angle_deg {
            loose.push(Params::NAMES[6 + i].to_string());
        }
    }
    if sigma.iter().any(|s| !s.is_finite()) {
        loose.push("all parameters (σ not finite)".into());
    }
    if !loose.is_empty() {
        let mut missing = missing_faces(&ps, &dir_now);
        if missing.is_empty() {
            missing.push("a direction off the plane or cone the poses lie on".into());
        }
        return Err(FitError::Degenerate {
            detail: format!("ill-conditioned: {} poorly constrained", loose.join(", ")),
            missing,
        });
    }

    let lin = Linearisation::new(p).ok_or_else(|| FitError::Degenerate {
        detail: "invalid geometry".into(),
        missing: vec![],
    })?;
    let residuals: Vec<f64> = ps.iter().map(|q| lin.magnitude(&q.mean) - g).collect();
    let rms_residual = (residuals.iter().map(|r| r * r).sum::<f64>() / n as f64).sqrt();
    let noise_chi2: f64 = residuals
        .iter()
        .zip(&core.noise_var)
        .map(|(r, v)| r * r / v)
        .sum();
    let max_relative_error = residuals.iter().fold(0.0f64, |m, r| m.max(r.abs() / g));

    // k-fold held-out error, folds by index (deterministic), each warm-started.
    let k = opts.folds.clamp(2, n);
    let mut held: Vec<f64> = Vec::with_capacity(n);
    for fold in 0..k {
        let train: Vec<&Pose> = ps
            .iter()
            .enumerate()
            .filter(|(i, _)| i % k != fold)
            .map(|(_, q)| *q)
            .collect();
        let test: Vec<&Pose> = ps
            .iter()
            .enumerate()
            .filter(|(i, _)| i % k == fold)
            .map(|(_, q)| *q)
            .collect();
        // Nine poses determine the nine parameters exactly: enough to predict the held-out one
        // (the MPU-6050 recording has only ten).
        if train.len() < 9 {
            continue;
        }
        if let Some(c) = solve(&train, g, *p, ALL_FREE, opts.max_iterations, core.model_var) {
            if let Some(l) = Linearisation::new(&c.params()) {
                held.extend(test.iter().map(|q| (l.magnitude(&q.mean) - g).abs() / g));
            }
        }
    }
    let holdout = if held.is_empty() {
        Holdout {
            rms: f64::NAN,
            max: f64::NAN,
        }
    } else {
        Holdout {
            rms: (held.iter().map(|e| e * e).sum::<f64>() / held.len() as f64).sqrt(),
            max: held.iter().fold(0.0f64, |m, e| m.max(*e)),
        }
    };

    // The reduced model: are the skew angles worth their three parameters?
    let six_start = p.orthogonalised();
    let six = solve(
        &ps,
        g,
        six_start,
        SIX_FREE,
        opts.max_iterations,
        core.model_var,
    );
    let (six_param, six_rms) = match six
        .as_ref()
        .and_then(|c| Linearisation::new(&c.params()).map(|l| (c.params(), l)))
    {
        Some((sp, l)) => {
            let ss = ps
                .iter()
                .map(|q| (l.magnitude(&q.mean) - g).powi(2))
                .sum::<f64>();
            (sp, (ss / n as f64).sqrt())
        }
        None => (six_start, f64::NAN),
    };
    let right = std::f64::consts::FRAC_PI_2;
    let skew_z = [
        (p.phi_rad - right).abs() / sigma[6],
        (p.psi_rad - right).abs() / sigma[7],
        (p.theta_rad - right).abs() / sigma[8],
    ];
    let skew_significant = skew_z.iter().any(|z| *z > 3.0);

    let mut covariance = [[0.0; 9]; 9];
    for (i, row) in covariance.iter_mut().enumerate() {
        for (j, c) in row.iter_mut().enumerate() {
            *c = cov[(i, j)];
        }
    }
    Ok(FitResult {
        params: *p,
        sigma,
        covariance,
        g,
        used,
        rejected,
        residuals,
        rms_residual,
        max_relative_error,
        holdout,
        six_param_rms_residual: six_rms,
        six_param,
        skew_z,
        skew_significant,
        reduced_chi2: noise_chi2 / dof,
        model_error: core.model_var.sqrt(),
        dof: n - 9,
        iterations: core.iterations,
        converged: core.converged,
    })
}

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
/// 0.144 (`tests/session.rs`). Weighting by the targets asks for what the targets need.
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

#[cfg(test)]
mod tests;
