//! Raw recording of the input bytes, so a session can be replayed through `accelcal fit` or
//! `input.file` and give the same poses. Rotated by size: `path` is the newest,
//! `path.1` … `path.<keep>` older (replay `cat path.N … path.1 path`). Rotation happens only
//! between reads, never inside a chunk, and a disconnect in a text stream is marked by a comment line
//! so that a partial line before the gap cannot join the first line after it (the live decoder
//! drops that partial line; the replay counts it as one bad line).
//!
//! The daemon does not call [`Recorder`] itself: [`RecorderTask`] runs it on a thread of its
//! own behind a bounded queue, so a slow or stalled disk (a rotation's renames, a full
//! NFS server) never stalls the pipeline, its clients or the watchdog. When the queue is full
//! the chunk is not recorded (the recording has a hole, the calibration does not) and that is
//! logged; write errors are logged at most once per [`LOG_EVERY`].

use crate::io::limit::LogLimit;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::time::{Duration, Instant};

/// Chunks queued for the recording thread (a port read is ≤ 4 KiB: ≤ 1 MiB queued).
pub const QUEUE_CHUNKS: usize = 256;
/// At most one log line per this period for each kind of recording trouble.
pub const LOG_EVERY: Duration = Duration::from_secs(10);

enum Rec {
    Data(Vec<u8>),
    Gap { text: bool },
}

/// A [`Recorder`] on its own thread.
pub struct RecorderTask {
    path: PathBuf,
    tx: Option<SyncSender<Rec>>,
    thread: Option<std::thread::JoinHandle<()>>,
    full_log: LogLimit,
}

impl RecorderTask {
    pub fn spawn(path: PathBuf, max_bytes: u64, keep: u32) -> std::io::Result<Self> {
        let (tx, rx) = sync_channel::<Rec>(QUEUE_CHUNKS);
        let mut r = Recorder::new(path.clone(), max_bytes, keep);
        let thread = std::thread::Builder::new()
            .name("accelcal-record".into())
            .spawn(move || {
                let mut errors = LogLimit::new(LOG_EVERY);
                while let Ok(m) = rx.recv() {
                    let res = match m {
                        Rec::Data(b) => r.write(&b),
                        Rec::Gap { text } => r.mark_gap(text),
                    };
                    if let Err(e) = res {
                        if let Some(held) = errors.allow(Instant::now()) {
                            tracing::error!(path = %r.path().display(), error = %e, similar = held, "recording");
                        }
                    }
                }
            })?;
        Ok(RecorderTask {
            path,
            tx: Some(tx),
            thread: Some(thread),
            full_log: LogLimit::new(LOG_EVERY),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn send(&mut self, m: Rec) {
        let Some(tx) = &self.tx else { return };
        match tx.try_send(m) {
            Ok(()) => {}
            Err(TrySendError::Full(m)) => {
                if let Some(held) = self.full_log.allow(Instant::now()) {
                    let bytes = match &m {
                        Rec::Data(b) => b.len(),
                        Rec::Gap { .. } => 0,
                    };
                    tracing::warn!(path = %self.path.display(), bytes, similar = held, "recording is behind (slow disk): chunk not recorded");
                }
            }
            Err(TrySendError::Disconnected(_)) => self.tx = None,
        }
    }

    /// Queue a chunk; never waits.
    pub fn write(&mut self, bytes: &[u8]) {
        self.send(Rec::Data(bytes.to_vec()));
    }

    /// Queue a gap mark (see [`Recorder::mark_gap`]).
    pub fn mark_gap(&mut self, text: bool) {
        self.send(Rec::Gap { text });
    }

    /// Write what is queued and stop the thread (blocking: call from a blocking context).
    pub fn finish(mut self) {
        self.tx = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for RecorderTask {
    fn drop(&mut self) {
        // Dropping the sender lets the thread write what is queued and end on its own.
        self.tx = None;
    }
}

pub struct Recorder {
    path: PathBuf,
    max_bytes: u64,
    keep: u32,
    file: Option<File>,
    size: u64,
}

impl Recorder {
    pub fn new(path: PathBuf, max_bytes: u64, keep: u32) -> Self {
        Recorder {
            path,
            max_bytes,
            keep,
            file: None,
            size: 0,
        }
    }

    fn rotated(&self, i: u32) -> PathBuf {
        let mut s = self.path.clone().into_os_string();
        s.push(format!(".{i}"));
        PathBuf::from(s)
    }

    fn rotate(&mut self) -> std::io::Result<()> {
        self.file = None;
        if self.keep == 0 {
            return std::fs::remove_file(&self.path);
        }
        let _ = std::fs::remove_file(self.rotated(self.keep));
        for i in (1..self.keep).rev() {
            let from = self.rotated(i);
            if from.exists() {
                std::fs::rename(&from, self.rotated(i + 1))?;
            }
        }
        std::fs::rename(&self.path, self.rotated(1))
    }

    fn open(&mut self) -> std::io::Result<&mut File> {
        if self.file.is_none() {
            let f = OpenOptions::new()
                .create(true)
                .append(true)
                .open(&self.path)?;
            self.size = f.metadata()?.len();
            self.file = Some(f);
        }
        self.file
            .as_mut()
            .ok_or_else(|| std::io::Error::other("recording not open"))
    }

    /// Append a chunk (a failure is returned so the daemon can log it; the pipeline goes on).
    pub fn write(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        if self.size >= self.max_bytes && self.file.is_some() {
            self.rotate()?;
        }
        let f = self.open()?;
        f.write_all(bytes)?;
        self.size += bytes.len() as u64;
        Ok(())
    }

    /// A disconnect. Text: end any partial line and leave a comment line (decoders skip it;
    /// a reader of the log sees where the gaps were). Binary formats get nothing: the frame
    /// decoder re-synchronises on the next header anyway.
    pub fn mark_gap(&mut self, text: bool) -> std::io::Result<()> {
        if text {
            self.write(b"\n# accelcal: disconnected\n")
        } else {
            Ok(())
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn record_rotates_by_size() {
        let d = tempfile::tempdir().expect("tempdir");
        let p = d.path().join("raw.log");
        let mut r = Recorder::new(p.clone(), 10, 2);
        for i in 0..5 {
            r.write(format!("line {i:04}\n").as_bytes()).expect("write");
        }
        assert_eq!(std::fs::read_to_string(&p).expect("r"), "line 0004\n");
        assert_eq!(
            std::fs::read_to_string(r.rotated(1)).expect("r"),
            "line 0003\n"
        );
        assert!(r.rotated(2).exists());
        assert!(!r.rotated(3).exists());
    }

    #[test]
    fn record_task_writes_in_order_and_finishes() {
        let d = tempfile::tempdir().expect("tempdir");
        let p = d.path().join("raw.log");
        let mut t = RecorderTask::spawn(p.clone(), 1 << 20, 1).expect("spawn");
        t.write(b"a,1\n");
        t.write(b"b,");
        t.mark_gap(true);
        t.finish();
        assert_eq!(
            std::fs::read(&p).expect("read"),
            b"a,1\nb,\n# accelcal: disconnected\n"
        );
    }
}
