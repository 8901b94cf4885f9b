//! A phone running phyphox as a live input, over its "remote access" HTTP interface.
//!
//! The phone is the server; this is a client that polls `/get` for the samples recorded since
//! the last timestamp it received. The samples carry the phone's own experiment time, so they
//! go to the core as [`Frame`]s and the deterministic core works unchanged: the same samples
//! give the same poses whether they come live, from a recording or from a replay.
//!
//! The parts:
//! - [`parse_config`]: which buffers hold the accelerometer (from `/config`), or a refusal
//!   naming the experiment to open when gravity has been removed;
//! - [`PollState`]: the threshold `T` and the experiment session, pure and deterministic (a
//!   reply in, frames out) — it is what guarantees that no sample is lost or repeated;
//! - [`Phone`]: one HTTP connection's worth of requests (`ureq`, plain HTTP, `Connection:
//!   close`, a timeout on every request);
//! - [`run`]: the polling loop with reconnection, for the daemon's input task and the
//!   session's reader thread alike.
//!
//! Facts about the protocol are from phyphox's sources (`RemoteServer.java`, the
//! "Remote-interface communication" wiki page); see the README's "With a phone".

use crate::frame::Frame;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::time::{Duration, Instant};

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

/// The buffers of the accelerometer, as the experiment names them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Buffers {
    pub title: String,
    pub time: String,
    pub x: String,
    pub y: String,
    pub z: String,
}

fn protocol(what: &'static str, why: impl Into<String>) -> PhoneError {
    PhoneError::Protocol {
        what,
        why: why.into(),
    }
}

/// The accelerometer's buffers from a `/config` reply. The experiment's `inputs` say which
/// sensor fills which buffer; an experiment whose only acceleration is a
/// `linear_acceleration` sensor (gravity removed) is refused with the experiment to open
/// instead. Apps that list no `inputs` are taken at their buffer names (`acc_time`, `accX`,
/// `accY`, `accZ` — those of "Acceleration with g").
pub fn parse_config(text: &str) -> Result<Buffers, PhoneError> {
    let v: Value = serde_json::from_str(text).map_err(|e| protocol("/config", e.to_string()))?;
    let title = ["localTitle", "title"]
        .iter()
        .find_map(|k| v.get(k).and_then(Value::as_str).filter(|s| !s.is_empty()))
        .unwrap_or("(untitled)")
        .to_string();
    let inputs = v.get("inputs").and_then(Value::as_array);
    let sources: Vec<&str> = inputs
        .into_iter()
        .flatten()
        .filter_map(|i| i.get("source").and_then(Value::as_str))
        .collect();
    for input in inputs.into_iter().flatten() {
        if input.get("source").and_then(Value::as_str) != Some("accelerometer") {
            continue;
        }
        let mut found: [Option<String>; 4] = Default::default();
        for o in input
            .get("outputs")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
        {
            let Some(map) = o.as_object() else { continue };
            for (component, buffer) in map {
                let slot = match component.as_str() {
                    "t" => 0,
                    "x" => 1,
                    "y" => 2,
                    "z" => 3,
                    _ => continue,
                };
                if let Some(b) = buffer.as_str() {
                    found[slot] = Some(b.to_string());
                }
            }
        }
        if let [Some(t), Some(x), Some(y), Some(z)] = found {
            return Ok(Buffers {
                title,
                time: t,
                x,
                y,
                z,
            });
        }
    }
    let open = format!(
        "open the \"{EXPERIMENT_WITH_G}\" experiment in phyphox and allow remote access there"
    );
    if sources.iter().any(|s| s.contains("linear_acceleration")) {
        return Err(PhoneError::WrongExperiment(format!(
            "the phone runs \"{title}\", which removes gravity (linear acceleration) and cannot \
             calibrate: {open}"
        )));
    }
    let names: Vec<&str> = v
        .get("buffers")
        .and_then(Value::as_array)
        .into_iter()
        .flatten()
        .filter_map(|b| b.get("name").and_then(Value::as_str))
        .collect();
    let classic = ["acc_time", "accX", "accY", "accZ"];
    if sources.is_empty() && classic.iter().all(|n| names.contains(n)) {
        return Ok(Buffers {
            title,
            time: classic[0].into(),
            x: classic[1].into(),
            y: classic[2].into(),
            z: classic[3].into(),
        });
    }
    Err(PhoneError::WrongExperiment(format!(
        "the phone runs \"{title}\", which has no accelerometer with its time and three axes: {open}"
    )))
}

