//! The daemon on a test rig: one unit after another on the same link. This shell-side part
//! knows which unit is on the link, stamps every published document with it and the time,
//! keeps the unit's own document (`[output] dir` → `<device>.json`), writes the archive row
//! of each calibration, and starts a fresh calibration — never a pooled one — when another
//! unit appears (a new identity line, or a different USB serial after a replug).
//!
//! The calibration in progress (its unit, key and start) is kept next to the state file, in
//! `<state>.rig.json`, so a restart — a `kill -9` included — continues the same calibration
//! and archive row instead of starting a duplicate.

use crate::archive::{Archive, ArchiveConfig, Record};
use crate::config::{Config, Source};
use crate::identity::{file_stem, usb_identity, IdScanner, Segment};
use crate::io::atomic::{write_atomic, Persisted};
use crate::io::state::StateFile;
use crate::params_doc::ParamsDoc;
use crate::pipeline::{Core, Event, FitEvent};
use anyhow::Context;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::SystemTime;

/// The calibration in progress, as saved in `<state>.rig.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    pub device: String,
    /// The archive key: the device, the start and a nonce, unique per calibration.
    pub key: String,
    pub started_utc: String,
    /// Where the identity came from, in words (`usb serial, /dev/serial/by-id/…`).
    #[serde(default)]
    pub context: String,
    /// Units the core told apart on this link without an identity, this one included: names
    /// them (`<link>#<start>.<n>`).
    #[serde(default)]
    pub unnamed: u32,
}

impl Calibration {
    fn new(device: &str, context: &str) -> Calibration {
        let now = SystemTime::now();
        let started_utc = crate::timestamp::utc(now);
        let nonce = now
            .duration_since(SystemTime::UNIX_EPOCH)
            .map(|d| d.subsec_nanos())
            .unwrap_or(0)
            ^ std::process::id().rotate_left(16);
        Calibration {
            device: device.into(),
            key: format!("{device}@{started_utc}#{nonce:08x}"),
            started_utc,
            context: context.into(),
            unnamed: 0,
        }
    }
}

pub struct Rig {
    scanner: Option<IdScanner>,
    /// The unit whose bytes the core is being fed (ahead of `cal` by the events not yet
    /// published).
    feeding: String,
    cal: Calibration,
    cal_path: PathBuf,
    archive: Option<Archive>,
    rig_name: String,
    dir: Option<PathBuf>,
    dir_writer: Option<Persisted>,
    /// The last document published for the current calibration.
    last_doc: Option<ParamsDoc>,
    state_path: PathBuf,
    state_device: String,
    core_format: crate::decode::FormatSpec,
}

/// Checks of the rig's keys, for [`Config::validate`]: the key path and what is wrong.
pub fn validate_config(cfg: &Config) -> Result<(), (String, String)> {
    if let Some(p) = &cfg.input.id_line {
        IdScanner::new(p).map_err(|e| ("input.id_line".to_string(), e))?;
        if cfg.input.format != crate::config::Format::Text {
            return Err(("input.id_line".into(), "only for format = \"text\"".into()));
        }
    }
    if let Some(a) = &cfg.accept {
        a.check().map_err(|e| {
            let key = e.split(' ').next().unwrap_or("accept").to_string();
            (key, e)
        })?;
    }
    Ok(())
}

/// Relative rig paths are relative to the configuration file, like the others.
pub fn resolve_paths(cfg: &mut Config, base: &Path) {
    let fix = |p: &mut PathBuf| {
        if p.is_relative() {
            *p = base.join(&*p);
        }
    };
    if let Some(a) = cfg.archive.as_mut() {
        fix(&mut a.path);
    }
    if let Some(d) = cfg.output.dir.as_mut() {
        fix(d);
    }
}

