//! What the detector reports: its events, its state for a status line, and why a hold
//! did not become a pose.

use super::hold::MIN_POSE_SAMPLES;
use crate::pose::Pose;
use serde::{Deserialize, Serialize};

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
