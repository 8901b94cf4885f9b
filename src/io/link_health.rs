//! Whether a connected device is really sending: the wall-clock facts the core cannot know
//! (it has no clock). A port that opens and stays silent, or that delivers bytes no decoder
//! turns into frames (a wrong baud rate), looks exactly like a device lying still to the core;
//! the session and the daemon ask this instead of pretending that a person is turning it.

use std::time::{Duration, Instant};

/// Silence this long after connecting (or after the last byte) is "no data".
pub const SILENT_AFTER: Duration = Duration::from_secs(3);
/// Bytes without a single frame for this long (and at least [`GARBAGE_MIN_BYTES`]) is
/// "bytes but no frames".
pub const GARBAGE_AFTER: Duration = Duration::from_secs(2);
/// Fewer bytes than this may be a device's greeting, not a stream.
pub const GARBAGE_MIN_BYTES: u64 = 256;

/// What is wrong with a connected link, if anything.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkProblem {
    /// Connected, and nothing has arrived for `for_s` seconds.
    Silent { for_s: f64 },
    /// Bytes arrive but none decodes into a frame.
    NoFrames { bytes: u64 },
}

impl LinkProblem {
    /// The line a person or a log reads, naming the next step.
    pub fn describe(&self, source: &str) -> String {
        match self {
            LinkProblem::Silent { for_s } => format!(
                "no data from {source} for {for_s:.0} s — is the device on and streaming? \
                 Check the cable and the baud rate (`accelcal probe {source}` shows what arrives)"
            ),
            LinkProblem::NoFrames { bytes } => format!(
                "bytes but no frames from {source} ({bytes} bytes) — check the baud rate and the \
                 format (`accelcal probe {source}` shows what arrives)"
            ),
        }
    }
}

/// The link's history since it last connected.
#[derive(Debug, Clone, Default)]
pub struct LinkHealth {
    connected_at: Option<Instant>,
    last_byte_at: Option<Instant>,
    first_byte_at: Option<Instant>,
    bytes: u64,
    /// Frames decoded before this connection (the decoder's counter is cumulative).
    frames_before: u64,
    /// Some frame has ever been decoded in this run.
    ever_frames: bool,
    /// Frame-shaped input (a phone) has arrived since the link connected.
    ever_frames_now: bool,
}

impl LinkHealth {
    /// The link opened at `now`; `frames` is the decoder's cumulative frame count.
    pub fn connected(&mut self, now: Instant, frames: u64) {
        *self = LinkHealth {
            connected_at: Some(now),
            frames_before: frames,
            ever_frames: self.ever_frames,
            ..LinkHealth::default()
        };
    }

    /// The link closed: nothing is expected until it opens again.
    pub fn disconnected(&mut self) {
        self.connected_at = None;
    }

    /// `n` bytes arrived at `now`.
    pub fn bytes(&mut self, n: usize, now: Instant) {
        if n == 0 {
            return;
        }
        self.bytes += n as u64;
        self.last_byte_at = Some(now);
        self.first_byte_at.get_or_insert(now);
    }

    /// A frame-shaped input (a phone's samples) arrived: the link is fine.
    pub fn frames_arrived(&mut self, now: Instant) {
        self.ever_frames = true;
        self.ever_frames_now = true;
        self.last_byte_at = Some(now);
        self.first_byte_at.get_or_insert(now);
    }

    /// Whether a frame has been decoded since the link last connected: the device is heard.
    pub fn heard(&self, frames: u64) -> bool {
        self.connected_at.is_some() && (frames > self.frames_before || self.ever_frames_now)
    }

    /// Whether any frame was ever decoded in this run (for an end-of-session summary).
    pub fn ever_frames(&self) -> bool {
        self.ever_frames
    }

    /// What is wrong at `now`, given the decoder's cumulative frame count.
    pub fn problem(&mut self, now: Instant, frames: u64) -> Option<LinkProblem> {
        let since = self.connected_at?;
        let decoded = frames > self.frames_before || self.ever_frames_now;
        if decoded {
            self.ever_frames = true;
        }
        let quiet_since = self.last_byte_at.unwrap_or(since);
        let quiet = now.saturating_duration_since(quiet_since);
        if quiet >= SILENT_AFTER {
            return Some(LinkProblem::Silent {
                for_s: quiet.as_secs_f64(),
            });
        }
        let garbage_for = self
            .first_byte_at
            .map_or(Duration::ZERO, |t| now.saturating_duration_since(t));
        if !decoded && self.bytes >= GARBAGE_MIN_BYTES && garbage_for >= GARBAGE_AFTER {
            return Some(LinkProblem::NoFrames { bytes: self.bytes });
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn silence_then_garbage_then_frames() {
        let t0 = Instant::now();
        let at = |s: f64| t0 + Duration::from_secs_f64(s);
        let mut h = LinkHealth::default();
        assert_eq!(
            h.problem(at(10.0), 0),
            None,
            "not connected: nothing expected"
        );
        h.connected(t0, 0);
        assert_eq!(h.problem(at(2.9), 0), None);
        assert_eq!(
            h.problem(at(3.0), 0),
            Some(LinkProblem::Silent { for_s: 3.0 })
        );
        h.bytes(100, at(3.5));
        assert_eq!(h.problem(at(6.0), 0), None, "a greeting is not garbage");
        h.bytes(4000, at(6.0));
        assert_eq!(h.problem(at(5.4), 0), None, "bytes for less than 2 s");
        assert_eq!(
            h.problem(at(6.0), 0),
            Some(LinkProblem::NoFrames { bytes: 4100 })
        );
        assert!(!h.ever_frames());
        assert!(!h.heard(0));
        assert_eq!(h.problem(at(6.0), 7), None, "frames decode");
        assert!(h.heard(7));
        assert!(h.ever_frames());
        h.connected(at(7.0), 7);
        assert_eq!(h.problem(at(8.0), 7), None);
        assert!(h.ever_frames(), "kept across a reconnection");
        assert!(!h.heard(7), "not heard again yet");
        h.disconnected();
        assert_eq!(h.problem(at(100.0), 7), None);
    }

    #[test]
    fn lines_name_the_port_and_the_next_step() {
        let l = LinkProblem::Silent { for_s: 5.2 }.describe("/dev/ttyACM0");
        assert!(l.starts_with("no data from /dev/ttyACM0 for 5 s"), "{l}");
        assert!(l.contains("accelcal probe /dev/ttyACM0"), "{l}");
        let l = LinkProblem::NoFrames { bytes: 9000 }.describe("/dev/ttyACM0");
        assert!(l.contains("check the baud rate"), "{l}");
    }
}
