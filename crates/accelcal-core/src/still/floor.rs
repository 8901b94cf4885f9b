//! The noise floor: what the detector learns of the sensor's noise from stationary runs of
//! windows, and the quantisation step it is raised to.

use super::detector::StillDetector;

/// Consecutive non-overlapping windows pooled into one noise-floor candidate.
pub(super) const FLOOR_BLOCK_WINDOWS: usize = 4;
/// How far above the learned floor the local noise level may be taken (variance ratio; 4× in
/// noise σ). Real parts differ by up to ~3× in σ between orientations (cross-axis coupling,
/// the ADC range an axis sits in); beyond this a raised difference variance is vibration or a
/// knock, not noise.
pub const LEVEL_SPAN: f64 = 16.0;

impl StillDetector {
    /// The learned per-axis noise variance (raw units²), `None` until learned.
    ///
    /// Every `window_s` the current window's variance and mean are recorded; each run of
    /// four consecutive such (non-overlapping) windows forms a block. A block is a floor
    /// candidate only if it is *stationary*: the variance of its four window means is at most
    /// their pooled within-window variance. White noise passes easily (the means scatter by
    /// σ²/n), while motion — even a rotation too slow for the window to flag — moves the mean
    /// between windows and fails. The floor is the per-axis minimum of the candidates'
    /// pooled variances, raised to at least `lsb²/12` (the quantisation noise of the smallest
    /// step seen) so that an axis that reads a constant count does not make every one-count
    /// flicker look like motion. A candidate with an axis of exactly zero variance before any
    /// step was seen on it says nothing about the noise and is ignored.
    ///
    /// The floor is the *lower clamp* of the local level the windows are judged against (see
    /// the module documentation), so orientations noisier than the quietest one are judged
    /// against their own noise.
    ///
    /// Consequences, by design: there is no mandatory initial rest, but the first hold of a
    /// stream needs about four windows (2 s by default) of stillness before it starts, and
    /// motion at the start of a stream never makes a pose, because until a stationary block
    /// has been seen there is no threshold and nothing is quiet. Steady vibration (stationary
    /// at the 2 s scale) is indistinguishable from noise without a reference; a later, truly
    /// still block lowers the floor. Use `abs_threshold` where this matters.
    pub fn noise_floor(&self) -> Option<[f64; 3]> {
        self.eff_floor
    }

    pub(super) fn effective_floor(&self, f: [f64; 3]) -> [f64; 3] {
        let mut e = f;
        for i in 0..3 {
            if self.lsb[i].is_finite() {
                e[i] = e[i].max(self.lsb[i] * self.lsb[i] / 12.0);
            }
        }
        e
    }

    /// Record the current window for the noise-floor learner (every `window_s`).
    #[cold]
    pub(super) fn epoch(&mut self, nf: f64) {
        // The quantum is found in the first windows; later, a sparse check is plenty.
        self.lsb_scans += 1;
        if self.lsb_scans <= 4 || self.lsb_scans.is_multiple_of(16) {
            self.scan_lsb();
        }
        self.epoch_floor(nf);
    }

    pub(super) fn scan_lsb(&mut self) {
        if self.head == self.win {
            return;
        }
        let mut prev = self.ring[(self.win & self.mask) as usize].raw;
        for j in self.win + 1..self.head {
            let x = self.ring[(j & self.mask) as usize].raw;
            for i in 0..3 {
                let d = (x[i] - prev[i]).abs();
                if d > 0.0 && d < self.lsb[i] {
                    self.lsb[i] = d;
                }
            }
            prev = x;
        }
    }

    pub(super) fn epoch_floor(&mut self, nf: f64) {
        let slot = self.epochs % FLOOR_BLOCK_WINDOWS;
        for i in 0..3 {
            self.epoch_var[slot][i] =
                ((nf * self.s2[i] - self.s1[i] * self.s1[i]) / (nf * (nf - 1.0))).max(0.0);
            self.epoch_mean[slot][i] = self.centre[i] + self.s1[i] / nf;
        }
        self.epochs += 1;
        if self.epochs < FLOOR_BLOCK_WINDOWS {
            return;
        }
        let m = FLOOR_BLOCK_WINDOWS as f64;
        let mut pooled = [0.0; 3];
        for i in 0..3 {
            let mean_of_means = self.epoch_mean.iter().map(|e| e[i]).sum::<f64>() / m;
            let var_of_means = self
                .epoch_mean
                .iter()
                .map(|e| (e[i] - mean_of_means).powi(2))
                .sum::<f64>()
                / (m - 1.0);
            pooled[i] = self.epoch_var.iter().map(|e| e[i]).sum::<f64>() / m;
            if !(var_of_means <= pooled[i] && pooled[i].is_finite()) {
                return;
            }
            if pooled[i] == 0.0 && !self.lsb[i].is_finite() {
                return;
            }
        }
        let floor = match self.floor {
            None => pooled,
            Some(f) => std::array::from_fn(|i| f[i].min(pooled[i])),
        };
        self.floor = Some(floor);
        self.eff_floor = Some(self.effective_floor(floor));
    }
}
