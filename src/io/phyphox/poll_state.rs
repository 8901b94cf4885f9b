//! Which samples have been received: the threshold `T` each `/get` asks after, the experiment
//! session, and what a reply gave. Pure, so the no-loss, no-duplicate property is tested
//! without a phone.

use super::reply::{Buffers, GetReply};
use super::resume::Resume;
use super::MAX_REPLY_BYTES;
use crate::frame::Frame;

/// Percent-encodes everything but RFC 3986's unreserved characters.
fn url_encode(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for b in s.bytes() {
        if b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.' | b'~') {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

/// What one reply gave.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Polled {
    pub frames: Vec<Frame>,
    /// Samples with a `null` (non-finite) time or axis: skipped, counted.
    pub nulls: u64,
    /// Samples at or before the threshold (a server that repeats the last one): skipped.
    pub repeated: u64,
    /// The experiment was reloaded on the phone: its time starts over, `T` was reset and this
    /// reply's data (filtered by the old `T`) was dropped; the next poll asks for everything.
    pub restarted: bool,
    /// `status.measuring` (true when the reply does not say).
    pub measuring: bool,
    /// The answer to a resume check: kept or dropped, in words for the log.
    pub resumed: Option<String>,
}

/// The threshold `T` and the experiment session: which samples have been received.
///
/// Deterministic and without I/O, so that the no-loss, no-duplicate property is a property of
/// this type: `T` only ever advances to the time of a sample that was handed out, every
/// sample after `T` is asked for again until it arrives, and a reply whose columns differ in
/// length is cut to the shortest (the rest is asked for again).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PollState {
    threshold: Option<f64>,
    session: Option<String>,
    /// Ask for the buffers in full (the phone refused or garbled a threshold query) while
    /// still handing out only the samples after `T`: a fresh start, never a replay.
    full: bool,
    /// `T` and the session come from a previous run: the next reply (the last time only)
    /// says whether the phone still has those buffers.
    checking: bool,
    /// The last reply was over [`MAX_REPLY_BYTES`]: ask for the phone's last time only, and
    /// go on from there.
    skipping: bool,
}

impl PollState {
    pub fn threshold(&self) -> Option<f64> {
        self.threshold
    }

    /// The experiment session of the samples handed out so far.
    pub fn session(&self) -> Option<&str> {
        self.session.as_deref()
    }

    /// Resume after a saved point: the first query asks only for the phone's last time, and
    /// [`PollState::accept`] keeps the point if the session is the same and the time has not
    /// gone back (else the buffers were restarted, and are read from the start).
    pub fn resuming(r: &Resume) -> PollState {
        PollState {
            threshold: Some(r.after_t_s).filter(|t| t.is_finite()),
            session: r.session.clone(),
            full: false,
            checking: true,
            skipping: false,
        }
    }

    /// After a reply over [`MAX_REPLY_BYTES`]: the next query asks for the phone's last time
    /// only, and `T` moves there (the samples between are skipped, said in [`Polled::resumed`]).
    pub fn skip_to_latest(&mut self) {
        self.skipping = true;
    }

    /// After a reply that made no sense ("Invalid threshold.", broken JSON): the next query
    /// asks for everything, and what was already handed out is skipped by its time. Within
    /// one experiment session times only grow, so this loses and repeats nothing; a new
    /// session is recognised by its id and starts over ([`Polled::restarted`]).
    pub fn start_over(&mut self) {
        self.full = true;
    }

    /// The `/get` query: every buffer in full at first and after a restart, then the entries
    /// after `T` (the time buffer filtered by itself, the axes by the time buffer).
    pub fn query(&self, b: &Buffers) -> String {
        let t = url_encode(&b.time);
        if self.checking || self.skipping {
            // `BUF=` (empty): the last value only.
            return format!("{t}=");
        }
        let axes = [&b.x, &b.y, &b.z].map(|n| url_encode(n));
        match self.threshold.filter(|_| !self.full) {
            None => format!(
                "{t}=full&{}=full&{}=full&{}=full",
                axes[0], axes[1], axes[2]
            ),
            // `{}` prints the shortest decimal that parses back to the same double.
            Some(th) => {
                let th = format!("{th}");
                let refd = url_encode(&format!("{th}|{}", b.time));
                format!(
                    "{t}={th}&{}={refd}&{}={refd}&{}={refd}",
                    axes[0], axes[1], axes[2]
                )
            }
        }
    }

