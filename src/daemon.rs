//! `accelcal run`: the core on a live port, for months, unattended (modelled on gpsd).
//!
//! One task owns the [`Core`] and everything that mutates with it; the port, the listeners,
//! each client and each output file have their own tasks, so nothing slow — a disk, a client,
//! a device being replugged — can stall the pipeline. The invariants:
//! - a captured pose is never lost: the pose set is saved (atomically) after every change,
//!   reloaded at start, and an unplug or shutdown first finalises a hold in progress;
//! - the parameters file is replaced atomically on each published fit, never torn;
//! - a client that does not read is dropped, not waited for.

use crate::config::Config;
use crate::io::atomic::{LockFile, Persisted};
use crate::io::record::Recorder;
use crate::io::serial::{self, InputMsg, InputSpec};
use crate::io::socket::{self, Client, Hub, Listener};
use crate::io::state::StateFile;
use crate::pipeline::{Core, Event, PoseAction};
use crate::pose::Pose;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, SystemTime};
use tokio::signal::unix::{signal, Signal, SignalKind};
use tokio::sync::{mpsc, watch};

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
}

/// Runs until SIGTERM/SIGINT, `shutdown`, or the end of a file/stdin input with
/// `exit_on_eof`. Errors are start-up errors (bad state file, socket cannot be bound); once
/// running, I/O trouble is logged and retried, never fatal.
pub async fn run(cfg: Config, opts: Options) -> anyhow::Result<()> {
    let mut d = Daemon::start(cfg, opts.fresh).await?;
    let mut sighup = opt_signal(opts.signals, SignalKind::hangup())?;
    let mut sigterm = opt_signal(opts.signals, SignalKind::terminate())?;
    let mut sigint = opt_signal(opts.signals, SignalKind::interrupt())?;
    let mut shutdown = opts.shutdown;
    let mut watchdog = sd_notify::watchdog_enabled().map(|t| {
        let mut i = tokio::time::interval((t / 2).max(Duration::from_millis(100)));
        i.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        i
    });
    loop {
        tokio::select! {
            m = d.input_rx.recv() => match m {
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
                None => {
                    // The input task ended without `End` (it panicked): start it again.
                    tracing::error!("input task ended unexpectedly; restarting it");
                    d.restart_input();
                }
            },
            Some(c) = d.joins_rx.recv() => d.hub.add(c),
            _ = recv(&mut sighup) => {
                match &opts.config_path {
                    Some(p) => d.reload(p).await,
                    None => tracing::warn!("SIGHUP: no configuration file to reload"),
                }
            }
            _ = recv(&mut sigterm) => { tracing::info!("SIGTERM"); break; }
            _ = recv(&mut sigint) => { tracing::info!("SIGINT"); break; }
            _ = stopped(&mut shutdown) => break,
            _ = tick(&mut watchdog) => {
                let _ = sd_notify::notify(&[sd_notify::NotifyState::Watchdog]);
            }
        }
    }
    d.stop().await;
    Ok(())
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
    joins_tx: mpsc::UnboundedSender<Client>,
    joins_rx: mpsc::UnboundedReceiver<Client>,
    hub: Hub,
    listeners: Vec<Listener>,
    state: Persisted,
    saved_poses: Vec<Pose>,
    params: Option<Persisted>,
    recorder: Option<Recorder>,
    connection: Connection,
    ready: bool,
    events: Vec<Event>,
    _lock: LockFile,
}

fn params_writer(cfg: &Config) -> Option<Persisted> {
    cfg.output
        .file
        .as_ref()
        .map(|p| Persisted::new(p.clone(), 0o644))
}

fn recorder(cfg: &Config) -> Option<Recorder> {
    cfg.record
        .as_ref()
        .map(|r| Recorder::new(r.path.clone(), r.max_bytes, r.keep))
}

async fn listeners(
    cfg: &Config,
    joins: &mpsc::UnboundedSender<Client>,
) -> anyhow::Result<Vec<Listener>> {
    let mut v = Vec::new();
    let q = cfg.output.client_queue;
    if let Some(p) = &cfg.output.socket {
        v.push(
            socket::listen_unix(p, q, joins.clone())
                .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?,
        );
        tracing::info!(socket = %p.display(), "listening");
    }
    if let Some(a) = &cfg.output.tcp {
        v.push(
            socket::listen_tcp(a, q, joins.clone())
                .await
                .map_err(|e| anyhow::anyhow!("{a}: {e}"))?,
        );
        if let Some(l) = v.last() {
            tracing::info!(tcp = %l.local_addr().unwrap_or_else(|| a.clone()), "listening");
        }
    }
    Ok(v)
}

