//! Start-up: every location checked, the saved poses loaded, the sinks and listeners
//! opened, the first state written before anything is captured.

use super::{Connection, Daemon, INPUT_RESTART_FIRST, INPUT_RESTART_MAX};
use crate::atomic_file::{LockFile, Persisted};
use crate::config::Config;
use crate::io::record::RecorderTask;
use crate::io::serial::InputMsg;
use crate::io::serial::{self, InputSpec};
use crate::io::state::{Loaded, StateFile};
use crate::pipeline::{Core, Event};
use crate::pose::Pose;
use crate::publish::envelope::Stamper;
use crate::publish::socket::{self, Admission, Hub, HubMsg, Listener};
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc;

pub(super) fn params_writer(cfg: &Config) -> Option<Persisted> {
    cfg.output
        .file
        .as_ref()
        .map(|p| Persisted::new(p.clone(), 0o644))
}

pub(super) fn recorder(cfg: &Config) -> Option<RecorderTask> {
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
pub(super) fn check_writable_dir(file: &Path, what: &str) -> anyhow::Result<()> {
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

pub(super) async fn bind_unix(
    p: &Path,
    admission: &Arc<Admission>,
    hub: &mpsc::UnboundedSender<HubMsg>,
) -> anyhow::Result<Listener> {
    let l = socket::listen_unix(p, admission.clone(), hub.clone())
        .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
    tracing::info!(socket = %p.display(), "listening");
    Ok(l)
}

pub(super) async fn bind_tcp(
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
    pub(super) async fn start(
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
        let lock = check_locations(&cfg)?;
        let mut problems = Vec::new();
        let mut saved_phone = None;
        let mut saved_unit = None;
        let poses = saved_poses(
            &cfg,
            fresh,
            &device,
            &core_cfg,
            &mut problems,
            (&mut saved_phone, &mut saved_unit),
        )?;
        let core = Core::with_poses(core_cfg, poses);
        // The poses' own calibration, when the state names one (a record from another build
        // that does not read is ignored: `<state>.rig.json` then says which one it is).
        let unit = saved_unit.and_then(|v| serde_json::from_value(v).ok());
        let rig = crate::rig::Rig::open(&cfg, fresh, unit)?;
        let rig_name = rig.rig_name().to_string();
        let outbox_changes = crate::publish::outbox::lock(rig.outbox()).changes();
        let metrics = std::sync::Arc::new(crate::metrics::Metrics::new());
        let (metrics_server, textfile) = start_metrics(&cfg, &metrics).await?;
        let mqtt = start_mqtt(&cfg, &rig, &metrics)?;
        let (hub_tx, hub_rx) = mpsc::unbounded_channel();
        let admission = Admission::new(cfg.output.client_queue, None);
        let (unix, tcp) = bind_listeners(&cfg, file, &admission, &hub_tx).await?;
        let phone_resume = crate::io::phyphox::ResumeTracker::from_saved(saved_phone);
        let (input, input_rx) = spawn_input(&cfg, defer_input, &phone_resume);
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
            gate: Default::default(),
            health: Default::default(),
            stamper: Stamper::new(&rig_name),
            outbox_changes,
            connection: Connection::Starting,
            problems,
            ready: false,
            events: Vec::new(),
            input_ended: false,
            phone_resume,
            rig,
            mqtt,
            fit_cals: VecDeque::new(),
            metrics_on: metrics_server.is_some() || textfile.is_some(),
            metrics,
            core_sample: Default::default(),
            hub_drops_seen: 0,
            input_closes_seen: 0,
            input_was_connected: false,
            _metrics_server: metrics_server,
            textfile,
            _lock: lock,
        };
        d.first_save_and_hello().await?;
        Ok(d)
    }

    /// Saving at once makes `--fresh` stick, records the device identity, and proves the
    /// state can be written before anything is captured; then the first lines are ready for
    /// the first client (the hello, a fit of resumed poses, a status).
    async fn first_save_and_hello(&mut self) -> anyhow::Result<()> {
        self.save_state();
        if let Err(e) = self.state.flush().await {
            // A full disk is a fault the daemon outlives (it keeps calibrating, says so in the
            // status and retries the write): refusing to start would turn it into a rig that
            // stays down after the space is back. Anything else is a location to fix.
            let full = matches!(e.raw_os_error(), Some(libc::ENOSPC | libc::EDQUOT));
            if !full {
                anyhow::bail!(
                    "{}: cannot save the state: {e}",
                    self.state.path().display()
                );
            }
        }
        self.on_saved();
        let hello = self.hello_info();
        self.hub.set_hello(hello);
        let mut first = Vec::new();
        if let Some(f) = self.core.fit_event() {
            first.push(Event::Fit(Box::new(f.clone())));
        }
        first.push(Event::Status(Box::new(self.core.status())));
        self.publish(first);
        Ok(())
    }
}

/// Temp files that a `kill -9` left beside the files this daemon replaces atomically (the
/// state, its calibration record, the parameters file), removed once the state's lock is held.
fn remove_stale_temps(cfg: &Config) {
    let mut rig = cfg.state.path.clone().into_os_string();
    rig.push(".rig.json");
    let files = [
        Some(cfg.state.path.clone()),
        Some(PathBuf::from(rig)),
        cfg.output.file.clone(),
    ];
    for f in files.iter().flatten() {
        for p in crate::atomic_file::remove_stale_temps(f) {
            tracing::info!(file = %p.display(), "removed a temp file a stopped writer left");
        }
    }
}

/// Every location the daemon will write checked (created if missing), and the state file's
/// lock taken: a second daemon on the same state is refused here.
fn check_locations(cfg: &Config) -> anyhow::Result<LockFile> {
    check_writable_dir(&cfg.state.path, "state")?;
    let lock_path = {
        let mut s = cfg.state.path.clone().into_os_string();
        s.push(".lock");
        PathBuf::from(s)
    };
    let lock = LockFile::acquire(&lock_path)
        .map_err(|e| anyhow::anyhow!("{}: {e}", lock_path.display()))?;
    remove_stale_temps(cfg);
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
    Ok(lock)
}

/// The poses saved by the last run (none with `--fresh`); a state file that cannot be used is
/// set aside and said in `problems`.
fn saved_poses(
    cfg: &Config,
    fresh: bool,
    device: &str,
    core_cfg: &crate::pipeline::CoreConfig,
    problems: &mut Vec<String>,
    (saved_phone, saved_unit): (
        &mut Option<crate::io::phyphox::Resume>,
        &mut Option<serde_json::Value>,
    ),
) -> anyhow::Result<Vec<Pose>> {
    Ok(if fresh {
        tracing::info!("--fresh: starting with no poses");
        Vec::new()
    } else {
        match StateFile::load_or_set_aside(
            &cfg.state.path,
            device,
            &core_cfg.format,
            core_cfg.poses.max_poses,
        )? {
            Loaded::Resumed { state, note } => {
                if let Some(n) = note {
                    tracing::info!(state = %cfg.state.path.display(), "{n}");
                }
                tracing::info!(poses = state.poses.len(), state = %cfg.state.path.display(), "resuming");
                *saved_phone = state.phone.clone();
                *saved_unit = state.unit.clone();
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
    })
}

/// The metrics' HTTP listener and textfile writer, as configured.
async fn start_metrics(
    cfg: &Config,
    metrics: &crate::metrics::Shared,
) -> anyhow::Result<(
    Option<crate::metrics::serve::Server>,
    Option<crate::metrics::serve::Textfile>,
)> {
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
    Ok((metrics_server, textfile))
}

/// The broker's publisher, when `[mqtt]` is configured.
fn start_mqtt(
    cfg: &Config,
    rig: &crate::rig::Rig,
    metrics: &crate::metrics::Shared,
) -> anyhow::Result<Option<crate::mqtt::Publisher>> {
    Ok(match &cfg.mqtt {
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
    })
}

type Listeners = (Option<(PathBuf, Listener)>, Option<(String, Listener)>);

/// The Unix and TCP listeners, as configured.
async fn bind_listeners(
    cfg: &Config,
    file: Option<&Path>,
    admission: &Arc<Admission>,
    hub_tx: &mpsc::UnboundedSender<HubMsg>,
) -> anyhow::Result<Listeners> {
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
            bind_unix(p, admission, hub_tx)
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
                bind_tcp(a, admission, hub_tx)
                    .await
                    .map_err(|e| at_key("output.tcp", e))?,
            ))
        }
        None => None,
    };
    Ok((unix, tcp))
}

/// The input task (or, to wait for a first client, a placeholder that sends nothing).
fn spawn_input(
    cfg: &Config,
    defer_input: bool,
    phone_resume: &crate::io::phyphox::ResumeTracker,
) -> (tokio::task::JoinHandle<()>, mpsc::Receiver<InputMsg>) {
    let (tx, input_rx) = mpsc::channel(256);
    let input = if defer_input {
        // Started by `restart_input` once a client is there; until then nothing arrives.
        tokio::spawn(async move {
            let _tx = tx;
            std::future::pending::<()>().await
        })
    } else {
        serial::spawn(
            InputSpec::from_config(cfg).resuming(phone_resume.point()),
            tx,
        )
    };
    (input, input_rx)
}
