//! Another process holding a SQLite file: `sqlite3` with `BEGIN EXCLUSIVE`, the way a
//! long-running reader or a stuck writer on the same machine would.

use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::time::Duration;

/// A `sqlite3` process holding the archive with `BEGIN EXCLUSIVE` until dropped.
pub struct Lock {
    child: Child,
    stdin: Option<ChildStdin>,
}

impl Lock {
    /// `None` (with the skip note) where the `sqlite3` tool is missing.
    pub fn take(db: &Path) -> Option<Lock> {
        accelcal::testdata::tool("sqlite3", &["sqlite3"])?;
        let mut child = Command::new("sqlite3")
            .arg(db)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("sqlite3");
        let mut stdin = child.stdin.take().expect("stdin");
        writeln!(
            stdin,
            "CREATE TABLE IF NOT EXISTS hold (x); BEGIN EXCLUSIVE; INSERT INTO hold VALUES (1); SELECT 'locked';"
        )
        .expect("write");
        stdin.flush().expect("flush");
        let mut line = String::new();
        BufReader::new(child.stdout.take().expect("stdout"))
            .read_line(&mut line)
            .expect("read");
        assert_eq!(line.trim(), "locked");
        Some(Lock {
            child,
            stdin: Some(stdin),
        })
    }

    pub fn release(mut self) {
        if let Some(mut s) = self.stdin.take() {
            let _ = writeln!(s, "ROLLBACK;");
            let _ = s.flush();
        }
        let _ = super::wait_timeout(&mut self.child, Duration::from_secs(10));
    }
}

impl Drop for Lock {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
