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

use crate::config::Config;
use crate::io::atomic::{LockFile, Outcome, Persisted};
use crate::io::record::RecorderTask;
use crate::io::serial::{self, InputMsg, InputSpec};
use crate::io::socket::{self, Admission, Hub, HubMsg, Listener};
use crate::io::state::{Loaded, StateFile};
use crate::pipeline::{Core, Event, PoseAction};
use crate::pose::Pose;
use crate::publish::envelope::{About, MqttLink, Stamper, StatusExtras};
use crate::timestamp::utc;
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, SystemTime};
use tokio::signal::unix::{signal, Signal, SignalKind};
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

/// Runs until SIGTERM/SIGINT, `shutdown`, or the end of a file/stdin input with
/// `exit_on_eof`. Errors are start-up errors (bad state file, socket cannot be bound, an output
/// directory that cannot be written) or [`NotSaved`] at the end; once running, I/O trouble is
/// logged and retried, never fatal.
pub async fn run(cfg: Config, opts: Options) -> anyhow::Result<RunSummary> {
    // Handlers first: a SIGTERM during start-up (which waits for the first state write) is
    // then a clean stop once started, not the default action's abrupt exit.
    let mut sighup = opt_signal(opts.signals, SignalKind::hangup())?;
    let mut sigterm = opt_signal(opts.signals, SignalKind::terminate())?;
    let mut sigint = opt_signal(opts.signals, SignalKind::interrupt())?;
    let mut d = Daemon::start(
        cfg,
        opts.fresh,
        opts.config_path.as_deref(),
        opts.wait_for_client.is_some(),
    )
    .await?;
    let mut shutdown = opts.shutdown;
    let mut metrics_tick = d.metrics_on.then(|| {
        let mut i = tokio::time::interval(METRICS_SAMPLE);
        i.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        i
    });
    if let Some(wait) = opts.wait_for_client {
        tracing::info!(
            timeout_s = wait.as_secs_f64(),
            "waiting for the first client before reading the input"
        );
        let deadline = tokio::time::Instant::now() + wait;
        while d.hub.is_empty() {
            tokio::select! {
                Some(m) = d.hub_rx.recv() => d.hub.handle(m),
                _ = tokio::time::sleep_until(deadline) => {
                    tracing::warn!("no client within {:.1} s: reading the input anyway", wait.as_secs_f64());
                    break;
                }
                _ = recv(&mut sigterm) => { tracing::info!("SIGTERM"); return d.stop().await; }
                _ = recv(&mut sigint) => { tracing::info!("SIGINT"); return d.stop().await; }
                _ = stopped(&mut shutdown) => return d.stop().await,
            }
        }
        d.restart_input();
    }
    let mut link_tick = tokio::time::interval(LINK_CHECK);
    link_tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut watchdog = sd_notify::watchdog_enabled().map(|t| {
        let mut i = tokio::time::interval((t / 2).max(Duration::from_millis(100)));
        i.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        i
    });
    loop {
        let restart_at = d.input_restart_at;
        tokio::select! {
            m = d.input_rx.recv(), if !d.input_ended && restart_at.is_none() => match m {
                Some(m) => {
                    if d.on_input(m) {
                        break;
                    }
                    // A fast replay can have many chunks queued: let the client writers run
                    // between them, or a burst would overflow queues of clients that do read.
                    if !d.hub.is_empty() {
                        tokio::task::yield_now().await;
                    }
                }
                None => d.input_died().await,
            },
            _ = sleep_until(restart_at) => {
                d.input_restart_at = None;
                d.restart_input();
            }
            Some(m) = d.hub_rx.recv() => d.hub.handle(m),
            Ok(()) = d.state_outcome.changed() => d.on_saved(),
            Ok(()) = d.outbox_changes.changed() => {
                // A sink delivered or failed: the status says so (and the metrics).
                d.outbox_changes.borrow_and_update();
                d.announce(Event::Status(Box::new(d.core.status())));
            }
            _ = recv(&mut sighup) => {
                match &opts.config_path {
                    Some(p) => d.reload(p).await,
                    None => tracing::warn!("SIGHUP: no configuration file to reload"),
                }
            }
            _ = recv(&mut sigterm) => { tracing::info!("SIGTERM"); break; }
            _ = recv(&mut sigint) => { tracing::info!("SIGINT"); break; }
            _ = stopped(&mut shutdown) => break,
            _ = tick(&mut metrics_tick) => d.sample_metrics(),
            _ = link_tick.tick() => d.check_link(),
            _ = tick(&mut watchdog) => {
                let _ = crate::io::systemd::notify(&[sd_notify::NotifyState::Watchdog]);
            }
        }
    }
    d.stop().await
}

async fn sleep_until(t: Option<tokio::time::Instant>) {
    match t {
        Some(t) => tokio::time::sleep_until(t).await,
        None => std::future::pending().await,
    }
}
fn opt_signal(on: bool, k: SignalKind) -> std::io::Result<Option<Signal>> {
    if on {
        signal(k).map(Some)
    } else {
        Ok(None)
    }
}

async fn recv(s: &mut Option<Signal>) {
    match s {
        Some(s) => {
            s.recv().await;
        }
        None => std::future::pending().await,
    }
}

async fn stopped(s: &mut Option<watch::Receiver<bool>>) {
    match s {
        Some(rx) => {
            if *rx.borrow() {
                return;
            }
            while rx.changed().await.is_ok() {
                if *rx.borrow() {
                    return;
                }
            }
        }
        None => std::future::pending().await,
    }
}

