//! Hold edges: where, among the buffered samples, a motion ended (the window turned quiet)
//! or began (the hold ends).

use super::detector::StillDetector;
use super::events::StillEvent;
use super::floor::LEVEL_SPAN;

/// Standard errors by which a block must differ from the rest of the hold to be motion. 4σ: a
/// scan over a few dozen blocks and three axes of pure noise cuts a hold early with
/// probability below 1 %, while a linear acceleration of a few noise σ shows within a block.
pub const EDGE_Z: f64 = 4.0;

impl StillDetector {
    /// Samples per edge-location block: a tenth of the window, at least 3.
    pub(super) fn edge_block(&self) -> u64 {
        ((self.head - self.win) / 10).max(3)
    }

    /// The window just turned quiet: where, among the buffered samples, the motion ended.
    /// Walks back from the newest samples comparing each block with the mean of everything
    /// after it; returns the time of the first sample after the last block that differs.
    #[cold]
    pub(super) fn locate_motion_end(&self) -> f64 {
        let h = self.edge_block();
        if self.head < self.tail + 2 * h {
            return self.ring[(self.tail & self.mask) as usize].t_s;
        }
        let c = *self.at(self.head - 1);
        let dev = |j: u64, i: usize| self.at(j)[i] - c[i];
        let hf = h as f64;
        let (mut suf, mut blk, mut qs) = ([0.0; 3], [0.0; 3], [0.0; 3]);
        for i in 0..3 {
            for j in self.head - h..self.head {
                suf[i] += dev(j, i);
                if j + 1 < self.head {
                    qs[i] += (dev(j + 1, i) - dev(j, i)).powi(2);
                }
            }
            for j in self.head - 2 * h..self.head - h {
                blk[i] += dev(j, i);
            }
        }
        // Suffix [j, head), block [j − h, j).
        let mut j = self.head - h;
        loop {
            let m = (self.head - j) as f64;
            let lv = self.edge_level(&qs, m - 1.0);
            for i in 0..3 {
                let diff = blk[i] / hf - suf[i] / m;
                let se2 = lv[i] * (1.0 / hf + 1.0 / m);
                if !(diff * diff <= EDGE_Z * EDGE_Z * se2) {
                    // One block more: the tail of a motion (the ringing of a hand or a
                    // support) decays into the hold below what one block can show.
                    let first = (j + 2 * h).min(self.head - 1);
                    return self.ring[(first & self.mask) as usize].t_s;
                }
            }
            if j - h <= self.tail {
                return self.ring[(self.tail & self.mask) as usize].t_s;
            }
            for i in 0..3 {
                let moved = dev(j - 1, i);
                suf[i] += moved;
                blk[i] += dev(j - h - 1, i) - moved;
                qs[i] += (dev(j, i) - moved).powi(2);
            }
            j -= 1;
        }
    }

    /// The hold ends (the window turned busy if `busy`; else a break or the end of the
    /// stream): where, among the buffered samples, the motion began. The buffered samples of
    /// the pose before that go into it; the rest are dropped.
    #[cold]
    pub(super) fn flush_until_motion(&mut self, busy: bool, out: &mut Vec<StillEvent>) {
        let h = self.edge_block();
        let mut p0 = self.tail;
        while p0 < self.head && self.ring[(p0 & self.mask) as usize].t_s < self.pose_from_s {
            p0 += 1;
        }
        if p0 >= self.head {
            return;
        }
        // Prefix: the pose so far plus buffered samples [p0, j); block [j, j + h).
        let c = *self.at(p0);
        let n0 = self.acc.n();
        let mut pre = [0.0; 3];
        if n0 > 0 {
            let m0 = self.acc.pose().mean;
            for i in 0..3 {
                pre[i] = (m0[i] - c[i]) * n0 as f64;
            }
        }
        let mut npre = n0;
        let (mut qs, mut nq) = (self.acc.total.q, self.acc.total.nq as f64);
        let hf = h as f64;
        let mut blk = [0.0; 3];
        let end_block = (p0 + h).min(self.head);
        for j in p0..end_block {
            for i in 0..3 {
                blk[i] += self.at(j)[i] - c[i];
            }
        }
        // Without a located onset: a busy window's motion is somewhere in it, so the window
        // goes; at a break or the end of a stream only the last block (the device may have
        // been picked up before the window could tell).
        let mut onset = if busy {
            self.win.max(p0)
        } else {
            self.head.saturating_sub(h).max(p0)
        };
        let mut j = p0;
        while j + h <= self.head {
            if npre >= 2 * h {
                let np = npre as f64;
                let lv = self.edge_level(&qs, nq);
                let mut moved = false;
                for i in 0..3 {
                    let diff = blk[i] / hf - pre[i] / np;
                    let se2 = lv[i] * (1.0 / hf + 1.0 / np);
                    moved |= !(diff * diff <= EDGE_Z * EDGE_Z * se2);
                }
                if moved {
                    onset = j;
                    break;
                }
            }
            if j > p0 {
                for i in 0..3 {
                    qs[i] += (self.at(j)[i] - self.at(j - 1)[i]).powi(2);
                }
                nq += 1.0;
            }
            for i in 0..3 {
                let d = self.at(j)[i] - c[i];
                pre[i] += d;
                blk[i] -= d;
                if j + h < self.head {
                    blk[i] += self.at(j + h)[i] - c[i];
                }
            }
            npre += 1;
            j += 1;
        }
        let cut_s =
            self.ring[(onset.min(self.head - 1) & self.mask) as usize].t_s - self.cfg.trim_s;
        for j in p0..onset {
            if self.cfg.trim_s > 0.0 && self.ring[(j & self.mask) as usize].t_s >= cut_s {
                break;
            }
            self.feed_pose(j, out);
        }
        // Those samples are in the pose now (or dropped): nothing more joins it.
        self.pose_from_s = f64::INFINITY;
    }

    /// The noise level (variance per axis) the edges are judged against: the
    /// successive-difference variance of the still samples on the hold's side of the edge,
    /// clamped like a window's level. Motion on the other side cannot inflate it.
    pub(super) fn edge_level(&self, q: &[f64; 3], pairs: f64) -> [f64; 3] {
        match (self.cfg.abs_threshold, self.eff_floor) {
            (Some(a), _) => [a / self.cfg.k; 3],
            (None, Some(fl)) => std::array::from_fn(|i| {
                let lv = if pairs > 0.0 { 0.5 * q[i] / pairs } else { 0.0 };
                lv.clamp(fl[i], LEVEL_SPAN * fl[i])
            }),
            (None, None) => self.quiet_level,
        }
    }
}