impl Daemon {
    async fn start(cfg: Config, fresh: bool) -> anyhow::Result<Daemon> {
        let device = cfg.source().identity();
        let core_cfg = cfg.core_config();
        let lock_path = {
            let mut s = cfg.state.path.clone().into_os_string();
            s.push(".lock");
            PathBuf::from(s)
        };
        let lock = LockFile::acquire(&lock_path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", lock_path.display()))?;
        let poses = if fresh {
            tracing::info!("--fresh: starting with no poses");
            Vec::new()
        } else {
            match StateFile::load(&cfg.state.path, &device, &core_cfg.format)? {
                Some(s) => {
                    tracing::info!(poses = s.poses.len(), state = %cfg.state.path.display(), "resuming");
                    s.poses
                }
                None => Vec::new(),
            }
        };
        let core = Core::with_poses(core_cfg, poses);
        let (joins_tx, joins_rx) = mpsc::unbounded_channel();
        let listeners = listeners(&cfg, &joins_tx).await?;
        let (tx, input_rx) = mpsc::channel(256);
        let input = serial::spawn(InputSpec::from_config(&cfg), tx);
        let state = Persisted::new(cfg.state.path.clone(), 0o644);
        let mut d = Daemon {
            params: params_writer(&cfg),
            recorder: recorder(&cfg),
            cfg,
            core,
            device,
            input,
            input_rx,
            joins_tx,
            joins_rx,
            hub: Hub::default(),
            listeners,
            state,
            saved_poses: Vec::new(),
            connection: Connection::Starting,
            ready: false,
            events: Vec::new(),
            _lock: lock,
        };
        // Saving at once makes `--fresh` stick and records the device identity.
        d.save_state();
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
        self.input = serial::spawn(InputSpec::from_config(&self.cfg), tx);
    }

    /// Returns true when the daemon should stop (the input ended and `exit_on_eof`).
    fn on_input(&mut self, m: InputMsg) -> bool {
        match m {
            InputMsg::Data(b) => {
                if let Some(r) = self.recorder.as_mut() {
                    if let Err(e) = r.write(&b) {
                        tracing::error!(path = %r.path().display(), error = %e, "recording");
                    }
                }
                let mut ev = std::mem::take(&mut self.events);
                ev.clear();
                self.core.feed_into(&b, &mut ev);
                if !ev.is_empty() {
                    self.publish_drain(&mut ev);
                }
                self.events = ev;
            }
            InputMsg::Connected(dev) => {
                tracing::info!(device = %dev, "connected");
                self.connection = Connection::Connected {
                    device: dev,
                    since: SystemTime::now(),
                };
                self.notify_ready();
                self.publish(vec![Event::Status(Box::new(self.core.status()))]);
            }
            InputMsg::Retrying(why) => {
                tracing::warn!(error = %why, "cannot open input; retrying");
                if !matches!(self.connection, Connection::Disconnected { .. }) {
                    self.connection = Connection::Disconnected {
                        since: SystemTime::now(),
                        reason: why,
                    };
                }
                self.notify_ready();
                self.publish(vec![Event::Status(Box::new(self.core.status()))]);
            }
            InputMsg::Disconnected(why) => {
                tracing::warn!(reason = %why, "disconnected");
                if let Some(r) = self.recorder.as_mut() {
                    let text = matches!(self.cfg.input.format, crate::config::Format::Text);
                    let _ = r.mark_gap(text);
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
                self.connection = Connection::Ended {
                    since: SystemTime::now(),
                };
                let mut ev = self.core.finish();
                ev.push(Event::Status(Box::new(self.core.status())));
                self.publish(ev);
                self.notify_ready();
                return self.cfg.input.exit_on_eof;
            }
        }
        false
    }

    fn notify_ready(&mut self) {
        if !self.ready {
            self.ready = true;
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Ready]);
        }
    }

    fn publish(&mut self, mut ev: Vec<Event>) {
        self.publish_drain(&mut ev);
    }

    /// Sends events to clients and files; saves the pose set if it changed.
    fn publish_drain(&mut self, ev: &mut Vec<Event>) {
        let mut poses_changed = false;
        for mut e in ev.drain(..) {
            match &mut e {
                Event::Pose(p) if matches!(p.action, PoseAction::Added | PoseAction::Merged) => {
                    poses_changed = true;
                    tracing::info!(
                        action = ?p.action,
                        poses = p.poses,
                        dir = p.dir_name.as_deref().unwrap_or(""),
                        "pose"
                    );
                }
                Event::Status(s) => {
                    s.connection = Some(self.connection.describe());
                    let msg = format!(
                        "{}: {} poses (min {}); {}",
                        s.state.as_str(),
                        s.poses,
                        s.min_poses,
                        s.connection.as_deref().unwrap_or("")
                    );
                    let _ = sd_notify::notify(&[sd_notify::NotifyState::Status(&msg)]);
                }
                Event::Fit(f) => {
                    if let Some(w) = &self.params {
                        let toml = w.path().extension().is_some_and(|x| x == "toml");
                        let body = if toml {
                            f.params.to_toml()
                        } else {
                            let mut j = f.params.to_json();
                            j.push('\n');
                            j
                        };
                        w.set(body.into_bytes());
                    }
                    tracing::info!(
                        state = f.state.as_str(),
                        poses = f.params.poses,
                        "fit published"
                    );
                }
                _ => {}
            }
            if self.hub.is_empty() && !matches!(e, Event::Status(_) | Event::Fit(_)) {
                continue;
            }
            let mut line = e.to_json_line();
            line.push('\n');
            let line: Arc<str> = line.into();
            match e {
                Event::Status(_) => self.hub.set_latest_status(line.clone()),
                Event::Fit(_) => self.hub.set_latest_fit(line.clone()),
                _ => {}
            }
            self.hub.broadcast(&line);
        }
        if poses_changed {
            self.save_state();
        }
    }

