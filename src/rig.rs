//! The daemon on a test rig: one unit after another on the same link. This shell-side part
//! knows which unit is on the link, stamps every published document with it and the time,
//! keeps the unit's own document (`[output] dir` → `<device>.json`), hands every version of
//! each calibration to the outbox (whose own thread stores it in the archive), and starts a
//! fresh calibration — never a pooled one — when another unit appears (a new identity line,
//! or a different USB serial after a replug).
//!
//! At a unit change the closed calibration (its last document, its poses, why it ended) is
//! written to the outbox *on this task*, before the state file forgets its poses: a small
//! fsynced file, once per unit, so that no crash can leave a finished unit neither in the
//! state nor in the outbox. Everything slow after that — SQLite, the broker — reads the
//! outbox from its own task.
//!
//! The calibration in progress (its unit, key and start) is kept next to the state file, in
//! `<state>.rig.json`, so a restart — a `kill -9` included — continues the same calibration
//! and archive row instead of starting a duplicate.

use crate::archive::task::OutboxTask;
use crate::archive::Location;
use crate::atomic_file::{write_atomic, Persisted};
use crate::config::archive::ArchiveConfig;
use crate::config::{Config, Source};
use crate::identity::{file_stem, usb_identity, IdScanner, Segment, Unreadable};
use crate::io::state::StateFile;
use crate::params_doc::ParamsDoc;
use crate::pipeline::{Core, Event, FitEvent};
use crate::publish::calibration::Calibration;
use crate::publish::outbox::{self, Entry, Outbox, Refusal};
use anyhow::Context;

use std::path::{Path, PathBuf};
use std::time::SystemTime;

pub struct Rig {
    scanner: Option<IdScanner>,
    /// The last identity line too long to read: while its unit is on the link, the status
    /// says so ([`Rig::hint`]).
    unreadable: Option<Unreadable>,
    /// The unit whose bytes the core is being fed (ahead of `cal` by the events not yet
    /// published).
    feeding: String,
    cal: Calibration,
    cal_path: PathBuf,
    outbox: outbox::Shared,
    outbox_task: Option<OutboxTask>,
    /// +1 per change of the current calibration (a document, the close): the version sinks
    /// confirm.
    version: u64,
    /// The `version` of the last document.
    doc_version: u64,
    /// The last refit's refusal, since the last document.
    refusal: Option<Refusal>,
    /// The pose set of the unit being closed, taken from the core when it was reset.
    closing_poses: Vec<crate::pose::Pose>,
    rig_name: String,
    dir: Option<PathBuf>,
    dir_writer: Option<Persisted>,
    /// Writers of closed units' documents the disk has not taken yet, by path: retried by
    /// their own task, and handed back to a later calibration of the same unit, so that one
    /// writer orders every document of a path and an old one never lands after a newer one.
    unit_writers: std::collections::BTreeMap<PathBuf, Persisted>,
    /// The last document published for the current calibration.
    last_doc: Option<ParamsDoc>,
    state_path: PathBuf,
    state_device: String,
    core_format: crate::decode::FormatSpec,
}

/// `[archive] rig`, else the host name, else `rig`.
pub fn rig_name(a: Option<&ArchiveConfig>) -> String {
    a.and_then(|a| a.rig.clone())
        .or_else(|| Some(crate::identity::host_name()))
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "rig".into())
}

/// The identity the configuration gives before the stream says anything: the USB serial of
/// the port, or the source's own name.
fn initial_identity(cfg: &Config) -> (String, String) {
    let src = cfg.source();
    match &src {
        Source::Port(p) => {
            if let Some(u) = usb_identity(p, Path::new("/sys"), Path::new("/dev")) {
                return (u.id(), usb_context(&u));
            }
        }
        Source::Usb {
            serial: Some(_), ..
        } => return (src.identity(), "usb serial from [input]".into()),
        _ => {}
    }
    (
        src.identity(),
        "the input's name (no identity seen yet)".into(),
    )
}

