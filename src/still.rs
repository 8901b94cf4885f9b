//! The stillness detector: turns a stream of frames into still poses.
//!
//! A synchronous, deterministic, I/O-free state machine. Everything it measures comes from the
//! frames' own timestamps, so a replayed log gives exactly the events of the live run, and the
//! same motion gives the same poses at 50, 100 or 1000 Hz.
//!
//! # How a pose is made
//! 1. **Window.** Per-axis sample variance over the last `window_s` seconds, kept as sums of
//!    `x − c` and `(x − c)²` around a centre `c` that is re-chosen (and the sums recomputed)
//!    every few window lengths. Raw counts near 32768 with a noise of a few
//!    counts lose nothing to cancellation, and rounding cannot accumulate over a long stream;
//!    the recomputation is amortised O(1).
//! 2. **Threshold.** The window is *quiet* when every axis' variance is at most
//!    `k × noise floor` (or `abs_threshold`, if given). The floor is learned from the stream,
//!    see [`StillDetector::noise_floor`]; until it is known, nothing is quiet.
//! 3. **Delay line.** Motion is seen only once the window already contains some of it, so a
//!    sample joins the pose only when it is older than `window_s + trim_s`: when motion is
//!    detected, the samples that might carry its onset are still in the delay line and are
//!    dropped. At the start, the pose begins `trim_s` after the window went quiet (the window
//!    itself then still holds the tail of the previous motion).
//! 4. **Hold.** Once the pose spans `min_hold_s`, [`StillEvent::Captured`] reports a
//!    provisional pose; the pose keeps improving until motion resumes (or [`StillDetector::finish`]),
//!    when it is validated and reported as [`StillEvent::Final`] or [`StillEvent::Discarded`].
//!
//! A knock during a hold makes the window busy at once: the hold ends with the samples older
//! than `window_s + trim_s` before the knock, and a new hold starts only after the window has
//! cleared the knock, so the samples around it are in no pose.
//!
//! The first hold of a stream starts only once the noise floor has been learned, about four
//! windows (2 s by default) into it; later holds need only the window and the trim.
//!
//! # Events
//! Every `Still` is followed by exactly one `Moving` (motion, a time discontinuity or
//! `finish`) and by exactly one `Final` or `Discarded` for that interval, in that order.

// Three-axis loops index several parallel arrays; the indexed form reads like the maths.
#![allow(clippy::needless_range_loop)]

use crate::frame::Frame;
use crate::pose::Pose;
use serde::{Deserialize, Serialize};

/// Largest number of samples kept (window plus delay line). The ring starts at 1024 samples
/// and doubles when the rate needs it (the only allocations after `new`, a few at most);
/// 65 536 samples cover the default 0.75 s of window and trim up to 87 kHz. Beyond that the
/// oldest samples leave early, so the effective window (in seconds) shrinks, but memory stays
/// bounded (2 MiB) however long or fast the stream.
pub const MAX_RING_SAMPLES: usize = 1 << 16;

/// A window needs a few samples before its variance means anything.
const MIN_WINDOW_SAMPLES: u64 = 4;
/// A pose needs enough samples that its variance is a usable weight.
const MIN_POSE_SAMPLES: u64 = 8;
/// Consecutive non-overlapping windows pooled into one noise-floor candidate.
const FLOOR_BLOCK_WINDOWS: usize = 4;
const INITIAL_RING: usize = 1 << 10;
/// The window sums are recomputed exactly after this many window lengths of add/remove:
/// rarely enough to cost nothing, often enough that rounding cannot build up.
const RECENTRE_WINDOWS: u64 = 8;

/// Settings of the stillness detector. All durations in seconds of stream time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StillConfig {
    /// Length of the sliding variance window. Long enough to average the noise (25 samples at
    /// 50 Hz), short enough that motion is seen within a fraction of a second. A window with
    /// fewer than 4 samples is never called quiet, so the default needs ≥ 8 Hz.
    pub window_s: f64,
    /// A still interval becomes a pose once its trimmed span reaches this.
    pub min_hold_s: f64,
    /// The window is quiet while each axis' variance is at most `k ×` the learned noise
    /// variance. 9 (three times the noise standard deviation): the sample variance of a
    /// 25-sample window of pure noise exceeds 4× its expectation with probability ~1e-10, so
    /// still windows are not called busy even after the floor, a minimum over many windows,
    /// has drifted down by half over hours; and a rotation as slow as ~1–2 °/s on a typical
    /// MEMS part (σ ≈ 1 mg) is still seen as motion.
    pub k: f64,
    /// Absolute variance threshold (raw units²) used instead of `k ×` the learned floor: for
    /// sensors whose noise is known, or environments with steady vibration that the learner
    /// would take for noise.
    pub abs_threshold: Option<f64>,
    /// Extra margin trimmed at both ends of a still interval, for hand release and the ringing
    /// of the support, which can be smaller than the threshold but still bias a mean.
    pub trim_s: f64,
}

impl Default for StillConfig {
    fn default() -> Self {
        StillConfig {
            window_s: 0.5,
            min_hold_s: 1.0,
            k: 9.0,
            abs_threshold: None,
            trim_s: 0.25,
        }
    }
}

impl StillConfig {
    /// Why the settings cannot work, if they cannot. [`StillDetector::new`] replaces invalid
    /// fields by their defaults instead of failing, so a daemon never stops on this; call it
    /// when loading a user's configuration to tell them.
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

    fn sanitised(mut self) -> Self {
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

/// What happened at a frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum StillEvent {
    /// The window went quiet.
    Still { t_s: f64 },
    /// The window got busy, or the stream broke (gap, time going back, `finish`).
    Moving { t_s: f64 },
    /// The hold just reached `min_hold_s`: a provisional pose, still improving.
    Captured { pose: Pose },
    /// The hold ended after reaching `min_hold_s` and passed validation.
    Final { pose: Pose },
    /// A still interval ended too short, or its pose failed validation.
    Discarded { t_s: f64, reason: String },
}

/// Where the detector is, for a status line.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum StillState {
    Moving,
    /// The window is quiet since `since_s`; the pose has no sample yet (delay line and trim).
    Settling {
        since_s: f64,
    },
    /// The window is quiet since `since_s` and the pose spans `held_s`.
    Holding {
        since_s: f64,
        held_s: f64,
    },
}

