//! The calibration archive: one SQLite row per calibration (`[archive] path`), what a rig
//! keeps of every unit it calibrated — which unit, when, on which rig, with what quality,
//! whether it passed, and the full parameters document.
//!
//! SQLite in WAL mode with `synchronous = FULL`: a committed row survives a `kill -9` or a
//! power cut, and readers (`accelcal results`, the `sqlite3` tool) never block the daemon. A
//! calibration is keyed by [`Record::key`] (its device plus the calibration's own identity):
//! writing it again updates the row, never adds one, so a daemon that restarts after a crash
//! and publishes the same calibration again cannot duplicate it. Once converged, a row is
//! never downgraded by a later, worse refit, and a finished row is never reopened.

use crate::params_doc::ParamsDoc;
use rusqlite::{params, Connection, OptionalExtension};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `[archive]` in the daemon's configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArchiveConfig {
    /// The SQLite file (created with its directory's permissions).
    pub path: PathBuf,
    /// This rig's name in every row (default: the host name).
    #[serde(default)]
    pub rig: Option<String>,
}

/// The schema, one step per entry; `PRAGMA user_version` is how many have been applied. A
/// step is never edited once released: a change is a new step.
const MIGRATIONS: &[&str] = &[
    // 1: the calibrations table.
    "CREATE TABLE calibrations (
        id INTEGER PRIMARY KEY,
        key TEXT NOT NULL UNIQUE,
        device TEXT NOT NULL,
        rig TEXT NOT NULL,
        started_utc TEXT NOT NULL,
        finished_utc TEXT,
        updated_utc TEXT NOT NULL,
        state TEXT NOT NULL,
        reason TEXT,
        verdict TEXT,
        failed TEXT,
        poses INTEGER NOT NULL,
        rms_ms2 REAL,
        holdout_rel REAL,
        temp_mean_c REAL,
        temp_min_c REAL,
        temp_max_c REAL,
        version TEXT NOT NULL,
        document TEXT NOT NULL
    );
    CREATE INDEX calibrations_device ON calibrations (device, started_utc);",
    // 2: every calibration's poses, and the refusal of one that ended without a document.
    "CREATE TABLE poses (
        calibration_key TEXT NOT NULL,
        idx INTEGER NOT NULL,
        status TEXT NOT NULL,
        t_start_s REAL NOT NULL,
        t_end_s REAL NOT NULL,
        mean_x REAL NOT NULL, mean_y REAL NOT NULL, mean_z REAL NOT NULL,
        var_x REAL NOT NULL, var_y REAL NOT NULL, var_z REAL NOT NULL,
        n INTEGER NOT NULL,
        temp_c REAL,
        PRIMARY KEY (calibration_key, idx)
    );
    ALTER TABLE calibrations ADD COLUMN refusal TEXT;",
];

/// The row's state: the document's, plus `abandoned` for a calibration closed before it
/// converged (the unit was taken off the rig).
pub const ABANDONED: &str = "abandoned";

/// What is written for a calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Record {
    /// Unique per calibration: `<device>@<started_utc>#<nonce>`.
    pub key: String,
    pub device: String,
    pub rig: String,
    pub started_utc: String,
    /// Set when the calibration was closed (the next unit arrived).
    pub finished_utc: Option<String>,
    pub updated_utc: String,
    /// `calibrating`, `converged`, `refused` or `abandoned`.
    pub state: String,
    /// Why it was abandoned or closed.
    pub reason: Option<String>,
    /// `pass` or `fail` when acceptance limits were given.
    pub verdict: Option<String>,
    /// The failed limits, as JSON (`[{"limit":…,"what":…,"value":…,"max":…}]`).
    pub failed: Option<String>,
    pub poses: i64,
    pub rms_ms2: Option<f64>,
    pub holdout_rel: Option<f64>,
    pub temp_mean_c: Option<f64>,
    pub temp_min_c: Option<f64>,
    pub temp_max_c: Option<f64>,
    /// accelcal's version.
    pub version: String,
    /// The parameters document, JSON.
    pub document: String,
}

