//! The SQLite engine (`[archive] path`): the embedded default, one file per rig or per lab.
//!
//! WAL mode with `synchronous = FULL`: a committed row survives a `kill -9` or a power cut,
//! and readers (`accelcal results`, the `sqlite3` tool) never block the daemon. A file that is
//! not a database is set aside rather than stopping a rig ([`SqliteArchive::open_or_set_aside`]).

use super::schema::{self, SQLITE_MIGRATIONS as MIGRATIONS};
use super::{ArchiveError, EntryRows, Filter, Record, Row, StoredPose};
use rusqlite::{params, Connection, OptionalExtension};
use std::path::{Path, PathBuf};

pub struct SqliteArchive {
    conn: Connection,
    path: String,
}

impl SqliteArchive {
    pub fn open(path: &Path) -> Result<SqliteArchive, ArchiveError> {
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
        let mut a = SqliteArchive { conn, path: p };
        a.migrate()?;
        Ok(a)
    }

    pub fn open_existing(path: &Path) -> Result<SqliteArchive, ArchiveError> {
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

    pub fn upsert(&mut self, r: &Record) -> Result<i64, ArchiveError> {
        upsert_in(&self.conn, r).map_err(|e| self.err(e))?;
        self.conn
            .query_row(schema::ID_OF_KEY, [&r.key], |row| row.get(0))
            .map_err(|e| self.err(e))
    }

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

    pub fn close(&mut self, key: &str, now_utc: &str, reason: &str) -> Result<(), ArchiveError> {
        self.conn
            .execute(schema::CLOSE, params![key, now_utc, reason])
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    pub(super) fn store(&mut self, e: &EntryRows) -> Result<i64, ArchiveError> {
        let tx = self.conn.transaction().map_err(|e| ArchiveError::Sql {
            path: self.path.clone(),
            source: e,
        })?;
        let done = store_in(&tx, e).and_then(|id| tx.commit().map(|_| id));
        done.map_err(|err| self.err(err))
    }

    pub fn poses_of(&self, key: &str) -> Result<Vec<StoredPose>, ArchiveError> {
        let mut stmt = self
            .conn
            .prepare(schema::POSES_OF)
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

    pub fn open_or_set_aside(path: &Path) -> Result<(SqliteArchive, Option<String>), ArchiveError> {
        match Self::open(path) {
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
                Ok((Self::open(path)?, Some(note)))
            }
            Err(e) => Err(e),
        }
    }

    pub fn list(&self, f: &Filter) -> Result<Vec<Row>, ArchiveError> {
        let mut stmt = self
            .conn
            .prepare(&schema::list_sql())
            .map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map(params![f.device, f.since_utc], row_of)
            .map_err(|e| self.err(e))?;
        rows.collect::<Result<Vec<_>, _>>().map_err(|e| self.err(e))
    }

    pub fn get(&self, id: i64) -> Result<Row, ArchiveError> {
        self.conn
            .query_row(&schema::get_sql(), [id], row_of)
            .optional()
            .map_err(|e| self.err(e))?
            .ok_or(ArchiveError::NoRow {
                path: self.path.clone(),
                id,
            })
    }
}

fn store_in(tx: &rusqlite::Transaction<'_>, e: &EntryRows) -> rusqlite::Result<i64> {
    let key = &e.record.key;
    upsert_in(tx, &e.record)?;
    tx.execute(schema::SET_REFUSAL, params![key, e.refusal])?;
    if !e.poses.is_empty() {
        tx.execute(schema::DELETE_POSES, [key])?;
        for p in &e.poses {
            tx.execute(
                schema::INSERT_POSE,
                params![
                    key,
                    p.idx,
                    p.status,
                    p.t_start_s,
                    p.t_end_s,
                    p.mean[0],
                    p.mean[1],
                    p.mean[2],
                    p.var[0],
                    p.var[1],
                    p.var[2],
                    p.n,
                    p.temp_c,
                ],
            )?;
        }
    }
    if let Some((fin, reason)) = &e.close {
        tx.execute(schema::CLOSE, params![key, fin, reason])?;
    }
    tx.query_row(schema::ID_OF_KEY, [key], |row| row.get(0))
}

/// The row of `r.key` inserted or updated ([`schema::UPSERT`]): one statement for the daemon's
/// archive, the collector's and the outbox's.
fn upsert_in(c: &Connection, r: &Record) -> rusqlite::Result<usize> {
    c.execute(
        schema::UPSERT,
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
            r.thermal_t_ref_c,
            r.thermal_t_min_c,
            r.thermal_t_max_c,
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
            thermal_t_ref_c: r.get(19)?,
            thermal_t_min_c: r.get(20)?,
            thermal_t_max_c: r.get(21)?,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::super::{Archive, ArchiveError, Filter, Record, ABANDONED};
    use super::MIGRATIONS;
    use crate::params_doc::{DocState, ParamsDoc};
    use rusqlite::Connection;

    fn doc(state: DocState, poses: usize) -> ParamsDoc {
        ParamsDoc {
            state: Some(state),
            poses,
            rms_residual: Some(0.003),
            ..ParamsDoc::default()
        }
    }

    /// Schema step 4: a document's thermal model lands in the range columns and, whole, in
    /// the stored document.
    #[test]
    fn archive_keeps_the_thermal_model_and_its_range() {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut a = Archive::open(&dir.path().join("t.sqlite")).expect("open");
        let model = crate::thermal::ThermalModel {
            t_ref_c: 30.0,
            t_min_c: 18.5,
            t_max_c: 44.0,
            source: crate::thermal::ThermalSource::Soak,
            order: [1, 0, 0],
            criterion: crate::thermal::CRITERION.into(),
            offset_raw_per_c_k: [[0.015, 0.0, 0.0], [0.0; 3], [0.0; 3]],
            offset_sigma_raw_per_c_k: [[1e-4, 0.0, 0.0], [0.0; 3], [0.0; 3]],
            scale_slope_per_c: None,
            scale_slope_sigma_per_c: None,
            notes: vec![],
        };
        let d = ParamsDoc {
            thermal: Some(model.clone()),
            ..doc(DocState::Converged, 12)
        };
        let t0 = "2026-12-13T12:00:00Z";
        let id = a
            .upsert(&Record::from_doc("u9@t0#1", "u9", "rig", t0, t0, &d))
            .expect("insert");
        let row = a.get(id).expect("row");
        assert_eq!(
            (
                row.record.thermal_t_ref_c,
                row.record.thermal_t_min_c,
                row.record.thermal_t_max_c
            ),
            (Some(30.0), Some(18.5), Some(44.0))
        );
        let back = ParamsDoc::from_json(&row.record.document, "archive").expect("document");
        assert_eq!(back.thermal, Some(model));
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
