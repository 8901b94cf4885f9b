//! The accelerometer's white noise and bias random walk, estimated from the still holds: what
//! estimators such as Kalibr ask for as `accelerometer_noise_density` and
//! `accelerometer_random_walk` (continuous-time, Kalibr's convention: a per-sample σ at rate
//! `f` is `density · √f`).
//!
//! - **Sample rate**: the median over the poses of `(n − 1) / (t_end − t_start)`.
//! - **White-noise density**: per pose, the calibrated covariance `M·diag(var)·Mᵀ` of one
//!   sample; its largest axis σ; the median over the poses; divided by `√rate`. A hold that was
//!   not perfectly still (a hand) only raises it: it is an honest upper bound of the sensor's
//!   own noise, never below it.
//! - **Bias random walk** (intensity `q`, density `√q`): a random walk adds `q·T/6` of variance
//!   about the mean of a hold of length `T`, so no hold can show less variance than that —
//!   `√q ≤ √(6·var/T)`, tightest for the longest quiet hold. Across the session (span `S`),
//!   the bias wandering between poses shows up in the fit's residuals, which have at most
//!   `q·S/6` of that variance after the nine parameters absorbed their share — `√q ≤
//!   RMS·√(6·n/(n−9)/S)`. The smaller of the two bounds is reported: an upper bound, because
//!   white noise and model error count into both. Without timing, [`CONSERVATIVE_RANDOM_WALK`].

use crate::fit::FitResult;
use crate::pose::Pose;
use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

/// Bias random walk (m/s³/√Hz) reported when the poses carry no timing: deliberately large,
/// so that an estimator fed with it trusts the accelerometer bias less, never more, than the
/// data would allow.
pub const CONSERVATIVE_RANDOM_WALK: f64 = 1e-2;

/// What the random-walk figure rests on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "from", rename_all = "snake_case")]
pub enum RandomWalkBasis {
    /// The variance of the longest quiet hold.
    LongestHold {
        /// Its length (s).
        hold_s: f64,
    },
    /// The fit's residuals over the whole session.
    Session {
        /// First to last pose sample (s).
        span_s: f64,
    },
    /// No timing in the poses: [`CONSERVATIVE_RANDOM_WALK`].
    Conservative,
}

