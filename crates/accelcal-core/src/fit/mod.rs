//! Least squares on `|a| = g`: the closed-form start, Levenberg–Marquardt, honest σ, held-out
//! error, outlier rejection, the reduced six-parameter model and the refusal of degenerate
//! pose sets.
//!
//! Everything here is a pure function of the poses: no clock, no I/O, deterministic. The
//! streaming core calls [`fit`] after every pose change (warm-started); `accelcal fit` calls it
//! once at the end of a log.

mod chol;
mod design;
mod holdout;
mod init;
mod lm;
mod outliers;
mod residual;
mod sigma;
/// The nine parameters with the thermal model, from poses at several temperatures.
pub mod thermal;
mod weighted;

pub use init::InitError;
pub use sigma::{inflation, t_widening};

use crate::model::Params;
use crate::params_doc::{Angles, Holdout, ParamsDoc, Rejected, Sigma, SixParam};
use crate::pose::Pose;
pub use design::{design_order, expected_gain};
#[cfg(test)]
use lm::Problem;
use lm::M9;
use nalgebra::Vector3;
use residual::Linearisation;
use serde::{Deserialize, Serialize};
use weighted::{covariance, WeightedFit, ALL_FREE};
#[cfg(test)]
use weighted::{model_variance, noise_variances, weight_of};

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

/// The turns inside holds that a fit corrected for.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Turns {
    /// Used poses that turned.
    pub poses: usize,
    /// Largest correction of a pose's `|a|` (m/s²).
    pub max_correction_ms2: f64,
}