/// The calibration a start continues: the one the state's poses belong to, else the record
/// in `<state>.rig.json`, else a new one (also when a different USB serial is on the port).
fn resumed_calibration(
    cfg: &Config,
    fresh: bool,
    of_poses: Option<Calibration>,
    cal_path: &Path,
) -> anyhow::Result<Calibration> {
    let saved = if fresh {
        None
    } else if let Some(c) = of_poses {
        Some(c)
    } else {
        match std::fs::read(cal_path) {
            Ok(b) => Some(
                serde_json::from_slice::<Calibration>(&b)
                    .with_context(|| format!("{}: not a calibration record", cal_path.display()))?,
            ),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(e) => return Err(anyhow::anyhow!("{}: {e}", cal_path.display())),
        }
    };
    let (id, context) = initial_identity(cfg);
    Ok(match saved {
        // A USB serial is authoritative: a different unit was plugged in while stopped.
        Some(c) if c.device == id || !id.starts_with("usb:") => c,
        _ => Calibration::new(&id, &context),
    })
}

fn usb_context(u: &crate::identity::UsbIdentity) -> String {
    match &u.by_id {
        Some(p) => format!("usb serial, {}", p.display()),
        None => "usb serial".into(),
    }
}

impl Rig {
    /// Resume the calibration in progress, or start one. `fresh`: the poses were discarded,
    /// so the calibration is a new one too. `of_poses`: the calibration the state file says
    /// its poses belong to; it wins over `<state>.rig.json`, whose write at a unit change may
    /// have been refused (a full disk) while a later state write went through: the resumed
    /// poses are never put under another unit's calibration.
    pub fn open(cfg: &Config, fresh: bool, of_poses: Option<Calibration>) -> anyhow::Result<Rig> {
        let scanner = match &cfg.input.id_line {
            Some(p) => Some(IdScanner::new(p).map_err(|e| anyhow::anyhow!("input.id_line: {e}"))?),
            None => None,
        };
        let mut sinks = Vec::new();
        if cfg.archive.is_some() {
            sinks.push(outbox::ARCHIVE);
        }
        if cfg.mqtt.is_some() {
            sinks.push(outbox::MQTT);
        }
        let outbox_dir = outbox::dir_for_state(&cfg.state.path);
        let (ob, notes) = Outbox::open(&outbox_dir, &sinks)
            .with_context(|| format!("{}: cannot open the outbox", outbox_dir.display()))?;
        for n in notes {
            tracing::error!("{n}");
        }
        if !ob.is_empty() {
            tracing::info!(entries = ob.len(), outbox = %outbox_dir.display(), "outbox: delivering what a previous run left");
        }
        let outbox = std::sync::Arc::new(std::sync::Mutex::new(ob));
        let archive = match &cfg.archive {
            Some(a) => Some(Location::of(a).map_err(|e| anyhow::anyhow!("{e}"))?),
            None => None,
        };
        let outbox_task = Some(OutboxTask::spawn(outbox.clone(), archive));
        let cal_path = {
            let mut s = cfg.state.path.clone().into_os_string();
            s.push(".rig.json");
            PathBuf::from(s)
        };
        let cal = resumed_calibration(cfg, fresh, of_poses, &cal_path)?;
        let mut rig = Rig {
            scanner,
            unreadable: None,
            feeding: cal.device.clone(),
            cal,
            cal_path,
            outbox,
            outbox_task,
            version: 0,
            doc_version: 0,
            refusal: None,
            closing_poses: Vec::new(),
            rig_name: rig_name(cfg.archive.as_ref()),
            dir: cfg.output.dir.clone(),
            dir_writer: None,
            unit_writers: Default::default(),
            last_doc: None,
            state_path: cfg.state.path.clone(),
            state_device: cfg.source().identity(),
            core_format: cfg.core_config().format,
        };
        if let Some(e) = outbox::lock(&rig.outbox).get(&rig.cal.key) {
            rig.version = e.version;
            rig.doc_version = e.doc_version;
            rig.last_doc = e.document.clone();
        }
        if let Err(e) = rig.save_calibration() {
            // The state file names the calibration too (a full disk: the record catches up at
            // the next unit change); anything else is a location that cannot be written.
            if !is_disk_full(&e) {
                return Err(e);
            }
            tracing::error!(error = %format!("{e:#}"), "calibration record not saved");
        }
        rig.dir_writer = rig.writer_for(&rig.cal.device.clone());
        tracing::info!(device = %rig.cal.device, key = %rig.cal.key, "calibration");
        Ok(rig)
    }

