//! The stillness detector: turns a stream of frames into still poses.
//!
//! A synchronous, deterministic, I/O-free state machine. Everything it measures comes from the
//! frames' own timestamps, so a replayed log gives exactly the events of the live run, and the
//! same motion gives the same poses at 50, 100 or 1000 Hz.
//!
//! # How a pose is made
//! 1. **Window.** Per-axis sample variance over the last `window_s` seconds, kept as sums of
//!    `x − c` and `(x − c)²` around a centre `c` that is re-chosen (and the sums recomputed)
//!    every few window lengths, plus the sum of squared successive differences. Raw counts near
//!    32768 with a noise of a few counts lose nothing to cancellation, and rounding cannot
//!    accumulate over a long stream; the recomputation is amortised O(1).
//! 2. **Threshold.** The window is *quiet* when every axis' variance is at most `k ×` the
//!    *local noise level* (or `abs_threshold`, if given). The local level is the window's own
//!    successive-difference variance `Σ(Δx)²/2(n−1)`: for white noise it equals the variance
//!    whatever the noise is, while a turn, however slow, raises the variance and barely the
//!    differences. It is clamped between the learned noise floor (see
//!    [`StillDetector::noise_floor`]) and [`LEVEL_SPAN`] × that floor, so a sensor whose noise
//!    triples in some orientation is judged against its own noise there, and a knock (which
//!    raises the differences too) is still far above any threshold. Until the floor is known,
//!    nothing is quiet.
//! 3. **Edges located in the delay line.** Samples join the pose only once they are older than
//!    the delay `1.5 × window_s + trim_s`, so when the window turns busy the samples that might
//!    carry the onset of the motion are still buffered. The onset is then *located*: walking
//!    forward from the pose, each block of `h` samples (`h` = a tenth of the window, at least 3)
//!    is compared with the mean of everything before it, and the first block that differs by
//!    more than [`EDGE_Z`] standard errors on some axis is where the motion began; only the
//!    samples from there on are dropped. When the window turns quiet, the end of the motion is
//!    located the same way walking backwards from the newest samples. A hold thus loses only
//!    what the data shows to be motion (plus `trim_s`, 0 by default, if a support is known to
//!    ring below the noise).
//! 4. **Hold.** Once the pose spans `min_hold_s` of samples, [`StillEvent::Captured`] reports a
//!    provisional pose; the pose keeps improving until motion resumes (or
//!    [`StillDetector::finish`]), when it is validated — the whole-hold variance against the
//!    threshold — with the turn inside it measured (a device easing to rest, creeping or
//!    slipping turns a little; the fit corrects the pose's magnitude for it, see
//!    [`StillDetector::hold_pose`]) — and
//!    reported as [`StillEvent::Final`] or [`StillEvent::Discarded`] (with a [`DiscardKind`]).
//!
//! A knock during a hold makes the window busy at once: the hold ends just before the knock
//! (located as above), and a new hold starts only after the window has cleared the knock and
//! its end has been located, so the samples around it are in no pose.
//!
//! The first hold of a stream starts only once the noise floor has been learned, about four
//! windows (2 s by default) into it; later holds need only the window.
//!
//! # Frames that are not data
//! Non-finite frames, absurd readings (beyond [`MAX_ABS_READING`], or more than
//! [`ABSURD_FACTOR`] × the largest reading seen so far), a reading repeated exactly for more
//! than [`STUCK_RUN`] frames (a stuck sensor or a repeated line) and a timestamp repeated for
//! more than [`STUCK_RUN`] frames (a frozen clock) are counted ([`FrameRejects`]) and never
//! reach the window or the floor learner; after a stuck or frozen run the stream restarts as
//! after a gap. So no such burst can change what the detector does afterwards.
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
/// 65 536 samples cover the default 1.25 s of window and delay up to 52 kHz. Beyond that the
/// oldest samples leave early, so the effective window (in seconds) shrinks, but memory stays
/// bounded (4 MiB: a sample carries time, reading, temperature and angular rate) however long
/// or fast the stream.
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
/// How far above the learned floor the local noise level may be taken (variance ratio; 4× in
/// noise σ). Real parts differ by up to ~3× in σ between orientations (cross-axis coupling,
/// the ADC range an axis sits in); beyond this a raised difference variance is vibration or a
/// knock, not noise.
pub const LEVEL_SPAN: f64 = 16.0;
/// Standard errors by which a block must differ from the rest of the hold to be motion. 4σ: a
/// scan over a few dozen blocks and three axes of pure noise cuts a hold early with
/// probability below 1 %, while a linear acceleration of a few noise σ shows within a block.
pub const EDGE_Z: f64 = 4.0;
/// Exactly repeated readings (or timestamps) beyond this many frames are not data. Real noise
/// repeats all three axes of a reading rarely (a few % per frame for a coarse 10-bit part):
/// 16 in a row is below 1e-20.
pub const STUCK_RUN: u32 = 16;
/// No accelerometer's reading is this large in any unit (a 32-bit ADC tops at 4.3e9 counts);
/// a larger value is a corrupt number that parsed.
pub const MAX_ABS_READING: f64 = 1e12;
/// A reading more than this times the largest seen so far is not an acceleration (a sensor's
/// full scale is at most some tens of g, and a stream at rest reads about 1 g).
pub const ABSURD_FACTOR: f64 = 1e3;
/// A hold turned when its block means scatter this many normal-equivalent standard deviations
/// beyond its noise on some axis (see [`Tilt`]).
pub const TURN_Z: f64 = 3.0;
/// Block summaries kept per pose for the tilt measurement (pairs are merged beyond this).
const TILT_BLOCKS: usize = 64;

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

