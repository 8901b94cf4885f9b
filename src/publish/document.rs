//! The parameters document as every shell writes it — the daemon's `output.file` and its
//! per-unit files, the guided session's saved file, `fit --output` and `simulate --truth`:
//! one set of stamps ([`stamp`]) and one save ([`save`]: JSON or TOML by extension, written
//! atomically with an fsync, read back and compared), so a reader never sees two shapes or a
//! torn file.

use crate::params_doc::{DocState, ParamsDoc};
use crate::params_file::ParamsDocFile;
use std::path::Path;
use std::time::SystemTime;

/// Why a document was not saved.
#[derive(Debug, thiserror::Error)]
pub enum SaveError {
    /// The reason is said for a person ([`crate::atomic_file::why_not_written`]); the
    /// kind is kept for callers that tell a full disk from the rest.
    #[error("cannot write {path}: {why}")]
    Write {
        path: String,
        why: String,
        kind: std::io::ErrorKind,
    },
    #[error("{path}: reading it back: {why}")]
    ReadBack { path: String, why: String },
    #[error("{path}: the file read back differs from what was written")]
    Differs { path: String },
}

/// The document with the stamps every written copy carries: the unit it calibrates, when, and
/// its state (a document is never written without one: a published fit is `calibrating` or
/// `converged`).
pub fn stamp(doc: &ParamsDoc, device: &str, at: SystemTime, state: DocState) -> ParamsDoc {
    let mut d = doc.clone();
    d.device = Some(device.to_string());
    d.calibrated_at = Some(crate::timestamp::utc(at));
    d.state = Some(d.state.unwrap_or(state));
    d
}

/// The file's bytes: TOML for a `.toml` path, JSON (one line and a newline) otherwise.
pub fn render(path: &Path, doc: &ParamsDoc) -> Vec<u8> {
    if is_toml(path) {
        doc.to_toml().into_bytes()
    } else {
        let mut j = doc.to_json();
        j.push('\n');
        j.into_bytes()
    }
}

fn is_toml(path: &Path) -> bool {
    path.extension().is_some_and(|e| e == "toml")
}

/// Write `doc` to `path` atomically and verify it reads back equal.
pub fn save(path: &Path, doc: &ParamsDoc) -> Result<(), SaveError> {
    let p = path.display().to_string();
    crate::atomic_file::write_atomic(path, &render(path, doc), 0o644).map_err(|e| {
        SaveError::Write {
            path: p.clone(),
            why: crate::atomic_file::why_not_written(path, &e),
            kind: e.kind(),
        }
    })?;
    let back = ParamsDoc::load(path).map_err(|e| SaveError::ReadBack {
        path: p.clone(),
        why: e.to_string(),
    })?;
    if &back != doc {
        return Err(SaveError::Differs { path: p });
    }
    Ok(())
}