/// Noise figures of the calibrated accelerometer, in m/s².
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct NoiseEstimate {
    /// Sample rate (Hz), `None` when no pose spans any time.
    pub rate_hz: Option<f64>,
    /// Per-sample σ of the calibrated reading (m/s²), worst axis, median over the poses.
    pub sample_sigma_ms2: f64,
    /// White-noise density (m/s²/√Hz), `None` without a rate.
    pub noise_density: Option<f64>,
    /// Upper bound of the bias random walk (m/s³/√Hz).
    pub random_walk: f64,
    /// What the bound rests on.
    pub random_walk_basis: RandomWalkBasis,
    /// Poses it was estimated from.
    pub poses: usize,
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// The estimate from the poses the fit used (`poses` is the slice given to the fit) and the
/// fit's calibration. `None` when the calibration is not a valid geometry or no pose is usable.
pub fn estimate(fit: &FitResult, poses: &[Pose]) -> Option<NoiseEstimate> {
    let m = fit.params.matrix().ok()?;
    let used: Vec<&Pose> = fit.used.iter().filter_map(|&i| poses.get(i)).collect();
    let span = |p: &Pose| p.t_end_s - p.t_start_s;
    // Per-sample calibrated variance, per axis.
    let axis_var = |p: &Pose| -> Vector3<f64> {
        let c = m * Matrix3::from_diagonal(&Vector3::from(p.var)) * m.transpose();
        c.diagonal()
    };
    let sample_sigma_ms2 = median(used.iter().map(|p| axis_var(p).max().sqrt()).collect())?;
    let rate_hz = median(
        used.iter()
            .filter(|p| span(p) > 0.0 && p.n >= 2)
            .map(|p| (p.n - 1) as f64 / span(p))
            .collect(),
    );
    let noise_density = rate_hz.map(|r| sample_sigma_ms2 / r.sqrt());

    let hold_bound = used
        .iter()
        .filter(|p| span(p) > 0.0)
        .map(|p| ((6.0 * axis_var(p).max() / span(p)).sqrt(), span(p)))
        .filter(|(b, _)| b.is_finite() && *b > 0.0)
        .min_by(|a, b| a.0.total_cmp(&b.0));
    let t0 = used
        .iter()
        .map(|p| p.t_start_s)
        .fold(f64::INFINITY, f64::min);
    let t1 = used
        .iter()
        .map(|p| p.t_end_s)
        .fold(f64::NEG_INFINITY, f64::max);
    let n = used.len() as f64;
    let session_bound = (t1 > t0 && n > 9.0)
        .then(|| {
            (
                fit.rms_residual * (6.0 * n / (n - 9.0) / (t1 - t0)).sqrt(),
                t1 - t0,
            )
        })
        .filter(|(b, _)| b.is_finite() && *b > 0.0);
    let (random_walk, random_walk_basis) = match (hold_bound, session_bound) {
        (Some((h, hold_s)), Some((s, _))) if h <= s => (h, RandomWalkBasis::LongestHold { hold_s }),
        (_, Some((s, span_s))) => (s, RandomWalkBasis::Session { span_s }),
        (Some((h, hold_s)), None) => (h, RandomWalkBasis::LongestHold { hold_s }),
        (None, None) => (CONSERVATIVE_RANDOM_WALK, RandomWalkBasis::Conservative),
    };
    Some(NoiseEstimate {
        rate_hz,
        sample_sigma_ms2,
        noise_density,
        random_walk,
        random_walk_basis,
        poses: used.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::{fit, FitOptions};
    use crate::model::{Params, STANDARD_GRAVITY};

    /// 26 poses of 3 s at 200 Hz, per-sample σ 0.02 m/s² on every axis of an ideal sensor.
    fn poses(timed: bool) -> (Vec<Pose>, Params) {
        let p = Params::orthogonal([0.0; 3], [1.0; 3]);
        let sigma = 0.02;
        let v: Vec<Pose> = crate::poses::reference_directions()
            .iter()
            .enumerate()
            .map(|(k, u)| {
                let mut q =
                    Pose::from_mean(u.map(|c| c * STANDARD_GRAVITY), [sigma * sigma; 3], 600);
                if timed {
                    q.t_start_s = 10.0 * k as f64;
                    q.t_end_s = q.t_start_s + 599.0 / 200.0;
                }
                // A little misfit so the residuals are not exactly zero.
                q.mean[0] += 1e-4 * (k as f64 % 3.0 - 1.0);
                q
            })
            .collect();
        (v, p)
    }

    #[test]
    fn noise_density_from_hold_variance_and_rate() {
        let (ps, _) = poses(true);
        let f = fit(&ps, &FitOptions::default(), None).unwrap();
        let e = estimate(&f, &ps).unwrap();
        let rate = e.rate_hz.unwrap();
        assert!((rate - 200.0).abs() < 1e-6, "{rate}");
        assert!((e.sample_sigma_ms2 - 0.02).abs() < 1e-4, "{e:?}");
        let d = e.noise_density.unwrap();
        assert!((d - 0.02 / 200f64.sqrt()).abs() < 1e-5, "{d}");
        assert!(e.random_walk > 0.0 && e.random_walk.is_finite());
        assert!(!matches!(
            e.random_walk_basis,
            RandomWalkBasis::Conservative
        ));
        // Without timing: no rate, no density, the conservative random walk.
        let (ps, _) = poses(false);
        let f = fit(&ps, &FitOptions::default(), None).unwrap();
        let e = estimate(&f, &ps).unwrap();
        assert_eq!(e.rate_hz, None);
        assert_eq!(e.noise_density, None);
        assert_eq!(e.random_walk, CONSERVATIVE_RANDOM_WALK);
    }
}