/// `[archive] rig`, else the host name, else `rig`.
pub fn rig_name(a: Option<&ArchiveConfig>) -> String {
    a.and_then(|a| a.rig.clone())
        .or_else(|| {
            std::fs::read_to_string("/proc/sys/kernel/hostname")
                .ok()
                .map(|s| s.trim().to_string())
        })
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

fn usb_context(u: &crate::identity::UsbIdentity) -> String {
    match &u.by_id {
        Some(p) => format!("usb serial, {}", p.display()),
        None => "usb serial".into(),
    }
}

impl Rig {
    /// Resume the calibration in progress, or start one. `fresh`: the poses were discarded,
    /// so the calibration is a new one too.
    pub fn open(cfg: &Config, fresh: bool) -> anyhow::Result<Rig> {
        let scanner = match &cfg.input.id_line {
            Some(p) => Some(IdScanner::new(p).map_err(|e| anyhow::anyhow!("input.id_line: {e}"))?),
            None => None,
        };
        let archive = match &cfg.archive {
            Some(a) => {
                Some(Archive::open(&a.path).with_context(|| "opening the archive".to_string())?)
            }
            None => None,
        };
        let cal_path = {
            let mut s = cfg.state.path.clone().into_os_string();
            s.push(".rig.json");
            PathBuf::from(s)
        };
        let saved = if fresh {
            None
        } else {
            match std::fs::read(&cal_path) {
                Ok(b) => Some(serde_json::from_slice::<Calibration>(&b).with_context(|| {
                    format!("{}: not a calibration record", cal_path.display())
                })?),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
                Err(e) => return Err(anyhow::anyhow!("{}: {e}", cal_path.display())),
            }
        };
        let (id, context) = initial_identity(cfg);
        let cal = match saved {
            // A USB serial is authoritative: a different unit was plugged in while stopped.
            Some(c) if c.device == id || !id.starts_with("usb:") => c,
            _ => Calibration::new(&id, &context),
        };
        let mut rig = Rig {
            scanner,
            feeding: cal.device.clone(),
            cal,
            cal_path,
            archive,
            rig_name: rig_name(cfg.archive.as_ref()),
            dir: cfg.output.dir.clone(),
            dir_writer: None,
            last_doc: None,
            state_path: cfg.state.path.clone(),
            state_device: cfg.source().identity(),
            core_format: cfg.core_config().format,
        };
        rig.save_calibration()?;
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

    fn save_calibration(&self) -> anyhow::Result<()> {
        let mut b = serde_json::to_vec_pretty(&self.cal)?;
        b.push(b'\n');
        write_atomic(&self.cal_path, &b, 0o644).with_context(|| self.cal_path.display().to_string())
    }

    fn writer_for(&self, device: &str) -> Option<Persisted> {
        self.dir
            .as_ref()
            .map(|d| Persisted::new(d.join(format!("{}.json", file_stem(device))), 0o644))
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
            }
        }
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
        let t_s = core.status().t_s;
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
            _ => {}
        }
    }

    fn on_fit(&mut self, f: &mut FitEvent) {
        let now = crate::timestamp::utc(SystemTime::now());
        f.params.device = Some(self.cal.device.clone());
        f.params.calibrated_at = Some(now.clone());
        if let Some(w) = &self.dir_writer {
            let mut j = f.params.to_json();
            j.push('\n');
            w.set(j.into_bytes());
        }
        if let Some(a) = self.archive.as_mut() {
            let r = Record::from_doc(
                &self.cal.key,
                &self.cal.device,
                &self.rig_name,
                &self.cal.started_utc,
                &now,
                &f.params,
            );
            if let Err(e) = a.upsert(&r) {
                tracing::error!(error = %e, "archive: calibration not recorded");
            }
        }
        self.last_doc = Some(f.params.clone());
    }

    /// Close the current calibration (archived as converged, or abandoned with the reason)
    /// and start the next unit's, durably and in that order: archive row, empty pose set,
    /// calibration record.
    fn close_and_start(&mut self, device: &str, previous_poses: usize, why: &str) {
        let now = crate::timestamp::utc(SystemTime::now());
        let reason = format!("device changed to {device} ({why})");
        tracing::info!(previous = %self.cal.device, device = %device, reason = %reason, "device changed");
        if let (Some(d), Some(doc)) = (&self.dir, &self.last_doc) {
            let path = d.join(format!("{}.json", file_stem(&self.cal.device)));
            let mut j = doc.to_json();
            j.push('\n');
            if let Err(e) = write_atomic(&path, j.as_bytes(), 0o644) {
                tracing::error!(path = %path.display(), error = %e, "cannot write");
            }
        }
        if let Some(a) = self.archive.as_mut() {
            let mut done = Ok(());
            if self.last_doc.is_none() && previous_poses > 0 {
                // Poses but never a fit: still a calibration that happened, with no document.
                let mut r = Record::from_doc(
                    &self.cal.key,
                    &self.cal.device,
                    &self.rig_name,
                    &self.cal.started_utc,
                    &now,
                    &ParamsDoc::default(),
                );
                r.poses = previous_poses as i64;
                r.rms_ms2 = None;
                r.document = "{}".into();
                done = a.upsert(&r).map(|_| ());
            }
            if let Err(e) = done.and_then(|_| a.close(&self.cal.key, &now, &reason)) {
                tracing::error!(error = %e, "archive: calibration not closed");
            }
        }
        let empty = StateFile::new(
            self.state_device.clone(),
            self.core_format.clone(),
            Vec::new(),
        );
        if let Err(e) = write_atomic(&self.state_path, &empty.to_json(), 0o644) {
            tracing::error!(path = %self.state_path.display(), error = %e, "state not cleared");
        }
        self.cal = Calibration::new(device, why);
        self.last_doc = None;
        if let Err(e) = self.save_calibration() {
            tracing::error!(error = %e, "calibration record not saved");
        }
        self.dir_writer = self.writer_for(device);
    }

    /// Write the current unit's document now (shutdown).
    pub async fn flush(&mut self) {
        if let Some(w) = &self.dir_writer {
            if let Err(e) = w.flush().await {
                tracing::error!(path = %w.path().display(), error = %e, "document not saved");
            }
        }
    }
}

/// An event line with the unit it is about: `{…,"device":"U-1"}`.
pub fn tag(mut line: String, device: &str) -> String {
    if line.ends_with('}') {
        line.pop();
        line.push_str(",\"device\":");
        line.push_str(&serde_json::to_string(device).unwrap_or_else(|_| "\"\"".into()));
        line.push('}');
    }
    line
}
