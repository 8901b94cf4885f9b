//! A still orientation: the mean of a quiet interval and what is needed to weight it.

use serde::{Deserialize, Serialize};

/// The mean reading of one still interval, in raw sensor units.
///
/// The fit weights a pose by the precision of its mean (`var / n`), so a long hold counts
/// for more than a short one, and a noisy one for less.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Mean reading per axis (sensor units).
    pub mean: [f64; 3],
    /// Per-axis sample variance of the readings in the interval (raw units²).
    pub var: [f64; 3],
    /// Samples in the interval.
    pub n: u64,
    /// Stream time (s) of the first sample.
    pub t_start_s: f64,
    /// Stream time (s) of the last sample.
    pub t_end_s: f64,
    /// Mean sensor temperature over the interval (°C), where the stream carries one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temp_c: Option<f64>,
    /// Covariance of the slow part of the readings, raw units², in the order xx, yy, zz, xy,
    /// xz, yz: the spread of a device that turned a little inside the hold (easing to rest,
    /// creeping), beyond its noise; zero for a hold that did not turn. Readings spread over an
    /// arc of the sensor's ellipsoid average to a point inside it, by exactly this much
    /// (`|M(x̄ − o)|² = g² − tr(M C Mᵀ)`), so the fit adds it back ([`Pose::tilt_matrix`]). It is
    /// not in [`Pose::var`], which holds the noise the pose's weight reflects.
    #[serde(default, skip_serializing_if = "is_zero6")]
    pub tilt_cov: [f64; 6],
    /// Mean angular rate over the interval (rad/s, per axis), where every one of its samples
    /// carried a gyro reading: over exactly the samples of [`Pose::mean`], so that `n` weighs
    /// it too. At rest this is the gyro's bias (plus Earth's rotation, ≤ 7.3e-5 rad/s, as
    /// projected on the axes in this orientation). See [`crate::gyro`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gyro_mean_rad_s: Option<[f64; 3]>,
    /// Per-axis sample variance of the angular rate over the same samples ((rad/s)²): the
    /// gyro's noise, which gives the precision of [`Pose::gyro_mean_rad_s`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gyro_var: Option<[f64; 3]>,
}

fn is_zero6(c: &[f64; 6]) -> bool {
    c.iter().all(|v| *v == 0.0)
}

impl Pose {
    /// [`Pose::tilt_cov`] as a symmetric 3×3 matrix.
    pub fn tilt_matrix(&self) -> [[f64; 3]; 3] {
        let c = &self.tilt_cov;
        [[c[0], c[3], c[4]], [c[3], c[1], c[5]], [c[4], c[5], c[2]]]
    }

    /// `tr(M C Mᵀ)` of the pose's turn `C` under the calibration matrix `m`: how far below
    /// `|a|²` the square of its mean's magnitude sits (0 for a pose that did not turn).
    pub fn turn_term(&self, m: &nalgebra::Matrix3<f64>) -> f64 {
        if !self.turned() {
            return 0.0;
        }
        let c = nalgebra::Matrix3::from(self.tilt_matrix());
        (m * c * m.transpose()).trace().max(0.0)
    }

    /// Whether the pose carries a turn (a non-zero [`Pose::tilt_cov`]).
    pub fn turned(&self) -> bool {
        !is_zero6(&self.tilt_cov)
    }

    /// Variance of the mean per axis. A floor keeps a perfectly quiet (quantised) axis from
    /// claiming infinite precision.
    pub fn var_of_mean(&self) -> [f64; 3] {
        let n = self.n.max(1) as f64;
        let v = |i: usize| self.var[i].max(1e-30) / n;
        [v(0), v(1), v(2)]
    }

    /// A pose built from a bare mean (tests, synthetic sets, external tools).
    pub fn from_mean(mean: [f64; 3], var: [f64; 3], n: u64) -> Self {
        Pose {
            mean,
            var,
            n,
            t_start_s: 0.0,
            t_end_s: 0.0,
            temp_c: None,
            tilt_cov: [0.0; 6],
            gyro_mean_rad_s: None,
            gyro_var: None,
        }
    }

    /// The gyro's mean and variance together, when the pose carries them (they always come
    /// as a pair from the detector; a hand-edited file with one alone counts as neither).
    pub fn gyro(&self) -> Option<([f64; 3], [f64; 3])> {
        self.gyro_mean_rad_s.zip(self.gyro_var)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pose that turned keeps its turn through the state file and the events (JSON); one
    /// written before poses carried a turn reads back as one that did not turn.
    #[test]
    fn pose_turn_round_trips_and_defaults_to_none() {
        let mut p = Pose::from_mean([1.0, 2.0, 9.8], [1e-4; 3], 300);
        assert!(!p.turned());
        let plain = serde_json::to_string(&p).unwrap();
        assert!(!plain.contains("tilt_cov"), "{plain}");
        p.tilt_cov = [4e-4, 0.0, 1e-4, 0.0, -2e-4, 0.0];
        let back: Pose = serde_json::from_str(&serde_json::to_string(&p).unwrap()).unwrap();
        assert_eq!(back, p);
        assert!(back.turned());
        assert_eq!(back.tilt_matrix()[0][2], -2e-4);
        assert_eq!(back.tilt_matrix()[2][0], -2e-4);
        let old: Pose = serde_json::from_str(&plain).unwrap();
        assert_eq!(old.tilt_cov, [0.0; 6]);
    }

    /// A pose with a gyro keeps it through JSON; one written before poses carried a gyro (a
    /// state file, an event log) reads back without one, and one without writes no gyro keys.
    #[test]
    fn pose_gyro_round_trips_and_old_json_has_none() {
        let old = r#"{"mean":[1.0,2.0,9.8],"var":[1e-4,1e-4,1e-4],"n":300,"t_start_s":1.5,"t_end_s":4.5,"temp_c":21.5}"#;
        let p: Pose = serde_json::from_str(old).unwrap();
        assert_eq!(
            (p.gyro_mean_rad_s, p.gyro_var, p.gyro()),
            (None, None, None)
        );
        assert_eq!(p.temp_c, Some(21.5));
        let plain = serde_json::to_string(&p).unwrap();
        assert!(!plain.contains("gyro"), "{plain}");
        let mut g = p;
        g.gyro_mean_rad_s = Some([0.01, -0.02, 3e-3]);
        g.gyro_var = Some([1e-6, 2e-6, 3e-6]);
        let j = serde_json::to_string(&g).unwrap();
        assert!(j.contains("\"gyro_mean_rad_s\":[0.01,-0.02,0.003]"), "{j}");
        let back: Pose = serde_json::from_str(&j).unwrap();
        assert_eq!(back, g);
        assert_eq!(back.gyro(), Some(([0.01, -0.02, 3e-3], [1e-6, 2e-6, 3e-6])));
    }
}
