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
}

impl Pose {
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
        }
    }
}