/// `v − v` is 0 for a finite value and NaN otherwise: one compare and branch for all four.
#[allow(clippy::eq_op)]
#[inline(always)]
fn all_finite(t: f64, x: &[f64; 3]) -> bool {
    (t - t) + (x[0] - x[0]) + (x[1] - x[1]) + (x[2] - x[2]) == 0.0
}

#[derive(Debug, Clone, Copy, Default)]
struct Sample {
    t_s: f64,
    raw: [f64; 3],
}

/// Running sums of one pose, centred on its first sample.
#[derive(Debug, Clone, Copy, Default)]
struct PoseAcc {
    centre: [f64; 3],
    s1: [f64; 3],
    s2: [f64; 3],
    n: u64,
    t_first_s: f64,
    t_last_s: f64,
}

impl PoseAcc {
    #[inline(always)]
    fn add(&mut self, s: &Sample) {
        if self.n == 0 {
            self.centre = s.raw;
            self.t_first_s = s.t_s;
        }
        for i in 0..3 {
            let d = s.raw[i] - self.centre[i];
            self.s1[i] += d;
            self.s2[i] += d * d;
        }
        self.n += 1;
        self.t_last_s = s.t_s;
    }

    fn held_s(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            self.t_last_s - self.t_first_s
        }
    }

    fn pose(&self) -> Pose {
        let n = self.n.max(1) as f64;
        let mut mean = [0.0; 3];
        let mut var = [0.0; 3];
        for i in 0..3 {
            mean[i] = self.centre[i] + self.s1[i] / n;
            var[i] = if self.n > 1 {
                ((self.s2[i] - self.s1[i] * self.s1[i] / n) / (n - 1.0)).max(0.0)
            } else {
                0.0
            };
        }
        Pose {
            mean,
            var,
            n: self.n,
            t_start_s: self.t_first_s,
            t_end_s: self.t_last_s,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Moving,
    /// Quiet since `since_s`.
    Quiet {
        since_s: f64,
    },
}

/// The stillness detector. See the module documentation for the method.
#[derive(Debug, Clone)]
pub struct StillDetector {
    cfg: StillConfig,
    delay_s: f64,

    // Ring of samples with monotonic indices: tail ≤ win ≤ head, head − tail ≤ ring.len().
    // [tail, win) is the delay line, [win, head) the variance window.
    ring: Vec<Sample>,
    mask: u64,
    head: u64,
    win: u64,
    tail: u64,

    centre: [f64; 3],
    s1: [f64; 3],
    s2: [f64; 3],
    removed_since_recentre: u64,

    /// When the window, restarted at the last discontinuity, first spans `window_s`.
    warm_at_s: f64,
    /// NaN before the first frame (and after a reset).
    t_last_s: f64,

    phase: Phase,
    /// Samples from this time on go into the pose; +∞ while moving (one compare per sample).
    pose_from_s: f64,
    /// The pose reaches `min_hold_s` with the sample at this time; +∞ once captured.
    capture_at_s: f64,
    acc: PoseAcc,

    // Noise-floor learning.
    next_epoch_s: f64,
    epoch_var: [[f64; 3]; FLOOR_BLOCK_WINDOWS],
    epoch_mean: [[f64; 3]; FLOOR_BLOCK_WINDOWS],
    epochs: usize,
    floor: Option<[f64; 3]>,
    /// Smallest non-zero step between consecutive samples seen per axis (scanned in the
    /// first windows and then every 16th, in `epoch`, off the hot path): the quantisation step of integer-count sensors.
    lsb: [f64; 3],
    lsb_scans: u64,
    /// Variance threshold per axis, `None` until the floor is known.
    thr: Option<[f64; 3]>,

    rejected_frames: u64,
}

impl StillDetector {
    /// A detector with no learned floor. Invalid config fields are replaced by their defaults
    /// (see [`StillConfig::validate`]).
    pub fn new(cfg: StillConfig) -> Self {
        let cfg = cfg.sanitised();
        let thr = cfg.abs_threshold.map(|a| [a; 3]);
        StillDetector {
            delay_s: cfg.window_s + cfg.trim_s,
            cfg,
            ring: vec![Sample::default(); INITIAL_RING],
            mask: INITIAL_RING as u64 - 1,
            head: 0,
            win: 0,
            tail: 0,
            centre: [0.0; 3],
            s1: [0.0; 3],
            s2: [0.0; 3],
            removed_since_recentre: 0,
            warm_at_s: f64::INFINITY,
            t_last_s: f64::NAN,
            phase: Phase::Moving,
            pose_from_s: f64::INFINITY,
            capture_at_s: f64::INFINITY,
            acc: PoseAcc::default(),
            next_epoch_s: f64::NEG_INFINITY,
            epoch_var: [[0.0; 3]; FLOOR_BLOCK_WINDOWS],
            epoch_mean: [[0.0; 3]; FLOOR_BLOCK_WINDOWS],
            epochs: 0,
            floor: None,
            lsb: [f64::INFINITY; 3],
            lsb_scans: 0,
            thr,
            rejected_frames: 0,
        }
    }

    pub fn config(&self) -> &StillConfig {
        &self.cfg
    }

    /// Frames ignored because a timestamp or reading was not finite. Such a frame is skipped
    /// rather than treated as a break: one corrupt frame should not cost a long hold, and a
    /// garbage-but-finite frame is caught as motion anyway.
    pub fn rejected_frames(&self) -> u64 {
        self.rejected_frames
    }

    /// Feed one frame. Events are appended to `out` (which the caller reuses, so the hot path
    /// does not allocate).
    ///
    /// A timestamp earlier than the previous one, or later by more than `window_s`, is a
    /// discontinuity: the device may have moved meanwhile, so the interval in progress ends
    /// there (as if motion had been seen at the last good frame) and the window starts afresh.
    #[inline]
    pub fn push(&mut self, f: &Frame, out: &mut Vec<StillEvent>) {
        let t = f.t_s;
        let x = f.raw;
        if !all_finite(t, &x) {
            self.rejected_frames += 1;
            return;
        }
        // NaN `t_last_s` (no previous frame) fails the test too and takes the cold path.
        let dt = t - self.t_last_s;
        if !(dt >= 0.0 && dt <= self.cfg.window_s) {
            self.restart(t, x, out);
        }
        self.t_last_s = t;

        if self.head - self.tail > self.mask {
            self.make_room(out);
        }
        let s = Sample { t_s: t, raw: x };
        self.ring[(self.head & self.mask) as usize] = s;
        self.head += 1;
        // The sums live in locals for the whole update and the test below: re-loading them
        // from `self` right after scalar stores defeats store forwarding and doubles the cost.
        let c = self.centre;
        let (mut s1, mut s2) = (self.s1, self.s2);
        for i in 0..3 {
            let d = x[i] - c[i];
            s1[i] += d;
            s2[i] += d * d;
        }
        // Samples leaving the variance window (they stay in the delay line).
        let w_edge = t - self.cfg.window_s;
        while self.win < self.head {
            let old = self.ring[(self.win & self.mask) as usize];
            if old.t_s > w_edge {
                break;
            }
            for i in 0..3 {
                let d = old.raw[i] - c[i];
                s1[i] -= d;
                s2[i] -= d * d;
            }
            self.win += 1;
            self.removed_since_recentre += 1;
        }
        self.s1 = s1;
        self.s2 = s2;
        // Samples leaving the delay line: into the pose, if one is being built.
        let d_edge = t - self.delay_s;
        while self.tail < self.win {
            let old = self.ring[(self.tail & self.mask) as usize];
            if old.t_s > d_edge {
                break;
            }
            self.tail += 1;
            self.feed_pose(&old, out);
        }
        let n = self.head - self.win;
        if self.removed_since_recentre >= RECENTRE_WINDOWS * n.max(16) {
            self.recentre();
            s1 = self.s1;
            s2 = self.s2;
        }

        if t < self.warm_at_s || n < MIN_WINDOW_SAMPLES {
            return;
        }
        let nf = n as f64;
        if t >= self.next_epoch_s {
            self.epoch(nf);
            self.next_epoch_s = t + self.cfg.window_s;
        }
        // Quiet iff n·S2 − S1² ≤ thr·n·(n−1) on every axis: the variance test without a division.
        let busy = match &self.thr {
            None => true,
            Some(thr) => {
                let nn = nf * (nf - 1.0);
                let mut busy = false;
                for i in 0..3 {
                    busy |= nf * s2[i] - s1[i] * s1[i] > thr[i] * nn;
                }
                busy
            }
        };
        match (self.phase, busy) {
            (Phase::Moving, false) => {
                self.phase = Phase::Quiet { since_s: t };
                self.pose_from_s = t + self.cfg.trim_s;
                self.capture_at_s = f64::INFINITY;
                self.acc = PoseAcc::default();
                out.push(StillEvent::Still { t_s: t });
            }
            (Phase::Quiet { .. }, true) => self.end_interval(t, out),
            _ => {}
        }
    }

    /// The first frame after a start or a discontinuity (see [`StillDetector::push`]).
    #[cold]
    #[inline(never)]
    fn restart(&mut self, t: f64, x: [f64; 3], out: &mut Vec<StillEvent>) {
        if !self.t_last_s.is_nan() {
            self.end_interval(self.t_last_s, out);
            self.reset_window();
        }
        self.centre = x;
        self.warm_at_s = t + self.cfg.window_s;
        self.next_epoch_s = t + self.cfg.window_s;
    }

    /// End of stream: the interval in progress ends here, its pose is validated and reported.
    /// The samples still in the delay line are not used (the device may have been picked up
    /// before the window could tell). The learned floor is kept.
    pub fn finish(&mut self, out: &mut Vec<StillEvent>) {
        if !self.t_last_s.is_nan() {
            self.end_interval(self.t_last_s, out);
        }
        self.reset_window();
    }

    /// After a disconnect: forget the window and any hold in progress, silently — bytes on
    /// both sides of a gap must not make one pose. Keeps the learned noise floor, so the next
    /// hold does not wait for it. To keep a hold that had already reached `min_hold_s`, call
    /// [`StillDetector::finish`] first.
    pub fn reset_stream(&mut self) {
        self.phase = Phase::Moving;
        self.acc = PoseAcc::default();
        self.reset_window();
    }

    pub fn state(&self) -> StillState {
        match self.phase {
            Phase::Moving => StillState::Moving,
            Phase::Quiet { since_s, .. } if self.acc.n == 0 => StillState::Settling { since_s },
            Phase::Quiet { since_s, .. } => StillState::Holding {
                since_s,
                held_s: self.acc.held_s(),
            },
        }
    }

    /// How far the hold in progress is towards `min_hold_s` (0..1), `None` while moving.
    pub fn hold_progress(&self) -> Option<f64> {
        match self.phase {
            Phase::Moving => None,
            Phase::Quiet { .. } if self.cfg.min_hold_s <= 0.0 => Some(1.0),
            Phase::Quiet { .. } => Some((self.acc.held_s() / self.cfg.min_hold_s).clamp(0.0, 1.0)),
        }
    }

    /// The pose being built, if it has samples (for a live display; it is not validated).
    pub fn current_pose(&self) -> Option<Pose> {
        match self.phase {
            Phase::Quiet { .. } if self.acc.n > 0 => Some(self.acc.pose()),
            _ => None,
        }
    }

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
    /// flicker look like motion.
    ///
    /// Consequences, by design: there is no mandatory initial rest, but the first hold of a
    /// stream needs about four windows (2 s by default) of stillness before it starts, and
    /// motion at the start of a stream never makes a pose, because until a stationary block
    /// has been seen there is no threshold and nothing is quiet. Steady vibration (stationary
    /// at the 2 s scale) is indistinguishable from noise without a reference; a later, truly
    /// still block lowers the floor, and any pose finalised after that must pass the lower
    /// threshold. Use `abs_threshold` where this matters.
    pub fn noise_floor(&self) -> Option<[f64; 3]> {
        self.floor.map(|f| self.effective_floor(f))
    }

    fn effective_floor(&self, f: [f64; 3]) -> [f64; 3] {
        let mut e = f;
        for i in 0..3 {
            if self.lsb[i].is_finite() {
                e[i] = e[i].max(self.lsb[i] * self.lsb[i] / 12.0);
            }
        }
        e
    }

    // --- internals -------------------------------------------------------------------------

    #[inline(always)]
    fn remove_from_window(&mut self, old: &Sample) {
        for i in 0..3 {
            let d = old.raw[i] - self.centre[i];
            self.s1[i] -= d;
            self.s2[i] -= d * d;
        }
        self.win += 1;
        self.removed_since_recentre += 1;
    }

    #[inline(always)]
    fn feed_pose(&mut self, s: &Sample, out: &mut Vec<StillEvent>) {
        if s.t_s >= self.pose_from_s {
            if self.acc.n == 0 {
                self.capture_at_s = s.t_s + self.cfg.min_hold_s;
            }
            self.acc.add(s);
            if s.t_s >= self.capture_at_s {
                self.capture_at_s = f64::INFINITY;
                out.push(StillEvent::Captured {
                    pose: self.acc.pose(),
                });
            }
        }
    }

    /// The ring is full: grow it up to [`MAX_RING_SAMPLES`], else push the oldest sample out
    /// early (through the window and the delay line).
    #[cold]
    fn make_room(&mut self, out: &mut Vec<StillEvent>) {
        let len = self.ring.len();
        if len < MAX_RING_SAMPLES {
            let new_len = len * 2;
            let new_mask = new_len as u64 - 1;
            let mut ring = vec![Sample::default(); new_len];
            for i in self.tail..self.head {
                ring[(i & new_mask) as usize] = self.ring[(i & self.mask) as usize];
            }
            self.ring = ring;
            self.mask = new_mask;
            return;
        }
        let old = self.ring[(self.tail & self.mask) as usize];
        if self.tail == self.win {
            self.remove_from_window(&old);
        }
        self.tail += 1;
        self.feed_pose(&old, out);
    }

    /// Re-centre the window sums on the window's mean and recompute them exactly.
    #[cold]
    fn recentre(&mut self) {
        let n = self.head - self.win;
        self.removed_since_recentre = 0;
        if n == 0 {
            self.s1 = [0.0; 3];
            self.s2 = [0.0; 3];
            return;
        }
        let nf = n as f64;
        let c: [f64; 3] = std::array::from_fn(|i| self.centre[i] + self.s1[i] / nf);
        let (mut s1, mut s2) = ([0.0; 3], [0.0; 3]);
        for j in self.win..self.head {
            let s = &self.ring[(j & self.mask) as usize];
            for i in 0..3 {
                let d = s.raw[i] - c[i];
                s1[i] += d;
                s2[i] += d * d;
            }
        }
        self.centre = c;
        self.s1 = s1;
        self.s2 = s2;
    }

    /// Record the current window for the noise-floor learner (every `window_s`).
    #[cold]
    fn epoch(&mut self, nf: f64) {
        // The quantum is found in the first windows; later, a sparse check is plenty.
        self.lsb_scans += 1;
        if self.lsb_scans <= 4 || self.lsb_scans.is_multiple_of(16) {
            self.scan_lsb();
        }
        self.epoch_floor(nf);
    }

    fn scan_lsb(&mut self) {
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

    fn epoch_floor(&mut self, nf: f64) {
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
        }
        let floor = match self.floor {
            None => pooled,
            Some(f) => std::array::from_fn(|i| f[i].min(pooled[i])),
        };
        self.floor = Some(floor);
        if self.cfg.abs_threshold.is_none() {
            let e = self.effective_floor(floor);
            self.thr = Some(e.map(|v| self.cfg.k * v));
        }
    }

    /// The quiet interval (if any) ends at `t_s`: emit `Moving`, then `Final` or `Discarded`.
    fn end_interval(&mut self, t_s: f64, out: &mut Vec<StillEvent>) {
        if let Phase::Quiet { .. } = self.phase {
            self.phase = Phase::Moving;
            self.pose_from_s = f64::INFINITY;
            self.capture_at_s = f64::INFINITY;
            out.push(StillEvent::Moving { t_s });
            let acc = std::mem::take(&mut self.acc);
            let held = acc.held_s();
            // The same test as the capture in `feed_pose`, so a captured pose is never "too short".
            if acc.n == 0 || acc.t_last_s < acc.t_first_s + self.cfg.min_hold_s {
                out.push(StillEvent::Discarded {
                    t_s,
                    reason: format!(
                        "hold too short: {held:.3} s of {:.3} s after trimming",
                        self.cfg.min_hold_s
                    ),
                });
                return;
            }
            let pose = acc.pose();
            match self.validate(&pose) {
                Ok(()) => out.push(StillEvent::Final { pose }),
                Err(reason) => out.push(StillEvent::Discarded { t_s, reason }),
            }
        }
    }

    /// A finished pose must be consistent with the threshold known *now*: its variance over
    /// the whole hold (which also sees a slow creep the window cannot) at most the threshold
    /// on every axis. If the floor dropped during or after a hold that formed under a higher
    /// one, the hold is rejected here.
    fn validate(&self, pose: &Pose) -> Result<(), String> {
        if pose.n < MIN_POSE_SAMPLES {
            return Err(format!("only {} samples (need {MIN_POSE_SAMPLES})", pose.n));
        }
        if pose.mean.iter().chain(&pose.var).any(|v| !v.is_finite()) {
            return Err("non-finite mean or variance".into());
        }
        let Some(thr) = self.thr else {
            return Err("noise floor not known".into());
        };
        for i in 0..3 {
            if pose.var[i] > thr[i] {
                return Err(format!(
                    "axis {} variance {:.3e} over the hold exceeds the threshold {:.3e} (drift or creep)",
                    ["x", "y", "z"][i],
                    pose.var[i],
                    thr[i]
                ));
            }
        }
        Ok(())
    }

    fn reset_window(&mut self) {
        self.head = 0;
        self.win = 0;
        self.tail = 0;
        self.s1 = [0.0; 3];
        self.s2 = [0.0; 3];
        self.removed_since_recentre = 0;
        self.warm_at_s = f64::INFINITY;
        self.t_last_s = f64::NAN;
        self.epochs = 0;
        self.phase = Phase::Moving;
        self.pose_from_s = f64::INFINITY;
        self.capture_at_s = f64::INFINITY;
        self.acc = PoseAcc::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Params;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    const G: f64 = crate::model::STANDARD_GRAVITY;

    /// A 16-bit unsigned-count sensor: mid-scale offset, 1 g ≈ 16384 counts, slightly skewed.
    fn sensor() -> Params {
        Params {
            offset: [32768.0 + 120.0, 32768.0 - 250.0, 32768.0 + 400.0],
            scale: [1670.7, 1675.0, 1668.0],
            phi_rad: 1.5693,
            psi_rad: 1.5719,
            theta_rad: 1.5690,
        }
    }

    fn unit(v: [f64; 3]) -> [f64; 3] {
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        v.map(|c| c / n)
    }

    fn slerp(a: [f64; 3], b: [f64; 3], s: f64) -> [f64; 3] {
        let dot: f64 = (0..3).map(|i| a[i] * b[i]).sum();
        let om = dot.clamp(-1.0, 1.0).acos();
        if om < 1e-9 {
            return a;
        }
        let (wa, wb) = (((1.0 - s) * om).sin() / om.sin(), (s * om).sin() / om.sin());
        unit(std::array::from_fn(|i| wa * a[i] + wb * b[i]))
    }

    #[derive(Clone, Copy)]
    enum Seg {
        Hold {
            dur_s: f64,
        },
        /// Smooth (smoothstep-eased) rotation of the up direction.
        Turn {
            to: [f64; 3],
            dur_s: f64,
        },
        /// A spike of `amp_g` along x+y for `dur_s`, after which the up direction is `then`.
        Knock {
            dur_s: f64,
            amp_g: f64,
            then: [f64; 3],
        },
    }

    /// The true still intervals and their noise-free raw readings.
    #[derive(Debug, Clone, Copy)]
    struct Truth {
        t0_s: f64,
        t1_s: f64,
        raw: [f64; 3],
    }

    struct Sim {
        frames: Vec<Frame>,
        holds: Vec<Truth>,
        knocks: Vec<(f64, f64)>,
    }

    fn simulate(start: [f64; 3], segs: &[Seg], rate_hz: f64, sigma: f64, seed: u64) -> Sim {
        let p = sensor();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let noise = Normal::new(0.0, sigma).unwrap();
        let mut frames = Vec::new();
        let mut holds = Vec::new();
        let mut knocks = Vec::new();
        let mut up = unit(start);
        let mut t0 = 0.0;
        let mut i: u64 = 0;
        for seg in segs {
            let dur = match *seg {
                Seg::Hold { dur_s } | Seg::Turn { dur_s, .. } | Seg::Knock { dur_s, .. } => dur_s,
            };
            let t1 = t0 + dur;
            if let Seg::Hold { .. } = seg {
                let a = up.map(|c| c * G);
                holds.push(Truth {
                    t0_s: t0,
                    t1_s: t1,
                    raw: p.invert(a).unwrap(),
                });
            }
            if let Seg::Knock { .. } = seg {
                knocks.push((t0, t1));
            }
            loop {
                let t = i as f64 / rate_hz;
                if t >= t1 {
                    break;
                }
                let a = match *seg {
                    Seg::Hold { .. } => up.map(|c| c * G),
                    Seg::Turn { to, .. } => {
                        let tau = ((t - t0) / dur).clamp(0.0, 1.0);
                        let s = tau * tau * (3.0 - 2.0 * tau);
                        slerp(up, unit(to), s).map(|c| c * G)
                    }
                    Seg::Knock { amp_g, .. } => {
                        let k = amp_g * G / 2f64.sqrt();
                        [up[0] * G + k, up[1] * G + k, up[2] * G]
                    }
                };
                let clean = p.invert(a).unwrap();
                let raw = clean.map(|c| c + noise.sample(&mut rng));
                frames.push(Frame {
                    t_s: t,
                    raw,
                    temp_c: None,
                });
                i += 1;
            }
            match *seg {
                Seg::Turn { to, .. } => up = unit(to),
                Seg::Knock { then, .. } => up = unit(then),
                Seg::Hold { .. } => {}
            }
            t0 = t1;
        }
        Sim {
            frames,
            holds,
            knocks,
        }
    }

    fn run(det: &mut StillDetector, frames: &[Frame]) -> Vec<StillEvent> {
        let mut out = Vec::new();
        for f in frames {
            det.push(f, &mut out);
        }
        det.finish(&mut out);
        out
    }

    fn finals(ev: &[StillEvent]) -> Vec<Pose> {
        ev.iter()
            .filter_map(|e| match e {
                StillEvent::Final { pose } => Some(*pose),
                _ => None,
            })
            .collect()
    }

    /// Each pose lies inside one true hold and its mean is within noise of that hold's truth.
    fn check_against_truth(poses: &[Pose], sim: &Sim, sigma: f64) {
        for p in poses {
            let h = sim
                .holds
                .iter()
                .find(|h| p.t_start_s >= h.t0_s && p.t_end_s < h.t1_s)
                .unwrap_or_else(|| panic!("pose {p:?} is not inside a true hold"));
            let tol = 6.0 * sigma / (p.n as f64).sqrt() + 1e-6;
            for i in 0..3 {
                assert!(
                    (p.mean[i] - h.raw[i]).abs() < tol,
                    "axis {i}: {} vs {} (tol {tol})",
                    p.mean[i],
                    h.raw[i]
                );
                assert!(p.var[i] < 2.0 * sigma * sigma, "var {:?}", p.var);
            }
        }
    }

    const X: [f64; 3] = [1.0, 0.0, 0.0];
    const Y: [f64; 3] = [0.0, 1.0, 0.0];
    const Z: [f64; 3] = [0.0, 0.0, 1.0];
    const NX: [f64; 3] = [-1.0, 0.0, 0.0];
    const NY: [f64; 3] = [0.0, -1.0, 0.0];
    const XZ: [f64; 3] = [0.7, 0.1, 0.7];

    fn tour() -> (Vec<Seg>, usize) {
        let mut segs = vec![Seg::Hold { dur_s: 5.0 }];
        for to in [X, Y, NX, NY, XZ, Z] {
            segs.push(Seg::Turn { to, dur_s: 1.5 });
            segs.push(Seg::Hold { dur_s: 3.0 });
        }
        (segs, 7)
    }

    #[test]
    fn still_one_pose_per_hold_with_means_within_noise() {
        let (segs, holds) = tour();
        let sigma = 20.0;
        let sim = simulate(Z, &segs, 100.0, sigma, 1);
        let mut det = StillDetector::new(StillConfig::default());
        let ev = run(&mut det, &sim.frames);
        let poses = finals(&ev);
        assert_eq!(poses.len(), holds, "{ev:#?}");
        check_against_truth(&poses, &sim, sigma);
        let floor = det.noise_floor().unwrap();
        for v in floor {
            assert!(
                v > 0.5 * sigma * sigma && v < 1.5 * sigma * sigma,
                "{floor:?}"
            );
        }
        // Every pose was announced as captured first, with the same start.
        let captured = ev
            .iter()
            .filter(|e| matches!(e, StillEvent::Captured { .. }))
            .count();
        assert_eq!(captured, holds);
    }

    #[test]
    fn still_events_are_paired() {
        let (segs, _) = tour();
        let sim = simulate(Z, &segs, 100.0, 20.0, 2);
        let ev = run(&mut StillDetector::new(StillConfig::default()), &sim.frames);
        let mut open = false;
        let mut ended = true;
        for e in &ev {
            match e {
                StillEvent::Still { .. } => {
                    assert!(!open && ended);
                    open = true;
                    ended = false;
                }
                StillEvent::Moving { .. } => {
                    assert!(open);
                    open = false;
                }
                StillEvent::Final { .. } | StillEvent::Discarded { .. } => {
                    assert!(!open && !ended);
                    ended = true;
                }
                StillEvent::Captured { .. } => assert!(open),
            }
        }
        assert!(!open && ended);
    }

    #[test]
    fn still_rate_does_not_change_the_poses() {
        let (segs, holds) = tour();
        let sigma = 20.0;
        let mut all = Vec::new();
        for (rate, seed) in [(50.0, 3), (100.0, 4), (1000.0, 5)] {
            let sim = simulate(Z, &segs, rate, sigma, seed);
            let poses = finals(&run(
                &mut StillDetector::new(StillConfig::default()),
                &sim.frames,
            ));
            assert_eq!(poses.len(), holds, "at {rate} Hz");
            check_against_truth(&poses, &sim, sigma);
            all.push(poses);
        }
        // Same intervals (edges within a couple of 50 Hz samples).
        for k in 0..holds {
            for r in 1..3 {
                assert!((all[r][k].t_start_s - all[0][k].t_start_s).abs() < 0.05);
                assert!((all[r][k].t_end_s - all[0][k].t_end_s).abs() < 0.05);
            }
        }
    }

    #[test]
    fn still_knock_splits_the_hold() {
        let tilted = unit([0.03, 0.0, 1.0]); // the knock shifts the device by ~1.7°
        let segs = [
            Seg::Hold { dur_s: 6.0 },
            Seg::Knock {
                dur_s: 0.05,
                amp_g: 0.5,
                then: tilted,
            },
            Seg::Hold { dur_s: 4.0 },
            Seg::Knock {
                dur_s: 0.05,
                amp_g: 0.5,
                then: tilted,
            },
            Seg::Hold { dur_s: 4.0 },
        ];
        let sigma = 20.0;
        for rate in [50.0, 100.0, 1000.0] {
            let sim = simulate(Z, &segs, rate, sigma, 6);
            let poses = finals(&run(
                &mut StillDetector::new(StillConfig::default()),
                &sim.frames,
            ));
            assert_eq!(poses.len(), 3, "at {rate} Hz: {poses:#?}");
            // Inside one hold each (so neither pre- and post-knock mixed nor the spike), and
            // clear of the knock by more than the window.
            check_against_truth(&poses, &sim, sigma);
            for p in &poses {
                for &(k0, k1) in &sim.knocks {
                    assert!(p.t_end_s < k0 - 0.5 || p.t_start_s > k1 + 0.5, "{p:?}");
                }
            }
        }
    }

    #[test]
    fn still_motion_at_stream_start_makes_no_pose() {
        // Start in motion — fast and slow turns — then two holds.
        let segs = [
            Seg::Turn { to: X, dur_s: 1.0 },
            Seg::Turn { to: Y, dur_s: 4.0 },
            Seg::Turn { to: XZ, dur_s: 0.7 },
            Seg::Turn { to: Z, dur_s: 6.0 },
            Seg::Hold { dur_s: 5.0 },
            Seg::Turn { to: X, dur_s: 1.5 },
            Seg::Hold { dur_s: 3.0 },
        ];
        let sim = simulate(NY, &segs, 100.0, 20.0, 7);
        let mut det = StillDetector::new(StillConfig::default());
        let poses = finals(&run(&mut det, &sim.frames));
        assert_eq!(poses.len(), 2, "{poses:#?}");
        check_against_truth(&poses, &sim, 20.0);

        // Only motion: nothing, and no floor learned.
        let slow = [
            Seg::Turn { to: X, dur_s: 9.0 },
            Seg::Turn { to: Y, dur_s: 12.0 },
            Seg::Turn {
                to: NX,
                dur_s: 10.0,
            },
        ];
        let sim = simulate(Z, &slow, 100.0, 20.0, 8);
        let mut det = StillDetector::new(StillConfig::default());
        let ev = run(&mut det, &sim.frames);
        assert!(finals(&ev).is_empty(), "{ev:#?}");
        assert!(det.noise_floor().is_none());
    }

    #[test]
    fn still_counts_near_mid_scale_with_tiny_noise() {
        let (segs, holds) = tour();
        let sigma = 3.0;
        let sim = simulate(Z, &segs, 200.0, sigma, 9);
        // Quantise as a real 16-bit sensor would.
        let frames: Vec<Frame> = sim
            .frames
            .iter()
            .map(|f| Frame {
                raw: f.raw.map(f64::round),
                ..*f
            })
            .collect();
        let mut det = StillDetector::new(StillConfig::default());
        let poses = finals(&run(&mut det, &frames));
        assert_eq!(poses.len(), holds);
        // Rounding adds 1/12 count² of noise and a bias of at most a fraction of a count.
        check_against_truth(&poses, &sim, sigma + 0.5);
        let floor = det.noise_floor().unwrap();
        for v in floor {
            assert!(v > 4.0 && v < 14.0, "{floor:?}");
        }
    }

    #[test]
    fn still_gap_and_time_jump_end_the_hold() {
        let segs = [Seg::Hold { dur_s: 14.0 }];
        let sim = simulate(Z, &segs, 100.0, 20.0, 10);
        // A 3 s gap at t = 6 s, with the device turned meanwhile (the later part reads X up).
        let p = sensor();
        let other = p.invert(X.map(|c| c * G)).unwrap();
        let mut frames = Vec::new();
        for f in &sim.frames {
            if f.t_s < 6.0 {
                frames.push(*f);
            } else if f.t_s >= 9.0 {
                let clean = p.invert(Z.map(|c| c * G)).unwrap();
                let raw = std::array::from_fn(|i| f.raw[i] - clean[i] + other[i]);
                frames.push(Frame { raw, ..*f });
            }
        }
        let mut det = StillDetector::new(StillConfig::default());
        let poses = finals(&run(&mut det, &frames));
        assert_eq!(poses.len(), 2, "{poses:#?}");
        assert!(poses[0].t_end_s < 6.0 && poses[1].t_start_s > 9.0);
        assert!((poses[1].mean[0] - other[0]).abs() < 10.0);

        // Time going backwards by 2 s in the middle of a hold.
        let mut frames = sim.frames.clone();
        for f in frames.iter_mut().filter(|f| f.t_s >= 7.0) {
            f.t_s -= 2.0;
        }
        let ev = run(&mut StillDetector::new(StillConfig::default()), &frames);
        let poses = finals(&ev);
        assert_eq!(poses.len(), 2, "{ev:#?}");
        for p in &poses {
            assert!(p.t_end_s >= p.t_start_s);
        }
        assert!(poses[0].t_end_s < 7.0 && poses[1].t_start_s > 5.0);
    }

    #[test]
    fn still_reset_stream_forgets_the_hold_but_keeps_the_floor() {
        let segs = [Seg::Hold { dur_s: 8.0 }];
        let sim = simulate(Z, &segs, 100.0, 20.0, 11);
        let mut det = StillDetector::new(StillConfig::default());
        let mut out = Vec::new();
        for f in sim.frames.iter().filter(|f| f.t_s < 5.0) {
            det.push(f, &mut out);
        }
        assert!(matches!(det.state(), StillState::Holding { .. }));
        assert!(det.hold_progress().unwrap() > 0.99);
        det.reset_stream();
        assert_eq!(det.state(), StillState::Moving);
        assert!(det.hold_progress().is_none());
        assert!(det.noise_floor().is_some());
        out.clear();
        // The next hold starts right after the window warms up: no second learning period.
        for f in sim.frames.iter().filter(|f| f.t_s >= 5.0) {
            det.push(f, &mut out);
        }
        match out.first() {
            Some(StillEvent::Still { t_s }) => assert!(*t_s < 5.6, "{t_s}"),
            e => panic!("{e:?}"),
        }
        det.finish(&mut out);
        let poses = finals(&out);
        assert_eq!(poses.len(), 1);
        assert!(poses[0].t_start_s > 5.0);
    }

    #[test]
    fn still_absolute_threshold_needs_no_learning() {
        let segs = [Seg::Hold { dur_s: 3.0 }];
        let sim = simulate(Z, &segs, 100.0, 20.0, 12);
        let cfg = StillConfig {
            abs_threshold: Some(9.0 * 400.0),
            ..StillConfig::default()
        };
        let poses = finals(&run(&mut StillDetector::new(cfg), &sim.frames));
        assert_eq!(poses.len(), 1);
        // With the learner, 3 s is not enough for the first hold.
        let ev = run(&mut StillDetector::new(StillConfig::default()), &sim.frames);
        assert!(finals(&ev).is_empty());
    }

    #[test]
    fn still_short_hold_is_discarded_and_nan_frames_ignored() {
        let segs = [
            Seg::Hold { dur_s: 5.0 },
            Seg::Turn { to: X, dur_s: 1.0 },
            Seg::Hold { dur_s: 1.2 }, // quiet, but too short after window and trims
            Seg::Turn { to: Z, dur_s: 1.0 },
        ];
        let sim = simulate(Z, &segs, 100.0, 20.0, 13);
        let mut frames = sim.frames.clone();
        frames[100].raw[1] = f64::NAN;
        frames[200].t_s = f64::INFINITY;
        let mut det = StillDetector::new(StillConfig::default());
        let ev = run(&mut det, &frames);
        assert_eq!(det.rejected_frames(), 2);
        assert_eq!(finals(&ev).len(), 1);
        assert!(ev.iter().any(
            |e| matches!(e, StillEvent::Discarded { reason, .. } if reason.contains("short"))
        ));
    }

    #[test]
    fn still_config_validation_and_serde() {
        assert!(StillConfig::default().validate().is_ok());
        let bad = StillConfig {
            window_s: -1.0,
            ..StillConfig::default()
        };
        assert!(bad.validate().is_err());
        assert_eq!(StillDetector::new(bad).config().window_s, 0.5);
        let c: StillConfig = toml::from_str("k = 6.0").unwrap();
        assert_eq!(c.k, 6.0);
        assert_eq!(c.window_s, 0.5);
        assert!(toml::from_str::<StillConfig>("kk = 6.0").is_err());
    }

    #[test]
    fn still_memory_is_bounded_at_very_high_rates() {
        // 200 kHz: the ring caps at MAX_RING_SAMPLES, the detector keeps working.
        let segs = [Seg::Hold { dur_s: 4.0 }];
        let sim = simulate(Z, &segs, 200_000.0, 20.0, 14);
        let mut det = StillDetector::new(StillConfig::default());
        let ev = run(&mut det, &sim.frames);
        assert!(det.ring.len() <= MAX_RING_SAMPLES);
        let poses = finals(&ev);
        assert_eq!(poses.len(), 1);
        check_against_truth(&poses, &sim, 20.0);
    }

    #[test]
    fn still_long_stream_of_large_swings_keeps_the_variance_exact() {
        // 20 min at 1 kHz of ±0.5 g swings (±8192 counts around 32768), then a hold with σ = 3
        // counts: the re-centred sums must see 9 counts², not rounding debris of 1e8-size terms.
        let p = sensor();
        let mut rng = ChaCha8Rng::seed_from_u64(15);
        let noise = Normal::new(0.0, 3.0).unwrap();
        let mut det = StillDetector::new(StillConfig::default());
        let mut out = Vec::new();
        let rate = 1000.0;
        let n_move = (1200.0 * rate) as u64;
        for i in 0..n_move + (6.0 * rate) as u64 {
            let t = i as f64 / rate;
            let up = if i < n_move {
                let a = 2.0 * std::f64::consts::PI * 0.7 * t;
                unit([0.5 * a.sin(), 0.5 * a.cos(), 1.0])
            } else {
                Z
            };
            let clean = p.invert(up.map(|c| c * G)).unwrap();
            let raw = clean.map(|c| c + noise.sample(&mut rng));
            det.push(
                &Frame {
                    t_s: t,
                    raw,
                    temp_c: None,
                },
                &mut out,
            );
        }
        det.finish(&mut out);
        let poses = finals(&out);
        assert_eq!(poses.len(), 1, "{out:#?}");
        let floor = det.noise_floor().unwrap();
        for v in floor {
            assert!((v - 9.0).abs() < 1.5, "{floor:?}");
        }
        let truth = p.invert(Z.map(|c| c * G)).unwrap();
        for i in 0..3 {
            assert!((poses[0].mean[i] - truth[i]).abs() < 0.5);
        }
    }

    #[test]
    fn still_progress_runs_from_settling_to_holding() {
        let sim = simulate(Z, &[Seg::Hold { dur_s: 6.0 }], 100.0, 20.0, 16);
        let mut det = StillDetector::new(StillConfig::default());
        let mut out = Vec::new();
        let mut seen = (false, false);
        let mut last = 0.0;
        for f in &sim.frames {
            det.push(f, &mut out);
            match det.state() {
                StillState::Settling { .. } => {
                    seen.0 = true;
                    assert_eq!(det.hold_progress(), Some(0.0));
                    assert!(det.current_pose().is_none());
                }
                StillState::Holding { held_s, .. } => {
                    seen.1 = true;
                    let p = det.hold_progress().unwrap();
                    assert!(p >= last && p <= 1.0);
                    assert!((p - (held_s / 1.0).min(1.0)).abs() < 1e-12);
                    last = p;
                    assert!(det.current_pose().is_some());
                }
                StillState::Moving => assert!(det.hold_progress().is_none()),
            }
        }
        assert!(seen.0 && seen.1 && last == 1.0);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
        /// Arbitrary junk — NaN, infinities, time going back and forth, huge values — never
        /// panics, and the events stay well-formed.
        #[test]
        fn still_never_panics_on_junk(
            steps in proptest::collection::vec(
                (-1.0f64..2.0, proptest::prelude::any::<u8>(), -1e6f64..1e6), 1..400)
        ) {
            let mut det = StillDetector::new(StillConfig::default());
            let mut out = Vec::new();
            let mut t = 0.0;
            for (dt, kind, v) in steps {
                t += dt * 0.02;
                let raw = match kind % 8 {
                    0 => [f64::NAN, v, v],
                    1 => [f64::INFINITY, 0.0, v],
                    2 | 3 => [v, v, v],
                    _ => [32768.0, 32768.0, 32768.0 + (kind as f64)],
                };
                let ts = if kind == 255 { f64::NAN } else { t };
                det.push(&Frame { t_s: ts, raw, temp_c: None }, &mut out);
                let _ = det.state();
                let _ = det.hold_progress();
                if kind == 254 {
                    det.reset_stream();
                }
            }
            det.finish(&mut out);
            for e in &out {
                if let StillEvent::Final { pose } = e {
                    proptest::prop_assert!(pose.mean.iter().all(|m| m.is_finite()));
                    proptest::prop_assert!(pose.t_end_s >= pose.t_start_s);
                }
            }
        }
    }
}
