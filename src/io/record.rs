//! Raw recording of the input bytes, so a session can be replayed through `accelcal fit` or
//! `input.file` and give the same poses. Rotated by size: `path` is the newest,
//! `path.1` … `path.<keep>` older (replay `cat path.N … path.1 path`). Rotation happens only
//! between reads, never inside a chunk, and a disconnect in a text stream is marked by a comment line
//! so that a partial line before the gap cannot join the first line after it (the live decoder
//! drops that partial line; the replay counts it as one bad line).

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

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
}
