//! The PostgreSQL engine (`[archive] url = "postgres://…"`): one archive that a lab's
//! collectors, its rigs and its analysts share.
//!
//! The synchronous `postgres` client: every caller already runs the archive on a thread of its
//! own (the collector's store thread, the outbox's thread, `results`), and a blocking call
//! there is what the SQLite engine does too. The schema is migrated at connect under a
//! transaction-scoped advisory lock, so two collectors starting together on an empty
//! database apply each step once. A lost connection (the server restarted) is noticed by
//! the failing call, which the caller retries with its backoff; the retry connects anew.
//!
//! The URL's password is never printed: [`PgUrl`]'s `Display` and `Debug` show `***` in its
//! place, and the errors name the archive by that form.

use super::schema::{self, POSTGRES_MIGRATIONS as MIGRATIONS};
use super::{ArchiveError, EntryRows, Filter, PgUrl, Record, Row, StoredPose};
use postgres::types::ToSql;
use postgres::{Client, NoTls};
use std::cell::RefCell;

/// An arbitrary constant: the advisory lock the migrations take.
const MIGRATION_LOCK: i64 = 0x6163_6365_6c63_616c;

pub struct PgArchive {
    url: PgUrl,
    /// `None` after a lost connection: the next call connects again.
    client: RefCell<Option<Client>>,
}

impl PgArchive {
    /// Connect and bring the schema up to date.
    pub fn connect(url: &PgUrl) -> Result<PgArchive, ArchiveError> {
        let a = PgArchive {
            url: url.clone(),
            client: RefCell::new(None),
        };
        a.with(|_| Ok(()))?;
        Ok(a)
    }

    fn err(&self, why: impl std::fmt::Display) -> ArchiveError {
        ArchiveError::Postgres {
            path: self.url.to_string(),
            why: why.to_string(),
        }
    }

    /// Run `f` on the connection, connecting (and migrating) first when there is none; a
    /// failure that closed the connection drops it, so that the caller's retry reconnects.
    fn with<T>(
        &self,
        f: impl FnOnce(&mut Client) -> Result<T, postgres::Error>,
    ) -> Result<T, ArchiveError> {
        let mut slot = self.client.borrow_mut();
        if slot.as_ref().is_none_or(Client::is_closed) {
            let cfg = self.url.config().map_err(|e| self.err(e))?;
            let mut c = cfg.connect(NoTls).map_err(|e| {
                self.err(format!(
                    "{}; check the URL's host, port, user and database and the password, and \
                     that the server is up",
                    why(&e)
                ))
            })?;
            self.migrate(&mut c)?;
            *slot = Some(c);
        }
        let Some(c) = slot.as_mut() else {
            return Err(self.err("not connected"));
        };
        let out = f(c);
        if c.is_closed() {
            *slot = None;
        }
        out.map_err(|e| self.err(why(&e)))
    }

    fn migrate(&self, c: &mut Client) -> Result<(), ArchiveError> {
        let have = version(c).map_err(|e| self.err(why(&e)))?;
        if have > MIGRATIONS.len() as i64 {
            return Err(ArchiveError::Newer {
                path: self.url.to_string(),
                found: have,
                known: MIGRATIONS.len(),
            });
        }
        if have == MIGRATIONS.len() as i64 {
            return Ok(());
        }
        let run = |c: &mut Client| -> Result<i64, postgres::Error> {
            let mut tx = c.transaction()?;
            tx.execute("SELECT pg_advisory_xact_lock($1)", &[&MIGRATION_LOCK])?;
            tx.batch_execute(
                "CREATE TABLE IF NOT EXISTS accelcal_schema (version BIGINT NOT NULL)",
            )?;
            let have: Option<i64> = tx
                .query_opt("SELECT version FROM accelcal_schema", &[])?
                .map(|r| r.try_get(0))
                .transpose()?;
            if have.is_none() {
                tx.execute("INSERT INTO accelcal_schema (version) VALUES (0)", &[])?;
            }
            let have = have.unwrap_or(0);
            for step in MIGRATIONS.iter().skip(have.max(0) as usize) {
                tx.batch_execute(step)?;
            }
            let now = MIGRATIONS.len() as i64;
            if have < now {
                tx.execute("UPDATE accelcal_schema SET version = $1", &[&now])?;
            }
            tx.commit()?;
            Ok(have)
        };
        let have = run(c).map_err(|e| self.err(why(&e)))?;
        if have > MIGRATIONS.len() as i64 {
            return Err(ArchiveError::Newer {
                path: self.url.to_string(),
                found: have,
                known: MIGRATIONS.len(),
            });
        }
        Ok(())
    }

    pub fn schema_version(&self) -> Result<i64, ArchiveError> {
        self.with(version)
    }

    pub fn upsert(&mut self, r: &Record) -> Result<i64, ArchiveError> {
        self.with(|c| {
            let mut tx = c.transaction()?;
            upsert_in(&mut tx, r)?;
            let id = id_of(&mut tx, &r.key)?;
            tx.commit()?;
            Ok(id)
        })
    }

    pub fn upsert_batch(&mut self, records: &[Record]) -> Result<(), ArchiveError> {
        self.with(|c| {
            let mut tx = c.transaction()?;
            let st = tx.prepare(&schema::numbered(schema::UPSERT))?;
            for r in records {
                tx.execute(&st, &upsert_params(r))?;
            }
            tx.commit()
        })
    }

    pub fn close(&mut self, key: &str, now_utc: &str, reason: &str) -> Result<(), ArchiveError> {
        self.with(|c| {
            c.execute(&schema::numbered(schema::CLOSE), &[&key, &now_utc, &reason])
                .map(drop)
        })
    }