/// A calibration and its quality.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FitResult {
    /// The calibration.
    pub params: Params,
    /// 1-σ of the nine parameters, seed order.
    pub sigma: [f64; 9],
    /// The part of [`Self::sigma`] that the poses' own noise gives (seed order): σ of the
    /// weighted estimate under pure noise, known from the poses' samples rather than estimated
    /// from the residuals (at most `sigma`).
    #[serde(skip)]
    pub noise_sigma: [f64; 9],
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
    /// Used poses whose device turned inside the hold ([`Pose::tilt_cov`]), and the largest
    /// amount (m/s²) by which putting that turn back raised a pose's `|a|`.
    pub turns: Turns,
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

    /// σ to hold against targets: what [`Self::sigma`] adds to the noise's σ
    /// ([`Self::noise_sigma`]) widened by [`t_widening`] for the degrees of freedom of the
    /// residuals it was read off, `σ_t² = σ_n² + t²(σ² − σ_n²)`. A fit of a dozen poses must not
    /// meet a target on a residual variance that a few unlucky degrees of freedom put too low;
    /// the noise's part comes from the poses' own samples (hundreds each), not from the
    /// residuals, and is not widened. Where `σ` is the noise's alone, σ_t is `σ`.
    pub fn sigma_for_targets(&self) -> [f64; 9] {
        let t = t_widening(self.dof);
        std::array::from_fn(|k| {
            let s = self.sigma[k];
            let n = self.noise_sigma[k];
            if !(n.is_finite() && n >= 0.0) {
                return s * t;
            }
            let n = n.min(s);
            (n * n + t * t * (s * s - n * n)).sqrt()
        })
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

/// Calibrate from pose means. `warm` (the previous solution) skips the closed-form start.
///
/// The stages: the poses checked ([`FitError::NonFinite`], [`FitError::TooFewPoses`]), a
/// start (`warm` or the closed-form ellipsoid), the weighted fit with outliers screened out,
/// σ (and the refusal of a set that leaves a parameter unconstrained), the residual figures,
/// the held-out error and the six-parameter comparison.
pub fn fit(all: &[Pose], opts: &FitOptions, warm: Option<&Params>) -> Result<FitResult, FitError> {
    if let Some(i) = all
        .iter()
        .position(|p| p.mean.iter().chain(p.var.iter()).any(|v| !v.is_finite()))
    {
        return Err(FitError::NonFinite(i));
    }
    if all.len() < MIN_POSES {
        let ps: Vec<&Pose> = all.iter().collect();
        return Err(FitError::TooFewPoses {
            have: all.len(),
            need: MIN_POSES,
            missing: missing_faces(&ps, &direction_with(warm)),
        });
    }
    let g = opts.g;
    let start = starting_point(all, g, warm)?;
    let (core, used, rejected) = outliers::screened_fit(all, opts, start)?;
    let ps: Vec<&Pose> = used.iter().map(|&i| &all[i]).collect();
    let n = ps.len();
    let p = core.params();
    let lin = Linearisation::new(&p).ok_or_else(|| FitError::Degenerate {
        detail: "invalid geometry".into(),
        missing: vec![],
    })?;
    let residuals: Vec<f64> = ps.iter().map(|q| lin.pose_magnitude(q) - g).collect();
    let rms_residual = (residuals.iter().map(|r| r * r).sum::<f64>() / n as f64).sqrt();
    let noise_chi2: f64 = residuals
        .iter()
        .zip(&core.noise_var)
        .map(|(r, v)| r * r / v)
        .sum();
    let (cov, noise_var) = parameter_covariance(&ps, g, &core, &p, opts, noise_chi2)?;
    let sigma: [f64; 9] = std::array::from_fn(|k| cov[(k, k)].max(0.0).sqrt());
    let noise_sigma: [f64; 9] = std::array::from_fn(|k| noise_var[k].max(0.0).sqrt().min(sigma[k]));
    let max_relative_error = residuals.iter().fold(0.0f64, |m, r| m.max(r.abs() / g));
    let turns = ps
        .iter()
        .filter(|q| q.turned())
        .fold(Turns::default(), |t, q| Turns {
            poses: t.poses + 1,
            max_correction_ms2: t
                .max_correction_ms2
                .max(lin.pose_magnitude(q) - lin.magnitude(&q.mean)),
        });
    let holdout = holdout::k_fold(&ps, g, &p, opts.folds, opts.max_iterations, core.model_var);
    let (six_param, six_rms) = holdout::six_param(&ps, g, &p, opts.max_iterations, core.model_var);
    let right = std::f64::consts::FRAC_PI_2;
    let skew_z = [
        (p.phi_rad - right).abs() / sigma[6],
        (p.psi_rad - right).abs() / sigma[7],
        (p.theta_rad - right).abs() / sigma[8],
    ];
    Ok(FitResult {
        params: p,
        sigma,
        noise_sigma,
        covariance: std::array::from_fn(|i| std::array::from_fn(|j| cov[(i, j)])),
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
        skew_significant: skew_z.iter().any(|z| *z > 3.0),
        reduced_chi2: noise_chi2 / (n - 9) as f64,
        model_error: core.model_var.sqrt(),
        dof: n - 9,
        turns,
        iterations: core.iterations,
        converged: core.converged,
    })
}

/// `warm` if it is a valid geometry, else the closed-form ellipsoid through the poses.
fn starting_point(all: &[Pose], g: f64, warm: Option<&Params>) -> Result<Params, FitError> {
    if let Some(w) = warm.filter(|w| Linearisation::new(w).is_some()) {
        return Ok(*w);
    }
    let ps: Vec<&Pose> = all.iter().collect();
    init::ellipsoid(&ps, g).map_err(|e| FitError::Degenerate {
        detail: e.to_string(),
        missing: missing_faces(&ps, &nominal_direction),
    })
}

/// The covariance of the screened fit ([`sigma::parameter_covariance`]), or the refusal of a
/// set that leaves some parameter barely constrained: which one, and which orientations would
/// constrain it.
///
/// The refusal judges the covariance the weights and the residual level imply (`(JᵀWJ)⁻¹`
/// scaled by the reduced χ² floored at one), not σ as widened for the uncertainty of the
/// model-error estimate: that widening says how little a few residuals tell about the misfit,
/// not that the poses fail to pin a parameter down. Refusing on it would also withdraw exactly
/// the fits whose σ was widened most, leaving the over-confident ones published.
fn parameter_covariance(
    ps: &[&Pose],
    g: f64,
    core: &WeightedFit,
    p: &Params,
    opts: &FitOptions,
    noise_chi2: f64,
) -> Result<(M9, lm::V9), FitError> {
    let dir_now = direction_with(Some(p));
    let unscaled = covariance(&core.jtj, ALL_FREE).ok_or_else(|| FitError::Degenerate {
        detail: "the Jacobian is singular".into(),
        missing: missing_faces(ps, &dir_now),
    })?;
    let dof = (ps.len() - 9) as f64;
    let (cov, noise_var) = sigma::parameter_covariance(ps, g, core, &unscaled, dof, noise_chi2);
    let judged = unscaled * sigma::sigma_scale(core.chi2, dof);
    let sigma: [f64; 9] = std::array::from_fn(|k| judged[(k, k)].max(0.0).sqrt());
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
    if sigma.iter().any(|s| !s.is_finite()) || (0..9).any(|k| !cov[(k, k)].is_finite()) {
        loose.push("all parameters (σ not finite)".into());
    }
    if loose.is_empty() {
        return Ok((cov, noise_var));
    }
    let mut missing = missing_faces(ps, &dir_now);
    if missing.is_empty() {
        missing.push("a direction off the plane or cone the poses lie on".into());
    }
    Err(FitError::Degenerate {
        detail: format!("ill-conditioned: {} poorly constrained", loose.join(", ")),
        missing,
    })
}

#[cfg(test)]
mod misfit_tests;
#[cfg(test)]
mod sigma_candidates;
#[cfg(test)]
mod sigma_tests;
#[cfg(test)]
mod tests;

/// How a pose that is not part of a fit compares with what the fit predicts for it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Consistency {
    /// `|a| − g` of the pose under the fit's calibration (units of `g`).
    pub residual: f64,
    /// The standard deviation that residual has if the pose comes from the fitted sensor: the
    /// noise of the pose's mean, the fit's model error and the fit's own uncertainty at that
    /// direction (`jᵀ·C·j`), in quadrature.
    pub sigma: f64,
}

impl Consistency {
    /// The residual in units of its σ.
    pub fn z(&self) -> f64 {
        self.residual / self.sigma
    }
}

/// [`Consistency`] of `pose` with `fit`; `None` when the calibration gives the pose no finite
/// `|a|` (then nothing can be said).
pub fn consistency(fit: &FitResult, pose: &Pose) -> Option<Consistency> {
    let lin = Linearisation::new(&fit.params)?;
    let (n, grad) = lin.pose_magnitude_and_grad(pose);
    let noise = weighted::variance_from_grad(&grad, &pose.var_of_mean());
    let j = lm::V9::from(grad);
    let cov = M9::from_fn(|i, k| fit.covariance[i][k]);
    let pred = (j.transpose() * cov * j)[(0, 0)];
    let var = noise + fit.model_error * fit.model_error + pred.max(0.0);
    let c = Consistency {
        residual: n - fit.g,
        sigma: var.max(1e-300).sqrt(),
    };
    (c.residual.is_finite() && c.sigma.is_finite()).then_some(c)
}
