//! What clients are told is on disk: events from a change of the pose set onwards wait for
//! the state write holding it.

use super::{Daemon, Unit};
use crate::io::state::StateFile;
use crate::pipeline::Event;
use crate::pose::Pose;
use std::collections::VecDeque;

/// The state writes in flight and what waits for them.
#[derive(Default)]
pub(super) struct StateGate {
    /// Pose count of each queued state write, by sequence number, until it is settled.
    pub(super) state_counts: VecDeque<(u64, usize)>,
    /// Poses in the last state write that reached the disk.
    pub(super) saved_count: usize,
    /// The pose set last handed to the state writer.
    pub(super) queued_poses: Option<Vec<Pose>>,
    /// Events waiting for the state write with that sequence number, with the unit each is
    /// about.
    pub(super) held: VecDeque<(u64, Event, Unit)>,
    /// The last write that settled by failing (a full disk), with its pose count: its retry
    /// may succeed later, with no newer write to count it.
    pub(super) failed: Option<(u64, usize)>,
}

impl Daemon {
    /// Hands the pose set to the state writer if it changed; returns the write's number.
    pub(super) fn save_state(&mut self) -> Option<u64> {
        let poses = self.core.poses();
        if self.gate.queued_poses.as_deref() == Some(poses) {
            return None;
        }
        self.gate.queued_poses = Some(poses.to_vec());
        let mut s = StateFile::new(
            self.device.clone(),
            self.core.config().format.clone(),
            poses.to_vec(),
        );
        s.phone = self.phone_resume.point();
        s.unit = serde_json::to_value(self.rig.calibration()).ok();
        let seq = self.state.set(s.to_json());
        self.gate.state_counts.push_back((seq, poses.len()));
        Some(seq)
    }

    /// The state writer made progress: update the saved count and problems, release events.
    pub(super) fn on_saved(&mut self) {
        let o = self.state_outcome.borrow_and_update().clone();
        if let Some((seq, n)) = self.gate.failed {
            if seq <= o.ok {
                self.gate.saved_count = n;
                self.gate.failed = None;
            }
        }
        while let Some(&(seq, n)) = self.gate.state_counts.front() {
            if seq > o.settled {
                break;
            }
            if seq <= o.ok {
                self.gate.saved_count = n;
            } else {
                self.gate.failed = Some((seq, n));
            }
            self.gate.state_counts.pop_front();
        }
        let was = self.problems.len();
        self.problems.retain(|p| !p.starts_with("state not saved"));
        if let Some(e) = &o.error {
            self.problems.push(format!(
                "state not saved ({}: {e}); {} poses on disk",
                self.state.path().display(),
                self.gate.saved_count
            ));
        }
        let changed = was != self.problems.len() || o.error.is_some();
        let before = self.gate.held.len();
        self.release_saved();
        if changed && before == self.gate.held.len() {
            // No held status carries the news: send one.
            self.announce(Event::Status(Box::new(self.core.status())));
        }
    }

    pub(super) fn release_saved(&mut self) {
        let settled = self.state_outcome.borrow().settled;
        while self
            .gate
            .held
            .front()
            .is_some_and(|(seq, _, _)| *seq <= settled)
        {
            if let Some((_, e, d)) = self.gate.held.pop_front() {
                self.announce_for(e, &d);
            }
        }
    }

    pub(super) fn release_all(&mut self) {
        while let Some((_, e, d)) = self.gate.held.pop_front() {
            self.announce_for(e, &d);
        }
    }
}