/// Why a still interval did not become a pose, for counting and for the refusal messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DiscardKind {
    /// Fewer than `min_hold_s` seconds of still samples.
    TooShort,
    /// Fewer than 8 samples (a very low rate).
    TooFewSamples,
    /// The pose's mean or variance is not a finite number.
    NotFinite,
    /// Still before any noise floor was learned (the first seconds of a stream).
    NoNoiseFloor,
    /// Its variance over the whole hold, once its slow tilt is taken out, exceeds the
    /// threshold (vibration).
    Noisy,
    /// A trend inside the hold. Not produced any more: a turn inside a hold goes with the
    /// pose and the fit corrects for it ([`Pose::tilt_cov`]); the kind stays so that status
    /// documents, metrics and refusals keep their keys.
    Creeping,
}

impl DiscardKind {
    /// Every reason, in the order refusals list them.
    pub const ALL: [DiscardKind; 6] = [
        DiscardKind::TooShort,
        DiscardKind::TooFewSamples,
        DiscardKind::NotFinite,
        DiscardKind::NoNoiseFloor,
        DiscardKind::Noisy,
        DiscardKind::Creeping,
    ];
}

/// Discarded holds by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct DiscardCounts {
    /// [`DiscardKind::TooShort`].
    pub too_short: u64,
    /// [`DiscardKind::TooFewSamples`].
    pub too_few_samples: u64,
    /// [`DiscardKind::NotFinite`].
    pub not_finite: u64,
    /// [`DiscardKind::NoNoiseFloor`].
    pub no_noise_floor: u64,
    /// [`DiscardKind::Noisy`].
    pub noisy: u64,
    /// [`DiscardKind::Creeping`].
    pub creeping: u64,
}

impl DiscardCounts {
    /// Count one more hold discarded for `k`.
    pub fn add(&mut self, k: DiscardKind) {
        *self.get_mut(k) += 1;
    }

    fn get_mut(&mut self, k: DiscardKind) -> &mut u64 {
        match k {
            DiscardKind::TooShort => &mut self.too_short,
            DiscardKind::TooFewSamples => &mut self.too_few_samples,
            DiscardKind::NotFinite => &mut self.not_finite,
            DiscardKind::NoNoiseFloor => &mut self.no_noise_floor,
            DiscardKind::Noisy => &mut self.noisy,
            DiscardKind::Creeping => &mut self.creeping,
        }
    }

    /// Holds discarded for `k`.
    pub fn get(&self, k: DiscardKind) -> u64 {
        let mut c = *self;
        *c.get_mut(k)
    }

    /// Holds discarded for any reason.
    pub fn total(&self) -> u64 {
        DiscardKind::ALL.iter().map(|&k| self.get(k)).sum()
    }
    /// One phrase per reason with a count, most common first, for a refusal:
    /// "11 holds were shorter than 1.2 s of stillness".
    pub fn phrases(&self, min_hold_s: f64) -> Vec<String> {
        let mut v: Vec<(u64, String)> = DiscardKind::ALL
            .iter()
            .filter(|&&k| self.get(k) > 0)
            .map(|&k| {
                let n = self.get(k);
                let (holds, were, had) = if n == 1 {
                    ("hold", "was", "had")
                } else {
                    ("holds", "were", "had")
                };
                let what = match k {
                    DiscardKind::TooShort => {
                        format!("{were} shorter than {min_hold_s:.1} s of stillness")
                    }
                    DiscardKind::TooFewSamples => {
                        format!("{had} fewer than {MIN_POSE_SAMPLES} samples")
                    }
                    DiscardKind::NotFinite => format!("{had} readings that are not numbers"),
                    DiscardKind::NoNoiseFloor => {
                        format!("{were} before the sensor's noise was learned")
                    }
                    DiscardKind::Noisy => {
                        format!("{were} too noisy over the whole hold (vibration)")
                    }
                    DiscardKind::Creeping => {
                        format!("kept turning (no steady part of {min_hold_s:.1} s)")
                    }
                };
                (n, format!("{n} {holds} {what}"))
            })
            .collect();
        v.sort_by_key(|e| std::cmp::Reverse(e.0));
        v.into_iter().map(|(_, p)| p).collect()
    }
}

/// Frames that never reached the detector's window, by why.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct FrameRejects {
    /// A NaN or infinite timestamp or reading.
    pub not_finite: u64,
    /// A reading beyond any accelerometer's range (a corrupt number that parsed).
    pub absurd: u64,
    /// The same reading repeated beyond [`STUCK_RUN`] frames.
    pub stuck: u64,
    /// The same timestamp repeated beyond [`STUCK_RUN`] frames.
    pub frozen_clock: u64,
}

