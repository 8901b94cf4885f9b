//! The quiet test: is the window busy, judged against its local noise level (clamped to the
//! learned floor) or the absolute threshold?

use super::detector::StillDetector;
use super::floor::LEVEL_SPAN;
use super::window::WindowSums;

impl StillDetector {
    /// Whether the window of `nf` samples with `sums` is busy, and its local noise level per
    /// axis (what the edges of a hold starting now are judged against). Nothing is quiet
    /// before the floor is known, unless `abs_threshold` is given.
    #[inline(always)]
    pub(super) fn window_busy(&self, nf: f64, sums: &WindowSums) -> (bool, [f64; 3]) {
        let (s1, s2, q) = (&sums.s1, &sums.s2, &sums.q);
        // Quiet iff n·S2 − S1² ≤ k·n(n−1)·level on every axis, level = clamp(Q/2(n−1), floor,
        // LEVEL_SPAN·floor): the variance test without a division. NaN counts as busy.
        let mut level = [0.0; 3];
        let busy = match (&self.cfg.abs_threshold, &self.eff_floor) {
            (Some(a), _) => {
                let nn = nf * (nf - 1.0);
                let mut busy = false;
                for i in 0..3 {
                    busy |= !(nf * s2[i] - s1[i] * s1[i] <= a * nn);
                    level[i] = a / self.cfg.k;
                }
                busy
            }
            (None, None) => true,
            (None, Some(fl)) => {
                let mut busy = false;
                let m1 = nf - 1.0;
                for i in 0..3 {
                    let lv = (0.5 * q[i] / m1).clamp(fl[i], LEVEL_SPAN * fl[i]);
                    level[i] = lv;
                    busy |= !(nf * s2[i] - s1[i] * s1[i] <= self.cfg.k * nf * m1 * lv);
                }
                busy
            }
        };
        (busy, level)
    }
}