/// Who the phone is, from `/meta` (phyphox ≥ 1.1.8; older apps have none).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Identity {
    pub model: Option<String>,
    pub manufacturer: Option<String>,
    pub sensor_name: Option<String>,
    pub sensor_vendor: Option<String>,
}

impl Identity {
    /// A device identity for the rig: `phone-<manufacturer>-<model>`, or `None` when `/meta`
    /// names neither. Two phones of one model share it: phyphox reports no serial number.
    pub fn device_id(&self) -> Option<String> {
        let words: Vec<&str> = [&self.manufacturer, &self.model]
            .iter()
            .filter_map(|x| x.as_deref())
            .flat_map(str::split_whitespace)
            .collect();
        (!words.is_empty()).then(|| format!("phone-{}", words.join("-")))
    }

    /// `Google Pixel 7, accelerometer LSM6DSO (STMicro)`, or "" when nothing is known.
    pub fn describe(&self) -> String {
        let mut s = [&self.manufacturer, &self.model]
            .iter()
            .filter_map(|x| x.as_deref())
            .collect::<Vec<_>>()
            .join(" ");
        if let Some(n) = &self.sensor_name {
            if !s.is_empty() {
                s.push_str(", ");
            }
            s.push_str("accelerometer ");
            s.push_str(n);
            if let Some(v) = &self.sensor_vendor {
                s.push_str(&format!(" ({v})"));
            }
        }
        s
    }
}

/// The device fields of a `/meta` reply. Key names differ between app versions (unverified
/// against every one), so any string field whose key names a model or a manufacturer/brand
/// is taken, and the accelerometer's `Name` and `Vendor`.
pub fn parse_meta(text: &str) -> Identity {
    let Ok(v) = serde_json::from_str::<Value>(text) else {
        return Identity::default();
    };
    let mut id = Identity::default();
    // The first non-empty string field whose key contains one of `words`, in that order of
    // preference ("Google" the manufacturer before "google" the brand).
    let field = |words: &[&str]| {
        let m = v.as_object()?;
        words.iter().find_map(|w| {
            m.iter().find_map(|(k, val)| {
                let s = val.as_str().filter(|s| !s.is_empty())?;
                k.to_ascii_lowercase().contains(w).then(|| s.to_string())
            })
        })
    };
    id.model = field(&["model"]);
    id.manufacturer = field(&["manufacturer", "brand"]);
    if let Some(acc) = v.pointer("/sensors/accelerometer") {
        let field = |k: &str| {
            acc.get(k)
                .or_else(|| acc.get(k.to_ascii_lowercase()))
                .and_then(Value::as_str)
                .map(String::from)
        };
        id.sensor_name = field("Name");
        id.sensor_vendor = field("Vendor");
    }
    id
}

/// The part of a `/get` reply the poller uses: the four columns (`None` where phyphox wrote
/// `null`, a non-finite value) and the status.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GetReply {
    pub time: Vec<Option<f64>>,
    pub xyz: [Vec<Option<f64>>; 3],
    pub session: Option<String>,
    pub measuring: Option<bool>,
}

