//! The resume point: how far a phone's buffers were handed to the core, saved by the daemon so
//! that a restart continues after it instead of taking the whole buffer twice.

use crate::frame::Frame;
use serde::{Deserialize, Serialize};

/// How far a phone's buffers have been read, as the daemon's state file keeps it: a restart
/// asks for the samples after `after_t_s` instead of the whole buffer again (whose samples
/// are already in the saved poses, and would come twice).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Resume {
    /// `status.session` of the experiment the time belongs to (`None`: the app sends none).
    pub session: Option<String>,
    /// Every sample up to this experiment time (s) was handed to the core.
    pub after_t_s: f64,
}

/// The daemon's side of [`Resume`]: the phone's session and the time of the last sample fed
/// to the core, for the next state write.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ResumeTracker {
    session: Option<String>,
    after_t_s: Option<f64>,
}

impl ResumeTracker {
    /// From the state file's resume point (`None`: read the phone from the start).
    pub fn from_saved(r: Option<Resume>) -> ResumeTracker {
        match r {
            Some(r) => ResumeTracker {
                session: r.session,
                after_t_s: Some(r.after_t_s).filter(|t| t.is_finite()),
            },
            None => ResumeTracker::default(),
        }
    }

    /// The poller's session: another one starts its time over, so the point is forgotten.
    pub fn session(&mut self, session: Option<String>) {
        if session != self.session {
            self.session = session;
            self.after_t_s = None;
        }
    }

    /// Frames about to be fed to the core (in time order, as the poller hands them out).
    pub fn frames(&mut self, frames: &[Frame]) {
        if let Some(f) = frames.last() {
            self.after_t_s = Some(f.t_s);
        }
    }

    /// What to save; `None` before the first sample.
    pub fn point(&self) -> Option<Resume> {
        Some(Resume {
            session: self.session.clone(),
            after_t_s: self.after_t_s?,
        })
    }
}
