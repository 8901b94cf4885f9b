//! `accelcal run`: the core on a live port, for months, unattended (modelled on gpsd).
//!
//! One task owns the [`Core`] and everything that mutates with it; the port, the listeners,
//! each client, each output file and the raw recording have their own tasks or threads, so
//! nothing slow — a disk, a client, a device being replugged — can stall the pipeline. The
//! invariants:
//! - a captured pose is never lost: the pose set is saved (atomically) after every change,
//!   reloaded at start, and an unplug or shutdown first finalises a hold in progress;
//! - what clients are told is on disk: events from a change of the pose set onwards are held
//!   back until the state file holding it is written (or the write failed — then the status
//!   says so), so a crash can never leave a client with a pose the restart does not have;
//! - the parameters file is replaced atomically on each published fit, never torn;
//! - a run whose last state or parameters could not be written ends with an error, not 0;
//! - a client that does not read is dropped, not waited for; one that hangs up is freed at once.

use crate::atomic_file::{LockFile, Outcome, Persisted};
use crate::config::Config;
use crate::io::record::RecorderTask;
use crate::io::serial::InputMsg;
use crate::pipeline::{Core, Event};
use crate::publish::socket::{Admission, Hub, HubMsg, Listener};

use crate::publish::envelope::Stamper;
use crate::timestamp::utc;
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, SystemTime};
use tokio::sync::{mpsc, watch};

/// First wait before restarting an input task that died (panicked); doubled per death up to
/// [`INPUT_RESTART_MAX`], and back to this after a task that lived [`INPUT_RESTART_RESET`].
pub const INPUT_RESTART_FIRST: Duration = Duration::from_millis(100);
pub const INPUT_RESTART_MAX: Duration = Duration::from_secs(30);
pub const INPUT_RESTART_RESET: Duration = Duration::from_secs(60);
/// How often the core's counters are copied into the metrics.
pub const METRICS_SAMPLE: Duration = Duration::from_secs(1);

/// The run ended but its last state or parameters are not on disk: exit non-zero so that
/// whoever ran it (systemd, a script) knows.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct NotSaved(pub String);

/// How the daemon is embedded.
#[derive(Debug, Default)]
pub struct Options {
    /// Re-read on SIGHUP. Without it SIGHUP is logged and ignored.
    pub config_path: Option<PathBuf>,
    /// Ignore (and overwrite) the saved poses.
    pub fresh: bool,
    /// Handle SIGHUP, SIGTERM and SIGINT. A `demo` running the daemon next to the simulator in
    /// one process leaves this off and stops it through `shutdown`.
    pub signals: bool,
    /// Stop when this becomes `true` (or its sender is dropped).
    pub shutdown: Option<watch::Receiver<bool>>,
    /// Read no input until the first client connects, or this long has passed (`replay`: a
    /// fast replay would otherwise be over before a consumer could connect).
    pub wait_for_client: Option<Duration>,
}

/// Where a run ended: what `replay --json` prints.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RunSummary {
    /// Frames decoded.
    pub frames: u64,
    pub poses: usize,
    /// `waiting`, `calibrating` or `converged`.
    pub state: String,
    /// The last published parameters document, if any.
    pub params: Option<crate::params_doc::ParamsDoc>,
    /// Why the last refit was refused, or how far there was to go.
    pub refused: Option<String>,
}

mod announce;
mod health;
mod input;
mod reload;
mod run_loop;
mod start;
mod state_gate;
mod stop;

pub use run_loop::run;

enum Connection {
    Starting,
    Connected { device: String, since: SystemTime },
    Disconnected { since: SystemTime, reason: String },
    Ended { since: SystemTime },
}

impl Connection {
    fn describe(&self) -> String {
        match self {
            Connection::Starting => "starting".into(),
            Connection::Connected { device, since } => {
                format!("connected to {device} since {}", utc(*since))
            }
            Connection::Disconnected { since, reason } => {
                format!("disconnected since {} ({reason})", utc(*since))
            }
            Connection::Ended { since } => format!("input ended at {}", utc(*since)),
        }
    }
}

struct Daemon {
    cfg: Config,
    core: Core,
    device: String,
    input: tokio::task::JoinHandle<()>,
    input_rx: mpsc::Receiver<InputMsg>,
    input_started: tokio::time::Instant,
    input_backoff: crate::backoff::Backoff,
    input_restart_at: Option<tokio::time::Instant>,
    hub_tx: mpsc::UnboundedSender<HubMsg>,
    hub_rx: mpsc::UnboundedReceiver<HubMsg>,
    hub: Hub,
    admission: Arc<Admission>,
    unix: Option<(PathBuf, Listener)>,
    tcp: Option<(String, Listener)>,
    state: Persisted,
    state_outcome: watch::Receiver<Outcome>,
    /// The state writes in flight and the events waiting for them.
    gate: state_gate::StateGate,
    /// Numbers and wraps every line the socket and the broker carry.
    stamper: Stamper,
    /// Bumped when a durable sink delivers or fails.
    outbox_changes: watch::Receiver<u64>,
    params: Option<Persisted>,
    recorder: Option<RecorderTask>,
    connection: Connection,
    /// What is probably wrong, for the status and the log (a state file set aside, a state
    /// that cannot be written).
    problems: Vec<String>,
    ready: bool,
    events: Vec<Event>,
    input_ended: bool,
    /// The input's health beyond the core's own hints: rate, silence.
    health: health::InputHealth,
    /// How far the phone's buffers have been fed to the core, saved with the poses.
    phone_resume: crate::io::phyphox::ResumeTracker,
    rig: crate::rig::Rig,
    /// The broker, when `[mqtt]` is configured.
    mqtt: Option<crate::mqtt::Publisher>,
    /// The calibration of each fit on its way to being announced, with its document's
    /// version (a unit change right after a fit must not relabel it).
    fit_cals: VecDeque<(crate::publish::calibration::Calibration, u64)>,
    metrics: crate::metrics::Shared,
    metrics_on: bool,
    core_sample: crate::metrics::CoreSample,
    hub_drops_seen: u64,
    /// Clients closed for sending too much, as last counted into the metrics.
    input_closes_seen: u64,
    input_was_connected: bool,
    _metrics_server: Option<crate::metrics::serve::Server>,
    textfile: Option<crate::metrics::serve::Textfile>,
    _lock: LockFile,
}

/// The unit an event is about, fixed when the core emitted it.
#[derive(Debug, Clone)]
struct Unit {
    device: String,
    key: String,
}

/// How often the daemon asks whether an open port has gone silent.
const LINK_CHECK: Duration = Duration::from_secs(1);

/// The wall time over which the frame rate is compared with the nominal rate.
const RATE_WINDOW: Duration = Duration::from_secs(3);
