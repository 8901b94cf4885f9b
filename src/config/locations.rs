//! The files `run` will write, checked without writing anything (`check-config`, which runs as
//! `ExecStartPre=`): each one's directory exists, or can be created under its nearest existing
//! ancestor, and may be written by this user. `run` then creates the directories and probes
//! them with a real file; this is the same question asked without side effects, so that a
//! configuration `check-config` calls fine is not one `run` refuses.

use super::Config;
use std::path::{Path, PathBuf};

impl Config {
    /// The files the daemon writes, by key, in the order collisions are reported: the
    /// parameters, the state, the recording, the metrics textfile, the archive.
    pub(super) fn written_files(&self) -> Vec<(&'static str, &Path)> {
        let mut files: Vec<(&'static str, &Path)> = Vec::new();
        if let Some(f) = &self.output.file {
            files.push(("output.file", f));
        }
        if !self.state.path.as_os_str().is_empty() {
            files.push(("state.path", &self.state.path));
        }
        if let Some(r) = &self.record {
            files.push(("record.path", &r.path));
        }
        if let Some(t) = self.metrics.as_ref().and_then(|m| m.textfile.as_ref()) {
            files.push(("metrics.textfile", t));
        }
        if let Some(p) = self.archive.as_ref().and_then(|a| a.path.as_ref()) {
            files.push(("archive.path", p));
        }
        files
    }

    /// The first file the daemon could not write: its key and why.
    pub fn unwritable_location(&self) -> Option<(&'static str, String)> {
        let mut files = self.written_files();
        let dir_probe = self.output.dir.as_ref().map(|d| d.join("unit.json"));
        if let Some(p) = &dir_probe {
            files.push(("output.dir", p));
        }
        files
            .into_iter()
            .find_map(|(key, p)| unwritable(p).map(|why| (key, why)))
    }
}

/// Why a file at `p` could not be created: its nearest existing ancestor is not a directory,
/// or this user may not write there.
fn unwritable(p: &Path) -> Option<String> {
    let dir = match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let existing = dir.ancestors().find(|a| a.exists())?;
    if !existing.is_dir() {
        return Some(format!(
            "{}: {} is not a directory, so {} cannot be created; give a path in a directory",
            p.display(),
            existing.display(),
            dir.display()
        ));
    }
    let c = std::ffi::CString::new(existing.as_os_str().as_encoded_bytes()).ok()?;
    // SAFETY: access(2) reads the NUL-terminated path we pass and nothing else.
    if unsafe { libc::access(c.as_ptr(), libc::W_OK | libc::X_OK) } == 0 {
        return None;
    }
    let e = std::io::Error::last_os_error();
    Some(format!(
        "{}: cannot write in {} ({e}); give a directory this user may write, or fix its permissions",
        p.display(),
        existing.display()
    ))
}