    pub(super) fn store(&mut self, e: &EntryRows) -> Result<i64, ArchiveError> {
        self.with(|c| {
            let key = &e.record.key;
            let mut tx = c.transaction()?;
            upsert_in(&mut tx, &e.record)?;
            tx.execute(&schema::numbered(schema::SET_REFUSAL), &[key, &e.refusal])?;
            if !e.poses.is_empty() {
                tx.execute(&schema::numbered(schema::DELETE_POSES), &[key])?;
                let st = tx.prepare(&schema::numbered(schema::INSERT_POSE))?;
                for p in &e.poses {
                    tx.execute(
                        &st,
                        &[
                            key,
                            &p.idx,
                            &p.status,
                            &p.t_start_s,
                            &p.t_end_s,
                            &p.mean[0],
                            &p.mean[1],
                            &p.mean[2],
                            &p.var[0],
                            &p.var[1],
                            &p.var[2],
                            &p.n,
                            &p.temp_c,
                        ],
                    )?;
                }
            }
            if let Some((fin, reason)) = &e.close {
                tx.execute(&schema::numbered(schema::CLOSE), &[key, fin, reason])?;
            }
            let id = id_of(&mut tx, key)?;
            tx.commit()?;
            Ok(id)
        })
    }

    pub fn poses_of(&self, key: &str) -> Result<Vec<StoredPose>, ArchiveError> {
        self.with(|c| {
            c.query(&schema::numbered(schema::POSES_OF), &[&key])?
                .iter()
                .map(|r| {
                    Ok(StoredPose {
                        index: r.try_get(0)?,
                        status: r.try_get(1)?,
                        mean: [r.try_get(2)?, r.try_get(3)?, r.try_get(4)?],
                        n: r.try_get(5)?,
                    })
                })
                .collect()
        })
    }

    pub fn list(&self, f: &Filter) -> Result<Vec<Row>, ArchiveError> {
        self.with(|c| {
            c.query(
                &schema::numbered(&schema::list_sql()),
                &[&f.device, &f.since_utc],
            )?
            .iter()
            .map(row_of)
            .collect()
        })
    }

    pub fn get(&self, id: i64) -> Result<Row, ArchiveError> {
        let row = self.with(|c| {
            c.query_opt(&schema::numbered(&schema::get_sql()), &[&id])?
                .as_ref()
                .map(row_of)
                .transpose()
        })?;
        row.ok_or(ArchiveError::NoRow {
            path: self.url.to_string(),
            id,
        })
    }
}

/// The server's own message when it sent one (`password authentication failed for user …`),
/// else the client's; neither carries the password.
fn why(e: &postgres::Error) -> String {
    match e.as_db_error() {
        Some(db) => format!("{}: {}", db.severity(), db.message()),
        None => e.to_string(),
    }
}

/// How many steps the database has: 0 when it has no `accelcal_schema` table yet.
fn version(c: &mut Client) -> Result<i64, postgres::Error> {
    let known: bool = c
        .query_one("SELECT to_regclass('accelcal_schema') IS NOT NULL", &[])?
        .try_get(0)?;
    if !known {
        return Ok(0);
    }
    Ok(c.query_opt("SELECT version FROM accelcal_schema", &[])?
        .map(|r| r.try_get(0))
        .transpose()?
        .unwrap_or(0))
}

fn upsert_params(r: &Record) -> [&(dyn ToSql + Sync); 21] {
    [
        &r.key,
        &r.device,
        &r.rig,
        &r.started_utc,
        &r.finished_utc,
        &r.updated_utc,
        &r.state,
        &r.reason,
        &r.verdict,
        &r.failed,
        &r.poses,
        &r.rms_ms2,
        &r.holdout_rel,
        &r.temp_mean_c,
        &r.temp_min_c,
        &r.temp_max_c,
        &r.version,
        &r.document,
        &r.thermal_t_ref_c,
        &r.thermal_t_min_c,
        &r.thermal_t_max_c,
    ]
}

fn upsert_in(tx: &mut postgres::Transaction<'_>, r: &Record) -> Result<u64, postgres::Error> {
    tx.execute(&schema::numbered(schema::UPSERT), &upsert_params(r))
}

fn id_of(tx: &mut postgres::Transaction<'_>, key: &str) -> Result<i64, postgres::Error> {
    tx.query_one(&schema::numbered(schema::ID_OF_KEY), &[&key])?
        .try_get(0)
}

fn row_of(r: &postgres::Row) -> Result<Row, postgres::Error> {
    Ok(Row {
        id: r.try_get(0)?,
        record: Record {
            key: r.try_get(1)?,
            device: r.try_get(2)?,
            rig: r.try_get(3)?,
            started_utc: r.try_get(4)?,
            finished_utc: r.try_get(5)?,
            updated_utc: r.try_get(6)?,
            state: r.try_get(7)?,
            reason: r.try_get(8)?,
            verdict: r.try_get(9)?,
            failed: r.try_get(10)?,
            poses: r.try_get(11)?,
            rms_ms2: r.try_get(12)?,
            holdout_rel: r.try_get(13)?,
            temp_mean_c: r.try_get(14)?,
            temp_min_c: r.try_get(15)?,
            temp_max_c: r.try_get(16)?,
            version: r.try_get(17)?,
            document: r.try_get(18)?,
            thermal_t_ref_c: r.try_get(19)?,
            thermal_t_min_c: r.try_get(20)?,
            thermal_t_max_c: r.try_get(21)?,
        },
    })
}