async fn tick(i: &mut Option<tokio::time::Interval>) {
    match i {
        Some(i) => {
            i.tick().await;
        }
        None => std::future::pending().await,
    }
}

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
    /// Pose count of each queued state write, by sequence number, until it is settled.
    state_counts: VecDeque<(u64, usize)>,
    /// Poses in the last state write that reached the disk.
    saved_count: usize,
    /// The pose set last handed to the state writer.
    queued_poses: Option<Vec<Pose>>,
    /// Events waiting for the state write with that sequence number, with the unit each is
    /// about.
    held: VecDeque<(u64, Event, Unit)>,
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
    /// The core's input hints last logged (`Core::hints`).
    hints: Vec<String>,
    /// Frames decoded since this instant, for the rate check (`check_rate`).
    rate_window: Option<(std::time::Instant, u64)>,
    /// The daemon's own hint: frames arrive far from `rate_hz` where it gives them their time.
    rate_hint: Option<String>,
    /// Whether the open port really sends (a silent one looks like a still device).
    link: crate::io::link_health::LinkHealth,
    /// "no data from PORT for N s", while it lasts.
    link_hint: Option<String>,
    /// How far the phone's buffers have been fed to the core, saved with the poses.
    phone_resume: crate::io::phyphox::ResumeTracker,
    rig: crate::rig::Rig,
    /// The broker, when `[mqtt]` is configured.
    mqtt: Option<crate::mqtt::Publisher>,
    /// The calibration of each fit on its way to being announced, with its document's
    /// version (a unit change right after a fit must not relabel it).
    fit_cals: VecDeque<(crate::rig::Calibration, u64)>,
    metrics: crate::metrics::Shared,
    metrics_on: bool,
    core_sample: crate::metrics::CoreSample,
    hub_drops_seen: u64,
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

fn params_writer(cfg: &Config) -> Option<Persisted> {
    cfg.output
        .file
        .as_ref()
        .map(|p| Persisted::new(p.clone(), 0o644))
}

fn recorder(cfg: &Config) -> Option<RecorderTask> {
    let r = cfg.record.as_ref()?;
    match RecorderTask::spawn(r.path.clone(), r.max_bytes, r.keep) {
        Ok(t) => Some(t),
        Err(e) => {
            tracing::error!(path = %r.path.display(), error = %e, "recording not started");
            None
        }
    }
}

/// The directory a file will be written in exists (created if missing: the daemon owns its
/// output locations) and accepts a new file. Checked at start, so that a typo or a read-only
/// mount is a refusal with the path, not an error per fit for the daemon's life.
fn check_writable_dir(file: &Path, what: &str) -> anyhow::Result<()> {
    let dir = match file.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&dir).map_err(|e| {
        anyhow::anyhow!("{}: cannot create the {what} directory: {e}", dir.display())
    })?;
    let probe = dir.join(format!(".accelcal-probe.{}", std::process::id()));
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
        .map_err(|e| anyhow::anyhow!("{}: cannot write the {what} there: {e}", dir.display()))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

async fn bind_unix(
    p: &Path,
    admission: &Arc<Admission>,
    hub: &mpsc::UnboundedSender<HubMsg>,
) -> anyhow::Result<Listener> {
    let l = socket::listen_unix(p, admission.clone(), hub.clone())
        .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
    tracing::info!(socket = %p.display(), "listening");
    Ok(l)
}

async fn bind_tcp(
    a: &str,
    admission: &Arc<Admission>,
    hub: &mpsc::UnboundedSender<HubMsg>,
) -> anyhow::Result<Listener> {
    let l = socket::listen_tcp(a, admission.clone(), hub.clone())
        .await
        .map_err(|e| anyhow::anyhow!("{a}: {e}"))?;
    tracing::info!(tcp = %l.local_addr().unwrap_or_else(|| a.to_string()), "listening");
    Ok(l)
}

