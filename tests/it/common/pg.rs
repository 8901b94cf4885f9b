//! A real PostgreSQL for the archive tests: a throwaway cluster (`initdb`) in its own temp
//! dir, on a free loopback port, with a password (scram-sha-256) so that the tests see what a
//! lab's server asks; stopped when dropped (SIGQUIT, PostgreSQL's immediate shutdown, then
//! SIGKILL if it lingers). As root the server cannot run as root: the cluster belongs to the
//! `postgres` user (Debian's package creates it) and the processes run as that user.
//!
//! Self-contained (no other test module), so that the load example includes it too.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub const USER: &str = "accelcal";
/// The test cluster's password: the tests check that no output ever shows it.
pub const PASSWORD: &str = "pw-7c1d9e";

pub struct Postgres {
    child: Option<Child>,
    pub port: u16,
    pub dir: tempfile::TempDir,
    bin: PathBuf,
    settings: Vec<(String, String)>,
}

/// The directory holding `initdb`, `postgres` and `pg_isready`: Debian's newest
/// `/usr/lib/postgresql/N/bin`, or `pg_config --bindir`; a skip when none (a failure under CI).
pub fn bin_dir() -> Option<PathBuf> {
    let mut candidates: Vec<PathBuf> = std::fs::read_dir("/usr/lib/postgresql")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.path().join("bin/initdb"))
                .collect()
        })
        .unwrap_or_default();
    candidates.sort();
    candidates.reverse();
    if let Ok(o) = Command::new("pg_config").arg("--bindir").output() {
        let dir = String::from_utf8_lossy(&o.stdout).trim().to_string();
        if o.status.success() && !dir.is_empty() {
            candidates.push(Path::new(&dir).join("initdb"));
        }
    }
    if candidates.is_empty() {
        candidates.push(PathBuf::from("/usr/lib/postgresql/15/bin/initdb"));
    }
    let initdb = accelcal::testdata::tool_at("PostgreSQL's initdb", &candidates)?;
    initdb.parent().map(Path::to_path_buf)
}

fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    l.local_addr().expect("addr").port()
}

/// The user and group the server runs as: ourselves, or `postgres` when we are root.
fn run_as() -> Option<(u32, u32)> {
    // SAFETY: geteuid(2) has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        return None;
    }
    let passwd = std::fs::read_to_string("/etc/passwd").unwrap_or_default();
    passwd.lines().find_map(|l| {
        let f: Vec<&str> = l.split(':').collect();
        (f.first() == Some(&"postgres") && f.len() > 3)
            .then(|| Some((f[2].parse().ok()?, f[3].parse().ok()?)))
            .flatten()
    })
}

fn as_server_user(c: &mut Command) -> &mut Command {
    if let Some((uid, gid)) = run_as() {
        c.uid(uid).gid(gid);
    }
    c
}

impl Postgres {
    /// A fresh cluster, started and accepting connections; `None` (after the skip note)
    /// without PostgreSQL. `settings` are `-c NAME=VALUE` for the server.
    pub fn start(settings: &[(&str, &str)]) -> Option<Postgres> {
        let bin = bin_dir()?;
        // SAFETY: geteuid(2) has no preconditions.
        if unsafe { libc::geteuid() } == 0 && run_as().is_none() {
            panic!("running as root and there is no `postgres` user to run the server as");
        }
        let dir = tempfile::Builder::new()
            .prefix("accelcal-pg")
            .tempdir()
            .expect("temp dir");
        if let Some((uid, gid)) = run_as() {
            std::os::unix::fs::chown(dir.path(), Some(uid), Some(gid)).expect("chown");
        }
        let pwfile = dir.path().join("pw");
        std::fs::write(&pwfile, PASSWORD).expect("pwfile");
        if let Some((uid, gid)) = run_as() {
            std::os::unix::fs::chown(&pwfile, Some(uid), Some(gid)).expect("chown");
        }
        let o = as_server_user(&mut Command::new(bin.join("initdb")))
            .arg("-D")
            .arg(dir.path().join("data"))
            .args([
                "-U",
                USER,
                "--auth=scram-sha-256",
                "-E",
                "UTF8",
                "--no-sync",
            ])
            .arg(format!("--pwfile={}", pwfile.display()))
            .stdin(Stdio::null())
            .output()
            .expect("initdb");
        assert!(
            o.status.success(),
            "initdb: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let mut pg = Postgres {
            child: None,
            port: free_port(),
            dir,
            bin,
            settings: settings
                .iter()
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect(),
        };
        pg.up();
        Some(pg)
    }