impl FrameRejects {
    /// Frames rejected for any reason.
    pub fn total(&self) -> u64 {
        self.not_finite + self.absurd + self.stuck + self.frozen_clock
    }
}

/// What happened at a frame. `t_s` is stream time (s); `pose` the interval's pose so far
/// (`Captured`) or whole (`Final`); `reason` why, in words.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
#[allow(missing_docs)] // the fields are named in the type's documentation above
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
    Discarded {
        t_s: f64,
        reason: String,
        kind: DiscardKind,
    },
}

/// Where the detector is, for a status line.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum StillState {
    /// The window is busy.
    Moving,
    /// The window is quiet since `since_s`; the pose has no sample yet (delay line).
    Settling {
        /// Stream time (s) the window went quiet.
        since_s: f64,
    },
    /// The window is quiet since `since_s` and the pose spans `held_s`.
    Holding {
        /// Stream time (s) the window went quiet.
        since_s: f64,
        /// How long the pose spans so far (s).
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
    /// The sensor's temperature (°C), NaN when the stream carries none.
    temp_c: f64,
    /// Angular rate (rad/s), NaN when the frame carries none. It rides with the sample so that
    /// a pose's gyro mean is over exactly the samples its accelerometer mean is over, whatever
    /// the edge location cuts.
    gyro_rad_s: [f64; 3],
}

/// A run of consecutive pose samples, for measuring the turn inside a hold.
#[derive(Debug, Clone, Copy, Default)]
struct Block {
    t_first_s: f64,
    t_last_s: f64,
    n: u64,
    /// Sums of `x − centre` and `(x − centre)²` (centre of the pose).
    s1: [f64; 3],
    s2: [f64; 3],
    /// Sum of squared successive differences inside the block, and their count.
    q: [f64; 3],
    nq: u64,
    last: [f64; 3],
    /// Sum and count of the finite temperatures.
    st: f64,
    nt: u64,
    /// Sums of `ω − gyro centre` and its square over the samples with a finite angular rate,
    /// and their count (centred like the readings, so a large bias loses nothing to
    /// cancellation in the variance).
    gs1: [f64; 3],
    gs2: [f64; 3],
    ng: u64,
}

impl Block {
    fn add(&mut self, smp: &Sample, centre: &[f64; 3], gyro_centre: &[f64; 3]) {
        let (t, raw) = (smp.t_s, &smp.raw);
        if smp.temp_c.is_finite() {
            self.st += smp.temp_c;
            self.nt += 1;
        }
        let w = &smp.gyro_rad_s;
        if all_finite(0.0, w) {
            for i in 0..3 {
                let d = w[i] - gyro_centre[i];
                self.gs1[i] += d;
                self.gs2[i] += d * d;
            }
            self.ng += 1;
        }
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

    /// `self` followed by `b`.
    fn merged(&self, b: &Block) -> Block {
        let mut m = *self;
        if m.n == 0 {
            return *b;
        }
        if b.n == 0 {
            return m;
        }
        // The difference across the junction is not kept: `q` and `nq` cover the pairs
        // inside each block only.
        for i in 0..3 {
            m.s1[i] += b.s1[i];
            m.s2[i] += b.s2[i];
            m.q[i] += b.q[i];
        }
        m.nq += b.nq;
        m.st += b.st;
        m.nt += b.nt;
        for i in 0..3 {
            m.gs1[i] += b.gs1[i];
            m.gs2[i] += b.gs2[i];
        }
        m.ng += b.ng;
        m.n += b.n;
        m.t_last_s = b.t_last_s;
        m.last = b.last;
        m
    }
}

/// Running sums of one pose, centred on its first sample, with block summaries for the tilt
/// measurement (bounded: adjacent blocks merge pairwise when there are too many).
#[derive(Debug, Clone, Default)]
struct PoseAcc {
    centre: [f64; 3],
    /// The first finite angular rate of the pose (the gyro sums' centre).
    gyro_centre: [f64; 3],
    total: Block,
    blocks: Vec<Block>,
    block_s: f64,
}

impl PoseAcc {
    fn new(block_s: f64) -> Self {
        PoseAcc {
            block_s,
            blocks: Vec::with_capacity(TILT_BLOCKS + 1),
            ..PoseAcc::default()
        }
    }

    fn n(&self) -> u64 {
        self.total.n
    }

