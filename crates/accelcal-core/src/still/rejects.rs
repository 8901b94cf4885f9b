//! Frames that are not data: the admission check every frame passes first, and the counts
//! of those kept out.

use super::detector::StillDetector;
use super::window::Sample;
use serde::{Deserialize, Serialize};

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

/// `v − v` is 0 for a finite value and NaN otherwise: one compare and branch for all four.
#[allow(clippy::eq_op)]
#[inline(always)]
pub(super) fn all_finite(t: f64, x: &[f64; 3]) -> bool {
    (t - t) + (x[0] - x[0]) + (x[1] - x[1]) + (x[2] - x[2]) == 0.0
}

impl StillDetector {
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
    pub(super) fn admit(&mut self, t: f64, x: &[f64; 3]) -> bool {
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
        self.last_seen = Sample { t_s: t, raw: *x };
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
}