    pub fn device(&self) -> &str {
        &self.cal.device
    }

    /// `[archive] rig`, else the host name.
    pub fn rig_name(&self) -> &str {
        &self.rig_name
    }

    pub fn calibration(&self) -> &Calibration {
        &self.cal
    }

    /// The outbox, for the broker task (which confirms documents) and the status.
    pub fn outbox(&self) -> &outbox::Shared {
        &self.outbox
    }

    /// The version of the current calibration's last document (what the broker confirms).
    pub fn doc_version(&self) -> u64 {
        self.doc_version
    }

    /// Deliver what can be delivered within `wait`; the rest stays in the outbox.
    pub async fn stop_outbox(&mut self, wait: std::time::Duration) {
        if let Some(t) = self.outbox_task.take() {
            t.stop(wait).await;
        }
    }

    fn entry(&self, now: &str) -> Entry {
        Entry {
            key: self.cal.key.clone(),
            device: self.cal.device.clone(),
            rig: self.rig_name.clone(),
            started_utc: self.cal.started_utc.clone(),
            updated_utc: now.to_string(),
            order: 0,
            version: self.version,
            doc_version: self.doc_version,
            document: self.last_doc.clone(),
            finished_utc: None,
            reason: None,
            refusal: self.refusal.clone(),
            poses: Vec::new(),
            pose_count: 0,
            delivered: Default::default(),
        }
    }

    /// Writes `<state>.rig.json`.
    fn save_calibration(&self) -> anyhow::Result<()> {
        let mut b = serde_json::to_vec_pretty(&self.cal)?;
        b.push(b'\n');
        write_atomic(&self.cal_path, &b, 0o644).with_context(|| self.cal_path.display().to_string())
    }

    /// The writer of `device`'s document: the one still holding a closed calibration's
    /// document the disk refused, if any (its queued write is then replaced by this
    /// calibration's first document, never written after it), else a new one.
    fn writer_for(&mut self, device: &str) -> Option<Persisted> {
        let path = self
            .dir
            .as_ref()?
            .join(format!("{}.json", file_stem(device)));
        Some(
            self.unit_writers
                .remove(&path)
                .unwrap_or_else(|| Persisted::new(path, 0o644)),
        )
    }

    /// Feed a chunk to the core, splitting it where an identity line names another unit:
    /// the core finishes the old unit's hold, then starts empty for the new one.
    pub fn feed(&mut self, core: &mut Core, bytes: &[u8], out: &mut Vec<Event>) {
        let Some(scanner) = self.scanner.as_mut() else {
            core.feed_into(bytes, out);
            return;
        };
        for seg in scanner.split(bytes) {
            match seg {
                Segment::Bytes(r) => core.feed_into(&bytes[r], out),
                Segment::Id(id) => {
                    if id != self.feeding {
                        let reason = format!("identity line: {id}");
                        self.switch(core, id, reason, out);
                    }
                }
                Segment::Unreadable(u) => self.unreadable_line(core, u, out),
            }
        }
    }