impl Record {
    /// The row for a published document.
    pub fn from_doc(
        key: &str,
        device: &str,
        rig: &str,
        started_utc: &str,
        now_utc: &str,
        doc: &ParamsDoc,
    ) -> Record {
        Record {
            key: key.into(),
            device: device.into(),
            rig: rig.into(),
            started_utc: started_utc.into(),
            finished_utc: None,
            updated_utc: now_utc.into(),
            state: doc.state.map_or("calibrating", |s| s.as_str()).to_string(),
            reason: None,
            verdict: doc.verdict.as_ref().map(|v| {
                if v.passed() {
                    "pass".to_string()
                } else {
                    "fail".to_string()
                }
            }),
            failed: doc
                .verdict
                .as_ref()
                .filter(|v| !v.passed())
                .and_then(|v| serde_json::to_string(&v.failed).ok()),
            poses: doc.poses as i64,
            rms_ms2: doc.rms_residual,
            holdout_rel: doc.holdout_relative_error.map(|h| h.rms),
            temp_mean_c: doc.temperature_c.map(|t| t.mean),
            temp_min_c: doc.temperature_c.map(|t| t.min),
            temp_max_c: doc.temperature_c.map(|t| t.max),
            version: env!("CARGO_PKG_VERSION").into(),
            document: doc.to_json(),
        }
    }
}

/// A stored row: its number and what was written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    pub id: i64,
    #[serde(flatten)]
    pub record: Record,
}

#[derive(Debug, thiserror::Error)]
pub enum ArchiveError {
    #[error("{path}: {source}")]
    Sql {
        path: String,
        source: rusqlite::Error,
    },
    #[error(
        "{path}: the archive has schema version {found}, newer than this accelcal knows \
         ({known}); use a newer accelcal to read it"
    )]
    Newer {
        path: String,
        found: i64,
        known: usize,
    },
    #[error("{path}: no calibration {id} in the archive")]
    NoRow { path: String, id: i64 },
}

/// One pose of a calibration, as the `poses` table holds it.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredPose {
    pub index: i64,
    /// `kept`, or `rejected` (an outlier the fit left out).
    pub status: String,
    /// Mean reading per axis (sensor units).
    pub mean: [f64; 3],
    /// Samples.
    pub n: i64,
}

/// Which rows `results` lists.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Filter {
    pub device: Option<String>,
    /// Rows started at or after this UTC time (`2026-12-13`, `2026-12-13T12:00:00Z`).
    pub since_utc: Option<String>,
}

pub struct Archive {
    conn: Connection,
    path: String,
}

const COLUMNS: &str = "id, key, device, rig, started_utc, finished_utc, updated_utc, state, \
    reason, verdict, failed, poses, rms_ms2, holdout_rel, temp_mean_c, temp_min_c, temp_max_c, \
    version, document";

impl Archive {
    /// Open (creating it if missing) and bring the schema up to date.
    pub fn open(path: &Path) -> Result<Archive, ArchiveError> {
        let p = path.display().to_string();
        let sql = |source| ArchiveError::Sql {
            path: p.clone(),
            source,
        };
        let conn = Connection::open(path).map_err(sql)?;
        // A second process (a reader, a daemon restarting while the old one exits) waits for
        // the lock instead of failing at once.
        conn.busy_timeout(std::time::Duration::from_secs(5))
            .map_err(sql)?;
        conn.pragma_update(None, "journal_mode", "WAL")
            .map_err(sql)?;
        conn.pragma_update(None, "synchronous", "FULL")
            .map_err(sql)?;
        let mut a = Archive { conn, path: p };
        a.migrate()?;
        Ok(a)
    }

