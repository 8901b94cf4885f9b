//! The detector's settings: [`StillConfig`], with its check and its defaults.

use serde::{Deserialize, Serialize};

/// Settings of the stillness detector. All durations in seconds of stream time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StillConfig {
    /// Length of the sliding variance window. Long enough to average the noise (25 samples at
    /// 50 Hz), short enough that motion is seen within a fraction of a second. A window with
    /// fewer than 4 samples is never called quiet, so the default needs ≥ 8 Hz.
    pub window_s: f64,
    /// A still interval becomes a pose once it holds this many seconds of samples.
    pub min_hold_s: f64,
    /// The window is quiet while each axis' variance is at most `k ×` the local noise level.
    /// 9 (three times the noise standard deviation): the sample variance of a 25-sample window
    /// of pure noise exceeds 4× its expectation with probability ~1e-10, and a rotation as
    /// slow as ~1–2 °/s on a typical MEMS part (σ ≈ 1 mg) is still seen as motion.
    pub k: f64,
    /// Absolute variance threshold (raw units²) used instead of `k ×` the local level: for
    /// sensors whose noise is known, or environments with steady vibration that the learner
    /// would take for noise.
    pub abs_threshold: Option<f64>,
    /// Extra margin trimmed at both ends of a still interval beyond the located edges, for a
    /// support known to ring below the noise. The edges themselves are located in the data.
    pub trim_s: f64,
}

impl Default for StillConfig {
    fn default() -> Self {
        StillConfig {
            window_s: 0.5,
            min_hold_s: 1.0,
            k: 9.0,
            abs_threshold: None,
            trim_s: 0.0,
        }
    }
}

impl StillConfig {
    /// Why the settings cannot work, if they cannot.
    /// [`StillDetector::new`](super::StillDetector::new) replaces invalid fields by their
    /// defaults instead of failing, so a daemon never stops on this; call it when loading a
    /// user's configuration to tell them.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        if !pos(self.window_s) {
            return Err(format!("window_s must be > 0 (got {})", self.window_s));
        }
        if !nonneg(self.min_hold_s) {
            return Err(format!("min_hold_s must be ≥ 0 (got {})", self.min_hold_s));
        }
        if !pos(self.k) {
            return Err(format!("k must be > 0 (got {})", self.k));
        }
        if let Some(a) = self.abs_threshold {
            if !pos(a) {
                return Err(format!("abs_threshold must be > 0 (got {a})"));
            }
        }
        if !nonneg(self.trim_s) {
            return Err(format!("trim_s must be ≥ 0 (got {})", self.trim_s));
        }
        Ok(())
    }

    pub(super) fn sanitised(mut self) -> Self {
        let d = StillConfig::default();
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        if !pos(self.window_s) {
            self.window_s = d.window_s;
        }
        if !nonneg(self.min_hold_s) {
            self.min_hold_s = d.min_hold_s;
        }
        if !pos(self.k) {
            self.k = d.k;
        }
        if self.abs_threshold.is_some_and(|a| !pos(a)) {
            self.abs_threshold = None;
        }
        if !nonneg(self.trim_s) {
            self.trim_s = d.trim_s;
        }
        self
    }
}