    /// An identity line too long to read: its unit is calibrated apart under the line's hash
    /// (pooling it with the unit before would mix two units' poses), and the first such line
    /// of a unit is a warning, in the log and on the socket.
    fn unreadable_line(&mut self, core: &mut Core, u: Unreadable, out: &mut Vec<Event>) {
        if u.name == self.feeding {
            self.unreadable = Some(u);
            return;
        }
        let reason = u.describe();
        let t_s = core.status().t_s;
        self.switch(core, u.name.clone(), reason.clone(), out);
        out.push(Event::Warning {
            t_s,
            what: "id_line_too_long".into(),
            reason,
        });
        self.unreadable = Some(u);
    }

    /// For the status's hints: the unit on the link announced itself with an identity line
    /// too long to read (and how many such lines came).
    pub fn hint(&self) -> Option<String> {
        let u = self
            .unreadable
            .as_ref()
            .filter(|u| u.name == self.feeding)?;
        let n = self.scanner.as_ref().map_or(0, IdScanner::unreadable_count);
        Some(format!("{} ({n} such lines so far)", u.describe()))
    }

    /// After a (re)connect: a different USB serial behind the port is a different unit.
    pub fn connected(&mut self, core: &mut Core, port: &str) -> Vec<Event> {
        let mut out = Vec::new();
        if let Some(s) = self.scanner.as_mut() {
            s.reset();
        }
        if let Some(u) = usb_identity(Path::new(port), Path::new("/sys"), Path::new("/dev")) {
            let id = u.id();
            if id != self.feeding {
                let reason = format!("{} on {port}", usb_context(&u));
                self.switch(core, id, reason, &mut out);
            }
        }
        out
    }

    /// The input named the device (a phone's `/meta`): a different name is a different unit.
    pub fn identified(&mut self, core: &mut Core, id: String) -> Vec<Event> {
        let mut out = Vec::new();
        if id != self.feeding {
            let reason = format!("the device says it is {id}");
            self.switch(core, id, reason, &mut out);
        }
        out
    }

    fn switch(&mut self, core: &mut Core, id: String, reason: String, out: &mut Vec<Event>) {
        out.extend(core.disconnected());
        let previous_poses = core.poses().len();
        self.closing_poses = core.poses().to_vec();
        let status = core.status();
        let t_s = status.t_s;
        // Too few poses for a first fit is no `refused` event, but it is why the unit ends
        // without a document: the archive keeps it (a refused refit's event, later in this
        // batch, replaces it; a fit clears it).
        if let (None, Some(why)) = (&self.refusal, status.refused) {
            self.refusal = Some(Refusal {
                reason: why,
                missing: status.missing,
            });
        }
        *core = Core::new(core.config().clone());
        out.push(Event::DeviceChanged {
            t_s,
            to: id.clone(),
            from: std::mem::replace(&mut self.feeding, id),
            reason,
            previous_poses,
        });
    }

    /// Every event passes here, in order, before it is sent or written.
    pub fn on_event(&mut self, e: &mut Event) {
        match e {
            Event::Fit(f) => self.on_fit(f),
            Event::DeviceChanged {
                from,
                to,
                previous_poses,
                reason,
                ..
            } => {
                let mut unnamed = 0;
                if to.is_empty() {
                    // The core told another sensor from the poses alone: it has no identity,
                    // so it is named after the link, its start and its place on the link.
                    unnamed = self.cal.unnamed + 1;
                    *from = self.cal.device.clone();
                    *to = format!(
                        "{}#{}.{unnamed}",
                        self.state_device,
                        crate::timestamp::utc(SystemTime::now())
                    );
                    self.feeding = to.clone();
                }
                let (device, n, why) = (to.clone(), *previous_poses, reason.clone());
                self.close_and_start(&device, n, &why);
                self.cal.unnamed = unnamed.max(self.cal.unnamed);
                if unnamed > 0 {
                    if let Err(e) = self.save_calibration() {
                        tracing::error!(error = %e, "calibration record not saved");
                    }
                }
            }
            Event::Refused {
                reason, missing, ..
            } => {
                self.refusal = Some(Refusal {
                    reason: reason.clone(),
                    missing: missing.clone(),
                });
            }
            _ => {}
        }
    }

