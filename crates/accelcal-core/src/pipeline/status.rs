//! Where the calibration stands and what to do next: the state, the coverage, the
//! suggested directions and the hints about the input.

use super::{CalState, Core, Status, Suggestion};
use crate::decode::FormatSpec;
use crate::fit;
use crate::pose::Pose;
use crate::poses::{Coverage, PoseSet};

/// How many suggestions a status carries: every missing reference direction, best first.
const SUGGESTIONS: usize = 26;

/// Bytes without a single decoded frame after which the status says what they look like.
pub const HINT_AFTER_BYTES: u64 = 4096;

impl Core {
    /// What is probably wrong with the input, in words, from the bytes and frames alone:
    /// bytes but no frame (and what the bytes look like), a clock that does not advance.
    pub fn hints(&self) -> Vec<String> {
        let mut h = Vec::new();
        if self.bytes_since_frame >= HINT_AFTER_BYTES {
            let is_text = matches!(self.cfg.format, FormatSpec::Text(_));
            let what = match (crate::decode::sniff(&self.tail), is_text) {
                (Some("mavlink"), _) => match &self.cfg.format {
                    FormatSpec::Mavlink(m) => format!(
                        "MAVLink frames, but no {} passing the filters; does the flight \
                         controller stream it (it may need a heartbeat and a \
                         SET_MESSAGE_INTERVAL request), and are id/sysid/compid right?",
                        m.message.name()
                    ),
                    _ => "bytes look like MAVLink frames; format = \"mavlink\"?".to_string(),
                },
                (Some("witmotion"), true) => {
                    "bytes look like WitMotion frames; format = \"witmotion\"?".to_string()
                }
                (Some("text"), false) => {
                    "bytes look like text lines; format = \"text\" with columns?".to_string()
                }
                (Some(v @ ("xsens" | "vectornav" | "mip")), _) => {
                    format!("bytes look like {v} frames; format = \"{v}\"?")
                }
                (Some("text"), true) => {
                    "text lines that do not match columns (field count or numbers); check \
                     columns and label"
                        .to_string()
                }
                _ => "the bytes look like neither text lines nor WitMotion frames; check the \
                      baud rate and format"
                    .to_string(),
            };
            h.push(format!(
                "over {HINT_AFTER_BYTES} bytes and no decoded frame: {what}"
            ));
        }
        // Only while nothing comes of the stream: a clock that looks odd but gives poses is
        // not wrong enough to say so.
        if self.set.poses().is_empty() {
            h.extend(self.clock.hint());
        }
        if self.detector.clock_frozen() {
            h.push(format!(
                "timestamps do not advance (t stuck at {} s): frames are rejected; is the \
                 device's clock running, and is the right column t?",
                self.last_t_s
            ));
        }
        h
    }

    /// Where the calibration stands.
    pub fn state(&self) -> CalState {
        match &self.fit_event {
            Some(e) if self.refused.is_none() => e.state,
            _ => CalState::Waiting,
        }
    }

    /// The coverage of the 26 reference directions as a person holding the device sees it:
    /// the pose set plus `held`, a pose captured (a
    /// [`PoseAction::Captured`](super::PoseAction::Captured) event) whose hold has not ended
    /// yet — it is final in all but its last samples, and a screen that waited for the hold to
    /// end would show it one pose late.
    pub fn coverage_with(&self, held: Option<&Pose>) -> Coverage {
        let dir = self.directions();
        match held {
            None => self.set.coverage(&dir),
            Some(h) => {
                let mut poses = self.set.poses().to_vec();
                poses.push(*h);
                PoseSet::from_poses_with(super::thermal::effective_poses_config(&self.cfg), poses)
                    .coverage(&dir)
            }
        }
    }

    /// Where the calibration stands, and what to do next.
    pub fn status(&self) -> Status {
        let dir = self.directions();
        let cov = self.set.coverage(&dir);
        let mut next: Vec<Suggestion> = match &self.fit {
            Some(f) => {
                // Every direction covered and the targets still not met (a rig's tight
                // targets): ask again where a second pose helps most. A re-take lands a degree
                // or more from the first (a hand, a fixture's play) and counts as a pose of its
                // own; one within `same_deg` is averaged with it.
                let again = cov.missing.is_empty() && self.state() != CalState::Converged;
                let cands: Vec<(&[f64; 3], String)> = if again {
                    cov.covered
                        .iter()
                        .map(|c| (&c.dir, format!("{} (again)", c.name)))
                        .collect()
                } else {
                    cov.missing
                        .iter()
                        .map(|m| (&m.dir, m.name.clone()))
                        .collect()
                };
                let dirs: Vec<[f64; 3]> = cands.iter().map(|(d, _)| **d).collect();
                let gains = fit::expected_gain(f, &dirs, &self.cfg.targets.in_units_of(&f.params));
                cands
                    .into_iter()
                    .zip(gains)
                    .map(|((dir, name), gain)| Suggestion {
                        dir: *dir,
                        name,
                        gain,
                    })
                    .collect()
            }
            // Before a fit: the precomputed design order (`fit::design_order`), skipping what
            // is covered. No gain is known yet.
            None => {
                let refs = crate::poses::reference_directions();
                let mut v: Vec<(usize, Suggestion)> = cov
                    .missing
                    .iter()
                    .map(|m| {
                        let same = |r: &[f64; 3]| {
                            r[0] * m.dir[0] + r[1] * m.dir[1] + r[2] * m.dir[2] > 1.0 - 1e-9
                        };
                        let rank = refs
                            .iter()
                            .position(same)
                            .and_then(|i| self.design_rank.get(i).copied())
                            .unwrap_or(usize::MAX);
                        (
                            rank,
                            Suggestion {
                                dir: m.dir,
                                name: m.name.clone(),
                                gain: 0.0,
                            },
                        )
                    })
                    .collect();
                v.sort_by_key(|(rank, _)| *rank);
                v.into_iter().map(|(_, s)| s).collect()
            }
        };
        next.sort_by(|a, b| b.gain.total_cmp(&a.gain));
        next.truncate(SUGGESTIONS);
        Status {
            t_s: self.last_t_s,
            state: self.state(),
            poses: self.set.len(),
            min_poses: self.min_poses(),
            covered: cov.covered.iter().map(|c| c.name.clone()).collect(),
            missing: cov.missing.iter().map(|c| c.name.clone()).collect(),
            spread: cov.spread,
            next,
            decode: self.decode_stats(),
            spikes: self.spikes,
            rejected_frames: self.detector.frame_rejects(),
            discarded_holds: self.discarded,
            refused: self.refused.clone(),
            held_poses: self.held.len(),
            hints: self.hints(),
            connection: None,
        }
    }
}
