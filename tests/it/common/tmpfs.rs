//! A small real tmpfs for the disk-full tests (`mount -t tmpfs -o size=…`), unmounted when
//! dropped, and a filler file that takes every free byte so the next write fails with ENOSPC.
//! Mounting needs root (CAP_SYS_ADMIN): without it the test is a skip locally and a failure
//! under `CI=true` (CI runs as root).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

pub struct Tmpfs {
    pub dir: PathBuf,
}

impl Tmpfs {
    /// A tmpfs of `size` (`1m`) on `dir` (created), or `None` (a skip) when it cannot be mounted.
    pub fn mount(dir: &Path, size: &str) -> Option<Tmpfs> {
        std::fs::create_dir_all(dir).expect("mount point");
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size},mode=0755")])
            .arg("tmpfs")
            .arg(dir)
            .stdin(Stdio::null())
            .output();
        let why = match out {
            Ok(o) if o.status.success() => {
                return Some(Tmpfs {
                    dir: dir.to_path_buf(),
                })
            }
            Ok(o) => String::from_utf8_lossy(&o.stderr).trim().to_string(),
            Err(e) => e.to_string(),
        };
        if accelcal::testdata::in_ci() {
            panic!("CI is set and the test needs to mount a tmpfs (root, CAP_SYS_ADMIN): {why}");
        }
        let _ = writeln!(
            std::io::stderr().lock(),
            "{} {} needs to mount a tmpfs (root, CAP_SYS_ADMIN): {why}; skipped (under CI=true this fails)",
            accelcal::testdata::SKIP_PREFIX,
            std::thread::current().name().unwrap_or("a test"),
        );
        None
    }

    /// Takes every free byte with `name`: the next write that needs a block fails with ENOSPC.
    /// Returns the bytes it took.
    pub fn fill(&self, name: &str) -> u64 {
        let mut f = std::fs::File::create(self.dir.join(name)).expect("filler");
        let chunk = vec![0xa5u8; 4096];
        let mut n = 0u64;
        loop {
            match f.write(&chunk) {
                Ok(0) => break,
                Ok(k) => n += k as u64,
                Err(e) if e.raw_os_error() == Some(libc::ENOSPC) => break,
                Err(e) => panic!("filler: {e}"),
            }
        }
        // A last partial page: single bytes until even that fails.
        while f.write(&[0u8]).is_ok_and(|k| k == 1) {
            n += 1;
        }
        n
    }

    /// Gives the space back.
    pub fn free(&self, name: &str) {
        std::fs::remove_file(self.dir.join(name)).expect("remove filler");
    }

    /// A write of one new page here fails with ENOSPC.
    pub fn is_full(&self) -> bool {
        let p = self.dir.join(".probe");
        let r = std::fs::write(&p, vec![0u8; 4096]);
        let _ = std::fs::remove_file(&p);
        r.is_err_and(|e| e.raw_os_error() == Some(libc::ENOSPC))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let ok = Command::new("umount")
            .arg(&self.dir)
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            // Something still has a file open there (a child being reaped): detach it now.
            let _ = Command::new("umount").arg("-l").arg(&self.dir).status();
        }
    }
}
