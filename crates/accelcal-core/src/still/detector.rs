//! The detector that drives the window, the floor learner, the edges and the hold: its
//! state, its construction and the per-frame step.

use super::config::StillConfig;
use super::events::{StillEvent, StillState};
use super::floor::FLOOR_BLOCK_WINDOWS;
use super::hold::PoseAcc;
use super::rejects::FrameRejects;
use super::window::{Extra, Sample, INITIAL_RING, MIN_WINDOW_SAMPLES};
use crate::frame::Frame;
use crate::pose::Pose;

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Phase {
    Moving,
    /// Quiet since `since_s`.
    Quiet {
        since_s: f64,
    },
}

/// The stillness detector. See the module documentation for the method.
#[derive(Debug, Clone)]
pub struct StillDetector {
    pub(super) cfg: StillConfig,
    pub(super) delay_s: f64,

    // Ring of samples with monotonic indices: tail ≤ win ≤ head, head − tail ≤ ring.len().
    // [tail, win) is the delay line, [win, head) the variance window.
    pub(super) ring: Vec<Sample>,
    /// The temperature and angular rate of each ring slot: empty until a frame carries either
    /// (see [`Extra`]), then as long as `ring`.
    pub(super) extras: Vec<Extra>,
    pub(super) mask: u64,
    pub(super) head: u64,
    pub(super) win: u64,
    pub(super) tail: u64,

    pub(super) centre: [f64; 3],
    pub(super) s1: [f64; 3],
    pub(super) s2: [f64; 3],
    /// Σ(Δx)² over the successive pairs inside the window.
    pub(super) q: [f64; 3],
    pub(super) removed_since_recentre: u64,

    /// When the window, restarted at the last discontinuity, first spans `window_s`.
    pub(super) warm_at_s: f64,
    /// NaN before the first frame (and after a reset).
    pub(super) t_last_s: f64,

    pub(super) phase: Phase,
    /// Samples from this time on go into the pose; +∞ while moving (one compare per sample).
    pub(super) pose_from_s: f64,
    /// The pose reaches `min_hold_s` with the sample at this time; +∞ once captured.
    pub(super) capture_at_s: f64,
    pub(super) acc: PoseAcc,
    /// The local noise level (variance per axis) of the last quiet window: the noise the
    /// edges of the current hold are judged against.
    pub(super) quiet_level: [f64; 3],

    // Noise-floor learning.
    pub(super) next_epoch_s: f64,
    pub(super) epoch_var: [[f64; 3]; FLOOR_BLOCK_WINDOWS],
    pub(super) epoch_mean: [[f64; 3]; FLOOR_BLOCK_WINDOWS],
    pub(super) epochs: usize,
    pub(super) floor: Option<[f64; 3]>,
    /// Smallest non-zero step between consecutive samples seen per axis (scanned in the
    /// first windows and then every 16th, in `epoch`, off the hot path): the quantisation step of integer-count sensors.
    pub(super) lsb: [f64; 3],
    pub(super) lsb_scans: u64,
    /// The floor with the quantisation noise (per axis), `None` until the floor is known.
    pub(super) eff_floor: Option<[f64; 3]>,

    // Frames that are not data.
    pub(super) rejects: FrameRejects,
    /// Largest |reading| accepted so far (0 until one is).
    pub(super) span_max: f64,
    pub(super) last_seen: Sample,
    pub(super) same_reading_run: u32,
    pub(super) same_time_run: u32,
    /// A stuck or frozen run ended: the next good frame restarts the stream.
    pub(super) broken: bool,
}

impl StillDetector {
    /// A detector with no learned floor. Invalid config fields are replaced by their defaults
    /// (see [`StillConfig::validate`]).
    pub fn new(cfg: StillConfig) -> Self {
        let cfg = cfg.sanitised();
        StillDetector {
            delay_s: 1.5 * cfg.window_s + cfg.trim_s,
            ring: vec![Sample::default(); INITIAL_RING],
            extras: Vec::new(),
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

        let sums = self.slide(f, out);
        let n = self.head - self.win;
        if t < self.warm_at_s || n < MIN_WINDOW_SAMPLES {
            return;
        }
        let nf = n as f64;
        if t >= self.next_epoch_s {
            self.epoch(nf);
            self.next_epoch_s = t + self.cfg.window_s;
        }
        let (busy, level) = self.window_busy(nf, &sums);
        self.advance_phase(t, busy, level, out);
    }

    /// The window, judged `busy` or quiet at `t` with `level` its local noise level: a hold
    /// starts, goes on (its edges judged against the latest quiet level) or ends.
    #[inline(always)]
    fn advance_phase(&mut self, t: f64, busy: bool, level: [f64; 3], out: &mut Vec<StillEvent>) {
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

    /// The first frame after a start or a discontinuity (see [`StillDetector::push`]).
    #[cold]
    #[inline(never)]
    pub(super) fn restart(&mut self, t: f64, x: [f64; 3], out: &mut Vec<StillEvent>) {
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
}