    /// Stop the server (immediate shutdown, as a crash would leave it) and wait for it.
    pub fn down(&mut self) {
        if let Some(mut c) = self.child.take() {
            // SAFETY: kill(2) on our own child's pid.
            unsafe {
                libc::kill(c.id() as i32, libc::SIGQUIT);
            }
            let end = Instant::now() + Duration::from_secs(10);
            while !matches!(c.try_wait(), Ok(Some(_)) | Err(_)) {
                if Instant::now() > end {
                    let _ = c.kill();
                    let _ = c.wait();
                    break;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    }

    /// Start (again, on the same port and data) and wait until it accepts connections.
    pub fn up(&mut self) {
        assert!(self.child.is_none(), "already running");
        let log = std::fs::File::create(self.dir.path().join("postgres.log")).expect("log");
        if let Some((uid, gid)) = run_as() {
            let _ = std::os::unix::fs::chown(
                self.dir.path().join("postgres.log"),
                Some(uid),
                Some(gid),
            );
        }
        let mut c = Command::new(self.bin.join("postgres"));
        as_server_user(&mut c)
            .arg("-D")
            .arg(self.dir.path().join("data"))
            .args(["-p", &self.port.to_string()])
            .args(["-c", "listen_addresses=127.0.0.1"])
            .arg("-c")
            .arg(format!(
                "unix_socket_directories={}",
                self.dir.path().display()
            ));
        for (k, v) in &self.settings {
            c.arg("-c").arg(format!("{k}={v}"));
        }
        let child = c
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .expect("spawn postgres");
        self.child = Some(child);
        // Ready when pg_isready says so (a bounded wait), or failed when the server exited.
        let end = Instant::now() + Duration::from_secs(30);
        loop {
            let ready = Command::new(self.bin.join("pg_isready"))
                .args(["-h", "127.0.0.1", "-p", &self.port.to_string(), "-t", "1"])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status()
                .is_ok_and(|s| s.success());
            if ready {
                return;
            }
            if let Some(c) = self.child.as_mut() {
                if let Ok(Some(st)) = c.try_wait() {
                    panic!("postgres exited ({st}): {}", self.log_text());
                }
            }
            assert!(
                Instant::now() < end,
                "postgres not ready: {}",
                self.log_text()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    pub fn log_text(&self) -> String {
        std::fs::read_to_string(self.dir.path().join("postgres.log")).unwrap_or_default()
    }

    /// The URL of database `db`, password included (what a lab's collector is given).
    pub fn url(&self, db: &str) -> String {
        format!("postgres://{USER}:{PASSWORD}@127.0.0.1:{}/{db}", self.port)
    }

    pub fn client(&self, db: &str) -> ::postgres::Client {
        ::postgres::Client::connect(&self.url(db), ::postgres::NoTls).expect("connect to postgres")
    }

    /// A new, empty database.
    pub fn create_db(&self, db: &str) -> String {
        self.client("postgres")
            .batch_execute(&format!("CREATE DATABASE {db}"))
            .expect("create database");
        self.url(db)
    }

    /// One number from `sql` (a count).
    pub fn count(&self, db: &str, sql: &str) -> i64 {
        self.client(db)
            .query_one(sql, &[])
            .and_then(|r| r.try_get(0))
            .unwrap_or(-1)
    }
}

impl Drop for Postgres {
    fn drop(&mut self) {
        self.down();
    }
}