impl Daemon {
    async fn start(
        cfg: Config,
        fresh: bool,
        file: Option<&Path>,
        defer_input: bool,
    ) -> anyhow::Result<Daemon> {
        let device = cfg.source().identity();
        let core_cfg = cfg.core_config();
        if cfg.input.format == crate::config::Format::Witmotion && cfg.input.columns.is_some() {
            tracing::warn!(
                "input.columns is ignored for format = \"witmotion\" (fixed frame layout)"
            );
        }
        check_writable_dir(&cfg.state.path, "state")?;
        let lock_path = {
            let mut s = cfg.state.path.clone().into_os_string();
            s.push(".lock");
            PathBuf::from(s)
        };
        let lock = LockFile::acquire(&lock_path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", lock_path.display()))?;
        if let Some(p) = &cfg.output.file {
            check_writable_dir(p, "parameters file")?;
        }
        if let Some(r) = &cfg.record {
            check_writable_dir(&r.path, "recording")?;
        }
        if let Some(d) = &cfg.output.dir {
            // Created here, or refused: a missing directory would fail every unit's document.
            check_writable_dir(&d.join("unit.json"), "unit documents")?;
        }
        if let Some(p) = cfg.archive.as_ref().and_then(|a| a.path.as_ref()) {
            check_writable_dir(p, "archive")?;
        }
        let mut problems = Vec::new();
        let mut saved_phone = None;
        let poses = if fresh {
            tracing::info!("--fresh: starting with no poses");
            Vec::new()
        } else {
            match StateFile::load_or_set_aside(
                &cfg.state.path,
                &device,
                &core_cfg.format,
                core_cfg.poses.max_poses,
            )? {
                Loaded::Resumed { state, note } => {
                    if let Some(n) = note {
                        tracing::info!(state = %cfg.state.path.display(), "{n}");
                    }
                    tracing::info!(poses = state.poses.len(), state = %cfg.state.path.display(), "resuming");
                    saved_phone = state.phone.clone();
                    state.poses
                }
                Loaded::SetAside { to, why } => {
                    let msg = format!(
                        "state file set aside as {} ({why}); started with no poses",
                        to.display()
                    );
                    tracing::error!("{msg}");
                    problems.push(msg);
                    tracing::info!(poses = 0, state = %cfg.state.path.display(), "resuming");
                    Vec::new()
                }
                Loaded::None => Vec::new(),
            }
        };
        let core = Core::with_poses(core_cfg, poses);
        let rig = crate::rig::Rig::open(&cfg, fresh)?;
        let rig_name = rig.rig_name().to_string();
        let outbox_changes = crate::publish::outbox::lock(rig.outbox()).changes();
        let metrics = std::sync::Arc::new(crate::metrics::Metrics::new());
        let mut metrics_server = None;
        let mut textfile = None;
        if let Some(m) = &cfg.metrics {
            if let Some(a) = &m.listen {
                let s = crate::metrics::serve::listen(a, metrics.clone())
                    .await
                    .map_err(|e| anyhow::anyhow!("metrics.listen: {a}: {e}"))?;
                tracing::info!(metrics = %format!("http://{}/metrics", s.addr), "listening");
                metrics_server = Some(s);
            }
            if let Some(t) = &m.textfile {
                check_writable_dir(t, "metrics textfile")?;
                textfile = Some(crate::metrics::serve::Textfile::start(
                    t.clone(),
                    Duration::from_secs_f64(m.textfile_interval_s),
                    metrics.clone(),
                ));
            }
        }
        let mqtt = match &cfg.mqtt {
            Some(m) => {
                let s = crate::mqtt::Settings::from_config(
                    m,
                    &crate::rig::rig_name(cfg.archive.as_ref()),
                    &cfg.state.path.display().to_string(),
                )?;
                Some(crate::mqtt::Publisher::start(
                    s,
                    rig.device(),
                    metrics.mqtt.clone(),
                    rig.outbox().clone(),
                ))
            }
            None => None,
        };
        let (hub_tx, hub_rx) = mpsc::unbounded_channel();
        let admission = Admission::new(cfg.output.client_queue, None);
        // A listener that cannot be bound (another rig's instance on the same port, a daemon
        // already serving the socket) is named by its key and the file that set it.
        let at_key = |key: &str, e: anyhow::Error| -> anyhow::Error {
            let mut why = format!("cannot listen on {e:#}");
            if key == "output.tcp" {
                why.push_str(
                    "; another program (another accelcal instance?) has that port: give each \
                     instance its own, or remove the key",
                );
            }
            match file {
                Some(f) => crate::config::ConfigError::at_key(f, key, why).into(),
                None => anyhow::anyhow!("{key}: {why}"),
            }
        };
        let unix = match &cfg.output.socket {
            Some(p) => Some((
                p.clone(),
                bind_unix(p, &admission, &hub_tx)
                    .await
                    .map_err(|e| at_key("output.socket", e))?,
            )),
            None => None,
        };
        let tcp = match &cfg.output.tcp {
            Some(a) => {
                if cfg.output.allow_remote {
                    tracing::warn!(tcp = %a, "allow_remote: the event stream is served without authentication beyond this host");
                }
                Some((
                    a.clone(),
                    bind_tcp(a, &admission, &hub_tx)
                        .await
                        .map_err(|e| at_key("output.tcp", e))?,
                ))
            }
            None => None,
        };
        let (tx, input_rx) = mpsc::channel(256);
        let phone_resume = crate::io::phyphox::ResumeTracker::from_saved(saved_phone);
        let input = if defer_input {
            // Started by `restart_input` once a client is there; until then nothing arrives.
            tokio::spawn(async move {
                let _tx = tx;
                std::future::pending::<()>().await
            })
        } else {
            serial::spawn(
                InputSpec::from_config(&cfg).resuming(phone_resume.point()),
                tx,
            )
        };
        let state = Persisted::new(cfg.state.path.clone(), 0o644);
        let state_outcome = state.outcome();
        let mut d = Daemon {
            params: params_writer(&cfg),
            recorder: recorder(&cfg),
            cfg,
            core,
            device,
            input,
            input_rx,
            input_started: tokio::time::Instant::now(),
            input_backoff: crate::backoff::Backoff::new(INPUT_RESTART_FIRST, INPUT_RESTART_MAX),
            input_restart_at: None,
            hub_tx,
            hub_rx,
            hub: Hub::default(),
            admission,
            unix,
            tcp,
            state,
            state_outcome,
            state_counts: VecDeque::new(),
            saved_count: 0,
            queued_poses: None,
            held: VecDeque::new(),
            stamper: Stamper::new(&rig_name),
            outbox_changes,
            connection: Connection::Starting,
            problems,
            ready: false,
            events: Vec::new(),
            input_ended: false,
            hints: Vec::new(),
            rate_window: None,
            rate_hint: None,
            link: Default::default(),
            link_hint: None,
            phone_resume,
            rig,
            mqtt,
            fit_cals: VecDeque::new(),
            metrics_on: metrics_server.is_some() || textfile.is_some(),
            metrics,
            core_sample: Default::default(),
            hub_drops_seen: 0,
            input_was_connected: false,
            _metrics_server: metrics_server,
            textfile,
            _lock: lock,
        };
        // Saving at once makes `--fresh` stick, records the device identity, and proves the
        // state can be written before anything is captured.
        d.save_state();
        if let Err(e) = d.state.flush().await {
            anyhow::bail!("{}: cannot save the state: {e}", d.state.path().display());
        }
        d.on_saved();
        let hello = d.hello_info();
        d.hub.set_hello(hello);
        let mut first = Vec::new();
        if let Some(f) = d.core.fit_event() {
            first.push(Event::Fit(Box::new(f.clone())));
        }
        first.push(Event::Status(Box::new(d.core.status())));
        d.publish(first);
        Ok(d)
    }

    fn restart_input(&mut self) {
        self.input.abort();
        let (tx, rx) = mpsc::channel(256);
        self.input_rx = rx;
        self.input_ended = false;
        self.input_started = tokio::time::Instant::now();
        let spec = InputSpec::from_config(&self.cfg).resuming(self.phone_resume.point());
        self.input = serial::spawn(spec, tx);
    }

    /// The input task ended without `End`: it panicked (or was cancelled). Log why and start
    /// it again after a backoff that doubles per death, so a task that dies at once is retried
    /// a few times a minute rather than in a hot loop.
    async fn input_died(&mut self) {
        let why = match (&mut self.input).await {
            Err(e) if e.is_panic() => {
                format!("panicked: {}", serial::panic_text(e.into_panic().as_ref()))
            }
            Err(e) => e.to_string(),
            Ok(()) => "ended".into(),
        };
        if self.input_started.elapsed() >= INPUT_RESTART_RESET {
            self.input_backoff.reset();
        }
        let wait = self.input_backoff.next_wait();
        tracing::error!(
            reason = %why,
            retry_in_ms = wait.as_millis() as u64,
            "input task died; restarting it"
        );
        self.set_disconnected(format!("input task {why}"));
        self.publish(vec![Event::Status(Box::new(self.core.status()))]);
        self.input_restart_at = Some(tokio::time::Instant::now() + wait);
    }

    /// Disconnected with this reason; `since` is kept across changes of reason within one
    /// outage, so the status shows the current cause and how long the outage has lasted.
    fn set_disconnected(&mut self, reason: String) {
        let since = match &self.connection {
            Connection::Disconnected { since, .. } => *since,
            _ => SystemTime::now(),
        };
        self.connection = Connection::Disconnected { since, reason };
    }

    /// Returns true when the daemon should stop (the input ended and `exit_on_eof`).
    fn on_input(&mut self, m: InputMsg) -> bool {
        match m {
            InputMsg::Data(b) => {
                if let Some(r) = self.recorder.as_mut() {
                    r.write(&b);
                }
                self.metrics.bytes.inc_by(b.len() as u64);
                self.link.bytes(b.len(), std::time::Instant::now());
                let mut ev = std::mem::take(&mut self.events);
                ev.clear();
                let t0 = std::time::Instant::now();
                self.rig.feed(&mut self.core, &b, &mut ev);
                let mut hints = self.core.hints();
                self.check_rate();
                self.link_hint = None;
                hints.extend(self.rate_hint.clone());
                if hints != self.hints {
                    // The input went wrong, or right again: say so once, in the log and in a
                    // status (no other event may come while nothing decodes).
                    for h in hints.iter().filter(|h| !self.hints.contains(h)) {
                        tracing::warn!("input: {h}");
                    }
                    self.hints = hints;
                    ev.push(Event::Status(Box::new(self.core.status())));
                }
                self.observe_fit_time(&ev, t0);
                if !ev.is_empty() {
                    self.publish_drain(&mut ev);
                }
                self.events = ev;
            }
            InputMsg::Frames(frames) => {
                if let Some(r) = self.recorder.as_mut() {
                    let text: String = frames.iter().map(crate::io::phyphox::frame_line).collect();
                    r.write(text.as_bytes());
                }
                self.link.frames_arrived(std::time::Instant::now());
                let mut ev = std::mem::take(&mut self.events);
                ev.clear();
                let t0 = std::time::Instant::now();
                self.phone_resume.frames(&frames);
                self.core.frames_into(&frames, &mut ev);
                self.observe_fit_time(&ev, t0);
                if !ev.is_empty() {
                    self.publish_drain(&mut ev);
                }
                self.events = ev;
            }
            InputMsg::Connected(dev) => {
                tracing::info!(device = %dev, "connected");
                self.metrics.input_connected.set(1);
                if self.input_was_connected {
                    self.metrics.input_reconnects.inc();
                }
                self.input_was_connected = true;
                self.rate_window = None;
                self.link
                    .connected(std::time::Instant::now(), self.core.decode_stats().frames);
                let mut ev = self.rig.connected(&mut self.core, &dev);
                self.connection = Connection::Connected {
                    device: dev,
                    since: SystemTime::now(),
                };
                self.notify_ready();
                ev.push(Event::Status(Box::new(self.core.status())));
                self.publish(ev);
            }
            InputMsg::PhoneSession(s) => self.phone_resume.session(s),
            InputMsg::Identified(id) => {
                let ev = self.rig.identified(&mut self.core, id);
                if !ev.is_empty() {
                    self.publish(ev);
                }
            }
            InputMsg::Retrying(why) => {
                tracing::warn!(error = %why, "cannot open input; retrying");
                self.link.disconnected();
                self.link_hint = None;
                self.set_disconnected(why);
                self.notify_ready();
                self.publish(vec![Event::Status(Box::new(self.core.status()))]);
            }
            InputMsg::Disconnected(why) => {
                tracing::warn!(reason = %why, "disconnected");
                self.link.disconnected();
                self.link_hint = None;
                self.metrics.input_connected.set(0);
                if let Some(r) = self.recorder.as_mut() {
                    r.mark_gap(matches!(self.cfg.input.format, crate::config::Format::Text));
                }
                self.connection = Connection::Disconnected {
                    since: SystemTime::now(),
                    reason: why,
                };
                let mut ev = self.core.disconnected();
                ev.push(Event::Status(Box::new(self.core.status())));
                self.publish(ev);
            }
            InputMsg::End => {
                tracing::info!("input ended");
                self.metrics.input_connected.set(0);
                self.connection = Connection::Ended {
                    since: SystemTime::now(),
                };
                let mut ev = self.core.finish();
                ev.push(Event::Status(Box::new(self.core.status())));
                self.publish(ev);
                self.notify_ready();
                // Without exit_on_eof the daemon keeps serving the result; the input is not
                // read again until a SIGHUP changes it.
                self.input_ended = true;
                return self.cfg.input.exit_on_eof;
            }
        }
        false
    }

    /// A fit among `ev`: the step that made it took this long (the fit dominates it).
    fn observe_fit_time(&self, ev: &[Event], t0: std::time::Instant) {
        if ev.iter().any(|e| matches!(e, Event::Fit(_))) {
            self.metrics
                .fit_duration_s
                .observe(t0.elapsed().as_secs_f64());
        }
    }

    /// The core's counters and the socket's clients into the metrics.
    fn sample_metrics(&mut self) {
        self.core_sample.sample(&self.core, &self.metrics);
        self.metrics.socket_clients.set(self.hub.len() as i64);
        self.count_hub_drops();
        let outbox = crate::publish::outbox::lock(self.rig.outbox()).status();
        self.metrics.observe_outbox(&outbox);
    }

    fn count_hub_drops(&mut self) {
        let d = self.hub.drops();
        self.metrics
            .client_drops
            .inc_by(d.saturating_sub(self.hub_drops_seen));
        self.hub_drops_seen = d;
    }

    /// The nominal rate that gives frames their time: WitMotion's, or a text stream's without
    /// a `t` column. `None` when the stream carries its own time.
    fn nominal_rate_hz(&self) -> Option<f64> {
        match &self.core.config().format {
            crate::decode::FormatSpec::WitMotion { rate_hz } => Some(*rate_hz),
            crate::decode::FormatSpec::Text(t) if !t.columns.has_time() => t.rate_hz,
            _ => None,
        }
    }

    /// Frames per wall second over windows of [`RATE_WINDOW`], against the nominal rate: a
    /// stream at 100× `rate_hz` makes holds look 100× longer in stream time (and one at a
    /// hundredth, too short), so nothing it gives is right. This needs a clock, so it is the
    /// shell's check; the figure and the verdict go into the status's hints.
    fn check_rate(&mut self) {
        let Some(nominal) = self.nominal_rate_hz() else {
            return;
        };
        let now = std::time::Instant::now();
        let frames = self.core.decode_stats().frames;
        let Some((t0, f0)) = self.rate_window else {
            self.rate_window = Some((now, frames));
            return;
        };
        let dt = now.duration_since(t0);
        if dt < RATE_WINDOW {
            return;
        }
        self.rate_window = Some((now, frames));
        let n = frames.saturating_sub(f0);
        if n < 10 {
            // Too few to say (an idle or unplugged device is not a wrong rate).
            return;
        }
        let hz = n as f64 / dt.as_secs_f64();
        self.rate_hint = (hz > 2.0 * nominal || hz < 0.5 * nominal).then(|| {
            format!(
                "frames arrive at {hz:.0} Hz but rate_hz = {nominal} gives them their time (no \
                 time column): stream time runs {:.2}× wall time; set rate_hz to the device's rate",
                hz / nominal
            )
        });
    }

    /// Once a second: a port that opened and has sent nothing for a while is said in the
    /// status's hints and the log, once (bytes that do not decode have the core's own hint).
    fn check_link(&mut self) {
        use crate::io::link_health::LinkProblem;
        let source = self.cfg.source().identity();
        let hint = match self
            .link
            .problem(std::time::Instant::now(), self.core.decode_stats().frames)
        {
            Some(p @ LinkProblem::Silent { .. }) => Some(p.describe(&source)),
            _ => None,
        };
        // Said when it starts; the seconds it has lasted do not make a new hint.
        if hint.is_some() == self.link_hint.is_some() {
            return;
        }
        if let Some(h) = &hint {
            tracing::warn!("input: {h}");
        }
        self.link_hint = hint;
        self.announce(Event::Status(Box::new(self.core.status())));
    }

    fn notify_ready(&mut self) {
        if !self.ready {
            self.ready = true;
            let _ = crate::io::systemd::notify(&[sd_notify::NotifyState::Ready]);
        }
    }

    fn publish(&mut self, mut ev: Vec<Event>) {
        self.publish_drain(&mut ev);
    }

    /// Writes the parameters file and logs; saves the pose set if it changed; then announces
    /// the events to clients — at once, or once the state holding the change is on disk.
    fn publish_drain(&mut self, ev: &mut Vec<Event>) {
        let mut poses_changed = false;
        // The unit each event is about, fixed now: a device change later in the batch must
        // not relabel the events before it when they are announced.
        let mut devices = Vec::with_capacity(ev.len());
        for e in ev.iter_mut() {
            self.rig.on_event(e);
            devices.push(self.unit());
            if self.mqtt.is_some() && matches!(e, Event::Fit(_)) {
                self.fit_cals
                    .push_back((self.rig.calibration().clone(), self.rig.doc_version()));
            }
            match e {
                Event::DeviceChanged { .. } => poses_changed = true,
                Event::Warning { what, reason, .. } => {
                    tracing::warn!(what = %what, "{reason}");
                }
                // The connection as it is now, not when a held status is released.
                Event::Status(s) => s.connection = Some(self.connection.describe()),
                Event::Pose(p) if matches!(p.action, PoseAction::Added | PoseAction::Merged) => {
                    poses_changed = true;
                    tracing::info!(
                        action = ?p.action,
                        poses = p.poses,
                        dir = p.dir_name.as_deref().unwrap_or(""),
                        "pose"
                    );
                }
                Event::Fit(f) => {
                    if let Some(w) = &self.params {
                        w.set(crate::publish::document::render(w.path(), &f.params));
                    }
                    tracing::info!(
                        state = f.state.as_str(),
                        poses = f.params.poses,
                        "fit published"
                    );
                }
                _ => {}
            }
        }
        let gate = if poses_changed {
            self.save_state()
        } else {
            None
        };
        // Anything after a held event waits too: clients see events in order.
        match gate.or(self.held.back().map(|(s, _, _)| *s)) {
            Some(seq) => {
                self.held
                    .extend(ev.drain(..).zip(devices).map(|(e, d)| (seq, e, d)));
                self.release_saved();
            }
            None => {
                for (e, d) in ev.drain(..).zip(devices) {
                    self.announce_for(e, &d);
                }
            }
        }
    }

    /// The unit on the link now.
    fn unit(&self) -> Unit {
        Unit {
            device: self.rig.device().to_string(),
            key: self.rig.calibration().key.clone(),
        }
    }

    /// To clients (and, for a status, systemd), about the unit on the link now.
    fn announce(&mut self, e: Event) {
        let u = self.unit();
        self.announce_for(e, &u);
    }

    /// The daemon's own status fields, beside the core's (the core knows nothing of disks);
    /// also tells systemd.
    fn status_extras(&mut self, s: &mut crate::pipeline::Status) -> StatusExtras {
        let rig_hint = self.rig.hint();
        for h in self
            .rate_hint
            .iter()
            .chain(&self.link_hint)
            .chain(&rig_hint)
        {
            if !s.hints.contains(h) {
                s.hints.push(h.clone());
            }
        }
        // The core ranks every direction (the guided session walks down the list); on the
        // wire the best few are enough unless the configuration asks for all.
        s.next.truncate(self.cfg.output.status_next);
        if s.connection.is_none() {
            s.connection = Some(self.connection.describe());
        }
        let outbox = crate::publish::outbox::lock(self.rig.outbox()).status();
        let msg = format!(
            "{}: {} poses (min {}); {}; {} saved{}{}",
            s.state.as_str(),
            s.poses,
            s.min_poses,
            s.connection.as_deref().unwrap_or(""),
            self.saved_count,
            self.problems
                .iter()
                .map(|p| format!("; {p}"))
                .collect::<String>(),
            outbox
                .sinks
                .iter()
                .filter(|(_, st)| st.pending > 0)
                .map(|(k, st)| format!("; {k}: {} pending", st.pending))
                .collect::<String>()
        );
        let _ = crate::io::systemd::notify(&[sd_notify::NotifyState::Status(&msg)]);
        self.metrics.observe_outbox(&outbox);
        StatusExtras {
            saved_poses: self.saved_count,
            problems: self.problems.clone(),
            mqtt: self.mqtt.as_ref().map(|m| MqttLink {
                connected: m.connected(),
                dropped_events: m.dropped(),
            }),
            outbox: (!outbox.sinks.is_empty()).then_some(outbox),
        }
    }

    /// To clients, the broker and (for a status) systemd, about `unit`.
    fn announce_for(&mut self, mut e: Event, unit: &Unit) {
        if let Event::DeviceChanged { .. } = &e {
            let hello = self.hello_info();
            self.hub.set_hello(hello);
        }
        let extras = match &mut e {
            Event::Status(s) => Some(self.status_extras(s)),
            _ => None,
        };
        self.metrics.on_event(&e);
        if self.hub.is_empty()
            && self.mqtt.is_none()
            && !matches!(e, Event::Status(_) | Event::Fit(_))
        {
            return;
        }
        let about = About {
            device: &unit.device,
            unit_key: Some(&unit.key),
        };
        let line = self.stamper.event(&e, extras.as_ref(), about);
        self.hub.set_next_seq(self.stamper.next_seq());
        if let Some(m) = self.mqtt.as_mut() {
            let cal = match e {
                Event::Fit(_) => self.fit_cals.pop_front(),
                _ => None,
            };
            let cal =
                cal.unwrap_or_else(|| (self.rig.calibration().clone(), self.rig.doc_version()));
            m.on_event(&e, &line, &unit.device, &cal.0, cal.1);
        }
        let mut text = line.text;
        text.push('\n');
        let line: Arc<str> = text.into();
        match e {
            Event::Status(_) => self.hub.set_latest_status(line.clone()),
            Event::Fit(_) => self.hub.set_latest_fit(line.clone()),
            _ => {}
        }
        self.hub.broadcast(&line);
        if self.hub.drops() != self.hub_drops_seen {
            self.count_hub_drops();
        }
    }

    /// What a new connection's `hello` says: the unit on the link and the rig.
    fn hello_info(&self) -> crate::publish::envelope::HelloInfo {
        crate::publish::envelope::HelloInfo {
            device: self.rig.device().to_string(),
            rig: self.rig.rig_name().to_string(),
        }
    }

    /// Hands the pose set to the state writer if it changed; returns the write's number.
    fn save_state(&mut self) -> Option<u64> {
        let poses = self.core.poses();
        if self.queued_poses.as_deref() == Some(poses) {
            return None;
        }
        self.queued_poses = Some(poses.to_vec());
        let mut s = StateFile::new(
            self.device.clone(),
            self.core.config().format.clone(),
            poses.to_vec(),
        );
        s.phone = self.phone_resume.point();
        let seq = self.state.set(s.to_json());
        self.state_counts.push_back((seq, poses.len()));
        Some(seq)
    }

    /// The state writer made progress: update the saved count and problems, release events.
    fn on_saved(&mut self) {
        let o = self.state_outcome.borrow_and_update().clone();
        while let Some(&(seq, n)) = self.state_counts.front() {
            if seq > o.settled {
                break;
            }
            if seq <= o.ok {
                self.saved_count = n;
            }
            self.state_counts.pop_front();
        }
        let was = self.problems.len();
        self.problems.retain(|p| !p.starts_with("state not saved"));
        if let Some(e) = &o.error {
            self.problems.push(format!(
                "state not saved ({}: {e}); {} poses on disk",
                self.state.path().display(),
                self.saved_count
            ));
        }
        let changed = was != self.problems.len() || o.error.is_some();
        let before = self.held.len();
        self.release_saved();
        if changed && before == self.held.len() {
            // No held status carries the news: send one.
            self.announce(Event::Status(Box::new(self.core.status())));
        }
    }

    fn release_saved(&mut self) {
        let settled = self.state_outcome.borrow().settled;
        while self.held.front().is_some_and(|(seq, _, _)| *seq <= settled) {
            if let Some((_, e, d)) = self.held.pop_front() {
                self.announce_for(e, &d);
            }
        }
    }

    fn release_all(&mut self) {
        while let Some((_, e, d)) = self.held.pop_front() {
            self.announce_for(e, &d);
        }
    }

    /// SIGHUP. A bad file is logged and the running configuration kept.
    async fn reload(&mut self, path: &std::path::Path) {
        let _ = crate::io::systemd::notify(&[sd_notify::NotifyState::Reloading]);
        let mut new = match Config::load(path) {
            Ok(c) => c,
            Err(e) => {
                tracing::error!(error = %e, "SIGHUP: configuration not reloaded");
                let _ = crate::io::systemd::notify(&[sd_notify::NotifyState::Ready]);
                return;
            }
        };
        tracing::info!(config = %path.display(), "SIGHUP: reloading");
        keep_restart_only_keys(&self.cfg, &mut new);
        let old_cc = self.core.config().clone();
        let new_cc = new.core_config();
        let same_poses = crate::io::state::pose_identity(&new_cc.format)
            == crate::io::state::pose_identity(&old_cc.format);
        if new.source().identity() != self.device || !same_poses {
            tracing::error!(
                "SIGHUP: the device, the axis mapping or the format's units changed; the saved \
                 poses belong to the old ones, so the input is kept — restart with --fresh to \
                 switch"
            );
            let _ = crate::io::systemd::notify(&[sd_notify::NotifyState::Ready]);
            return;
        }
        if new_cc.format != old_cc.format {
            tracing::info!(
                "SIGHUP: input timing settings changed (they do not change the poses); applied"
            );
        }
        let mut ev = Vec::new();
        let input_changed = InputSpec::from_config(&new) != InputSpec::from_config(&self.cfg);
        if new_cc.still != old_cc.still
            || new_cc.poses != old_cc.poses
            || new_cc.format != old_cc.format
        {
            // Detector, pose-set and decoder settings live inside the core: rebuild it from
            // its poses.
            ev.extend(self.core.disconnected());
            let poses = self.core.poses().to_vec();
            self.core = Core::with_poses(new_cc.clone(), poses);
            if let Some(f) = self.core.fit_event() {
                ev.push(Event::Fit(Box::new(f.clone())));
            }
        } else if new_cc.fit != old_cc.fit
            || new_cc.min_poses != old_cc.min_poses
            || new_cc.targets != old_cc.targets
            || new_cc.g_source != old_cc.g_source
        {
            ev.extend(self.core.reconfigure(
                new_cc.fit.clone(),
                new_cc.min_poses,
                new_cc.targets.clone(),
                new_cc.g_source.clone(),
            ));
        }
        if new.output.file != self.cfg.output.file {
            let ok = match &new.output.file {
                Some(p) => match check_writable_dir(p, "parameters file") {
                    Ok(()) => true,
                    Err(e) => {
                        tracing::error!(error = %e, "SIGHUP: parameters file kept where it was");
                        new.output.file = self.cfg.output.file.clone();
                        false
                    }
                },
                None => true,
            };
            if ok {
                self.params = params_writer(&new);
                if let (Some(_), Some(f)) = (&self.params, self.core.fit_event()) {
                    ev.push(Event::Fit(Box::new(f.clone())));
                }
            }
        }
        self.admission.set_queue(new.output.client_queue);
        self.rebind(&mut new).await;
        if new.record != self.cfg.record {
            self.recorder = recorder(&new);
        }
        self.cfg = new;
        if input_changed {
            tracing::info!("SIGHUP: input settings changed; reopening");
            self.connection = Connection::Disconnected {
                since: SystemTime::now(),
                reason: "reopening with new settings".into(),
            };
            ev.extend(self.core.disconnected());
            self.input_restart_at = None;
            self.restart_input();
        }
        ev.push(Event::Status(Box::new(self.core.status())));
        self.publish(ev);
        self.save_state();
        let _ = crate::io::systemd::notify(&[sd_notify::NotifyState::Ready]);
    }
}

/// The keys a SIGHUP does not apply, each named in a log line and kept as it was (so the
/// running configuration says what is in effect): what owns a file or a connection for the
/// daemon's life. The state file carries the daemon's lock and the rig's `<state>.rig.json`
/// beside it; the archive and the units' directory belong to the outbox's open calibration;
/// the id line decides which unit the open calibration is; the broker session and the
/// metrics listener are set up once.
fn keep_restart_only_keys(old: &Config, new: &mut Config) {
    let mut kept = Vec::new();
    if new.state.path != old.state.path {
        kept.push("[state] path");
        new.state.path = old.state.path.clone();
    }
    if new.archive != old.archive {
        kept.push("[archive]");
        new.archive = old.archive.clone();
    }
    if new.output.dir != old.output.dir {
        kept.push("[output] dir");
        new.output.dir = old.output.dir.clone();
    }
    if new.input.id_line != old.input.id_line {
        kept.push("[input] id_line");
        new.input.id_line = old.input.id_line.clone();
    }
    if new.log != old.log {
        kept.push("[log]");
        new.log = old.log.clone();
    }
    if new.mqtt != old.mqtt {
        kept.push("[mqtt]");
        new.mqtt = old.mqtt.clone();
    }
    if new.metrics != old.metrics {
        kept.push("[metrics]");
        new.metrics = old.metrics.clone();
    }
    for key in kept {
        tracing::warn!(
            key,
            "SIGHUP: changed, but takes effect at the next start; kept as it was"
        );
    }
}

impl Daemon {
    /// New listeners are bound before the old ones are dropped, and only if every one of them
    /// binds: a SIGHUP never leaves the daemon without a socket. On failure the old listeners
    /// stay and `new` is given the old addresses back, so the running configuration says
    /// what is actually served.
    async fn rebind(&mut self, new: &mut Config) {
        let unix_changed = new.output.socket.as_ref() != self.unix.as_ref().map(|(p, _)| p);
        let tcp_changed = new.output.tcp.as_ref() != self.tcp.as_ref().map(|(a, _)| a);
        if !unix_changed && !tcp_changed {
            return;
        }
        let mut unix = None;
        let mut tcp = None;
        let mut failed = None;
        if unix_changed {
            if let Some(p) = &new.output.socket {
                match bind_unix(p, &self.admission, &self.hub_tx).await {
                    Ok(l) => unix = Some((p.clone(), l)),
                    Err(e) => failed = Some(e),
                }
            }
        }
        if tcp_changed && failed.is_none() {
            if let Some(a) = &new.output.tcp {
                match bind_tcp(a, &self.admission, &self.hub_tx).await {
                    Ok(l) => tcp = Some((a.clone(), l)),
                    Err(e) => failed = Some(e),
                }
            }
        }
        if let Some(e) = failed {
            // A new Unix listener that did bind is dropped here, removing only its own path.
            drop(unix);
            tracing::error!(
                error = %e,
                "SIGHUP: cannot listen; keeping the old listeners ({})",
                self.listening()
            );
            new.output.socket = self.unix.as_ref().map(|(p, _)| p.clone());
            new.output.tcp = self.tcp.as_ref().map(|(a, _)| a.clone());
            return;
        }
        if unix_changed {
            self.unix = unix;
        }
        if tcp_changed {
            self.tcp = tcp;
        }
    }