pub fn parse_get(text: &str, b: &Buffers) -> Result<GetReply, PhoneError> {
    let v: Value = serde_json::from_str(text).map_err(|e| protocol("/get", e.to_string()))?;
    if let Some(e) = v.get("error").and_then(Value::as_str) {
        return Err(protocol("/get", e.to_string()));
    }
    let column = |name: &str| -> Result<Vec<Option<f64>>, PhoneError> {
        // Unknown buffers are left out of the reply: an empty column, not an error (the
        // experiment may have been swapped; the next `/config` says so).
        let Some(buf) = v.pointer(&format!("/buffer/{}/buffer", pointer_escape(name))) else {
            return Ok(Vec::new());
        };
        let arr = buf
            .as_array()
            .ok_or_else(|| protocol("/get", format!("buffer {name} is not an array")))?;
        Ok(arr
            .iter()
            .map(|x| x.as_f64().filter(|f| f.is_finite()))
            .collect())
    };
    let status = v.get("status");
    Ok(GetReply {
        time: column(&b.time)?,
        xyz: [column(&b.x)?, column(&b.y)?, column(&b.z)?],
        session: status.and_then(|s| s.get("session")).and_then(|s| match s {
            Value::String(s) => Some(s.clone()),
            Value::Null => None,
            other => Some(other.to_string()),
        }),
        measuring: status
            .and_then(|s| s.get("measuring"))
            .and_then(Value::as_bool),
    })
}

fn pointer_escape(s: &str) -> String {
    s.replace('~', "~0").replace('/', "~1")
}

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

/// A connection to one phone: the experiment's buffers and where the polling stands.
pub struct Phone {
    agent: ureq::Agent,
    base: String,
    pub buffers: Buffers,
    pub identity: Identity,
    pub state: PollState,
}

fn agent(timeout: Duration) -> ureq::Agent {
    ureq::Agent::config_builder()
        .timeout_global(Some(timeout))
        .http_status_as_error(false)
        // No pooling: phyphox closes every connection, and keep-alive is reported to break
        // some app versions.
        .max_idle_connections(0)
        .max_idle_connections_per_host(0)
        // A phone never redirects; whatever does (a captive portal, a proxy, another host on
        // the phone's address) is not the phone, and its samples must not be taken for it.
        .max_redirects(0)
        .build()
        .into()
}

impl Phone {
    /// Reads `/config` (and `/meta` when the app has it). `state` carries `T` over a
    /// reconnection, so the samples the phone recorded meanwhile are fetched, not lost.
    pub fn connect(spec: &PhoneSpec, state: PollState) -> Result<Phone, PhoneError> {
        let agent = agent(spec.timeout);
        let base = spec.url.trim_end_matches('/').to_string();
        let buffers = parse_config(&get(&agent, &base, "/config")?)?;
        let identity = get(&agent, &base, "/meta")
            .map(|t| parse_meta(&t))
            .unwrap_or_default();
        Ok(Phone {
            agent,
            base,
            buffers,
            identity,
            state,
        })
    }

    /// `phyphox at URL ("Acceleration with g"): Google Pixel 7, accelerometer …`.
    pub fn describe(&self) -> String {
        let id = self.identity.describe();
        format!(
            "phyphox at {} (\"{}\"){}",
            self.base,
            self.buffers.title,
            if id.is_empty() {
                String::new()
            } else {
                format!(": {id}")
            }
        )
    }

    /// One `/get`.
    pub fn poll(&mut self) -> Result<Polled, PhoneError> {
        let path = format!("/get?{}", self.state.query(&self.buffers));
        let text = get(&self.agent, &self.base, &path)?;
        let reply = parse_get(&text, &self.buffers)?;
        Ok(self.state.accept(reply))
    }

    /// `/control?cmd=start`: true if the phone said it started.
    pub fn start(&self) -> Result<bool, PhoneError> {
        let text = get(&self.agent, &self.base, "/control?cmd=start")?;
        let v: Value =
            serde_json::from_str(&text).map_err(|e| protocol("/control", e.to_string()))?;
        Ok(v.get("result").and_then(Value::as_bool).unwrap_or(false))
    }

    pub fn into_state(self) -> PollState {
        self.state
    }
}

