//! The rig's outbox: every calibration's latest document (and, once it is closed, its poses
//! and how it ended), kept on disk until every durable sink — the archive, the broker — has
//! confirmed it. The rule it keeps: a finished calibration is stored durably on the rig
//! before anything acknowledges it, and each sink delivers it at least once, idempotently
//! (the archive and the collector key rows by the calibration's key), whatever fails and for
//! however long.
//!
//! One JSON file per calibration in `<state>.outbox/`, named by the order the calibrations
//! started (`0000000007.json`), written atomically with an fsync; a file that cannot be read
//! is set aside as `*.bad`, never deleted. A file is removed only when its calibration is
//! closed and every sink has confirmed its last version. Confirmations are versions: the
//! rig bumps `version` on every change and `doc_version` on every new document, the archive
//! confirms `version` (it stores the close and the poses too) and the broker `doc_version`.

use crate::params_doc::ParamsDoc;
use crate::pose::Pose;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};

/// The sink that stores every calibration in SQLite (`[archive]`).
pub const ARCHIVE: &str = "archive";
/// The lab's broker (`[mqtt]`).
pub const MQTT: &str = "mqtt";

/// Why a calibration was closed without a document: the last refit was refused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Refusal {
    pub reason: String,
    #[serde(default)]
    pub missing: Vec<String>,
}

/// One calibration as the sinks need it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Entry {
    /// The archive key: `<device>@<started_utc>#<nonce>`.
    pub key: String,
    pub device: String,
    pub rig: String,
    pub started_utc: String,
    pub updated_utc: String,
    /// Where it stands in the outbox: the order calibrations started in.
    #[serde(default)]
    pub order: u64,
    /// +1 per change (a document, a close).
    pub version: u64,
    /// The `version` of the last document.
    pub doc_version: u64,
    /// The latest published parameters document.
    #[serde(default)]
    pub document: Option<ParamsDoc>,
    /// Set when the calibration was closed (the next unit arrived).
    #[serde(default)]
    pub finished_utc: Option<String>,
    /// Why it was closed.
    #[serde(default)]
    pub reason: Option<String>,
    /// The last refit's refusal, when it ended without converging.
    #[serde(default)]
    pub refusal: Option<Refusal>,
    /// The pose set at the close (empty while open: the state file holds it then).
    #[serde(default)]
    pub poses: Vec<Pose>,
    /// Pose count at the close.
    #[serde(default)]
    pub pose_count: usize,
    /// Per sink, the version it confirmed.
    #[serde(default)]
    pub delivered: BTreeMap<String, u64>,
}

impl Entry {
    /// The version `sink` must confirm; 0 when it has nothing to take (the broker carries
    /// documents only).
    pub fn due(&self, sink: &str) -> u64 {
        if sink == MQTT {
            if self.document.is_some() {
                self.doc_version
            } else {
                0
            }
        } else {
            self.version
        }
    }

    pub fn pending_for(&self, sink: &str) -> bool {
        self.delivered.get(sink).copied().unwrap_or(0) < self.due(sink)
    }
}

/// One sink's account, for the status and the metrics.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SinkStatus {
    /// Calibrations (or versions of the open one) it has not confirmed.
    pub pending: usize,
    /// Versions confirmed since start.
    pub delivered: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_error: Option<String>,
    /// Of the pending ones, those held in memory only: their last version could not be
    /// written to the outbox (a full disk); written again as soon as the disk takes them.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub unwritten: usize,
    /// Something the operator should know that is not a failure (a damaged archive set aside).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// Every sink's account.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct OutboxStatus {
    #[serde(flatten)]
    pub sinks: BTreeMap<String, SinkStatus>,
}