    #[inline(always)]
    fn add(&mut self, s: &Sample) {
        if self.total.n == 0 {
            self.centre = s.raw;
        }
        if self.total.ng == 0 && all_finite(0.0, &s.gyro_rad_s) {
            self.gyro_centre = s.gyro_rad_s;
        }
        let (c, gc) = (self.centre, self.gyro_centre);
        self.total.add(s, &c, &gc);
        let new_block = match self.blocks.last() {
            None => true,
            Some(b) => s.t_s - b.t_first_s >= self.block_s,
        };
        if new_block {
            if self.blocks.len() >= TILT_BLOCKS {
                // Merge pairs and double the block length: the memory stays bounded.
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
            self.blocks.push(Block::default());
        }
        if let Some(b) = self.blocks.last_mut() {
            b.add(s, &c, &gc);
        }
    }

    fn held_s(&self) -> f64 {
        if self.total.n == 0 {
            0.0
        } else {
            self.total.t_last_s - self.total.t_first_s
        }
    }

    fn pose_of(&self, b: &Block) -> Pose {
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

    fn pose(&self) -> Pose {
        self.pose_of(&self.total)
    }

    /// Successive-difference variance of the hold per axis (its own white-noise level).
    fn diff_level(b: &Block) -> [f64; 3] {
        std::array::from_fn(|i| {
            if b.nq > 0 {
                b.q[i] / (2.0 * b.nq as f64)
            } else {
                0.0
            }
        })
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
    /// Σ(Δx)² over the successive pairs inside the window.
    q: [f64; 3],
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
    /// The local noise level (variance per axis) of the last quiet window: the noise the
    /// edges of the current hold are judged against.
    quiet_level: [f64; 3],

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
    /// The floor with the quantisation noise (per axis), `None` until the floor is known.
    eff_floor: Option<[f64; 3]>,

    // Frames that are not data.
    rejects: FrameRejects,
    /// Largest |reading| accepted so far (0 until one is).
    span_max: f64,
    last_seen: Sample,
    same_reading_run: u32,
    same_time_run: u32,
    /// A stuck or frozen run ended: the next good frame restarts the stream.
    broken: bool,
}

impl StillDetector {
    /// A detector with no learned floor. Invalid config fields are replaced by their defaults
    /// (see [`StillConfig::validate`]).
    pub fn new(cfg: StillConfig) -> Self {
        let cfg = cfg.sanitised();
        StillDetector {
            delay_s: 1.5 * cfg.window_s + cfg.trim_s,
            ring: vec![Sample::default(); INITIAL_RING],
            mask: INITIAL_RING as u64 - 1,
            head: 0,
            win: 0,
            tail: 0,
            centre: [0.0; 3],
            s1: [0.0; 3],
            s2: [0.0; 3],
            q: [0.0; 3],
            removed_since_recentre: 0,
            warm_at_s: f64::INFINITY,
            t_last_s: f64::NAN,
            phase: Phase::Moving,
            pose_from_s: f64::INFINITY,
            capture_at_s: f64::INFINITY,
            acc: PoseAcc::new(cfg.window_s / 2.0),
            quiet_level: [0.0; 3],
            next_epoch_s: f64::NEG_INFINITY,
            epoch_var: [[0.0; 3]; FLOOR_BLOCK_WINDOWS],
            epoch_mean: [[0.0; 3]; FLOOR_BLOCK_WINDOWS],
            epochs: 0,
            floor: None,
            lsb: [f64::INFINITY; 3],
            lsb_scans: 0,
            eff_floor: None,
            rejects: FrameRejects::default(),
            span_max: 0.0,
            last_seen: Sample {
                t_s: f64::NAN,
                raw: [f64::NAN; 3],
                temp_c: f64::NAN,
                gyro_rad_s: [f64::NAN; 3],
            },
            same_reading_run: 0,
            same_time_run: 0,
            broken: false,
            cfg,
        }
    }

    /// The tuning it runs with.
    pub fn config(&self) -> &StillConfig {
        &self.cfg
    }

    /// Frames ignored because a timestamp or reading was not finite. Such a frame is skipped
    /// rather than treated as a break: one corrupt frame should not cost a long hold, and a
    /// garbage-but-finite frame is caught as motion anyway.
    pub fn rejected_frames(&self) -> u64 {
        self.rejects.not_finite
    }

    /// Every frame kept out of the window, by why (see the module documentation).
    pub fn frame_rejects(&self) -> FrameRejects {
        self.rejects
    }

    /// The latest frames all carried the same timestamp (a frozen clock): they are being
    /// rejected now, not only once.
    pub fn clock_frozen(&self) -> bool {
        self.same_time_run >= STUCK_RUN
    }

    /// Is this frame data? Counts it if not. Called before anything else looks at it.
    #[inline(always)]
    fn admit(&mut self, t: f64, x: &[f64; 3]) -> bool {
        if !all_finite(t, x) {
            self.rejects.not_finite += 1;
            return false;
        }
        let m = x[0].abs().max(x[1].abs()).max(x[2].abs());
        if !(m <= MAX_ABS_READING) || (self.span_max > 0.0 && m > ABSURD_FACTOR * self.span_max) {
            self.rejects.absurd += 1;
            return false;
        }
        if *x == self.last_seen.raw {
            self.same_reading_run += 1;
        } else {
            self.same_reading_run = 0;
        }
        if t == self.last_seen.t_s {
            self.same_time_run += 1;
        } else {
            self.same_time_run = 0;
        }
        self.last_seen = Sample {
            t_s: t,
            raw: *x,
            temp_c: f64::NAN,
            gyro_rad_s: [f64::NAN; 3],
        };
        if self.same_reading_run >= STUCK_RUN {
            self.rejects.stuck += 1;
            self.broken = true;
            return false;
        }
        if self.same_time_run >= STUCK_RUN {
            self.rejects.frozen_clock += 1;
            self.broken = true;
            return false;
        }
        if m > self.span_max {
            self.span_max = m;
        }
        true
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
        if !self.admit(t, &x) {
            return;
        }
        // NaN `t_last_s` (no previous frame) fails the test too and takes the cold path.
        let dt = t - self.t_last_s;
        if self.broken || !(dt >= 0.0 && dt <= self.cfg.window_s) {
            self.broken = false;
            self.restart(t, x, out);
        }
        self.t_last_s = t;

        if self.head - self.tail > self.mask {
            self.make_room(out);
        }
        let s = Sample {
            t_s: t,
            raw: x,
            temp_c: f.temp_c.unwrap_or(f64::NAN),
            gyro_rad_s: f.gyro_rad_s.unwrap_or([f64::NAN; 3]),
        };
        let has_prev = self.head > self.win;
        let prev = self.ring[(self.head.wrapping_sub(1) & self.mask) as usize].raw;
        self.ring[(self.head & self.mask) as usize] = s;
        self.head += 1;
        // The sums live in locals for the whole update and the test below: re-loading them
        // from `self` right after scalar stores defeats store forwarding and doubles the cost.
        let c = self.centre;
        let (mut s1, mut s2, mut q) = (self.s1, self.s2, self.q);
        for i in 0..3 {
            let d = x[i] - c[i];
            s1[i] += d;
            s2[i] += d * d;
        }
        if has_prev {
            for i in 0..3 {
                let d = x[i] - prev[i];
                q[i] += d * d;
            }
        }
        // Samples leaving the variance window (they stay in the delay line).
        let w_edge = t - self.cfg.window_s;
        while self.win < self.head {
            let old = self.ring[(self.win & self.mask) as usize];
            if old.t_s > w_edge {
                break;
            }
            let next = self.ring[((self.win + 1) & self.mask) as usize];
            for i in 0..3 {
                let d = old.raw[i] - c[i];
                s1[i] -= d;
                s2[i] -= d * d;
                let e = next.raw[i] - old.raw[i];
                q[i] -= e * e;
            }
            self.win += 1;
            self.removed_since_recentre += 1;
        }
        self.s1 = s1;
        self.s2 = s2;
        self.q = q;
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
            q = self.q;
        }

        if t < self.warm_at_s || n < MIN_WINDOW_SAMPLES {
            return;
        }
        let nf = n as f64;
        if t >= self.next_epoch_s {
            self.epoch(nf);
            self.next_epoch_s = t + self.cfg.window_s;
        }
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
        match (self.phase, busy) {
            (Phase::Moving, false) => {
                self.quiet_level = level;
                self.phase = Phase::Quiet { since_s: t };
                self.pose_from_s = self.locate_motion_end() + self.cfg.trim_s;
                self.capture_at_s = f64::INFINITY;
                self.acc = PoseAcc::new(self.cfg.window_s / 2.0);
                out.push(StillEvent::Still { t_s: t });
            }
            (Phase::Quiet { .. }, false) => self.quiet_level = level,
            (Phase::Quiet { .. }, true) => self.end_interval(t, true, out),
            _ => {}
        }
    }

    /// Samples per edge-location block: a tenth of the window, at least 3.
    fn edge_block(&self) -> u64 {
        ((self.head - self.win) / 10).max(3)
    }

    #[inline(always)]
    fn at(&self, j: u64) -> &[f64; 3] {
        &self.ring[(j & self.mask) as usize].raw
    }

    /// The window just turned quiet: where, among the buffered samples, the motion ended.
    /// Walks back from the newest samples comparing each block with the mean of everything
    /// after it; returns the time of the first sample after the last block that differs.
    #[cold]
    fn locate_motion_end(&self) -> f64 {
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
    fn flush_until_motion(&mut self, busy: bool, out: &mut Vec<StillEvent>) {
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
            let s = self.ring[(j & self.mask) as usize];
            if self.cfg.trim_s > 0.0 && s.t_s >= cut_s {
                break;
            }
            self.feed_pose(&s, out);
        }
        // Those samples are in the pose now (or dropped): nothing more joins it.
        self.pose_from_s = f64::INFINITY;
    }

    /// The noise level (variance per axis) the edges are judged against: the
    /// successive-difference variance of the still samples on the hold's side of the edge,
    /// clamped like a window's level. Motion on the other side cannot inflate it.
    fn edge_level(&self, q: &[f64; 3], pairs: f64) -> [f64; 3] {
        match (self.cfg.abs_threshold, self.eff_floor) {
            (Some(a), _) => [a / self.cfg.k; 3],
            (None, Some(fl)) => std::array::from_fn(|i| {
                let lv = if pairs > 0.0 { 0.5 * q[i] / pairs } else { 0.0 };
                lv.clamp(fl[i], LEVEL_SPAN * fl[i])
            }),
            (None, None) => self.quiet_level,
        }
    }

    /// The first frame after a start or a discontinuity (see [`StillDetector::push`]).
    #[cold]
    #[inline(never)]
    fn restart(&mut self, t: f64, x: [f64; 3], out: &mut Vec<StillEvent>) {
        if !self.t_last_s.is_nan() {
            self.end_interval(self.t_last_s, false, out);
            self.reset_window();
        }
        self.centre = x;
        self.warm_at_s = t + self.cfg.window_s;
        self.next_epoch_s = t + self.cfg.window_s;
    }

    /// End of stream: the interval in progress ends here, its pose is validated and reported.
    /// Of the samples still in the delay line, those before any located motion join the pose,
    /// except the last block. The learned floor is kept.
    pub fn finish(&mut self, out: &mut Vec<StillEvent>) {
        if !self.t_last_s.is_nan() {
            self.end_interval(self.t_last_s, false, out);
        }
        self.reset_window();
    }

    /// After a disconnect: forget the window and any hold in progress, silently — bytes on
    /// both sides of a gap must not make one pose. Keeps the learned noise floor, so the next
    /// hold does not wait for it. To keep a hold that had already reached `min_hold_s`, call
    /// [`StillDetector::finish`] first.
    pub fn reset_stream(&mut self) {
        self.phase = Phase::Moving;
        self.acc = PoseAcc::new(self.cfg.window_s / 2.0);
        self.reset_window();
    }

    /// Where it is now, for a status line.
    pub fn state(&self) -> StillState {
        match self.phase {
            Phase::Moving => StillState::Moving,
            Phase::Quiet { since_s, .. } if self.acc.n() == 0 => StillState::Settling { since_s },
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
            Phase::Quiet { .. } if self.acc.n() > 0 => Some(self.acc.pose()),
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
        let next = self.ring[((self.win + 1) & self.mask) as usize];
        let has_next = self.win + 1 < self.head;
        for i in 0..3 {
            let d = old.raw[i] - self.centre[i];
            self.s1[i] -= d;
            self.s2[i] -= d * d;
            if has_next {
                let e = next.raw[i] - old.raw[i];
                self.q[i] -= e * e;
            }
        }
        self.win += 1;
        self.removed_since_recentre += 1;
    }

    #[inline(always)]
    fn feed_pose(&mut self, s: &Sample, out: &mut Vec<StillEvent>) {
        if s.t_s >= self.pose_from_s {
            if self.acc.n() == 0 {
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

    /// Re-centre the window sums on its newest sample and recompute them exactly.
    #[cold]
    fn recentre(&mut self) {
        self.removed_since_recentre = 0;
        let (mut s1, mut s2, mut q) = ([0.0; 3], [0.0; 3], [0.0; 3]);
        if self.head == self.win {
            self.s1 = s1;
            self.s2 = s2;
            self.q = q;
            return;
        }
        let c = *self.at(self.head - 1);
        let mut prev: Option<[f64; 3]> = None;
        for j in self.win..self.head {
            let x = *self.at(j);
            for i in 0..3 {
                let d = x[i] - c[i];
                s1[i] += d;
                s2[i] += d * d;
                if let Some(p) = prev {
                    let e = x[i] - p[i];
                    q[i] += e * e;
                }
            }
            prev = Some(x);
        }
        self.centre = c;
        self.s1 = s1;
        self.s2 = s2;
        self.q = q;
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

    /// The quiet interval (if any) ends at `t_s`: locate the motion onset in the buffered
    /// samples, emit `Moving`, then `Final` or `Discarded`.
    fn end_interval(&mut self, t_s: f64, busy: bool, out: &mut Vec<StillEvent>) {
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

    fn too_short(&self, p: &Pose) -> bool {
        p.n == 0 || p.t_end_s < p.t_start_s + self.cfg.min_hold_s
    }

    /// A finished hold becomes a pose if it is long enough, consistent with the threshold
    /// known *now* (its variance over the whole hold at most `k ×` its own noise level, which
    /// also sees vibration the window cannot), with the turn inside it measured (see
    /// [`StillDetector::hold_pose`]).
    fn validate(&self, acc: &PoseAcc) -> Result<Pose, (DiscardKind, String)> {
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
    fn hold_threshold(&self, acc: &PoseAcc) -> Result<[f64; 3], (DiscardKind, String)> {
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
    fn hold_pose(&self, acc: &PoseAcc) -> Pose {
        let pose = acc.pose();
        Tilt::of(&acc.blocks, &pose).applied(pose)
    }

    fn reset_window(&mut self) {
        self.head = 0;
        self.win = 0;
        self.tail = 0;
        self.s1 = [0.0; 3];
        self.s2 = [0.0; 3];
        self.q = [0.0; 3];
        self.removed_since_recentre = 0;
        self.warm_at_s = f64::INFINITY;
        self.t_last_s = f64::NAN;
        self.epochs = 0;
        self.phase = Phase::Moving;
        self.pose_from_s = f64::INFINITY;
        self.capture_at_s = f64::INFINITY;
        self.acc = PoseAcc::new(self.cfg.window_s / 2.0);
    }
}

/// How a hold moved inside it: the covariance of its slow part (the scatter of the block
/// means beyond what the noise inside the blocks explains).
#[derive(Debug, Clone, Copy)]
struct Tilt {
    /// xx, yy, zz, xy, xz, yz (raw units², per sample), as [`Pose::tilt_cov`].
    cov: [f64; 6],
}

impl Tilt {
    fn of(blocks: &[Block], pose: &Pose) -> Tilt {
        let n: f64 = blocks.iter().map(|b| b.n as f64).sum();
        let within_dof: f64 = blocks.iter().map(|b| b.n as f64 - 1.0).sum();
        if blocks.len() < 2 || !(n > 0.0) {
            return Tilt { cov: [0.0; 6] };
        }
        let mean: [f64; 3] =
            std::array::from_fn(|i| blocks.iter().map(|b| b.s1[i]).sum::<f64>() / n);
        let dev = |b: &Block, i: usize| b.s1[i] / (b.n as f64).max(1.0) - mean[i];
        let between = |i: usize, j: usize| {
            blocks
                .iter()
                .map(|b| b.n as f64 * dev(b, i) * dev(b, j))
                .sum::<f64>()
                / n
        };
        // Σ n_b (m_b − m)² has expectation (blocks − 1) × the noise variance; the axes' noises
        // are independent, so the cross terms need no such correction.
        let within: [f64; 3] = std::array::from_fn(|i| {
            if within_dof > 0.0 {
                blocks
                    .iter()
                    .map(|b| (b.s2[i] - b.s1[i] * b.s1[i] / (b.n as f64).max(1.0)).max(0.0))
                    .sum::<f64>()
                    / within_dof
            } else {
                pose.var[i]
            }
        });
        let dof = blocks.len() as f64 - 1.0;
        // A hold turned only if its block means scatter beyond the noise on some axis (their
        // χ² by Wilson–Hilferty): otherwise the positive part of the noise would make every
        // hold a turning one, with a correction of a few 1e-8 of g.
        let wh = 2.0 / (9.0 * dof);
        let turned = (0..3).any(|i| {
            let chi2 = between(i, i) * n / within[i].max(1e-300);
            ((chi2 / dof).cbrt() - (1.0 - wh)) / wh.sqrt() > TURN_Z
        });
        if !turned {
            return Tilt { cov: [0.0; 6] };
        }
        let diag: [f64; 3] =
            std::array::from_fn(|i| (between(i, i) - dof * within[i] / n).max(0.0));
        let off = |i: usize, j: usize| {
            let bound = (diag[i] * diag[j]).sqrt();
            between(i, j).clamp(-bound, bound)
        };
        let cov = [diag[0], diag[1], diag[2], off(0, 1), off(0, 2), off(1, 2)];
        if cov.iter().all(|v| v.is_finite()) {
            Tilt { cov }
        } else {
            Tilt { cov: [0.0; 6] }
        }
    }

    /// `pose` carrying the turn, with the slow part taken out of its variance (what is left
    /// is the noise its weight should reflect).
    fn applied(&self, mut pose: Pose) -> Pose {
        pose.tilt_cov = self.cov;
        for i in 0..3 {
            pose.var[i] = (pose.var[i] - self.cov[i]).max(0.0);
        }
        pose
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
                    gyro_rad_s: None,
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
                // The first samples of a smooth turn may join while they are within noise
                // (the mean is checked below).
                .find(|h| p.t_start_s >= h.t0_s && p.t_end_s < h.t1_s + 0.05)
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

    /// Readings on an arc of a sphere (a device turning at a steady rate inside a hold): the
    /// mean sits inside by `R(1 − sinc(Δ/2))`, and the turn the pose carries puts it back on
    /// the sphere (`|x̄|² + tr C = R²`) to within a few percent of that shortfall.
    #[test]
    fn still_tilt_of_an_arc_puts_its_mean_back_on_the_sphere() {
        let (r, span_rad, rate_hz, hold_s) = (16384.0, 0.05, 100.0, 4.0);
        let mut acc = PoseAcc::new(0.25);
        let n = (hold_s * rate_hz) as usize;
        for k in 0..n {
            let a = span_rad * (k as f64 / (n - 1) as f64 - 0.5);
            acc.add(&Sample {
                t_s: k as f64 / rate_hz,
                raw: [r * a.sin(), 0.0, r * a.cos()],
                temp_c: f64::NAN,
                gyro_rad_s: [f64::NAN; 3],
            });
        }
        let pose = acc.pose();
        let norm2 = |m: &[f64; 3]| m.iter().map(|v| v * v).sum::<f64>();
        let shortfall = r - norm2(&pose.mean).sqrt();
        let expected = r * (1.0 - (span_rad / 2.0).sin() / (span_rad / 2.0));
        assert!(
            (shortfall - expected).abs() < 0.01 * expected,
            "{shortfall} vs {expected}"
        );
        let fixed = Tilt::of(&acc.blocks, &pose).applied(pose);
        let c = fixed.tilt_cov;
        let left = r - (norm2(&fixed.mean) + c[0] + c[1] + c[2]).sqrt();
        assert!(left.abs() < 0.05 * expected, "{left} of {expected} left");
        // The turn is about y: all of it in x and z, none in y.
        assert!(c[1] == 0.0 && c[3] == 0.0 && c[5] == 0.0, "{c:?}");
        assert!(fixed.var.iter().all(|v| *v < pose.var[0] * 0.05));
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

    /// A pose's gyro mean and variance are over exactly the samples of its reading mean (the
    /// edges located and cut alike): with a rate that ramps with time, any sample more or less
    /// would move the mean. A hold where one frame lacks the rate has no gyro; the others do.
    #[test]
    fn still_gyro_is_over_exactly_the_pose_samples() {
        let (segs, holds) = tour();
        let sim = simulate(Z, &segs, 100.0, 20.0, 12);
        let rate = |t: f64| [0.01 + 1e-3 * t, -0.02 + 3e-4 * (7.0 * t).sin(), 5e-4 * t];
        let mut frames = sim.frames.clone();
        for f in &mut frames {
            f.gyro_rad_s = Some(rate(f.t_s));
        }
        let poses = finals(&run(
            &mut StillDetector::new(StillConfig::default()),
            &frames,
        ));
        assert_eq!(poses.len(), holds);
        for p in &poses {
            let inside: Vec<[f64; 3]> = frames
                .iter()
                .filter(|f| f.t_s >= p.t_start_s && f.t_s <= p.t_end_s)
                .map(|f| rate(f.t_s))
                .collect();
            assert_eq!(inside.len() as u64, p.n);
            let n = inside.len() as f64;
            let (m, v) = p.gyro().expect("every sample had a rate");
            for i in 0..3 {
                let want = inside.iter().map(|w| w[i]).sum::<f64>() / n;
                let var = inside.iter().map(|w| (w[i] - want).powi(2)).sum::<f64>() / (n - 1.0);
                assert!((m[i] - want).abs() < 1e-14, "{m:?} vs {want}");
                assert!(
                    (v[i] - var).abs() <= 1e-9 * var.max(1e-300),
                    "{v:?} vs {var}"
                );
            }
        }
        // One frame without a rate in the second hold: that pose alone has no gyro.
        let mid = 0.5 * (poses[1].t_start_s + poses[1].t_end_s);
        if let Some(f) = frames.iter_mut().find(|f| f.t_s >= mid) {
            f.gyro_rad_s = None;
        }
        let again = finals(&run(
            &mut StillDetector::new(StillConfig::default()),
            &frames,
        ));
        assert_eq!(again.len(), holds);
        for (k, p) in again.iter().enumerate() {
            assert_eq!(p.gyro().is_some(), k != 1, "pose {k}");
            assert_eq!(p.mean, poses[k].mean, "the readings are untouched");
        }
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
        // Same intervals (edges within a few 50 Hz samples).
        for k in 0..holds {
            for r in 1..3 {
                assert!((all[r][k].t_start_s - all[0][k].t_start_s).abs() < 0.1);
                assert!((all[r][k].t_end_s - all[0][k].t_end_s).abs() < 0.1);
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
            // ending close to the knock: only what the data shows to be motion is dropped.
            check_against_truth(&poses, &sim, sigma);
            for p in &poses {
                for &(k0, k1) in &sim.knocks {
                    assert!(p.t_end_s < k0 || p.t_start_s > k1, "{p:?}");
                }
            }
            for (k, &(k0, _)) in sim.knocks.iter().enumerate() {
                assert!(poses[k].t_end_s > k0 - 0.1, "{:?} knock at {k0}", poses[k]);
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
        assert!(poses[0].t_end_s < 6.0 && poses[1].t_start_s >= 9.0);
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
        assert!(poses[0].t_end_s < 7.0 && poses[1].t_start_s >= 5.0);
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
        assert!(poses[0].t_start_s >= 5.0);
    }

    #[test]
    fn still_absolute_threshold_needs_no_learning() {
        let segs = [Seg::Hold { dur_s: 3.0 }];
        let sim = simulate(Z, &segs, 100.0, 20.0, 12);
        let cfg = StillConfig {
            abs_threshold: Some(9.0 * 400.0),
            ..StillConfig::default()
        };
        let fixed = finals(&run(&mut StillDetector::new(cfg), &sim.frames));
        assert_eq!(fixed.len(), 1);
        // With the learner, the first hold starts only once the floor is known, about four
        // windows into the stream (its start is then located up to the delay line back).
        let learned = finals(&run(
            &mut StillDetector::new(StillConfig::default()),
            &sim.frames,
        ));
        assert_eq!(learned.len(), 1);
        assert!(fixed[0].t_start_s < 0.6, "{fixed:?}");
        assert!(learned[0].t_start_s > 1.0, "{learned:?}");
    }

    #[test]
    fn still_short_hold_is_discarded_and_nan_frames_ignored() {
        let segs = [
            Seg::Hold { dur_s: 5.0 },
            Seg::Turn { to: X, dur_s: 1.0 },
            Seg::Hold { dur_s: 0.6 }, // quiet, but shorter than min_hold_s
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
                    gyro_rad_s: None,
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
                det.push(&Frame { t_s: ts, raw, temp_c: None, gyro_rad_s: None }, &mut out);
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
