//! The calibration archive: one row per calibration, what a rig or a lab keeps of every unit
//! it calibrated — which unit, when, on which rig, with what quality, whether it passed, and
//! the full parameters document — and the poses it was fitted from.
//!
//! Two engines behind one interface ([`Archive`]): SQLite, the embedded default, chosen by a
//! path (`[archive] path`, `--archive lab.sqlite`), and PostgreSQL, chosen by a URL
//! (`[archive] url = "postgres://…"`, `--archive postgres://…`), for a lab whose collectors
//! and analysts share one archive. The schema and the statements are one text for both
//! ([`schema`]): the same tables, the same versioned migrations applied at open, the same
//! idempotent upsert keyed by [`Record::key`] (its device plus the calibration's own
//! identity). Writing a calibration again updates its row, never adds one, so a daemon that
//! restarts after a crash, a QoS 1 redelivery, or two collectors that both see one message
//! cannot duplicate it. Once converged, a row is never downgraded by a later, worse refit, and
//! a finished row is never reopened.

mod postgres;
pub mod schema;
mod sqlite;
pub mod task;

/// The URL type of `[archive] url`, which the PostgreSQL engine connects to.
pub use crate::config::archive::PgUrl;

use crate::config::archive::ArchiveConfig;

use crate::config::credentials::{credentials_path, read_password};
use crate::params_doc::ParamsDoc;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Where an archive is: an SQLite file or a PostgreSQL server.
#[derive(Debug, Clone, PartialEq)]
pub enum Location {
    Sqlite(PathBuf),
    Postgres(PgUrl),
}

impl Location {
    /// Where `[archive]`'s rows go; the password file is read here (at start), not kept in
    /// the configuration.
    pub fn of(cfg: &ArchiveConfig) -> Result<Location, String> {
        if let Some(u) = &cfg.url {
            let mut u = u.clone();
            if let Some(p) = &cfg.password_file {
                let p = credentials_path(p)?;
                u.set_password(read_password("archive.password_file", &p)?);
            }
            return Ok(Location::Postgres(u));
        }
        match &cfg.path {
            Some(p) => Ok(Location::Sqlite(p.clone())),
            None => Err("[archive] has neither `path` nor `url`".into()),
        }
    }

    /// `--archive`'s value: a `postgres://` or `postgresql://` URL, else an SQLite path.
    pub fn parse(arg: &str) -> Result<Location, String> {
        if PgUrl::looks_like(arg) {
            Ok(Location::Postgres(PgUrl::parse(arg)?))
        } else {
            Ok(Location::Sqlite(PathBuf::from(arg)))
        }
    }
}

/// Names the archive in logs and errors; a URL's password is never shown.
impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Location::Sqlite(p) => write!(f, "{}", p.display()),
            Location::Postgres(u) => write!(f, "{u}"),
        }
    }
}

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
    /// The thermal model's reference temperature (°C), when the document carries one.
    #[serde(default)]
    pub thermal_t_ref_c: Option<f64>,
    /// Lowest temperature (°C) the thermal model is valid at.
    #[serde(default)]
    pub thermal_t_min_c: Option<f64>,
    /// Highest temperature (°C) the thermal model is valid at.
    #[serde(default)]
    pub thermal_t_max_c: Option<f64>,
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
            thermal_t_ref_c: doc.thermal.as_ref().map(|m| m.t_ref_c),
            thermal_t_min_c: doc.thermal.as_ref().map(|m| m.t_min_c),
            thermal_t_max_c: doc.thermal.as_ref().map(|m| m.t_max_c),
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
    /// PostgreSQL: `path` is the URL without its password.
    #[error("{path}: {why}")]
    Postgres { path: String, why: String },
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

/// What storing an outbox entry writes, worked out once for both engines: its row, its
/// refusal, its poses (the whole set, replacing what was there) and its close.
struct EntryRows {
    record: Record,
    refusal: Option<String>,
    poses: Vec<PoseRow>,
    close: Option<(String, String)>,
}

struct PoseRow {
    idx: i64,
    status: &'static str,
    t_start_s: f64,
    t_end_s: f64,
    mean: [f64; 3],
    var: [f64; 3],
    n: i64,
    temp_c: Option<f64>,
}

impl EntryRows {
    fn of(e: &crate::publish::outbox::Entry) -> EntryRows {
        let doc = e.document.clone().unwrap_or_default();
        let mut record = Record::from_doc(
            &e.key,
            &e.device,
            &e.rig,
            &e.started_utc,
            &e.updated_utc,
            &doc,
        );
        if e.document.is_none() {
            record.poses = e.pose_count as i64;
            record.rms_ms2 = None;
            record.document = "{}".into();
        }
        let rejected: std::collections::BTreeSet<usize> =
            doc.rejected.iter().map(|r| r.pose).collect();
        let poses = e
            .poses
            .iter()
            .enumerate()
            .map(|(i, p)| PoseRow {
                idx: i as i64,
                status: if rejected.contains(&i) {
                    "rejected"
                } else {
                    "kept"
                },
                t_start_s: p.t_start_s,
                t_end_s: p.t_end_s,
                mean: p.mean,
                var: p.var,
                n: p.n as i64,
                temp_c: p.temp_c,
            })
            .collect();
        EntryRows {
            record,
            refusal: e
                .refusal
                .as_ref()
                .and_then(|r| serde_json::to_string(r).ok()),
            poses,
            close: e.finished_utc.clone().zip(e.reason.clone()),
        }
    }
}