/// The outbox directory and what is in it. Shared by the daemon, the archive thread and the
/// broker task through [`Shared`]; every method is a few small file operations.
#[derive(Debug)]
pub struct Outbox {
    dir: PathBuf,
    sinks: Vec<&'static str>,
    entries: BTreeMap<u64, Entry>,
    /// Entries whose last version is not on disk (the write failed), by order.
    unwritten: std::collections::BTreeSet<u64>,
    /// Why the last write failed, while any entry is unwritten.
    write_error: Option<String>,
    status: OutboxStatus,
    next_order: u64,
    /// Bumped whenever [`Outbox::status`] changes, so the daemon can say so at once.
    changed: tokio::sync::watch::Sender<u64>,
}

/// The outbox as the tasks hold it.
pub type Shared = Arc<Mutex<Outbox>>;

/// Locks the outbox; a panic elsewhere while it was held does not make it unusable (its
/// state is the files, re-read on the next start).
pub fn lock(s: &Shared) -> MutexGuard<'_, Outbox> {
    s.lock().unwrap_or_else(|p| p.into_inner())
}

/// `<state>.outbox`.
pub fn dir_for_state(state: &Path) -> PathBuf {
    let mut s = state.as_os_str().to_owned();
    s.push(".outbox");
    PathBuf::from(s)
}

