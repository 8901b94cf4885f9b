//! The gyroscope's bias, measured for free by the still holds of an accelerometer calibration.
//!
//! A device at rest turns only with the Earth, so over a hold a gyro reads its bias plus
//! Earth's rotation as projected on its axes, plus noise. Every pose of a stream that carries
//! a gyro holds that reading's mean ([`Pose::gyro_mean_rad_s`]) over exactly the samples of its
//! accelerometer mean, and its variance. [`GyroBias::from_poses`] combines them.
//!
//! # Why the holds disagree, and what σ says
//! Earth's rotation, Ω = 7.292e-5 rad/s, is a fixed vector in the room; in each orientation it
//! projects differently on the sensor's axes, anywhere between −Ω and +Ω per axis. The holds'
//! means therefore differ by up to ~1.5e-4 rad/s *whatever the noise*, and a consumer MEMS
//! gyro's hold mean is known far better than that (noise ~1e-3 rad/s per sample, 300 samples:
//! ~6e-5). Slow bias drift (flicker, temperature) adds to the scatter the same way. A σ from
//! the within-hold noise alone would then be several times too small; one from the scatter of
//! the hold means alone ignores how long each hold was and, with few holds, can come out near
//! zero by chance. So each hold mean is modelled as `bias + u_k + e_k`: `e_k` the hold's own
//! noise (variance `var / n`), `u_k` an orientation- and time-dependent part with a variance τ²
//! common to all holds. τ² is estimated by the method of moments from the scatter in excess of
//! what the noise explains (truncated at 0), and σ of the weighted mean includes both
//! (a random-effects combination). With Earth's rate negligible (a simulator, a tactical-grade
//! part read over short holds) τ² comes out ≈ 0 and σ is the noise's; the truncation makes it
//! a few % conservative on average at two dozen holds.
//!
//! What the estimate *is*: the bias plus the n-weighted mean of Earth's rate over the
//! orientations held (a fraction of Ω for a well-spread set, at most Ω). Removing it would
//! need the heading and the latitude of every hold, which an accelerometer calibration does
//! not know. The gyro's scale is not measured at all (still holds see no rate).
//!
//! The holds are weighted by their sample count `n`, as the accelerometer poses are merged:
//! simple, and equal to the inverse-variance weighting when the holds' noise is alike and τ²
//! is small. When τ² dominates, equal weights would be a little more efficient; the σ is
//! right for the weights used either way.

use crate::params_doc::GyroBiasRadS;
use crate::pose::Pose;

/// Holds with a gyro a bias estimate needs: one hold gives no scatter, so nothing would tell
/// Earth's rate and drift apart from the bias's uncertainty.
pub const MIN_GYRO_HOLDS: usize = 2;

/// Why there is no bias estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum GyroRefusal {
    /// No pose carries a gyro (the stream has none).
    #[error("no pose carries a gyro reading")]
    NoGyro,
    /// Too few poses carry one.
    #[error("only {have} hold carries a gyro reading; the bias and its σ need {MIN_GYRO_HOLDS}")]
    TooFewHolds {
        /// Poses with a usable gyro mean and variance.
        have: usize,
    },
}

/// A pose's gyro, if it is usable: finite, with a non-negative variance and some samples.
fn usable(p: &Pose) -> Option<(f64, [f64; 3], [f64; 3])> {
    let (m, v) = p.gyro()?;
    let ok =
        p.n > 0 && m.iter().all(|x| x.is_finite()) && v.iter().all(|x| x.is_finite() && *x >= 0.0);
    ok.then_some((p.n as f64, m, v))
}

