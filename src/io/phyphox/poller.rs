//! The polling loop: connect, poll at the configured interval, tell the shell what changed,
//! and after any failure reconnect with a capped backoff, until the shell says stop.

use super::http::Phone;
use super::poll_state::{PollState, Polled};
use super::{PhoneError, PhoneSpec, AUTOSTART_EVERY, FIRST_RETRY};
use crate::backoff::Backoff;
use crate::frame::Frame;
use std::time::{Duration, Instant};

/// What the poller tells its shell (the daemon's input task, the session's reader).
#[derive(Debug, Clone, PartialEq)]
pub enum PhoneMsg {
    /// The phone's identity from `/meta` (`phone-Google-Pixel-7`), sent before `Connected`
    /// when the phone names itself: the rig keeps one calibration per identity.
    Identified(String),
    /// Polling (again); the description names the phone, the experiment and the sensor.
    Connected(String),
    Frames(Vec<Frame>),
    /// No samples are coming, and why: not reachable, the wrong experiment, paused. The stream
    /// is not broken — the phone keeps its buffers, and polling resumes after `T`.
    Waiting(String),
    /// The experiment was restarted on the phone: its time starts over, so nothing may span
    /// this point (the shell ends a hold in progress).
    Restarted(String),
    /// The experiment session the frames that follow belong to (sent when it is first known
    /// and when it changes): the daemon saves it with its resume point.
    Session(Option<String>),
    /// Something for the log (the answer to a resume check).
    Note(String),
}

/// Counters of a running poller (for the figures and the logs).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PollStats {
    pub polls: u64,
    pub samples: u64,
    pub nulls: u64,
    pub repeated: u64,
    pub failures: u64,
    /// Replies refused for being over [`super::MAX_REPLY_BYTES`] (each also a failure).
    pub too_large: u64,
}

/// Polls until `sink` returns false or `keep_going` does. Never returns an error: an
/// unreachable phone, the wrong experiment and a paused measurement are reported through
/// [`PhoneMsg::Waiting`] (once per change) and retried, with a backoff from 50 ms doubling
/// up to `reconnect_max`.
pub fn run(
    spec: &PhoneSpec,
    keep_going: impl Fn() -> bool,
    sink: impl FnMut(PhoneMsg) -> bool,
) -> PollStats {
    let mut poller = Poller {
        spec,
        keep_going,
        sink,
        stats: PollStats::default(),
        sent_session: None,
        backoff: Backoff::new(FIRST_RETRY, spec.reconnect_max),
        told: None,
    };
    let state = spec
        .resume
        .as_ref()
        .map_or_else(PollState::default, PollState::resuming);
    // `Err(Stopped)` only says that the shell asked to stop: the counters are the answer
    // either way.
    let _ = poller.reconnect_until_stopped(state);
    poller.stats
}

/// [`run`] on a thread of its own (named `accelcal-phyphox`), for shells without a runtime.
pub fn spawn_thread(
    spec: PhoneSpec,
    keep_going: impl Fn() -> bool + Send + 'static,
    sink: impl FnMut(PhoneMsg) -> bool + Send + 'static,
) -> std::io::Result<std::thread::JoinHandle<PollStats>> {
    std::thread::Builder::new()
        .name("accelcal-phyphox".into())
        .spawn(move || run(&spec, keep_going, sink))
}

/// The shell said stop: `keep_going` returned false, or the sink did.
struct Stopped;

/// Why polling one connection ended.
enum ConnectionEnd {
    Stopped,
    /// A request failed: why, for the shell and for where the next connection starts.
    Failed(PhoneError),
}

impl From<Stopped> for ConnectionEnd {
    fn from(_: Stopped) -> ConnectionEnd {
        ConnectionEnd::Stopped
    }
}

/// The loop's memory across connections: counters, backoff, and what the shell was told.
struct Poller<'s, K, S> {
    spec: &'s PhoneSpec,
    keep_going: K,
    sink: S,
    stats: PollStats,
    /// The session last sent (`Some(None)`: sent that the app names none).
    sent_session: Option<Option<String>>,
    backoff: Backoff,
    /// The last `Waiting` said: each reason is reported once, not on every retry.
    told: Option<String>,
}

/// One connection's view of the phone: what to announce and whether it has been.
struct Connection {
    phone: Phone,
    description: String,
    device_id: Option<String>,
    /// `Connected` was sent since the last restart or pause.
    connected: bool,
    /// The experiment is idle (not measuring, nothing buffered) since then.
    paused_since: Option<Instant>,
    /// The last autostart request.
    last_start: Option<Instant>,
    /// When the next `/get` is due.
    next_poll: Instant,
}

impl Connection {
    fn new(phone: Phone) -> Connection {
        Connection {
            description: phone.describe(),
            device_id: phone.identity.device_id(),
            phone,
            connected: false,
            paused_since: None,
            last_start: None,
            next_poll: Instant::now(),
        }
    }

    /// Sleeps until the next tick of `interval`; after a slow reply, polls at once and does
    /// not try to catch up the missed ticks.
    fn wait_for_next_poll(&mut self, interval: Duration) {
        self.next_poll += interval;
        let now = Instant::now();
        match self.next_poll.checked_duration_since(now) {
            Some(d) => std::thread::sleep(d),
            None => self.next_poll = now,
        }
    }
}

