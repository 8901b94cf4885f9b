//! A hold and the pose it becomes: the running sums of its samples (with the block
//! summaries the turn inside it is measured from), its end and its validation.

use super::detector::{Phase, StillDetector};
use super::events::{DiscardKind, StillEvent};
use super::floor::LEVEL_SPAN;
use super::rejects::all_finite;
use super::turn::Tilt;
use super::window::{Extra, Sample};
use crate::pose::Pose;

/// A pose needs enough samples that its variance is a usable weight.
pub(super) const MIN_POSE_SAMPLES: u64 = 8;
/// Block summaries kept per pose for the tilt measurement (pairs are merged beyond this).
pub(super) const TILT_BLOCKS: usize = 64;

/// The sums of a whole hold: its readings (centred on its first), their successive
/// differences, its time span; and the temperature and angular rate, which only a stream that
/// carries them ever adds to (see [`Extra`]).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct HoldSums {
    pub(super) t_first_s: f64,
    pub(super) t_last_s: f64,
    pub(super) n: u64,
    /// Sums of `x − centre` and `(x − centre)²` (centre of the pose).
    pub(super) s1: [f64; 3],
    pub(super) s2: [f64; 3],
    /// Sum of squared successive differences, and their count.
    pub(super) q: [f64; 3],
    pub(super) nq: u64,
    pub(super) last: [f64; 3],
    /// Sum and count of the finite temperatures.
    pub(super) st: f64,
    pub(super) nt: u64,
    /// Sums of `ω − gyro centre` and its square over the samples with a finite angular rate,
    /// and their count (centred like the readings, so a large bias loses nothing to
    /// cancellation in the variance).
    pub(super) gs1: [f64; 3],
    pub(super) gs2: [f64; 3],
    pub(super) ng: u64,
}

impl HoldSums {
    /// One more sample's reading.
    #[inline(always)]
    pub(super) fn add(&mut self, smp: &Sample, centre: &[f64; 3]) {
        let (t, raw) = (smp.t_s, &smp.raw);
        if self.n == 0 {
            self.t_first_s = t;
        } else {
            for i in 0..3 {
                let d = raw[i] - self.last[i];
                self.q[i] += d * d;
            }
            self.nq += 1;
        }
        for i in 0..3 {
            let d = raw[i] - centre[i];
            self.s1[i] += d;
            self.s2[i] += d * d;
        }
        self.n += 1;
        self.t_last_s = t;
        self.last = *raw;
    }

    /// The same sample's temperature and angular rate, those that are finite.
    #[inline]
    pub(super) fn add_extra(&mut self, e: &Extra, gyro_centre: &[f64; 3]) {
        if e.temp_c.is_finite() {
            self.st += e.temp_c;
            self.nt += 1;
        }
        let w = &e.gyro_rad_s;
        if all_finite(0.0, w) {
            for i in 0..3 {
                let d = w[i] - gyro_centre[i];
                self.gs1[i] += d;
                self.gs2[i] += d * d;
            }
            self.ng += 1;
        }
    }
}

/// A run of consecutive pose samples, for measuring the turn inside a hold: what [`Tilt`]
/// reads of it (its count and the sums of its readings), and when it began.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Block {
    pub(super) t_first_s: f64,
    pub(super) n: u64,
    /// Sums of `x − centre` and `(x − centre)²` (centre of the pose).
    pub(super) s1: [f64; 3],
    pub(super) s2: [f64; 3],
}

impl Block {
    #[inline(always)]
    fn add(&mut self, smp: &Sample, centre: &[f64; 3]) {
        if self.n == 0 {
            self.t_first_s = smp.t_s;
        }
        for i in 0..3 {
            let d = smp.raw[i] - centre[i];
            self.s1[i] += d;
            self.s2[i] += d * d;
        }
        self.n += 1;
    }

    /// `self` followed by `b`.
    pub(super) fn merged(&self, b: &Block) -> Block {
        let mut m = *self;
        if m.n == 0 {
            return *b;
        }
        if b.n == 0 {
            return m;
        }
        for i in 0..3 {
            m.s1[i] += b.s1[i];
            m.s2[i] += b.s2[i];
        }
        m.n += b.n;
        m
    }
}

/// Running sums of one pose, centred on its first sample, with block summaries for the tilt
/// measurement (bounded: adjacent blocks merge pairwise when there are too many).
#[derive(Debug, Clone, Default)]
pub(super) struct PoseAcc {
    pub(super) centre: [f64; 3],
    /// The first finite angular rate of the pose (the gyro sums' centre).
    pub(super) gyro_centre: [f64; 3],
    pub(super) total: HoldSums,
    pub(super) blocks: Vec<Block>,
    pub(super) block_s: f64,
}

