//! Atomic file replacement: temp file in the same directory, fsync, rename, fsync of the
//! directory. `rename(2)` within one file system is atomic, so a reader opening the path sees
//! either the old or the new file; the two fsyncs make the same true after a power cut (without
//! the first, the rename can reach the disk before the data and leave an empty file).

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// Replace `path` with `bytes` atomically. The temp file is created with `O_EXCL|O_NOFOLLOW`,
/// so a symlink planted under the temp name by someone sharing the directory makes this fail
/// instead of writing through it.
pub fn write_atomic(path: &Path, bytes: &[u8], mode: u32) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::other(format!("{} has no file name", path.display())))?;
    let tmp = dir.join(format!(
        ".{}.tmp.{}.{}",
        name.to_string_lossy(),
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let result = (|| {
        let mut f = OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(mode)
            .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
            .open(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        File::open(&dir)?.sync_all()
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Why a write of `path` failed, said with what to do: the directory that does not exist, the
/// permission that is missing, a full disk; otherwise the system's own words. For the one-line
/// errors of commands a person runs (`fit --output`, `--export`), where "No such file or
/// directory" alone does not say which part of the path is missing.
pub fn why_not_written(path: &Path, e: &std::io::Error) -> String {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    match e.kind() {
        std::io::ErrorKind::NotFound if !dir.is_dir() => format!(
            "the directory {} does not exist: create it, or name a file in an existing directory",
            dir.display()
        ),
        std::io::ErrorKind::PermissionDenied => format!(
            "permission denied: writing needs write access to {} (or name another path)",
            dir.display()
        ),
        std::io::ErrorKind::StorageFull => {
            format!(
                "the disk holding {} is full: free space and run again",
                dir.display()
            )
        }
        _ => e.to_string(),
    }
}

/// Temp files of [`write_atomic`] for `path` left by a writer that died before its rename
/// (`kill -9`, a power cut): `.NAME.tmp.PID.N` beside `path` whose PID is no running process.
/// Removed; the names of those removed are returned for the log. A file of a live process (a
/// write in flight) is left alone, so this is safe to call while another process writes.
pub fn remove_stale_temps(path: &Path) -> Vec<PathBuf> {
    let (Some(dir), Some(name)) = (path.parent(), path.file_name()) else {
        return Vec::new();
    };
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let prefix = format!(".{}.tmp.", name.to_string_lossy());
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut removed = Vec::new();
    for e in entries.flatten() {
        let file = e.file_name();
        let Some(rest) = file.to_str().and_then(|f| f.strip_prefix(&prefix)) else {
            continue;
        };
        let Some(pid) = rest.split('.').next().and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        let alive = pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists();
        if !alive && std::fs::remove_file(e.path()).is_ok() {
            removed.push(e.path());
        }
    }
    removed
}

/// First wait before a failed write is tried again (a full disk), doubled per failure up to
/// [`RETRY_MAX`]; a new content is tried at once.
pub const RETRY_FIRST: Duration = Duration::from_millis(100);
pub const RETRY_MAX: Duration = Duration::from_secs(10);

/// One file written from a background task with "latest wins": the pipeline hands over new
/// content without waiting for the disk, writes that are overtaken are skipped, and an older
/// write can never land after a newer one (the sequence number is checked under the lock).
/// A write that fails is tried again ([`RETRY_FIRST`] doubling to [`RETRY_MAX`]) until it
/// succeeds or newer content replaces it: once a full disk has room again, the file catches
/// up without waiting for the next change (a still device may bring none for hours).
/// Each [`Persisted::set`] returns a sequence number, and [`Persisted::outcome`] says which
/// ones have reached the disk — so the daemon can announce a pose only once it is saved.
#[derive(Clone)]
pub struct Persisted {
    inner: Arc<Inner>,
}

/// Where the writes stand: every content up to `settled` was written or overtaken by a
/// later one, successfully up to `ok`; `error` is the last failure, cleared by a success.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Outcome {
    pub settled: u64,
    pub ok: u64,
    pub error: Option<String>,
}

struct Inner {
    path: PathBuf,
    mode: u32,
    written: Mutex<u64>,
    latest: Mutex<Option<(u64, Arc<Vec<u8>>)>>,
    notify: tokio::sync::Notify,
    outcome: tokio::sync::watch::Sender<Outcome>,
}

impl Persisted {
    /// Spawns the writer task on the current runtime.
    pub fn new(path: PathBuf, mode: u32) -> Self {
        let p = Persisted {
            inner: Arc::new(Inner {
                path,
                mode,
                written: Mutex::new(0),
                latest: Mutex::new(None),
                notify: tokio::sync::Notify::new(),
                outcome: tokio::sync::watch::channel(Outcome::default()).0,
            }),
        };
        let inner = p.inner.clone();
        tokio::spawn(async move {
            let mut backoff = crate::backoff::Backoff::new(RETRY_FIRST, RETRY_MAX);
            let mut failing = false;
            loop {
                if failing {
                    let wait = backoff.next_wait();
                    tokio::select! {
                        _ = inner.notify.notified() => {}
                        _ = tokio::time::sleep(wait) => {}
                    }
                } else {
                    inner.notify.notified().await;
                }
                if Arc::strong_count(&inner) == 1 {
                    return;
                }
                let i2 = inner.clone();
                let r = tokio::task::spawn_blocking(move || i2.write_latest()).await;
                failing = matches!(r, Ok(Err(_)));
                if !failing {
                    backoff.reset();
                }
                if Arc::strong_count(&inner) == 1 {
                    return;
                }
            }
        });
        p
    }

    /// Queue `bytes` and write them now, on the caller's thread (a closed unit's last
    /// document): ordered with the task's writes like any other content. A failure is
    /// retried by the task, as every failed write is.
    pub fn write_now(&self, bytes: Vec<u8>) -> std::io::Result<()> {
        self.set(bytes);
        self.inner.write_latest()
    }

    /// The latest content is not on disk yet (queued, or its write failed and waits for the
    /// next retry).
    pub fn pending(&self) -> bool {
        let written = *self.inner.written.lock().unwrap_or_else(|e| e.into_inner());
        let latest = self.inner.latest.lock().unwrap_or_else(|e| e.into_inner());
        latest.as_ref().is_some_and(|(seq, _)| *seq > written)
    }

    pub fn path(&self) -> &Path {
        &self.inner.path
    }

    /// Queue new content; returns at once with its sequence number (1, 2, …).
    pub fn set(&self, bytes: Vec<u8>) -> u64 {
        let mut l = self.inner.latest.lock().unwrap_or_else(|e| e.into_inner());
        let seq = l.as_ref().map(|(s, _)| s + 1).unwrap_or(1);
        *l = Some((seq, Arc::new(bytes)));
        drop(l);
        self.inner.notify.notify_one();
        seq
    }

    /// Follows the writes' [`Outcome`].
    pub fn outcome(&self) -> tokio::sync::watch::Receiver<Outcome> {
        self.inner.outcome.subscribe()
    }

    /// Write the latest content now (shutdown), waiting for the disk.
    pub async fn flush(&self) -> std::io::Result<()> {
        let i = self.inner.clone();
        tokio::task::spawn_blocking(move || i.write_latest())
            .await
            .map_err(std::io::Error::other)?
    }
}

impl Drop for Persisted {
    fn drop(&mut self) {
        // The writer task holds one reference; wake it so it sees it is the last and exits.
        if Arc::strong_count(&self.inner) == 2 {
            self.inner.notify.notify_one();
        }
    }
}

impl Inner {
    fn write_latest(&self) -> std::io::Result<()> {
        let mut written = self.written.lock().unwrap_or_else(|e| e.into_inner());
        let latest = self
            .latest
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        let Some((seq, bytes)) = latest else {
            return Ok(());
        };
        if seq <= *written {
            return Ok(());
        }
        match write_atomic(&self.path, &bytes, self.mode) {
            Ok(()) => {
                if self.outcome.borrow().error.is_some() {
                    tracing::info!(path = %self.path.display(), "written again");
                }
                *written = seq;
                self.outcome.send_replace(Outcome {
                    settled: seq,
                    ok: seq,
                    error: None,
                });
                Ok(())
            }
            Err(e) => {
                let was_failing = self.outcome.borrow().error.is_some();
                // Every pose change retries; a full disk would log each of them.
                if !was_failing {
                    tracing::error!(path = %self.path.display(), error = %e, "cannot write");
                }
                self.outcome.send_modify(|o| {
                    o.settled = seq;
                    o.error = Some(e.to_string());
                });
                Err(e)
            }
        }
    }
}

/// An exclusive lock held for the life of the daemon: two daemons on one state file would
/// each overwrite the other's poses. `flock` is released by the kernel when the process dies
/// (`kill -9` included), so a stale lock file never blocks a restart.
pub struct LockFile {
    _file: File,
}

impl LockFile {
    pub fn acquire(path: &Path) -> std::io::Result<LockFile> {
        let f = OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .mode(0o644)
            .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
            .open(path)?;
        // std's lock is flock(2) on Linux: held until the last fd closes, dropped by a kill -9.
        match f.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::WouldBlock,
                    "another accelcal daemon is using this state file",
                ))
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(e),
        }
        Ok(LockFile { _file: f })
    }
}

#[cfg(test)]
mod tests {
    /// A dead writer's temp file goes; a live one's, another file's and the file stay.
    #[test]
    fn stale_temps_of_dead_writers_are_removed() {
        let d = tempfile::tempdir().expect("tempdir");
        let p = d.path().join("state.json");
        std::fs::write(&p, "{}").expect("file");
        // PID 4194304 is above Linux's pid_max limit: never a running process.
        let dead = d.path().join(".state.json.tmp.4194304.0");
        let live = d
            .path()
            .join(format!(".state.json.tmp.{}.7", std::process::id()));
        let other = d.path().join(".params.json.tmp.4194304.0");
        for f in [&dead, &live, &other] {
            std::fs::write(f, "x").expect("temp");
        }
        assert_eq!(remove_stale_temps(&p), vec![dead.clone()]);
        assert!(!dead.exists() && live.exists() && other.exists() && p.exists());
    }

    use super::*;

    #[test]
    fn atomic_replaces_and_leaves_no_temp() {
        let d = tempfile::tempdir().expect("tempdir");
        let p = d.path().join("out.json");
        write_atomic(&p, b"one", 0o644).expect("write");
        write_atomic(&p, b"two", 0o644).expect("write");
        assert_eq!(std::fs::read(&p).expect("read"), b"two");
        let n = std::fs::read_dir(d.path()).expect("ls").count();
        assert_eq!(n, 1);
    }

    #[tokio::test]
    async fn atomic_persisted_latest_wins() {
        let d = tempfile::tempdir().expect("tempdir");
        let p = d.path().join("s.json");
        let w = Persisted::new(p.clone(), 0o600);
        for i in 0..100 {
            w.set(format!("{i}").into_bytes());
        }
        w.flush().await.expect("flush");
        assert_eq!(std::fs::read_to_string(&p).expect("read"), "99");
        assert_eq!(w.outcome().borrow().ok, 100);
    }

    #[tokio::test]
    async fn atomic_persisted_reports_a_failed_write() {
        let d = tempfile::tempdir().expect("tempdir");
        let w = Persisted::new(d.path().join("missing").join("s.json"), 0o600);
        let seq = w.set(b"x".to_vec());
        assert!(w.flush().await.is_err());
        let o = w.outcome().borrow().clone();
        assert_eq!((o.settled, o.ok), (seq, 0));
        assert!(o.error.is_some());
    }
}