    fn save_state(&mut self) {
        let poses = self.core.poses();
        if !self.saved_poses.is_empty() && self.saved_poses == poses {
            return;
        }
        self.saved_poses = poses.to_vec();
        let s = StateFile::new(
            self.device.clone(),
            self.core.config().format.clone(),
            self.saved_poses.clone(),
        );
        self.state.set(s.to_json());
    }

    /// SIGHUP. A bad file is logged and the running configuration kept.
    async fn reload(&mut self, path: &std::path::Path) {
        let _ = sd_notify::notify(&[sd_notify::NotifyState::Reloading]);
        let new = match Config::load(path) {
            Ok(c) => c,
            Err(e) => {
                tracing::error!(error = %e, "SIGHUP: configuration not reloaded");
                let _ = sd_notify::notify(&[sd_notify::NotifyState::Ready]);
                return;
            }
        };
        tracing::info!(config = %path.display(), "SIGHUP: reloading");
        let old_cc = self.core.config().clone();
        let new_cc = new.core_config();
        if new.source().identity() != self.device || new_cc.format != old_cc.format {
            tracing::error!(
                "SIGHUP: the device or input format changed; the saved poses belong to the old \
                 one, so the input is kept — restart with --fresh to switch"
            );
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Ready]);
            return;
        }
        let mut ev = Vec::new();
        let input_changed = InputSpec::from_config(&new) != InputSpec::from_config(&self.cfg);
        if new_cc.still != old_cc.still || new_cc.poses != old_cc.poses {
            // Detector and pose-set settings live inside the core: rebuild it from its poses.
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
            self.params = params_writer(&new);
            if let (Some(w), Some(f)) = (&self.params, self.core.fit_event()) {
                let _ = w;
                ev.push(Event::Fit(Box::new(f.clone())));
            }
        }
        if new.output.socket != self.cfg.output.socket
            || new.output.tcp != self.cfg.output.tcp
            || new.output.client_queue != self.cfg.output.client_queue
        {
            self.listeners.clear();
            match listeners(&new, &self.joins_tx).await {
                Ok(l) => self.listeners = l,
                Err(e) => tracing::error!(error = %e, "SIGHUP: cannot listen"),
            }
        }
        if new.state.path != self.cfg.state.path {
            self.state = Persisted::new(new.state.path.clone(), 0o644);
            self.saved_poses.clear();
        }
        if new.record != self.cfg.record {
            self.recorder = recorder(&new);
        }
        if new.log != self.cfg.log {
            tracing::warn!("SIGHUP: [log] changes take effect at the next start");
        }
        self.cfg = new;
        if input_changed {
            tracing::info!("SIGHUP: input settings changed; reopening");
            ev.extend(self.core.disconnected());
            self.restart_input();
        }
        ev.push(Event::Status(Box::new(self.core.status())));
        self.publish(ev);
        self.save_state();
        let _ = sd_notify::notify(&[sd_notify::NotifyState::Ready]);
    }

    /// Finalise a hold in progress, write everything, close the listeners.
    async fn stop(mut self) {
        let _ = sd_notify::notify(&[sd_notify::NotifyState::Stopping]);
        self.input.abort();
        if !matches!(self.connection, Connection::Ended { .. }) {
            let ev = self.core.disconnected();
            self.publish(ev);
        }
        self.save_state();
        if let Err(e) = self.state.flush().await {
            tracing::error!(path = %self.state.path().display(), error = %e, "state not saved");
        }
        if let Some(w) = &self.params {
            if let Err(e) = w.flush().await {
                tracing::error!(path = %w.path().display(), error = %e, "parameters not saved");
            }
        }
        self.listeners.clear();
        tracing::info!(poses = self.core.poses().len(), "stopped");
    }
}

/// `2026-12-13T12:43:56Z`. Civil-from-days (H. Hinnant) instead of a date crate: this is the
/// only date the daemon prints.
pub fn utc(t: SystemTime) -> String {
    let secs = t
        .duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0);
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn daemon_utc_format() {
        let t = SystemTime::UNIX_EPOCH + Duration::from_secs(1_797_165_836);
        assert_eq!(utc(t), "2026-12-13T12:43:56Z");
        assert_eq!(utc(SystemTime::UNIX_EPOCH), "1970-01-01T00:00:00Z");
    }
}