impl PoseAcc {
    pub(super) fn new(block_s: f64) -> Self {
        PoseAcc {
            block_s,
            blocks: Vec::with_capacity(TILT_BLOCKS + 1),
            ..PoseAcc::default()
        }
    }

    pub(super) fn n(&self) -> u64 {
        self.total.n
    }

    /// One more sample of the hold, with what else it carries when the stream carries
    /// anything else (`None`: nothing, as if every such field were NaN).
    #[inline(always)]
    pub(super) fn add(&mut self, s: &Sample, extra: Option<&Extra>) {
        if self.total.n == 0 {
            self.centre = s.raw;
        }
        if let Some(e) = extra {
            if self.total.ng == 0 && all_finite(0.0, &e.gyro_rad_s) {
                self.gyro_centre = e.gyro_rad_s;
            }
            let gc = self.gyro_centre;
            self.total.add_extra(e, &gc);
        }
        let c = self.centre;
        self.total.add(s, &c);
        let new_block = match self.blocks.last() {
            None => true,
            Some(b) => s.t_s - b.t_first_s >= self.block_s,
        };
        if new_block {
            if self.blocks.len() >= TILT_BLOCKS {
                self.merge_blocks();
            }
            self.blocks.push(Block::default());
        }
        if let Some(b) = self.blocks.last_mut() {
            b.add(s, &c);
        }
    }

    /// Merge pairs and double the block length: the memory stays bounded.
    #[cold]
    fn merge_blocks(&mut self) {
        let merged: Vec<Block> = self
            .blocks
            .chunks(2)
            .map(|p| {
                if p.len() == 2 {
                    p[0].merged(&p[1])
                } else {
                    p[0]
                }
            })
            .collect();
        self.blocks = merged;
        self.block_s *= 2.0;
    }

    pub(super) fn held_s(&self) -> f64 {
        if self.total.n == 0 {
            0.0
        } else {
            self.total.t_last_s - self.total.t_first_s
        }
    }

    pub(super) fn pose_of(&self, b: &HoldSums) -> Pose {
        let n = b.n.max(1) as f64;
        let mut mean = [0.0; 3];
        let mut var = [0.0; 3];
        for i in 0..3 {
            mean[i] = self.centre[i] + b.s1[i] / n;
            var[i] = if b.n > 1 {
                ((b.s2[i] - b.s1[i] * b.s1[i] / n) / (n - 1.0)).max(0.0)
            } else {
                0.0
            };
        }
        // The gyro only when every sample carried one: its mean is then over exactly the
        // samples of the accelerometer mean, and `n` is its sample count too (the pose set's
        // merge and the bias estimate weigh by `n`). A hold where the rate dropped out now and
        // then has no gyro rather than one over an unstated subset.
        let gyro = (b.n > 0 && b.ng == b.n).then(|| {
            let mut gm = [0.0; 3];
            let mut gv = [0.0; 3];
            for i in 0..3 {
                gm[i] = self.gyro_centre[i] + b.gs1[i] / n;
                gv[i] = if b.n > 1 {
                    ((b.gs2[i] - b.gs1[i] * b.gs1[i] / n) / (n - 1.0)).max(0.0)
                } else {
                    0.0
                };
            }
            (gm, gv)
        });
        Pose {
            mean,
            var,
            n: b.n,
            t_start_s: b.t_first_s,
            t_end_s: b.t_last_s,
            temp_c: (b.nt > 0).then(|| b.st / b.nt as f64),
            tilt_cov: [0.0; 6],
            gyro_mean_rad_s: gyro.map(|g| g.0),
            gyro_var: gyro.map(|g| g.1),
        }
    }

    pub(super) fn pose(&self) -> Pose {
        self.pose_of(&self.total)
    }

    /// Successive-difference variance of the hold per axis (its own white-noise level).
    pub(super) fn diff_level(b: &HoldSums) -> [f64; 3] {
        std::array::from_fn(|i| {
            if b.nq > 0 {
                b.q[i] / (2.0 * b.nq as f64)
            } else {
                0.0
            }
        })
    }
}

impl StillDetector {
    /// The sample at ring index `j` joins the pose if it is recent enough; a capture when the
    /// pose reaches `min_hold_s` with it.
    #[inline(always)]
    pub(super) fn feed_pose(&mut self, j: u64, out: &mut Vec<StillEvent>) {
        let k = (j & self.mask) as usize;
        let s = self.ring[k];
        if s.t_s >= self.pose_from_s {
            if self.acc.n() == 0 {
                self.capture_at_s = s.t_s + self.cfg.min_hold_s;
            }
            // No extras ring (a stream with neither temperature nor gyro): `None`.
            self.acc.add(&s, self.extras.get(k));
            if s.t_s >= self.capture_at_s {
                self.capture_at_s = f64::INFINITY;
                out.push(StillEvent::Captured {
                    pose: self.acc.pose(),
                });
            }
        }
    }

