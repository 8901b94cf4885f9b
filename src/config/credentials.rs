//! Secrets named by path: a password file in `[mqtt]` or `[archive]` may start with
//! `$CREDENTIALS_DIRECTORY`, the directory systemd's `LoadCredential=` fills, which is only
//! known when the daemon starts.

use std::path::{Path, PathBuf};

/// The prefix a credentials path may start with: systemd's `LoadCredential=` directory,
/// expanded from the environment at start (the path is not known when the file is written).
pub const CREDENTIALS_DIR: &str = "$CREDENTIALS_DIRECTORY";

/// `p` with a leading `$CREDENTIALS_DIRECTORY` expanded from the environment (systemd's
/// `LoadCredential=`); any other path as it is.
pub fn credentials_path(p: &Path) -> Result<PathBuf, String> {
    let s = p.to_string_lossy();
    match s.strip_prefix(CREDENTIALS_DIR) {
        Some(rest) => match std::env::var_os("CREDENTIALS_DIRECTORY") {
            Some(d) => Ok(Path::new(&d).join(rest.trim_start_matches('/'))),
            None => Err(format!(
                "{}: CREDENTIALS_DIRECTORY is not set (no LoadCredential= in the unit?)",
                p.display()
            )),
        },
        None => Ok(p.to_path_buf()),
    }
}