impl Outbox {
    /// Open (creating the directory) and read what a previous run left. Files that do not
    /// read are set aside as `*.bad` and named in the returned notes.
    pub fn open(dir: &Path, sinks: &[&'static str]) -> std::io::Result<(Outbox, Vec<String>)> {
        std::fs::create_dir_all(dir)?;
        let mut notes = Vec::new();
        let mut entries = BTreeMap::new();
        for f in std::fs::read_dir(dir)? {
            let p = f?.path();
            let Some(order) = p
                .file_name()
                .and_then(|n| n.to_str())
                .and_then(|n| n.strip_suffix(".json"))
                .and_then(|n| n.parse::<u64>().ok())
            else {
                if is_stale_temp(&p) {
                    let _ = std::fs::remove_file(&p);
                }
                continue;
            };
            match std::fs::read(&p)
                .map_err(|e| e.to_string())
                .and_then(|b| serde_json::from_slice::<Entry>(&b).map_err(|e| e.to_string()))
            {
                Ok(mut e) => {
                    e.order = order;
                    entries.insert(order, e);
                }
                Err(why) => {
                    let bad = p.with_extension("json.bad");
                    let _ = std::fs::rename(&p, &bad);
                    notes.push(format!(
                        "outbox entry {} set aside as {} ({why})",
                        p.display(),
                        bad.display()
                    ));
                }
            }
        }
        let next_order = entries.keys().next_back().map_or(1, |k| k + 1);
        let mut o = Outbox {
            dir: dir.to_path_buf(),
            sinks: sinks.to_vec(),
            entries,
            unwritten: Default::default(),
            write_error: None,
            status: OutboxStatus::default(),
            next_order,
            changed: tokio::sync::watch::Sender::new(0),
        };
        for s in sinks {
            o.status.sinks.insert(s.to_string(), SinkStatus::default());
        }
        o.recount();
        Ok((o, notes))
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn path_of(&self, order: u64) -> PathBuf {
        self.dir.join(format!("{order:010}.json"))
    }

    /// Follows changes of [`Outbox::status`].
    pub fn changes(&self) -> tokio::sync::watch::Receiver<u64> {
        self.changed.subscribe()
    }

    fn bump(&self) {
        self.changed.send_modify(|n| *n += 1);
    }

    fn recount(&mut self) {
        let before = self.status.clone();
        self.recount_quietly();
        if self.status != before {
            self.bump();
        }
    }

    fn recount_quietly(&mut self) {
        for s in &self.sinks {
            let n = self.entries.values().filter(|e| e.pending_for(s)).count();
            let kept = self
                .entries
                .values()
                .filter(|e| e.pending_for(s) && self.unwritten.contains(&e.order))
                .count();
            if let Some(st) = self.status.sinks.get_mut(*s) {
                st.pending = n;
                st.unwritten = kept;
            }
        }
    }

    fn write(&self, e: &Entry) -> std::io::Result<()> {
        let mut b = serde_json::to_vec(e).map_err(std::io::Error::other)?;
        b.push(b'\n');
        crate::atomic_file::write_atomic(&self.path_of(e.order), &b, 0o644)
    }

    /// Writes the entry `order` and keeps account of a failure: an entry whose last version
    /// is not on disk stays in [`Outbox::unwritten`] until a write of it succeeds.
    fn write_order(&mut self, order: u64) -> std::io::Result<()> {
        let Some(e) = self.entries.get(&order) else {
            self.unwritten.remove(&order);
            return Ok(());
        };
        match self.write(e) {
            Ok(()) => {
                self.unwritten.remove(&order);
                if self.unwritten.is_empty() {
                    self.write_error = None;
                }
                Ok(())
            }
            Err(err) => {
                self.unwritten.insert(order);
                self.write_error = Some(err.to_string());
                Err(err)
            }
        }
    }

    /// Entries held in memory only (their last version could not be written).
    pub fn unwritten(&self) -> usize {
        self.unwritten.len()
    }

    /// Why the last outbox write failed, while an entry is unwritten.
    pub fn write_error(&self) -> Option<&str> {
        self.write_error.as_deref()
    }

    /// Store a new version of a calibration (created on its first version), durably: when
    /// this returns `Ok` the file is on disk. On an error the entry is still kept in memory
    /// and written again by [`Outbox::retry_writes`].
    pub fn put(&mut self, mut e: Entry) -> std::io::Result<()> {
        let existing = self
            .entries
            .iter()
            .find(|(_, x)| x.key == e.key)
            .map(|(k, x)| (*k, x.delivered.clone()));
        match existing {
            Some((order, delivered)) => {
                if self.entries[&order].version >= e.version {
                    // Overtaken (a queued update behind a close written at once): keep the newer.
                    return Ok(());
                }
                e.order = order;
                // Confirmations of versions this one supersedes stay: they count towards it.
                for (s, v) in delivered {
                    e.delivered.entry(s).or_insert(v);
                }
            }
            None => {
                e.order = self.next_order;
                self.next_order += 1;
            }
        }
        let order = e.order;
        self.entries.insert(order, e);
        let res = self.write_order(order);
        self.recount();
        res
    }

    /// Write again every entry whose last version is not on disk (after a failed
    /// [`Outbox::put`] or confirmation: a full disk that has room again), oldest first.
    pub fn retry_writes(&mut self) -> std::io::Result<()> {
        let orders: Vec<u64> = self.unwritten.iter().copied().collect();
        let res = orders.into_iter().try_for_each(|o| self.write_order(o));
        self.recount();
        res
    }

    /// The stored entry of `key` (a calibration resumed after a restart continues its
    /// versions and keeps its document).
    pub fn get(&self, key: &str) -> Option<&Entry> {
        self.entries.values().find(|e| e.key == key)
    }

    /// What `sink` has not confirmed, oldest first.
    pub fn pending(&self, sink: &str) -> Vec<Entry> {
        self.entries
            .values()
            .filter(|e| e.pending_for(sink))
            .cloned()
            .collect()
    }

    /// `sink` has `version` of `key`. The entry is removed once closed and confirmed by
    /// every sink.
    pub fn delivered(&mut self, key: &str, sink: &str, version: u64) -> std::io::Result<()> {
        let Some(order) = self
            .entries
            .iter()
            .find(|(_, e)| e.key == key)
            .map(|(k, _)| *k)
        else {
            return Ok(());
        };
        let Some(e) = self.entries.get_mut(&order) else {
            return Ok(());
        };
        let had = e.delivered.get(sink).copied().unwrap_or(0);
        if version <= had {
            return Ok(());
        }
        e.delivered.insert(sink.to_string(), version);
        let done = e.finished_utc.is_some() && self.sinks.iter().all(|s| !e.pending_for(s));
        if let Some(st) = self.status.sinks.get_mut(sink) {
            st.delivered += 1;
            st.last_error = None;
        }
        self.bump();
        let res = if done {
            self.entries.remove(&order);
            self.unwritten.remove(&order);
            match std::fs::remove_file(self.path_of(order)) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
                _ => Ok(()),
            }
        } else {
            self.write_order(order)
        };
        self.recount();
        res
    }

    /// A sink failed: say why in its account.
    pub fn failed(&mut self, sink: &str, why: String) {
        if let Some(st) = self.status.sinks.get_mut(sink) {
            if st.last_error.as_ref() != Some(&why) {
                st.last_error = Some(why);
                self.changed.send_modify(|n| *n += 1);
            }
        }
    }

    /// A note for `sink`'s account.
    pub fn note(&mut self, sink: &str, note: String) {
        if let Some(st) = self.status.sinks.get_mut(sink) {
            st.note = Some(note);
        }
        self.bump();
    }

    pub fn status(&self) -> OutboxStatus {
        self.status.clone()
    }

    /// The entries kept (pending for some sink, or open).
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

/// `write_atomic`'s temp files left by a `kill -9` mid-write (`.<name>.tmp.<pid>.<n>`).
fn is_stale_temp(p: &Path) -> bool {
    p.file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.starts_with('.') && n.contains(".tmp."))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(key: &str, version: u64, doc: bool) -> Entry {
        Entry {
            key: key.into(),
            device: "U".into(),
            rig: "r".into(),
            started_utc: "t0".into(),
            updated_utc: "t1".into(),
            order: 0,
            version,
            doc_version: if doc { version } else { 0 },
            document: doc.then(ParamsDoc::default),
            finished_utc: None,
            reason: None,
            refusal: None,
            poses: Vec::new(),
            pose_count: 0,
            delivered: BTreeMap::new(),
        }
    }

    #[test]
    fn outbox_keeps_an_entry_until_every_sink_confirmed_its_last_version() {
        let d = tempfile::tempdir().expect("tmp");
        let dir = d.path().join("o");
        let (mut o, notes) = Outbox::open(&dir, &[ARCHIVE, MQTT]).expect("open");
        assert!(notes.is_empty());
        o.put(entry("a", 1, true)).expect("put");
        o.put(entry("b", 1, false)).expect("put");
        assert_eq!(o.pending(ARCHIVE).len(), 2);
        // The broker takes documents only.
        assert_eq!(o.pending(MQTT).len(), 1);
        o.delivered("a", ARCHIVE, 1).expect("ok");
        o.delivered("a", MQTT, 1).expect("ok");
        // Open: kept (a later version may come).
        assert_eq!(o.len(), 2);
        let mut closed = entry("a", 2, true);
        closed.doc_version = 1;
        closed.finished_utc = Some("t2".into());
        o.put(closed).expect("put");
        assert_eq!(o.pending(ARCHIVE).len(), 2);
        assert_eq!(
            o.pending(MQTT).len(),
            0,
            "the document was already delivered"
        );
        drop(o);
        // A restart reads the same, and a torn file is set aside, not lost.
        std::fs::write(dir.join("0000000009.json"), b"{torn").expect("write");
        let (mut o, notes) = Outbox::open(&dir, &[ARCHIVE, MQTT]).expect("open");
        assert_eq!(notes.len(), 1, "{notes:?}");
        assert!(dir.join("0000000009.json.bad").exists());
        assert_eq!(o.pending(ARCHIVE).len(), 2);
        o.delivered("a", ARCHIVE, 2).expect("ok");
        assert_eq!(o.len(), 1, "closed and confirmed everywhere: removed");
        assert!(!dir.join("0000000001.json").exists());
        assert_eq!(o.status().sinks[ARCHIVE].pending, 1);
    }
}