    /// The quiet interval (if any) ends at `t_s`: locate the motion onset in the buffered
    /// samples, emit `Moving`, then `Final` or `Discarded`.
    pub(super) fn end_interval(&mut self, t_s: f64, busy: bool, out: &mut Vec<StillEvent>) {
        if let Phase::Quiet { .. } = self.phase {
            self.flush_until_motion(busy, out);
            self.phase = Phase::Moving;
            self.pose_from_s = f64::INFINITY;
            self.capture_at_s = f64::INFINITY;
            out.push(StillEvent::Moving { t_s });
            let acc = std::mem::replace(&mut self.acc, PoseAcc::new(self.cfg.window_s / 2.0));
            match self.validate(&acc) {
                Ok(pose) => out.push(StillEvent::Final { pose }),
                Err((kind, reason)) => out.push(StillEvent::Discarded { t_s, reason, kind }),
            }
        }
    }

    pub(super) fn too_short(&self, p: &Pose) -> bool {
        p.n == 0 || p.t_end_s < p.t_start_s + self.cfg.min_hold_s
    }

    /// A finished hold becomes a pose if it is long enough, consistent with the threshold
    /// known *now* (its variance over the whole hold at most `k ×` its own noise level, which
    /// also sees vibration the window cannot), with the turn inside it measured (see
    /// [`StillDetector::hold_pose`]).
    pub(super) fn validate(&self, acc: &PoseAcc) -> Result<Pose, (DiscardKind, String)> {
        let pose = acc.pose();
        if self.too_short(&pose) {
            return Err((
                DiscardKind::TooShort,
                format!(
                    "hold too short: {:.3} s of {:.3} s of stillness",
                    acc.held_s(),
                    self.cfg.min_hold_s
                ),
            ));
        }
        if pose.n < MIN_POSE_SAMPLES {
            return Err((
                DiscardKind::TooFewSamples,
                format!("only {} samples (need {MIN_POSE_SAMPLES})", pose.n),
            ));
        }
        if pose.mean.iter().chain(&pose.var).any(|v| !v.is_finite()) {
            return Err((DiscardKind::NotFinite, "non-finite mean or variance".into()));
        }
        let pose = self.hold_pose(acc);
        let thr = self.hold_threshold(acc)?;
        for i in 0..3 {
            if !(pose.var[i] <= thr[i]) {
                return Err((
                    DiscardKind::Noisy,
                    format!(
                        "axis {} variance {:.3e} over the hold exceeds the threshold {:.3e} (vibration)",
                        ["x", "y", "z"][i],
                        pose.var[i],
                        thr[i]
                    ),
                ));
            }
        }
        Ok(pose)
    }

    /// `k ×` the hold's own noise level (clamped like a window's), or `abs_threshold`.
    pub(super) fn hold_threshold(&self, acc: &PoseAcc) -> Result<[f64; 3], (DiscardKind, String)> {
        if let Some(a) = self.cfg.abs_threshold {
            return Ok([a; 3]);
        }
        let Some(fl) = self.eff_floor else {
            return Err((DiscardKind::NoNoiseFloor, "noise floor not known".into()));
        };
        let lv = PoseAcc::diff_level(&acc.total);
        Ok(std::array::from_fn(|i| {
            self.cfg.k * lv[i].clamp(fl[i], LEVEL_SPAN * fl[i])
        }))
    }

    /// The hold as a pose, with the turn inside it measured. A device that eases to rest,
    /// creeps, or slips a little inside a hold changes its orientation, which the `|a| = g`
    /// fit does not care about; what it does care about is that the mean of readings spread
    /// over an arc sits inside the sensor's ellipsoid, by half their spread
    /// (`|x̄|² = mean |x|² − tr Cov`, an identity for any spread). The spread of the slow part
    /// is measured from the scatter of the block means beyond their noise ([`Tilt`]) and goes
    /// with the pose ([`Pose::tilt_cov`]); the fit, which knows the ellipsoid, adds it back.
    /// Cutting the hold to a part that does not turn would throw samples away to avoid an
    /// error that the correction removes.
    pub(super) fn hold_pose(&self, acc: &PoseAcc) -> Pose {
        let pose = acc.pose();
        Tilt::of(&acc.blocks, &pose).applied(pose)
    }
}
