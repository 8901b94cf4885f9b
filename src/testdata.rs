//! Where the tests find the real recordings and the external tools they drive.
//!
//! The recordings live beside the checkout, in `../shared/data` relative to the package root
//! (`ACCELCAL_SHARED_DATA` points elsewhere). A test that needs one, or `tmux`, or Chromium,
//! asks here. Locally a missing one is a skip with one line on stderr starting with
//! [`SKIP_PREFIX`]; when `CI` is set (any value but empty, `false` or `0`) it is a failure
//! that names what is missing, so a CI run can never pass having tested nothing. `.ci/run`
//! also counts the prefix in the test output and fails if any appeared.
//!
//! Public only so that the integration tests in `tests/` share the one rule; not an API.

use std::io::Write;
use std::path::{Path, PathBuf};

/// The first words of every skip note (counted by `.ci/run`).
pub const SKIP_PREFIX: &str = "SKIP(accelcal-test):";

/// Overrides the folder of recordings (default `../shared/data` beside the package root).
pub const DATA_ENV: &str = "ACCELCAL_SHARED_DATA";

/// True when the `CI` variable says this is a CI run: set, non-empty, and not `false`/`0`.
pub fn in_ci() -> bool {
    ci_value_means_ci(std::env::var("CI").ok().as_deref())
}

fn ci_value_means_ci(v: Option<&str>) -> bool {
    match v.map(str::trim) {
        None | Some("") | Some("0") => false,
        Some(v) => !v.eq_ignore_ascii_case("false"),
    }
}

/// The folder holding the recordings: `$ACCELCAL_SHARED_DATA`, else `../shared/data`
/// relative to the package root.
pub fn data_dir() -> PathBuf {
    match std::env::var_os(DATA_ENV) {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data"),
    }
}

/// A recording by its path inside the data folder (`"imu_tk/xsens_acc.mat"`), if it can be
/// read. Missing: `None` after a skip note, or a panic naming the file under CI.
pub fn recording(rel: &str) -> Option<PathBuf> {
    let p = data_dir().join(rel);
    match std::fs::File::open(&p) {
        Ok(_) => Some(p),
        Err(e) => {
            missing(&format!("recording {} ({e})", p.display()), DATA_ENV);
            None
        }
    }
}

/// The bytes of a recording; missing as in [`recording`].
pub fn recording_bytes(rel: &str) -> Option<Vec<u8>> {
    let p = recording(rel)?;
    match std::fs::read(&p) {
        Ok(b) => Some(b),
        Err(e) => {
            missing(&format!("recording {} ({e})", p.display()), DATA_ENV);
            None
        }
    }
}

/// The first of `names` found as an executable on `PATH` (`tool("Chromium", &["chromium",
/// "chromium-browser"])`); missing as in [`recording`].
pub fn tool(what: &str, names: &[&str]) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    for dir in std::env::split_paths(&path) {
        for n in names {
            let p = dir.join(n);
            if is_executable(&p) {
                return Some(p);
            }
        }
    }
    missing(
        &format!("{what} (none of {} on PATH)", names.join(", ")),
        "PATH",
    );
    None
}

/// The first of `candidates` (full paths: a tool outside `PATH`, like PostgreSQL's server in
/// `/usr/lib/postgresql/15/bin`) that is an executable; missing as in [`recording`].
pub fn tool_at(what: &str, candidates: &[PathBuf]) -> Option<PathBuf> {
    if let Some(p) = candidates.iter().find(|p| is_executable(p)) {
        return Some(p.clone());
    }
    let names: Vec<String> = candidates.iter().map(|p| p.display().to_string()).collect();
    missing(
        &format!("{what} (none of {})", names.join(", ")),
        "PATH or install it",
    );
    None
}

fn is_executable(p: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(p).is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
}

/// Fail under CI, else print the skip note. Written to the process's stderr directly, not
/// through `eprintln!`, so that the test harness does not capture it: the note shows in every
/// run, passing or not, where `.ci/run` can count it.
fn missing(what: &str, hint: &str) {
    if in_ci() {
        panic!("CI is set and the test needs {what}; install it or set {hint}");
    }
    let _ = writeln!(
        std::io::stderr().lock(),
        "{SKIP_PREFIX} {} needs {what}; skipped (set {hint}; under CI=true this fails)",
        std::thread::current().name().unwrap_or("a test"),
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ci_variable_values() {
        for (v, ci) in [
            (None, false),
            (Some(""), false),
            (Some("0"), false),
            (Some("false"), false),
            (Some("FALSE"), false),
            (Some("true"), true),
            (Some("1"), true),
            (Some("yes"), true),
        ] {
            assert_eq!(ci_value_means_ci(v), ci, "CI={v:?}");
        }
    }
}