impl GyroBiasRadS {
    /// The gyro bias per axis from the poses that carry a gyro (see the module documentation
    /// for the method and what σ includes). Poses without one are ignored, so a set that mixes
    /// them (a state file from before the gyro was read) still gives an estimate from the rest.
    pub fn from_poses(poses: &[Pose]) -> Result<GyroBiasRadS, GyroRefusal> {
        let holds: Vec<(f64, [f64; 3], [f64; 3])> = poses.iter().filter_map(usable).collect();
        match holds.len() {
            0 => return Err(GyroRefusal::NoGyro),
            h if h < MIN_GYRO_HOLDS => return Err(GyroRefusal::TooFewHolds { have: h }),
            _ => {}
        }
        let n_total: f64 = holds.iter().map(|h| h.0).sum();
        let w: Vec<f64> = holds.iter().map(|h| h.0 / n_total).collect();
        let sum_w2: f64 = w.iter().map(|x| x * x).sum();
        let mut value = [0.0; 3];
        let mut sigma = [0.0; 3];
        let mut between = [0.0; 3];
        for i in 0..3 {
            let b: f64 = holds.iter().zip(&w).map(|(h, wk)| wk * h.1[i]).sum();
            // Variance of each hold's mean from its own noise.
            let s2: Vec<f64> = holds.iter().map(|h| h.2[i] / h.0).collect();
            // E[Σ w_k (m_k − b)²] = Σ w_k (1 − w_k) s_k² + τ² (1 − Σ w_k²).
            let scatter: f64 = holds
                .iter()
                .zip(&w)
                .map(|(h, wk)| wk * (h.1[i] - b).powi(2))
                .sum();
            let noise_part: f64 = w.iter().zip(&s2).map(|(wk, s)| wk * (1.0 - wk) * s).sum();
            let tau2 = ((scatter - noise_part) / (1.0 - sum_w2)).max(0.0);
            let var_b: f64 = w.iter().zip(&s2).map(|(wk, s)| wk * wk * (s + tau2)).sum();
            value[i] = b;
            sigma[i] = var_b.sqrt();
            between[i] = tau2.sqrt();
        }
        let all = value.iter().chain(&sigma).chain(&between);
        if !all.clone().all(|v| v.is_finite()) {
            // Unreachable with finite inputs short of overflow; no NaN may reach the document.
            return Err(GyroRefusal::NoGyro);
        }
        Ok(GyroBiasRadS {
            value,
            sigma,
            between_holds: between,
            holds: holds.len(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// A hold of `n` samples of `bias + extra + N(0, sd²)`, summarised as the detector does.
    fn hold(rng: &mut ChaCha8Rng, n: u64, bias: [f64; 3], extra: [f64; 3], sd: f64) -> Pose {
        let noise = Normal::new(0.0, sd).unwrap();
        let xs: Vec<[f64; 3]> = (0..n)
            .map(|_| std::array::from_fn(|i| bias[i] + extra[i] + noise.sample(rng)))
            .collect();
        let nf = n as f64;
        let m: [f64; 3] = std::array::from_fn(|i| xs.iter().map(|x| x[i]).sum::<f64>() / nf);
        let v: [f64; 3] = std::array::from_fn(|i| {
            xs.iter().map(|x| (x[i] - m[i]).powi(2)).sum::<f64>() / (nf - 1.0)
        });
        let mut p = Pose::from_mean([0.0, 0.0, 9.8], [1e-4; 3], n);
        p.gyro_mean_rad_s = Some(m);
        p.gyro_var = Some(v);
        p
    }

    #[test]
    fn gyro_refuses_without_two_holds() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let plain = Pose::from_mean([0.0, 0.0, 9.8], [1e-4; 3], 100);
        assert_eq!(
            GyroBiasRadS::from_poses(&[plain, plain]),
            Err(GyroRefusal::NoGyro)
        );
        let one = hold(&mut rng, 100, [0.01; 3], [0.0; 3], 1e-3);
        let e = GyroBiasRadS::from_poses(&[plain, one, plain]).expect_err("one hold");
        assert_eq!(e, GyroRefusal::TooFewHolds { have: 1 });
        assert_eq!(
            e.to_string(),
            "only 1 hold carries a gyro reading; the bias and its σ need 2"
        );
        let two = hold(&mut rng, 100, [0.01; 3], [0.0; 3], 1e-3);
        let b = GyroBiasRadS::from_poses(&[plain, one, two]).expect("two holds");
        assert_eq!(b.holds, 2);
        // A NaN (a hand-edited state) or a negative variance is no gyro.
        let mut bad = two;
        bad.gyro_var = Some([-1.0, 0.0, 0.0]);
        assert!(GyroBiasRadS::from_poses(&[one, bad]).is_err());
    }

    /// White noise only: the n-weighted mean, σ from the noise (τ ≈ 0), and error/σ of unit
    /// size over many trials. Unequal hold lengths check that the weights are `n`.
    #[test]
    fn gyro_noise_only_sigma_is_right() {
        let bias = [0.012, -0.034, 0.0051];
        let sd = 2e-3;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut z2 = [0.0; 3];
        let trials = 400;
        for _ in 0..trials {
            let poses: Vec<Pose> = (0..24)
                .map(|k| hold(&mut rng, 150 + 40 * (k % 5), bias, [0.0; 3], sd))
                .collect();
            let b = GyroBiasRadS::from_poses(&poses).expect("estimate");
            for i in 0..3 {
                z2[i] += ((b.value[i] - bias[i]) / b.sigma[i]).powi(2);
            }
            // The noise-only σ: sd / √N.
            let n: f64 = poses.iter().map(|p| p.n as f64).sum();
            for i in 0..3 {
                let r = b.sigma[i] / (sd / n.sqrt());
                assert!((0.95..1.6).contains(&r), "{r}");
            }
        }
        for z in z2 {
            let rms = (z / trials as f64).sqrt();
            assert!((0.85..1.1).contains(&rms), "{rms}");
        }
    }

    /// Holds that disagree beyond their noise (Earth's rate projected per orientation, drift):
    /// σ follows the scatter, and stays honest; a noise-only σ would be far too small.
    #[test]
    fn gyro_between_hold_scatter_widens_sigma() {
        let bias = [0.003, 0.002, -0.001];
        let (sd, tau) = (1e-3, 2e-4);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let spread = Normal::new(0.0, tau).unwrap();
        let mut z2 = [0.0; 3];
        let trials = 400;
        for _ in 0..trials {
            let poses: Vec<Pose> = (0..24)
                .map(|_| {
                    let extra = std::array::from_fn(|_| spread.sample(&mut rng));
                    hold(&mut rng, 300, bias, extra, sd)
                })
                .collect();
            let b = GyroBiasRadS::from_poses(&poses).expect("estimate");
            for i in 0..3 {
                z2[i] += ((b.value[i] - bias[i]) / b.sigma[i]).powi(2);
                // τ̂ near the true 2e-4 (it is measured from 24 holds).
                assert!((0.3e-4..4e-4).contains(&b.between_holds[i]), "{b:?}");
                // Far above the noise-only σ = 1e-3/√7200 = 1.2e-5.
                assert!(b.sigma[i] > 2.0 * sd / (7200f64).sqrt(), "{b:?}");
            }
        }
        for z in z2 {
            let rms = (z / trials as f64).sqrt();
            assert!((0.85..1.2).contains(&rms), "{rms}");
        }
    }
}