    /// Open an existing archive for reading: a typo in `--archive` must not create an empty
    /// file and report "no calibrations".
    pub fn open_existing(path: &Path) -> Result<Archive, ArchiveError> {
        if !path.exists() {
            return Err(ArchiveError::Sql {
                path: path.display().to_string(),
                source: rusqlite::Error::SqliteFailure(
                    rusqlite::ffi::Error::new(rusqlite::ffi::SQLITE_CANTOPEN),
                    Some("no such file".into()),
                ),
            });
        }
        Self::open(path)
    }

    fn err(&self, source: rusqlite::Error) -> ArchiveError {
        ArchiveError::Sql {
            path: self.path.clone(),
            source,
        }
    }

    pub fn schema_version(&self) -> Result<i64, ArchiveError> {
        self.conn
            .pragma_query_value(None, "user_version", |r| r.get(0))
            .map_err(|e| self.err(e))
    }

    fn migrate(&mut self) -> Result<(), ArchiveError> {
        let have = self.schema_version()?;
        if have > MIGRATIONS.len() as i64 {
            return Err(ArchiveError::Newer {
                path: self.path.clone(),
                found: have,
                known: MIGRATIONS.len(),
            });
        }
        for (i, step) in MIGRATIONS.iter().enumerate().skip(have as usize) {
            let tx = self.conn.transaction().map_err(|e| ArchiveError::Sql {
                path: self.path.clone(),
                source: e,
            })?;
            let done = tx
                .execute_batch(step)
                .and_then(|_| tx.pragma_update(None, "user_version", (i + 1) as i64))
                .and_then(|_| tx.commit());
            done.map_err(|e| self.err(e))?;
        }
        Ok(())
    }

    /// Insert or update the row of `r.key`. An unfinished row is updated; a finished one is
    /// left alone; a converged row is not replaced by a non-converged state unless the
    /// calibration is being closed. Returns the row's id.
    pub fn upsert(&mut self, r: &Record) -> Result<i64, ArchiveError> {
        upsert_in(&self.conn, r).map_err(|e| self.err(e))?;
        self.conn
            .query_row(
                "SELECT id FROM calibrations WHERE key = ?1",
                [&r.key],
                |row| row.get(0),
            )
            .map_err(|e| self.err(e))
    }

    /// Insert or update the rows of `records` in one transaction, in order: one fsync for a
    /// batch, so a lab's collector is not serialised on the disk's flush time. All or none:
    /// a failure rolls the whole batch back, and the caller retries (or redelivers) it whole.
    pub fn upsert_batch(&mut self, records: &[Record]) -> Result<(), ArchiveError> {
        let tx = self.conn.transaction().map_err(|e| ArchiveError::Sql {
            path: self.path.clone(),
            source: e,
        })?;
        let done = records
            .iter()
            .try_for_each(|r| upsert_in(&tx, r).map(drop))
            .and_then(|()| tx.commit());
        done.map_err(|e| self.err(e))
    }