fn get(agent: &ureq::Agent, base: &str, path: &str) -> Result<String, PhoneError> {
    let url = format!("{base}{path}");
    let mut resp = agent
        .get(&url)
        .header("Connection", "close")
        .call()
        .map_err(|e| PhoneError::Unreachable(format!("{url}: {e}")))?;
    let status = resp.status().as_u16();
    let body = resp
        .body_mut()
        .with_config()
        .limit(MAX_REPLY_BYTES)
        .read_to_string()
        .map_err(|e| match e {
            ureq::Error::BodyExceedsLimit(_) => PhoneError::TooLarge { url: url.clone() },
            e => PhoneError::Unreachable(format!("{url}: {e}")),
        })?;
    if status == 400 && path.starts_with("/get") {
        // "Invalid threshold.": the poller starts over from the full buffers.
        return Err(protocol("/get", body.trim().to_string()));
    }
    if (300..400).contains(&status) {
        let to = resp
            .headers()
            .get("location")
            .and_then(|v| v.to_str().ok())
            .unwrap_or("?")
            .to_string();
        return Err(PhoneError::Unreachable(format!(
            "{url}: HTTP {status}, a redirect to {to}; phyphox never redirects, so this is not \
             the phone (a captive portal or proxy?): give the address the app shows, not \
             followed"
        )));
    }
    if !(200..300).contains(&status) {
        return Err(PhoneError::Unreachable(format!("{url}: HTTP {status}")));
    }
    Ok(body)
}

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
    /// Replies refused for being over [`MAX_REPLY_BYTES`] (each also a failure).
    pub too_large: u64,
}

/// Polls until `sink` returns false or `keep_going` does. Never returns an error: an
/// unreachable phone, the wrong experiment and a paused measurement are reported through
/// [`PhoneMsg::Waiting`] (once per change) and retried, with a backoff from 50 ms doubling
/// up to `reconnect_max`.
pub fn run(
    spec: &PhoneSpec,
    keep_going: impl Fn() -> bool,
    mut sink: impl FnMut(PhoneMsg) -> bool,
) -> PollStats {
    let mut stats = PollStats::default();
    let mut state = spec
        .resume
        .as_ref()
        .map_or_else(PollState::default, PollState::resuming);
    let mut sent_session: Option<Option<String>> = None;
    let mut backoff = crate::backoff::Backoff::new(FIRST_RETRY, spec.reconnect_max);
    // The last `Waiting` said: each reason is reported once, not on every retry.
    let mut told: Option<String> = None;
    while keep_going() {
        // A copy: a connection that fails must not take `T` with it, or the next one would
        // ask for the buffers from the start and count every sample again.
        let mut phone = match Phone::connect(spec, state.clone()) {
            Ok(p) => p,
            Err(e) => {
                stats.failures += 1;
                if let PhoneError::TooLarge { .. } = e {
                    stats.too_large += 1;
                }
                if !say_once(&mut told, e.to_string(), &mut sink) {
                    return stats;
                }
                std::thread::sleep(backoff.next_wait());
                continue;
            }
        };
        let description = phone.describe();
        let device_id = phone.identity.device_id();
        let mut connected = false;
        let mut paused_since: Option<Instant> = None;
        let mut last_start: Option<Instant> = None;
        let mut next = Instant::now();
        let why = loop {
            if !keep_going() {
                return stats;
            }
            let polled = match phone.poll() {
                Ok(p) => p,
                Err(e) => break e,
            };
            stats.polls += 1;
            stats.samples += polled.frames.len() as u64;
            stats.nulls += polled.nulls;
            stats.repeated += polled.repeated;
            backoff.reset();
            if let Some(note) = &polled.resumed {
                if !sink(PhoneMsg::Note(note.clone())) {
                    return stats;
                }
            }
            let session = phone.state.session().map(str::to_string);
            if sent_session.as_ref() != Some(&session) {
                sent_session = Some(session.clone());
                if !sink(PhoneMsg::Session(session)) {
                    return stats;
                }
            }
            if polled.restarted {
                let msg = "the experiment was restarted on the phone: its time starts over".into();
                if !sink(PhoneMsg::Restarted(msg)) {
                    return stats;
                }
                connected = false;
            }
            let idle = polled.frames.is_empty() && !polled.measuring;
            if !idle {
                paused_since = None;
                if !connected {
                    connected = true;
                    told = None;
                    if let Some(id) = &device_id {
                        if !sink(PhoneMsg::Identified(id.clone())) {
                            return stats;
                        }
                    }
                    if !sink(PhoneMsg::Connected(description.clone())) {
                        return stats;
                    }
                }
            }
            if !polled.frames.is_empty() && !sink(PhoneMsg::Frames(polled.frames)) {
                return stats;
            }
            if idle {
                if paused_since.is_none() {
                    paused_since = Some(Instant::now());
                    let msg = if spec.autostart {
                        "phyphox is not measuring: starting it (autostart)".to_string()
                    } else {
                        "phyphox is not measuring: press ▶ in the app (or set autostart)"
                            .to_string()
                    };
                    if !say_once(&mut told, msg, &mut sink) {
                        return stats;
                    }
                    connected = false;
                }
                if spec.autostart && last_start.is_none_or(|t| t.elapsed() >= AUTOSTART_EVERY) {
                    last_start = Some(Instant::now());
                    if let Err(e) = phone.start() {
                        break e;
                    }
                }
            }
            next += spec.poll_interval;
            let now = Instant::now();
            match next.checked_duration_since(now) {
                Some(d) => std::thread::sleep(d),
                // A slow reply: poll at once, and do not try to catch up missed ticks.
                None => next = now,
            }
        };
        stats.failures += 1;
        state = phone.into_state();
        if let PhoneError::TooLarge { .. } = why {
            stats.too_large += 1;
            state.skip_to_latest();
        }
        if let PhoneError::Protocol { .. } = why {
            // A reply that makes no sense ("Invalid threshold.", broken JSON, a captive
            // portal's HTML): ask for the full buffers rather than repeat the same request,
            // still skipping what was handed out.
            state.start_over();
        }
        if !say_once(&mut told, why.to_string(), &mut sink) {
            return stats;
        }
        std::thread::sleep(backoff.next_wait());
    }
    stats
}

