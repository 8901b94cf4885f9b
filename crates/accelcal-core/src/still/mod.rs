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

mod config;
mod detector;
mod edges;
mod events;
mod floor;
mod hold;
mod rejects;
mod threshold;
mod turn;
mod window;

pub use config::StillConfig;
pub use detector::StillDetector;
pub use edges::EDGE_Z;
pub use events::{DiscardCounts, DiscardKind, StillEvent, StillState};
pub use floor::LEVEL_SPAN;
pub use rejects::{FrameRejects, ABSURD_FACTOR, MAX_ABS_READING, STUCK_RUN};
pub use turn::TURN_Z;
pub use window::MAX_RING_SAMPLES;

#[cfg(test)]
mod tests;