    /// Close the calibration `key`: its row gets `finished_utc`, and an unconverged one becomes
    /// `abandoned` with `reason`. A calibration that never had a fit (no row) stays without one.
    pub fn close(&mut self, key: &str, now_utc: &str, reason: &str) -> Result<(), ArchiveError> {
        self.conn
            .execute(CLOSE, params![key, now_utc, reason])
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    /// Store an outbox entry in one transaction: its row (inserted or updated), its poses
    /// (replaced: the entry holds the whole set) and, when closed, the close. Idempotent: the
    /// same entry stored twice leaves the same rows.
    pub fn store(&mut self, e: &crate::publish::outbox::Entry) -> Result<i64, ArchiveError> {
        let tx = self.conn.transaction().map_err(|e| ArchiveError::Sql {
            path: self.path.clone(),
            source: e,
        })?;
        let done = store_in(&tx, e).and_then(|id| tx.commit().map(|_| id));
        done.map_err(|err| self.err(err))
    }

    /// The poses stored for a calibration.
    pub fn poses_of(&self, key: &str) -> Result<Vec<StoredPose>, ArchiveError> {
        let mut stmt = self
            .conn
            .prepare(
                "SELECT idx, status, mean_x, mean_y, mean_z, n FROM poses \
                 WHERE calibration_key = ?1 ORDER BY idx",
            )
            .map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map([key], |r| {
                Ok(StoredPose {
                    index: r.get(0)?,
                    status: r.get(1)?,
                    mean: [r.get(2)?, r.get(3)?, r.get(4)?],
                    n: r.get(5)?,
                })
            })
            .map_err(|e| self.err(e))?;
        rows.collect::<Result<Vec<_>, _>>().map_err(|e| self.err(e))
    }

    /// [`Archive::open`], and a file that is not an archive (corrupt, or something else) is
    /// moved aside — kept, named in the note — and a fresh archive started in its place, so
    /// that a damaged file never stops a rig calibrating. A newer schema is not set aside: it
    /// is a newer accelcal's archive, and the error says so.
    pub fn open_or_set_aside(path: &Path) -> Result<(Archive, Option<String>), ArchiveError> {
        match Archive::open(path) {
            Ok(a) => Ok((a, None)),
            Err(ArchiveError::Sql { source, .. }) if is_not_an_archive(&source) => {
                let aside = aside_name(path);
                std::fs::rename(path, &aside).map_err(|e| ArchiveError::Sql {
                    path: path.display().to_string(),
                    source: rusqlite::Error::ToSqlConversionFailure(Box::new(e)),
                })?;
                for ext in ["-wal", "-shm"] {
                    let mut side = path.as_os_str().to_owned();
                    side.push(ext);
                    let _ = std::fs::remove_file(PathBuf::from(side));
                }
                let note = format!(
                    "archive {} was not a database ({source}); set aside as {}, started a fresh one",
                    path.display(),
                    aside.display()
                );
                Ok((Archive::open(path)?, Some(note)))
            }
            Err(e) => Err(e),
        }
    }

    pub fn list(&self, f: &Filter) -> Result<Vec<Row>, ArchiveError> {
        let mut stmt = self
            .conn
            .prepare(&format!(
                "SELECT {COLUMNS} FROM calibrations \
                 WHERE (?1 IS NULL OR device = ?1) AND (?2 IS NULL OR started_utc >= ?2) \
                 ORDER BY id"
            ))
            .map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map(params![f.device, f.since_utc], row_of)
            .map_err(|e| self.err(e))?;
        rows.collect::<Result<Vec<_>, _>>().map_err(|e| self.err(e))
    }

    pub fn get(&self, id: i64) -> Result<Row, ArchiveError> {
        self.conn
            .query_row(
                &format!("SELECT {COLUMNS} FROM calibrations WHERE id = ?1"),
                [id],
                row_of,
            )
            .optional()
            .map_err(|e| self.err(e))?
            .ok_or(ArchiveError::NoRow {
                path: self.path.clone(),
                id,
            })
    }
}

fn store_in(
    tx: &rusqlite::Transaction<'_>,
    e: &crate::publish::outbox::Entry,
) -> rusqlite::Result<i64> {
    let doc = e.document.clone().unwrap_or_default();
    let mut r = Record::from_doc(
        &e.key,
        &e.device,
        &e.rig,
        &e.started_utc,
        &e.updated_utc,
        &doc,
    );
    if e.document.is_none() {
        r.poses = e.pose_count as i64;
        r.rms_ms2 = None;
        r.document = "{}".into();
    }
    let refusal = e
        .refusal
        .as_ref()
        .and_then(|r| serde_json::to_string(r).ok());
    upsert_in(tx, &r)?;
    tx.execute(
        "UPDATE calibrations SET refusal = ?2 WHERE key = ?1 AND finished_utc IS NULL",
        params![e.key, refusal],
    )?;
    if !e.poses.is_empty() {
        tx.execute("DELETE FROM poses WHERE calibration_key = ?1", [&e.key])?;
        let rejected: std::collections::BTreeSet<usize> =
            doc.rejected.iter().map(|r| r.pose).collect();
        for (i, p) in e.poses.iter().enumerate() {
            let status = if rejected.contains(&i) {
                "rejected"
            } else {
                "kept"
            };
            tx.execute(
                "INSERT INTO poses (calibration_key, idx, status, t_start_s, t_end_s, mean_x, \
                 mean_y, mean_z, var_x, var_y, var_z, n, temp_c) \
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13)",
                params![
                    e.key,
                    i as i64,
                    status,
                    p.t_start_s,
                    p.t_end_s,
                    p.mean[0],
                    p.mean[1],
                    p.mean[2],
                    p.var[0],
                    p.var[1],
                    p.var[2],
                    p.n as i64,
                    p.temp_c,
                ],
            )?;
        }
    }
    if let (Some(fin), Some(reason)) = (&e.finished_utc, &e.reason) {
        tx.execute(CLOSE, params![e.key, fin, reason])?;
    }
    tx.query_row(
        "SELECT id FROM calibrations WHERE key = ?1",
        [&e.key],
        |row| row.get(0),
    )
}

/// The row of `r.key` inserted or updated ([`UPSERT`]): one statement for the daemon's
/// archive, the collector's and the outbox's.
fn upsert_in(c: &Connection, r: &Record) -> rusqlite::Result<usize> {
    c.execute(
        UPSERT,
        params![
            r.key,
            r.device,
            r.rig,
            r.started_utc,
            r.finished_utc,
            r.updated_utc,
            r.state,
            r.reason,
            r.verdict,
            r.failed,
            r.poses,
            r.rms_ms2,
            r.holdout_rel,
            r.temp_mean_c,
            r.temp_min_c,
            r.temp_max_c,
            r.version,
            r.document,
        ],
    )
}

/// SQLite's word for a file that is not a database (or a damaged one).
fn is_not_an_archive(e: &rusqlite::Error) -> bool {
    matches!(
        e.sqlite_error_code(),
        Some(rusqlite::ErrorCode::NotADatabase) | Some(rusqlite::ErrorCode::DatabaseCorrupt)
    )
}

fn aside_name(path: &Path) -> PathBuf {
    let stamp = crate::timestamp::utc(std::time::SystemTime::now()).replace(':', "");
    let mut s = path.as_os_str().to_owned();
    s.push(format!(".corrupt-{stamp}"));
    PathBuf::from(s)
}

const UPSERT: &str = "INSERT INTO calibrations (key, device, rig, started_utc, finished_utc, \
    updated_utc, state, reason, verdict, failed, poses, rms_ms2, holdout_rel, \
    temp_mean_c, temp_min_c, temp_max_c, version, document) \
    VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18) \
    ON CONFLICT (key) DO UPDATE SET \
      finished_utc = excluded.finished_utc, updated_utc = excluded.updated_utc, \
      state = excluded.state, reason = excluded.reason, verdict = excluded.verdict, \
      failed = excluded.failed, poses = excluded.poses, rms_ms2 = excluded.rms_ms2, \
      holdout_rel = excluded.holdout_rel, temp_mean_c = excluded.temp_mean_c, \
      temp_min_c = excluded.temp_min_c, temp_max_c = excluded.temp_max_c, \
      version = excluded.version, document = excluded.document \
    WHERE calibrations.finished_utc IS NULL \
      AND NOT (calibrations.state = 'converged' AND excluded.state != 'converged')";

const CLOSE: &str = "UPDATE calibrations SET finished_utc = ?2, updated_utc = ?2, reason = ?3, \
    state = CASE WHEN state = 'converged' THEN state ELSE 'abandoned' END \
    WHERE key = ?1 AND finished_utc IS NULL";

fn row_of(r: &rusqlite::Row<'_>) -> rusqlite::Result<Row> {
    Ok(Row {
        id: r.get(0)?,
        record: Record {
            key: r.get(1)?,
            device: r.get(2)?,
            rig: r.get(3)?,
            started_utc: r.get(4)?,
            finished_utc: r.get(5)?,
            updated_utc: r.get(6)?,
            state: r.get(7)?,
            reason: r.get(8)?,
            verdict: r.get(9)?,
            failed: r.get(10)?,
            poses: r.get(11)?,
            rms_ms2: r.get(12)?,
            holdout_rel: r.get(13)?,
            temp_mean_c: r.get(14)?,
            temp_min_c: r.get(15)?,
            temp_max_c: r.get(16)?,
            version: r.get(17)?,
            document: r.get(18)?,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params_doc::DocState;

    fn doc(state: DocState, poses: usize) -> ParamsDoc {
        ParamsDoc {
            state: Some(state),
            poses,
            rms_residual: Some(0.003),
            ..ParamsDoc::default()
        }
    }

    #[test]
    fn archive_upsert_is_idempotent_and_keeps_converged_rows() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("a.sqlite");
        let mut a = Archive::open(&path).expect("open");
        assert_eq!(
            a.schema_version().expect("version"),
            MIGRATIONS.len() as i64
        );
        let t0 = "2026-12-13T12:00:00Z";
        let rec = |d: &ParamsDoc| Record::from_doc("u1@t0#1", "u1", "rig", t0, t0, d);
        let id = a
            .upsert(&rec(&doc(DocState::Calibrating, 12)))
            .expect("insert");
        assert_eq!(
            a.upsert(&rec(&doc(DocState::Converged, 14)))
                .expect("again"),
            id
        );
        // A later calibrating refit does not downgrade the converged row.
        a.upsert(&rec(&doc(DocState::Calibrating, 15)))
            .expect("worse");
        let rows = a.list(&Filter::default()).expect("list");
        assert_eq!(rows.len(), 1);
        assert_eq!(
            (rows[0].record.state.as_str(), rows[0].record.poses),
            ("converged", 14)
        );
        a.close("u1@t0#1", "2026-12-13T12:05:00Z", "next unit")
            .expect("close");
        a.upsert(&rec(&doc(DocState::Converged, 20)))
            .expect("after close");
        let r = a.get(id).expect("get");
        assert_eq!(r.record.poses, 14, "a finished row is not reopened");
        assert_eq!(
            r.record.finished_utc.as_deref(),
            Some("2026-12-13T12:05:00Z")
        );
        // An unconverged calibration closes as abandoned, with its reason.
        let r2 = Record::from_doc(
            "u2@t1#2",
            "u2",
            "rig",
            "2026-12-14T08:00:00Z",
            t0,
            &doc(DocState::Calibrating, 11),
        );
        let id2 = a.upsert(&r2).expect("u2");
        a.close("u2@t1#2", "2026-12-14T08:01:00Z", "device changed to u3")
            .expect("close");
        let r = a.get(id2).expect("get");
        assert_eq!(r.record.state, ABANDONED);
        assert_eq!(r.record.reason.as_deref(), Some("device changed to u3"));
        drop(a);
        // Reopening applies no migration twice; the filters select.
        let a = Archive::open(&path).expect("reopen");
        let f = Filter {
            device: Some("u2".into()),
            since_utc: None,
        };
        assert_eq!(a.list(&f).expect("by device").len(), 1);
        let f = Filter {
            device: None,
            since_utc: Some("2026-12-14".into()),
        };
        assert_eq!(a.list(&f).expect("since").len(), 1);
        assert!(matches!(a.get(99), Err(ArchiveError::NoRow { .. })));
    }

    #[test]
    fn archive_refuses_a_newer_schema() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("a.sqlite");
        drop(Archive::open(&path).expect("open"));
        let c = Connection::open(&path).expect("raw");
        c.pragma_update(None, "user_version", 99).expect("bump");
        drop(c);
        let e = Archive::open(&path).err().expect("newer").to_string();
        assert!(e.contains("schema version 99"), "{e}");
        assert!(Archive::open_existing(&dir.path().join("missing.sqlite")).is_err());
    }
}