    fn on_fit(&mut self, f: &mut FitEvent) {
        let now = SystemTime::now();
        f.params =
            crate::publish::document::stamp(&f.params, &self.cal.device, now, f.state.doc_state());
        if let Some(w) = &self.dir_writer {
            w.set(crate::publish::document::render(w.path(), &f.params));
        }
        self.last_doc = Some(f.params.clone());
        self.refusal = None;
        self.version += 1;
        self.doc_version = self.version;
        if let Some(t) = &self.outbox_task {
            t.put(self.entry(&crate::timestamp::utc(now)));
        }
    }

    /// Close the current calibration (archived as converged, or abandoned with the reason)
    /// and start the next unit's, durably and in that order: archive row, empty pose set,
    /// calibration record.
    fn close_and_start(&mut self, device: &str, previous_poses: usize, why: &str) {
        let now = crate::timestamp::utc(SystemTime::now());
        let reason = format!("device changed to {device} ({why})");
        tracing::info!(previous = %self.cal.device, device = %device, reason = %reason, "device changed");
        if let Some(w) = self.dir_writer.take() {
            self.write_unit_doc(w);
        }
        let poses = std::mem::take(&mut self.closing_poses);
        if self.last_doc.is_some() || previous_poses > 0 {
            self.version += 1;
            let mut e = self.entry(&now);
            e.finished_utc = Some(now.clone());
            e.reason = Some(reason.clone());
            e.pose_count = previous_poses;
            e.poses = poses;
            // Durable before the state file forgets the poses (below).
            if let Err(err) = outbox::lock(&self.outbox).put(e) {
                tracing::error!(error = %err, key = %self.cal.key, "outbox: finished calibration not written; kept in memory and retried");
            }
            if let Some(t) = &self.outbox_task {
                t.wake();
            }
        }
        let next = Calibration::new(device, why);
        let mut empty = StateFile::new(
            self.state_device.clone(),
            self.core_format.clone(),
            Vec::new(),
        );
        empty.unit = serde_json::to_value(&next).ok();
        if let Err(e) = write_atomic(&self.state_path, &empty.to_json(), 0o644) {
            tracing::error!(path = %self.state_path.display(), error = %e, "state not cleared");
        }
        self.cal = next;
        self.last_doc = None;
        self.refusal = None;
        self.version = 0;
        self.doc_version = 0;
        if let Err(e) = self.save_calibration() {
            tracing::error!(error = %e, "calibration record not saved");
        }
        self.dir_writer = self.writer_for(device);
    }

    /// A closed unit's last document, written now through the unit's writer; one the disk
    /// refuses (a full disk) stays with that writer, which writes it again until the disk
    /// takes it, unless a later calibration of the same unit replaces it first.
    fn write_unit_doc(&mut self, w: Persisted) {
        if let Some(doc) = &self.last_doc {
            let bytes = crate::publish::document::render(w.path(), doc);
            if let Err(e) = w.write_now(bytes) {
                tracing::error!(path = %w.path().display(), error = %e, "cannot write; kept and written again later");
            }
        }
        self.unit_writers.retain(|_, w| w.pending());
        if w.pending() {
            self.unit_writers.insert(w.path().to_path_buf(), w);
        }
    }

    /// Write the current unit's document, and those of closed units still waiting, now
    /// (shutdown).
    pub async fn flush(&mut self) {
        for w in self.dir_writer.iter().chain(self.unit_writers.values()) {
            if let Err(e) = w.flush().await {
                tracing::error!(path = %w.path().display(), error = %e, "document not saved");
            }
        }
    }
}

/// A write refused for want of space (ENOSPC, or a quota): the daemon keeps running and the
/// write is retried, where another error at start is a location to fix.
fn is_disk_full(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .and_then(std::io::Error::raw_os_error)
            .is_some_and(|n| n == libc::ENOSPC || n == libc::EDQUOT)
    })
}