    fn listening(&self) -> String {
        let mut v: Vec<String> = Vec::new();
        if let Some((p, _)) = &self.unix {
            v.push(p.display().to_string());
        }
        if let Some((a, l)) = &self.tcp {
            v.push(l.local_addr().unwrap_or_else(|| a.clone()));
        }
        if v.is_empty() {
            "none".into()
        } else {
            v.join(", ")
        }
    }

    /// Finalise a hold in progress, write everything, close the listeners. An error if the
    /// last state or parameters could not be written.
    async fn stop(mut self) -> anyhow::Result<RunSummary> {
        let _ = crate::io::systemd::notify(&[sd_notify::NotifyState::Stopping]);
        self.input.abort();
        if !matches!(self.connection, Connection::Ended { .. }) {
            let ev = self.core.disconnected();
            self.publish(ev);
        }
        self.save_state();
        let mut unsaved = Vec::new();
        if let Err(e) = self.state.flush().await {
            tracing::error!(path = %self.state.path().display(), error = %e, "state not saved");
            unsaved.push(format!(
                "{}: state not saved: {e} ({} poses in memory)",
                self.state.path().display(),
                self.core.poses().len()
            ));
        }
        self.on_saved();
        self.release_all();
        if let Some(w) = &self.params {
            if let Err(e) = w.flush().await {
                tracing::error!(path = %w.path().display(), error = %e, "parameters not saved");
                unsaved.push(format!("{}: parameters not saved: {e}", w.path().display()));
            }
        }
        self.rig.flush().await;
        if let Some(m) = self.mqtt.take() {
            m.shutdown().await;
        }
        self.rig.stop_outbox(OUTBOX_STOP_WAIT).await;
        self.sample_metrics();
        if let Some(t) = &self.textfile {
            if let Err(e) = t.flush().await {
                tracing::error!(path = %t.path().display(), error = %e, "metrics not written");
            }
        }
        if let Some(r) = self.recorder.take() {
            let _ = tokio::task::spawn_blocking(move || r.finish()).await;
        }
        self.unix = None;
        self.tcp = None;
        self.hub.close(Duration::from_secs(2)).await;
        tracing::info!(poses = self.core.poses().len(), "stopped");
        let status = self.core.status();
        if unsaved.is_empty() {
            Ok(RunSummary {
                frames: status.decode.frames,
                poses: status.poses,
                state: status.state.as_str().to_string(),
                params: self.core.fit_event().map(|f| f.params.clone()),
                refused: status.refused,
            })
        } else {
            Err(NotSaved(unsaved.join("; ")).into())
        }
    }
}

/// How long a stop waits for the archive to take what the outbox holds (the rest is
/// delivered at the next start).
const OUTBOX_STOP_WAIT: Duration = Duration::from_secs(3);

/// How often the daemon asks whether an open port has gone silent.
const LINK_CHECK: Duration = Duration::from_secs(1);

/// The wall time over which the frame rate is compared with the nominal rate.
const RATE_WINDOW: Duration = Duration::from_secs(3);