fn say_once(
    told: &mut Option<String>,
    why: String,
    sink: &mut impl FnMut(PhoneMsg) -> bool,
) -> bool {
    if told.as_deref() == Some(why.as_str()) {
        return true;
    }
    *told = Some(why.clone());
    sink(PhoneMsg::Waiting(why))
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

/// A frame as a `t,x,y,z` text line that the text decoder reads back to the same doubles
/// (`{}` prints the shortest round-trip decimal): the daemon's recording of a phone replays
/// to the same poses.
pub fn frame_line(f: &Frame) -> String {
    format!("{},{},{},{}\n", f.t_s, f.raw[0], f.raw[1], f.raw[2])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_g() -> &'static str {
        r#"{"crc32":1,"title":"Acceleration with g","localTitle":"Beschleunigung mit g",
            "category":"Raw Sensors",
            "buffers":[{"name":"acc_time","size":0},{"name":"accX","size":0},
                       {"name":"accY","size":0},{"name":"accZ","size":0},{"name":"acc","size":0}],
            "inputs":[{"source":"accelerometer","outputs":[{"x":"accX"},{"y":"accY"},{"z":"accZ"},{"t":"acc_time"}]}],
            "export":[]}"#
    }

    fn buffers() -> Buffers {
        parse_config(with_g()).unwrap()
    }

    #[test]
    fn phyphox_config_finds_the_accelerometer_buffers() {
        let b = buffers();
        assert_eq!(
            (b.time.as_str(), b.x.as_str(), b.y.as_str(), b.z.as_str()),
            ("acc_time", "accX", "accY", "accZ")
        );
        assert_eq!(b.title, "Beschleunigung mit g");
        // Renamed buffers follow the `inputs`, not the names.
        let renamed = with_g().replace("\"accX\"", "\"ax\"");
        assert_eq!(parse_config(&renamed).unwrap().x, "ax");
    }

    #[test]
    fn phyphox_config_refuses_linear_acceleration_and_says_what_to_open() {
        let linear = with_g()
            .replace("\"accelerometer\"", "\"linear_acceleration\"")
            .replace("Beschleunigung mit g", "Acceleration (without g)");
        let e = parse_config(&linear).unwrap_err().to_string();
        assert!(e.contains("\"Acceleration (without g)\""), "{e}");
        assert!(e.contains("removes gravity"), "{e}");
        assert!(
            e.contains("open the \"Acceleration with g\" experiment"),
            "{e}"
        );
        let other = r#"{"title":"Pendulum","buffers":[{"name":"gyrX"}],"inputs":[{"source":"gyroscope","outputs":[{"x":"gyrX"}]}]}"#;
        let e = parse_config(other).unwrap_err().to_string();
        assert!(
            e.contains("\"Pendulum\"") && e.contains("Acceleration with g"),
            "{e}"
        );
        assert!(matches!(
            parse_config("<html>"),
            Err(PhoneError::Protocol { .. })
        ));
    }

    #[test]
    fn phyphox_meta_names_the_phone_and_its_sensor() {
        let id = parse_meta(
            r#"{"deviceModel":"Pixel 7","deviceManufacturer":"Google","version":"1.1.16",
                "sensors":{"accelerometer":{"Name":"LSM6DSO Accelerometer","Vendor":"STMicro","Range":78.4}}}"#,
        );
        assert_eq!(
            id.describe(),
            "Google Pixel 7, accelerometer LSM6DSO Accelerometer (STMicro)"
        );
        assert_eq!(parse_meta("not json"), Identity::default());
    }

    fn reply(times: &[Option<f64>], session: &str, measuring: bool) -> String {
        let col = |f: &dyn Fn(f64) -> f64| {
            times
                .iter()
                .map(|t| t.map_or("null".to_string(), |t| format!("{:e}", f(t))))
                .collect::<Vec<_>>()
                .join(",")
        };
        format!(
            r#"{{"buffer":{{"acc_time":{{"size":0,"updateMode":"partial","buffer":[{}]}},
                 "accX":{{"size":0,"updateMode":"partial","buffer":[{}]}},
                 "accY":{{"size":0,"updateMode":"partial","buffer":[{}]}},
                 "accZ":{{"size":0,"updateMode":"partial","buffer":[{}]}}}},
               "status":{{"session":"{session}","measuring":{measuring},"timedRun":false,"countDown":0}}}}"#,
            col(&|t| t),
            col(&|t| t + 1.0),
            col(&|t| t + 2.0),
            col(&|_| 9.81)
        )
    }

    #[test]
    fn phyphox_poll_state_advances_t_skips_repeats_and_nulls() {
        let b = buffers();
        let mut s = PollState::default();
        assert_eq!(s.query(&b), "acc_time=full&accX=full&accY=full&accZ=full");
        let p = s.accept(parse_get(&reply(&[Some(0.01), Some(0.02)], "a", true), &b).unwrap());
        assert_eq!(p.frames.len(), 2);
        assert_eq!(p.frames[1].raw, [1.02, 2.02, 9.81]);
        assert_eq!(s.threshold(), Some(0.02));
        assert_eq!(
            s.query(&b),
            "acc_time=0.02&accX=0.02%7Cacc_time&accY=0.02%7Cacc_time&accZ=0.02%7Cacc_time"
        );
        // A server that repeats the last sample, and a null in the middle.
        let p =
            s.accept(parse_get(&reply(&[Some(0.02), None, Some(0.04)], "a", true), &b).unwrap());
        assert_eq!((p.frames.len(), p.repeated, p.nulls), (1, 1, 1));
        assert_eq!(s.threshold(), Some(0.04));
        // Columns of different lengths: cut to the shortest, T only as far as that.
        let mut r = parse_get(&reply(&[Some(0.05), Some(0.06)], "a", true), &b).unwrap();
        r.xyz[2].pop();
        let p = s.accept(r);
        assert_eq!(p.frames.len(), 1);
        assert_eq!(s.threshold(), Some(0.05));
    }

    #[test]
    fn phyphox_new_session_resets_t() {
        let b = buffers();
        let mut s = PollState::default();
        s.accept(parse_get(&reply(&[Some(5.0)], "a", true), &b).unwrap());
        let p = s.accept(parse_get(&reply(&[Some(6.0)], "b", true), &b).unwrap());
        assert!(p.restarted && p.frames.is_empty());
        assert_eq!(s.threshold(), None);
        let p = s.accept(parse_get(&reply(&[Some(0.01)], "b", false), &b).unwrap());
        assert_eq!(p.frames.len(), 1);
        assert!(!p.measuring);
    }

    #[test]
    fn phyphox_resume_keeps_the_saved_point_unless_the_buffers_restarted() {
        let b = buffers();
        let saved = Resume {
            session: Some("a".into()),
            after_t_s: 5.0,
        };
        // The same session, time past the point: the point is kept, nothing handed out twice.
        let mut s = PollState::resuming(&saved);
        assert_eq!(s.query(&b), "acc_time=");
        let p = s.accept(parse_get(&reply(&[Some(7.0)], "a", true), &b).unwrap());
        assert!(p.frames.is_empty(), "{p:?}");
        assert!(p
            .resumed
            .as_deref()
            .is_some_and(|n| n.contains("resuming after t = 5 s")));
        assert_eq!(s.threshold(), Some(5.0));
        assert!(s.query(&b).starts_with("acc_time=5&"));
        let p = s.accept(parse_get(&reply(&[Some(6.0), Some(7.0)], "a", true), &b).unwrap());
        assert_eq!(p.frames.len(), 2);
        // Another session, or the same one whose time went back (cleared): from the start.
        for (last, session, why) in [
            (7.0, "b", "session is b, not a"),
            (2.0, "a", "time is at 2 s, before 5 s"),
        ] {
            let mut s = PollState::resuming(&saved);
            let p = s.accept(parse_get(&reply(&[Some(last)], session, true), &b).unwrap());
            let note = p.resumed.unwrap_or_default();
            assert!(
                note.contains(why) && note.contains("from the start"),
                "{note}"
            );
            assert_eq!(s.threshold(), None);
            assert_eq!(s.session(), Some(session));
            assert!(s.query(&b).starts_with("acc_time=full"));
        }
        // The daemon's tracker: a new session forgets the point; frames move it.
        let mut t = ResumeTracker::from_saved(Some(saved.clone()));
        assert_eq!(t.point(), Some(saved));
        t.session(Some("b".into()));
        assert_eq!(t.point(), None);
        t.frames(&[Frame {
            t_s: 0.5,
            raw: [0.0, 0.0, 9.8],
            temp_c: None,
            gyro_rad_s: None,
        }]);
        assert_eq!(t.point().map(|r| r.after_t_s), Some(0.5));
    }

    #[test]
    fn phyphox_get_reports_a_bad_threshold_and_missing_buffers() {
        let b = buffers();
        assert!(matches!(
            parse_get(r#"{"error":"Invalid threshold."}"#, &b),
            Err(PhoneError::Protocol { .. })
        ));
        let r = parse_get(
            r#"{"buffer":{},"status":{"session":"x","measuring":true}}"#,
            &b,
        )
        .unwrap();
        assert!(r.time.is_empty());
    }

    #[test]
    fn phyphox_frame_lines_read_back_to_the_same_doubles() {
        let f = Frame {
            t_s: 12.510000001,
            raw: [0.1 + 0.2, -9.80665, 1e-7],
            temp_c: None,
            gyro_rad_s: None,
        };
        let line = frame_line(&f);
        let back: Vec<f64> = line.trim().split(',').map(|s| s.parse().unwrap()).collect();
        assert_eq!(back, vec![f.t_s, f.raw[0], f.raw[1], f.raw[2]]);
    }
}