    pub fn accept(&mut self, r: GetReply) -> Polled {
        let measuring = r.measuring.unwrap_or(true);
        if self.checking {
            return self.check_resume(&r, measuring);
        }
        if self.skipping {
            return self.skip(&r, measuring);
        }
        if let (Some(new), Some(old)) = (&r.session, &self.session) {
            if new != old {
                self.session = r.session.clone();
                self.threshold = None;
                return Polled {
                    restarted: true,
                    measuring,
                    ..Polled::default()
                };
            }
        }
        if self.session.is_none() {
            self.session = r.session.clone();
        }
        self.full = false;
        let n = r.xyz.iter().map(Vec::len).fold(r.time.len(), usize::min);
        let mut p = Polled {
            frames: Vec::with_capacity(n),
            measuring,
            ..Polled::default()
        };
        for i in 0..n {
            let Some(t) = r.time[i] else {
                p.nulls += 1;
                continue;
            };
            if self.threshold.is_some_and(|th| t <= th) {
                p.repeated += 1;
                continue;
            }
            self.threshold = Some(t);
            match (r.xyz[0][i], r.xyz[1][i], r.xyz[2][i]) {
                (Some(x), Some(y), Some(z)) => p.frames.push(Frame {
                    t_s: t,
                    raw: [x, y, z],
                    temp_c: None,
                    gyro_rad_s: None,
                }),
                _ => p.nulls += 1,
            }
        }
        p
    }

    /// The reply to the skip query (the phone's last time): `T` moves there.
    fn skip(&mut self, r: &GetReply, measuring: bool) -> Polled {
        self.skipping = false;
        if self.session.is_none() {
            self.session = r.session.clone();
        }
        let last = r.time.iter().rev().find_map(|t| *t);
        let from = self
            .threshold
            .map_or("the start".to_string(), |t| format!("t = {t} s"));
        let note = match last {
            Some(l) if self.threshold.is_none_or(|t| l > t) => {
                self.threshold = Some(l);
                format!(
                    "phone: the samples from {from} to t = {l} s were skipped (their reply was \
                     over the {} MiB cap); reading on from there",
                    MAX_REPLY_BYTES >> 20
                )
            }
            _ => format!("phone: nothing skipped, reading on from {from}"),
        };
        Polled {
            resumed: Some(note),
            measuring,
            ..Polled::default()
        }
    }

    /// The reply to the resume check (the phone's last time): keep the saved point, or read
    /// from the start when the phone's buffers are not the ones it belongs to.
    fn check_resume(&mut self, r: &GetReply, measuring: bool) -> Polled {
        self.checking = false;
        let last = r.time.iter().rev().find_map(|t| *t);
        let saved = self.threshold.unwrap_or(0.0);
        let changed = match (&r.session, &self.session) {
            (Some(new), Some(old)) if new != old => {
                Some(format!("its experiment session is {new}, not {old}"))
            }
            _ => match last {
                None => Some("its buffers are empty".to_string()),
                Some(l) if l < saved => Some(format!("its time is at {l} s, before {saved} s")),
                _ => None,
            },
        };
        let note = match changed {
            Some(why) => {
                self.threshold = None;
                self.session = r.session.clone();
                format!(
                    "phone: the saved resume point (t = {saved} s) is not in the phone's buffers \
                     ({why}: the experiment was restarted or cleared); reading them from the start"
                )
            }
            None => format!(
                "phone: resuming after t = {saved} s (saved by the previous run); the samples \
                 before it are in the saved poses"
            ),
        };
        Polled {
            resumed: Some(note),
            measuring,
            ..Polled::default()
        }
    }
}
