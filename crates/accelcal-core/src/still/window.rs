//! The sliding variance window: the ring of samples (the window and the delay line behind
//! it) and the centred sums kept over it.

use super::detector::{Phase, StillDetector};
use super::events::StillEvent;
use super::hold::PoseAcc;
use crate::frame::Frame;

/// Largest number of samples kept (window plus delay line). The ring starts at 1024 samples
/// and doubles when the rate needs it (the only allocations after `new`, a few at most);
/// 65 536 samples cover the default 1.25 s of window and delay up to 52 kHz. Beyond that the
/// oldest samples leave early, so the effective window (in seconds) shrinks, but memory stays
/// bounded however long or fast the stream: 2 MiB of times and readings, and 2 MiB more of
/// temperatures and angular rates where the stream carries them.
pub const MAX_RING_SAMPLES: usize = 1 << 16;

/// A window needs a few samples before its variance means anything.
pub(super) const MIN_WINDOW_SAMPLES: u64 = 4;
pub(super) const INITIAL_RING: usize = 1 << 10;
/// The window sums are recomputed exactly after this many window lengths of add/remove:
/// rarely enough to cost nothing, often enough that rounding cannot build up.
pub(super) const RECENTRE_WINDOWS: u64 = 8;

/// The window's running sums per axis, around the detector's centre `c`: `Σ(x − c)`,
/// `Σ(x − c)²` and `Σ(Δx)²` over its successive pairs.
#[derive(Debug, Clone, Copy)]
pub(super) struct WindowSums {
    pub(super) s1: [f64; 3],
    pub(super) s2: [f64; 3],
    pub(super) q: [f64; 3],
}

/// One sample in the ring: its time and reading, all the window and the edges look at.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Sample {
    pub(super) t_s: f64,
    pub(super) raw: [f64; 3],
}

/// What a sample carries besides its reading, in a ring of its own beside the readings
/// (same indices) that exists only once the stream has carried a temperature or an angular
/// rate: a stream of bare readings neither stores nor sums them. It rides with the sample so
/// that a pose's gyro mean is over exactly the samples its accelerometer mean is over,
/// whatever the edge location cuts.
#[derive(Debug, Clone, Copy)]
pub(super) struct Extra {
    /// The sensor's temperature (°C), NaN when the frame carries none.
    pub(super) temp_c: f64,
    /// Angular rate (rad/s), NaN when the frame carries none.
    pub(super) gyro_rad_s: [f64; 3],
}

impl Extra {
    /// A sample that carried neither.
    pub(super) const NONE: Extra = Extra {
        temp_c: f64::NAN,
        gyro_rad_s: [f64::NAN; 3],
    };
}

impl StillDetector {
    /// Store the frame as the newest sample and slide the window to end at it: the sums gain
    /// the sample and lose those older than `window_s` (which stay in the delay line), and the
    /// samples leaving the delay line join the pose, if one is being built. Returns the sums
    /// for the quiet test.
    #[inline(always)]
    pub(super) fn slide(&mut self, f: &Frame, out: &mut Vec<StillEvent>) -> WindowSums {
        let t = f.t_s;
        if self.head - self.tail > self.mask {
            self.make_room(out);
        }
        if f.temp_c.is_some() || f.gyro_rad_s.is_some() || !self.extras.is_empty() {
            self.store_extra(f);
        }
        let s = Sample { t_s: t, raw: f.raw };
        // The sums live in locals for the whole update and the test after it: re-loading them
        // from `self` right after scalar stores defeats store forwarding and doubles the cost.
        let sums = self.add_newest(s);
        let sums = self.drop_older_than(t - self.cfg.window_s, sums);
        self.s1 = sums.s1;
        self.s2 = sums.s2;
        self.q = sums.q;
        self.drain_delay_line(t - self.delay_s, out);
        let n = self.head - self.win;
        if self.removed_since_recentre >= RECENTRE_WINDOWS * n.max(16) {
            self.recentre();
            return WindowSums {
                s1: self.s1,
                s2: self.s2,
                q: self.q,
            };
        }
        sums
    }

    /// The frame's temperature and angular rate into the extras ring at the head, which is
    /// made (every slot empty) by the first frame that carries either.
    #[inline]
    fn store_extra(&mut self, f: &Frame) {
        if self.extras.len() != self.ring.len() {
            self.extras = vec![Extra::NONE; self.ring.len()];
        }
        self.extras[(self.head & self.mask) as usize] = Extra {
            temp_c: f.temp_c.unwrap_or(f64::NAN),
            gyro_rad_s: f.gyro_rad_s.unwrap_or([f64::NAN; 3]),
        };
    }

    /// Store `s` at the head of the ring; the window's sums with it added.
    #[inline(always)]
    fn add_newest(&mut self, s: Sample) -> WindowSums {
        let x = s.raw;
        let has_prev = self.head > self.win;
        let prev = self.ring[(self.head.wrapping_sub(1) & self.mask) as usize].raw;
        self.ring[(self.head & self.mask) as usize] = s;
        self.head += 1;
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
        WindowSums { s1, s2, q }
    }

    /// Samples at or before `w_edge` leave the variance window (they stay in the delay line):
    /// `sums` without them.
    #[inline(always)]
    fn drop_older_than(&mut self, w_edge: f64, sums: WindowSums) -> WindowSums {
        let c = self.centre;
        let WindowSums {
            mut s1,
            mut s2,
            mut q,
        } = sums;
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
        WindowSums { s1, s2, q }
    }

    /// Samples at or before `d_edge` leave the delay line: into the pose, if one is being
    /// built.
    #[inline(always)]
    fn drain_delay_line(&mut self, d_edge: f64, out: &mut Vec<StillEvent>) {
        while self.tail < self.win {
            if self.ring[(self.tail & self.mask) as usize].t_s > d_edge {
                break;
            }
            self.tail += 1;
            self.feed_pose(self.tail - 1, out);
        }
    }

    #[inline(always)]
    pub(super) fn at(&self, j: u64) -> &[f64; 3] {
        &self.ring[(j & self.mask) as usize].raw
    }

    #[inline(always)]
    pub(super) fn remove_from_window(&mut self, old: &Sample) {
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

    /// The ring is full: grow it up to [`MAX_RING_SAMPLES`], else push the oldest sample out
    /// early (through the window and the delay line).
    #[cold]
    pub(super) fn make_room(&mut self, out: &mut Vec<StillEvent>) {
        let len = self.ring.len();
        if len < MAX_RING_SAMPLES {
            let new_len = len * 2;
            let new_mask = new_len as u64 - 1;
            let mut ring = vec![Sample::default(); new_len];
            for i in self.tail..self.head {
                ring[(i & new_mask) as usize] = self.ring[(i & self.mask) as usize];
            }
            self.ring = ring;
            if !self.extras.is_empty() {
                let mut extras = vec![Extra::NONE; new_len];
                for i in self.tail..self.head {
                    extras[(i & new_mask) as usize] = self.extras[(i & self.mask) as usize];
                }
                self.extras = extras;
            }
            self.mask = new_mask;
            return;
        }
        let old = self.ring[(self.tail & self.mask) as usize];
        if self.tail == self.win {
            self.remove_from_window(&old);
        }
        self.tail += 1;
        self.feed_pose(self.tail - 1, out);
    }

    /// Re-centre the window sums on its newest sample and recompute them exactly.
    #[cold]
    pub(super) fn recentre(&mut self) {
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

    pub(super) fn reset_window(&mut self) {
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