impl<K: Fn() -> bool, S: FnMut(PhoneMsg) -> bool> Poller<'_, K, S> {
    /// Connects, polls until a request fails, tells the shell why, and after the backoff
    /// connects again, from where the failed connection stood.
    fn reconnect_until_stopped(&mut self, mut state: PollState) -> Result<(), Stopped> {
        while (self.keep_going)() {
            // A copy: a connection that fails must not take `T` with it, or the next one would
            // ask for the buffers from the start and count every sample again.
            let why = match Phone::connect(self.spec, state.clone()) {
                Err(e) => e,
                Ok(phone) => {
                    let mut conn = Connection::new(phone);
                    let ConnectionEnd::Failed(why) = self.poll_connection(&mut conn) else {
                        return Err(Stopped);
                    };
                    state = conn.phone.into_state();
                    recover(&mut state, &why);
                    why
                }
            };
            self.count_failure(&why);
            self.say_once(why.to_string())?;
            std::thread::sleep(self.backoff.next_wait());
        }
        Ok(())
    }

    /// Polls one connection every `poll_interval` until a request fails or the shell says stop.
    fn poll_connection(&mut self, conn: &mut Connection) -> ConnectionEnd {
        loop {
            if !(self.keep_going)() {
                return ConnectionEnd::Stopped;
            }
            if let Err(end) = self.poll_once(conn) {
                return end;
            }
            conn.wait_for_next_poll(self.spec.poll_interval);
        }
    }

    /// One `/get`: counted, what changed told to the shell, the frames handed on, and a
    /// paused experiment reported (and started, with `autostart`).
    fn poll_once(&mut self, conn: &mut Connection) -> Result<(), ConnectionEnd> {
        let polled = conn.phone.poll().map_err(ConnectionEnd::Failed)?;
        self.count(&polled);
        self.backoff.reset();
        if let Some(note) = &polled.resumed {
            self.send(PhoneMsg::Note(note.clone()))?;
        }
        self.send_session_if_changed(conn.phone.state.session())?;
        if polled.restarted {
            let msg = "the experiment was restarted on the phone: its time starts over".into();
            self.send(PhoneMsg::Restarted(msg))?;
            conn.connected = false;
        }
        let idle = polled.frames.is_empty() && !polled.measuring;
        if !idle {
            self.announce(conn)?;
        }
        if !polled.frames.is_empty() {
            self.send(PhoneMsg::Frames(polled.frames))?;
        }
        if idle {
            self.while_idle(conn)?;
        }
        Ok(())
    }

    /// Samples are coming (again): `Identified` and `Connected`, once per connection, restart
    /// or pause.
    fn announce(&mut self, conn: &mut Connection) -> Result<(), Stopped> {
        conn.paused_since = None;
        if conn.connected {
            return Ok(());
        }
        conn.connected = true;
        self.told = None;
        if let Some(id) = &conn.device_id {
            self.send(PhoneMsg::Identified(id.clone()))?;
        }
        self.send(PhoneMsg::Connected(conn.description.clone()))
    }

    /// Not measuring and nothing buffered: said once per pause; with `autostart`, the phone
    /// is asked to start at most every [`AUTOSTART_EVERY`].
    fn while_idle(&mut self, conn: &mut Connection) -> Result<(), ConnectionEnd> {
        if conn.paused_since.is_none() {
            conn.paused_since = Some(Instant::now());
            let msg = if self.spec.autostart {
                "phyphox is not measuring: starting it (autostart)".to_string()
            } else {
                "phyphox is not measuring: press ▶ in the app (or set autostart)".to_string()
            };
            self.say_once(msg)?;
            conn.connected = false;
        }
        if self.spec.autostart
            && conn
                .last_start
                .is_none_or(|t| t.elapsed() >= AUTOSTART_EVERY)
        {
            conn.last_start = Some(Instant::now());
            conn.phone.start().map_err(ConnectionEnd::Failed)?;
        }
        Ok(())
    }

    /// `Session` when the experiment session is first known and whenever it changes.
    fn send_session_if_changed(&mut self, session: Option<&str>) -> Result<(), Stopped> {
        let session = session.map(str::to_string);
        if self.sent_session.as_ref() == Some(&session) {
            return Ok(());
        }
        self.sent_session = Some(session.clone());
        self.send(PhoneMsg::Session(session))
    }

    fn count(&mut self, polled: &Polled) {
        self.stats.polls += 1;
        self.stats.samples += polled.frames.len() as u64;
        self.stats.nulls += polled.nulls;
        self.stats.repeated += polled.repeated;
    }

    fn count_failure(&mut self, why: &PhoneError) {
        self.stats.failures += 1;
        if let PhoneError::TooLarge { .. } = why {
            self.stats.too_large += 1;
        }
    }

    /// `Waiting(why)`, unless it is what the shell was last told.
    fn say_once(&mut self, why: String) -> Result<(), Stopped> {
        if self.told.as_deref() == Some(why.as_str()) {
            return Ok(());
        }
        self.told = Some(why.clone());
        self.send(PhoneMsg::Waiting(why))
    }

    fn send(&mut self, msg: PhoneMsg) -> Result<(), Stopped> {
        if (self.sink)(msg) {
            Ok(())
        } else {
            Err(Stopped)
        }
    }
}

/// Where the next connection starts after a failed one: past the samples of a reply too large
/// to read (asking again would only get a longer one), or from the full buffers after a reply
/// that made no sense ("Invalid threshold.", broken JSON, a captive portal's HTML) rather than
/// the same request again — still skipping what was handed out.
fn recover(state: &mut PollState, why: &PhoneError) {
    match why {
        PhoneError::TooLarge { .. } => state.skip_to_latest(),
        PhoneError::Protocol { .. } => state.start_over(),
        _ => {}
    }
}