/// An open archive, on either engine. Every method is one transaction (or one read).
pub enum Archive {
    Sqlite(sqlite::SqliteArchive),
    /// Boxed: a PostgreSQL client is large, an SQLite connection a pointer.
    Postgres(Box<postgres::PgArchive>),
}

/// The same call on whichever engine holds the archive.
macro_rules! on_engine {
    ($self:expr, $a:ident => $call:expr) => {
        match $self {
            Archive::Sqlite($a) => $call,
            Archive::Postgres($a) => $call,
        }
    };
}

impl Archive {
    /// Open an SQLite archive (creating it if missing) and bring the schema up to date.
    pub fn open(path: &Path) -> Result<Archive, ArchiveError> {
        sqlite::SqliteArchive::open(path).map(Archive::Sqlite)
    }

    /// Open an existing SQLite archive for reading: a typo in `--archive` must not create an
    /// empty file and report "no calibrations".
    pub fn open_existing(path: &Path) -> Result<Archive, ArchiveError> {
        sqlite::SqliteArchive::open_existing(path).map(Archive::Sqlite)
    }

    /// [`Archive::open`], and a file that is not an archive (corrupt, or something else) is
    /// moved aside — kept, named in the note — and a fresh archive started in its place, so
    /// that a damaged file never stops a rig calibrating. A newer schema is not set aside: it
    /// is a newer accelcal's archive, and the error says so.
    pub fn open_or_set_aside(path: &Path) -> Result<(Archive, Option<String>), ArchiveError> {
        sqlite::SqliteArchive::open_or_set_aside(path).map(|(a, n)| (Archive::Sqlite(a), n))
    }

    /// Open the archive at `loc` for writing: an SQLite file as [`Archive::open_or_set_aside`],
    /// a PostgreSQL server connected to with its schema brought up to date.
    pub fn connect(loc: &Location) -> Result<(Archive, Option<String>), ArchiveError> {
        match loc {
            Location::Sqlite(p) => Self::open_or_set_aside(p),
            Location::Postgres(u) => Ok((
                Archive::Postgres(Box::new(postgres::PgArchive::connect(u)?)),
                None,
            )),
        }
    }

    /// Open the archive at `loc` for reading (`results`): an SQLite file must exist.
    pub fn connect_existing(loc: &Location) -> Result<Archive, ArchiveError> {
        match loc {
            Location::Sqlite(p) => Self::open_existing(p),
            Location::Postgres(u) => {
                postgres::PgArchive::connect(u).map(|a| Archive::Postgres(Box::new(a)))
            }
        }
    }

    /// How many migration steps the archive has.
    pub fn schema_version(&self) -> Result<i64, ArchiveError> {
        on_engine!(self, a => a.schema_version())
    }

    /// Insert or update the row of `r.key`. An unfinished row is updated; a finished one is
    /// left alone; a converged row is not replaced by a non-converged state unless the
    /// calibration is being closed. Returns the row's id.
    pub fn upsert(&mut self, r: &Record) -> Result<i64, ArchiveError> {
        on_engine!(self, a => a.upsert(r))
    }

    /// Insert or update the rows of `records` in one transaction, in order: one flush for a
    /// batch, so a lab's collector is not serialised on the disk's flush time. All or none:
    /// a failure rolls the whole batch back, and the caller retries (or redelivers) it whole.
    pub fn upsert_batch(&mut self, records: &[Record]) -> Result<(), ArchiveError> {
        on_engine!(self, a => a.upsert_batch(records))
    }

    /// Close the calibration `key`: its row gets `finished_utc`, and an unconverged one becomes
    /// `abandoned` with `reason`. A calibration that never had a fit (no row) stays without one.
    pub fn close(&mut self, key: &str, now_utc: &str, reason: &str) -> Result<(), ArchiveError> {
        on_engine!(self, a => a.close(key, now_utc, reason))
    }

    /// Store an outbox entry in one transaction: its row (inserted or updated), its poses
    /// (replaced: the entry holds the whole set) and, when closed, the close. Idempotent: the
    /// same entry stored twice leaves the same rows.
    pub fn store(&mut self, e: &crate::publish::outbox::Entry) -> Result<i64, ArchiveError> {
        let rows = EntryRows::of(e);
        on_engine!(self, a => a.store(&rows))
    }

    /// The poses stored for a calibration.
    pub fn poses_of(&self, key: &str) -> Result<Vec<StoredPose>, ArchiveError> {
        on_engine!(self, a => a.poses_of(key))
    }

    pub fn list(&self, f: &Filter) -> Result<Vec<Row>, ArchiveError> {
        on_engine!(self, a => a.list(f))
    }

    pub fn get(&self, id: i64) -> Result<Row, ArchiveError> {
        on_engine!(self, a => a.get(id))
    }
}
