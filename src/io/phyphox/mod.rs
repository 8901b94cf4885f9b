//! A phone running phyphox as a live input, over its "remote access" HTTP interface.
//!
//! The phone is the server; this is a client that polls `/get` for the samples recorded since
//! the last timestamp it received. The samples carry the phone's own experiment time, so they
//! go to the core as [`Frame`]s and the deterministic core works unchanged: the same samples
//! give the same poses whether they come live, from a recording or from a replay.
//!
//! The parts:
//! - `reply` ([`parse_config`], [`parse_meta`], [`parse_get`]): which buffers hold the
//!   accelerometer (from `/config`), or a refusal naming the experiment to open when gravity
//!   has been removed; the phone's identity; the samples of one `/get`;
//! - `poll_state` ([`PollState`]): the threshold `T` and the experiment session, pure and
//!   deterministic (a reply in, frames out) — it is what guarantees that no sample is lost or
//!   repeated;
//! - `resume` ([`Resume`], [`ResumeTracker`]): how far the buffers were read, kept in the
//!   daemon's state file so a restart asks only for what came after;
//! - `http` ([`Phone`]): one HTTP connection's worth of requests (`ureq`, plain HTTP,
//!   `Connection: close`, a timeout on every request);
//! - `poller` ([`run`]): the polling loop with reconnection, for the daemon's input task and
//!   the session's reader thread alike.
//!
//! Facts about the protocol are from phyphox's sources (`RemoteServer.java`, the
//! "Remote-interface communication" wiki page); see the README's "With a phone".

mod http;
mod poll_state;
mod poller;
mod reply;
mod resume;
#[cfg(test)]
mod tests;

use crate::frame::Frame;
use std::time::Duration;

pub use http::Phone;
pub use poll_state::{PollState, Polled};
pub use poller::{run, spawn_thread, PhoneMsg, PollStats};
pub use reply::{parse_config, parse_get, parse_meta, Buffers, GetReply, Identity};
pub use resume::{Resume, ResumeTracker};

/// Everything the poller needs, from `[input]` or the session's flags.
#[derive(Debug, Clone, PartialEq)]
pub struct PhoneSpec {
    /// `http://PHONE:8080` (a trailing `/` is ignored).
    pub url: String,
    /// Time between the starts of two `/get` requests.
    pub poll_interval: Duration,
    /// Longest a single request may take before the phone counts as not reachable.
    pub timeout: Duration,
    /// Send `/control?cmd=start` when the experiment is not measuring.
    pub autostart: bool,
    /// Longest wait between reconnection attempts (the daemon's `reconnect_max_s`).
    pub reconnect_max: Duration,
    /// Where a previous run of the daemon stopped reading (its state file): the first poll
    /// checks that the phone's buffers are still the same ones and resumes after it.
    pub resume: Option<Resume>,
}

impl PhoneSpec {
    pub fn new(url: &str) -> PhoneSpec {
        PhoneSpec {
            url: url.trim_end_matches('/').to_string(),
            poll_interval: DEFAULT_POLL_INTERVAL,
            timeout: DEFAULT_TIMEOUT,
            autostart: false,
            reconnect_max: Duration::from_millis(500),
            resume: None,
        }
    }
}

/// Ten polls a second: at 100 Hz about ten samples per reply, and a hold's progress on the
/// screen lags the phone by at most a tenth of a second.
pub const DEFAULT_POLL_INTERVAL: Duration = Duration::from_millis(100);
/// A phone on a busy Wi-Fi answers within tens of milliseconds; two seconds without an answer
/// means it went to sleep, left the network or the app lost the foreground.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(2);
const FIRST_RETRY: Duration = Duration::from_millis(50);
/// With `autostart`, how often `/control?cmd=start` is repeated while the phone stays paused.
const AUTOSTART_EVERY: Duration = Duration::from_secs(1);
/// The most one reply may hold: about two minutes of the fastest phone accelerometer phyphox
/// reads (500 Hz with Android's high-sampling-rate permission; four buffers of numbers of
/// about 13 bytes each, `-9.8066502E0,`: 26 kB/s, 3.4 MB in 130 s) — far more than one poll
/// (0.1 s, 3 kB) or the catch-up after a Wi-Fi hiccup, and, parsed, a small part of the
/// daemon's 64 MiB memory budget. The body is read incrementally and refused once past it.
pub const MAX_REPLY_BYTES: u64 = 4 << 20;

/// The experiment phyphox must run for a calibration.
pub const EXPERIMENT_WITH_G: &str = "Acceleration with g";

/// The poller's settings from `[input]`, when the input is a phone.
pub fn spec_from_input(i: &crate::config::Input) -> Option<PhoneSpec> {
    let url = i.phyphox.as_deref()?;
    let mut s = PhoneSpec::new(url);
    if let Some(p) = i.poll_interval_s {
        s.poll_interval = Duration::from_secs_f64(p);
    }
    if let Some(t) = i.phyphox_timeout_s {
        s.timeout = Duration::from_secs_f64(t);
    }
    s.autostart = i.autostart;
    s.reconnect_max = Duration::from_secs_f64(i.reconnect_max_s.clamp(0.01, 1.0));
    Some(s)
}

/// Why the phone gives no samples.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PhoneError {
    /// No answer, a refused connection, a timeout, an HTTP error.
    #[error("phone not reachable: {0}")]
    Unreachable(String),
    /// The experiment running on the phone cannot calibrate.
    #[error("{0}")]
    WrongExperiment(String),
    /// An answer that is not what phyphox sends.
    #[error("phone not reachable: {what} answered something phyphox does not send: {why}")]
    Protocol { what: &'static str, why: String },
    /// A reply over [`MAX_REPLY_BYTES`]: refused unread. Asking again would only get a
    /// longer one, so the poller goes on from the phone's latest sample
    /// ([`PollState::skip_to_latest`]).
    #[error(
        "phone not reachable: {url} sent a reply over the {} MiB cap of one reply (about two \
         minutes of a 500 Hz accelerometer); refused, retrying from the phone's latest sample \
         (the ones before it are skipped); if this is not the phone, give the address the app \
         shows",
        MAX_REPLY_BYTES >> 20
    )]
    TooLarge { url: String },
}

fn protocol(what: &'static str, why: impl Into<String>) -> PhoneError {
    PhoneError::Protocol {
        what,
        why: why.into(),
    }
}

/// A frame as a `t,x,y,z` text line that the text decoder reads back to the same doubles
/// (`{}` prints the shortest round-trip decimal): the daemon's recording of a phone replays
/// to the same poses.
pub fn frame_line(f: &Frame) -> String {
    format!("{},{},{},{}\n", f.t_s, f.raw[0], f.raw[1], f.raw[2])
}
