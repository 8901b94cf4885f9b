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

/// The permission bits that let every user of the machine read or replace a file.
const OTHERS_RW: u32 = 0o006;

/// Why the password file `p` (expanded) is exposed, as ssh says of a private key: a mode that
/// lets every user of the machine read (or replace) it. `None` when it is private to its owner
/// and group — `root:accelcal 0640` is how a service account is given a secret — or cannot be
/// read (the read that follows says so).
pub fn exposure(key: &str, p: &Path) -> Option<String> {
    use std::os::unix::fs::PermissionsExt;
    let mode = std::fs::metadata(p).ok()?.permissions().mode() & 0o7777;
    if mode & OTHERS_RW == 0 {
        return None;
    }
    let what = if mode & 0o004 != 0 {
        "readable"
    } else {
        "writable"
    };
    Some(format!(
        "{key}: {} is mode {mode:04o}, {what} by every user of this machine; chmod 600 {}",
        p.display(),
        p.display()
    ))
}

/// The password: the first line of the file at `p` (expanded), with a warning in the log when
/// every user may read it ([`exposure`]). The file is still used: see `docs/daemon.md`.
pub fn read_password(key: &str, p: &Path) -> Result<String, String> {
    let text = std::fs::read_to_string(p).map_err(|e| format!("{key}: {}: {e}", p.display()))?;
    if let Some(w) = exposure(key, p) {
        tracing::warn!("{w}");
    }
    Ok(text.lines().next().unwrap_or("").to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn credentials_a_password_file_others_may_read_is_named_with_its_mode() {
        let d = tempfile::tempdir().expect("tmp");
        let p = d.path().join("pw");
        std::fs::write(&p, "s3cret\nignored\n").expect("write");
        let set = |m: u32| {
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(m)).expect("chmod")
        };
        set(0o644);
        let w = exposure("mqtt.password_file", &p).expect("0644 is exposed");
        assert!(w.contains("mode 0644, readable by every user"), "{w}");
        assert!(w.ends_with(&format!("chmod 600 {}", p.display())), "{w}");
        assert!(!w.contains("s3cret"), "{w}");
        set(0o602);
        let w = exposure("k", &p).expect("0602 is exposed");
        assert!(w.contains("mode 0602, writable"), "{w}");
        for private in [0o600, 0o400, 0o640] {
            set(private);
            assert_eq!(exposure("k", &p), None, "{private:o}");
        }
        assert_eq!(read_password("k", &p).as_deref(), Ok("s3cret"));
        let e = read_password("archive.password_file", &d.path().join("none")).expect_err("gone");
        assert!(e.starts_with("archive.password_file: "), "{e}");
    }
}
