//! `kill -9` at seeded moments of a run of units: a rig daemon reading the simulator's ptys
//! one unit after another (an id line per unit), publishing to a real mosquitto, and
//! `accelcal collect` archiving the broker's messages into the lab's SQLite. The daemon and the
//! collector are each killed with SIGKILL at seeded random moments (a unit and an offset into
//! it) and started again. At the end every unit must be in the rig's archive once and in the
//! lab's archive once, under the same key. Used by `examples/kill_run.rs` (100 units) and
//! `tests/it/kill_run.rs` (a CI-sized run).

use accelcal::archive::{Archive, Filter, Row};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What to run.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The accelcal binary (daemon, simulator, collector).
    pub bin: PathBuf,
    pub units: usize,
    pub daemon_kills: usize,
    pub collector_kills: usize,
    pub seed: u64,
    /// Poses per unit and each hold's length (simulated seconds).
    pub poses: usize,
    pub hold_s: f64,
    /// The simulator's pace (times real time).
    pub speed: f64,
    /// Give up after this long.
    pub max: Duration,
    /// Where everything lives (kept by the caller if it wants the logs).
    pub dir: PathBuf,
}

/// One archive's account of the units.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Count {
    pub rows: usize,
    /// Rows beyond the first of a unit.
    pub duplicates: usize,
    /// Units with no row.
    pub lost: usize,
    /// Their names.
    pub missing: Vec<String>,
}

/// What a run did.
#[derive(Debug, Clone, Default)]
pub struct Outcome {
    pub units: usize,
    pub rig: Count,
    pub lab: Count,
    /// Rig rows with a document whose key the lab does not have at the rig's pose count.
    pub lab_mismatched: usize,
    /// Units the rig archived without a document (never a fit: too few poses after a kill
    /// took the noise floor's learning with it): nothing for the broker to carry.
    pub no_fit: Vec<String>,
    pub daemon_kills: usize,
    pub collector_kills: usize,
    pub wall: Duration,
    /// Why it gave up (the deadline), when it did.
    pub error: Option<String>,
}

impl Outcome {
    /// Every unit once in each archive, the same calibration in both.
    pub fn ok(&self) -> bool {
        let clean = |c: &Count, n: usize| c.rows == n && c.duplicates == 0 && c.lost == 0;
        self.error.is_none()
            && clean(&self.rig, self.units)
            && clean(&self.lab, self.units - self.no_fit.len())
            && self.lab_mismatched == 0
    }

    /// The summary table (Markdown).
    pub fn table(&self, p: &Plan) -> String {
        let mut s = format!(
            "kill_run: seed {}, {} units of {} poses × {} s at {}× real time, wall {:.0} s\n\n",
            p.seed,
            p.units,
            p.poses,
            p.hold_s,
            p.speed,
            self.wall.as_secs_f64()
        );
        s += "| | rig archive (SQLite) | lab archive (collector, SQLite) |\n|---|---|---|\n";
        s += &format!(
            "| units finished | {} | {} with a fit ({} without: {:?}) |\n",
            self.units,
            self.units - self.no_fit.len(),
            self.no_fit.len(),
            self.no_fit
        );
        s += &format!("| rows | {} | {} |\n", self.rig.rows, self.lab.rows);
        s += &format!(
            "| duplicates | {} | {} |\n",
            self.rig.duplicates, self.lab.duplicates
        );
        s += &format!("| lost | {} | {} |\n", self.rig.lost, self.lab.lost);
        s += &format!(
            "| `kill -9` | {} of the daemon | {} of the collector |\n",
            self.daemon_kills, self.collector_kills
        );
        s += &format!(
            "| lab row ≠ rig row (key, poses) | | {} |\n",
            self.lab_mismatched
        );
        if let Some(e) = &self.error {
            s += &format!(
                "\nFAILED: {e}; missing in the rig's archive {:?}, in the lab's {:?}\n",
                self.rig.missing, self.lab.missing
            );
        }
        s
    }
}

/// A kill: when unit `unit` (0-based) has been running for `after`.
#[derive(Debug, Clone, Copy)]
struct Kill {
    unit: usize,
    after: Duration,
    daemon: bool,
}

/// The seeded schedule, in order of unit and offset.
fn schedule(p: &Plan, unit_s: f64) -> Vec<Kill> {
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let mut k: Vec<Kill> = (0..p.daemon_kills + p.collector_kills)
        .map(|i| Kill {
            unit: rng.random_range(0..p.units),
            after: Duration::from_secs_f64(rng.random_range(0.0..unit_s)),
            daemon: i < p.daemon_kills,
        })
        .collect();
    k.sort_by_key(|k| (k.unit, k.after));
    k
}

fn mosquitto(dir: &Path, port: u16) -> Child {
    // As root mosquitto drops to its own user, which cannot write its persistence here.
    // SAFETY: geteuid(2) has no preconditions.
    let user = if unsafe { libc::geteuid() } == 0 {
        "user root\n"
    } else {
        ""
    };
    let conf = dir.join("mosquitto.conf");
    let text = format!(
        "listener {port} 127.0.0.1\nallow_anonymous true\npersistence true\n\
         persistence_location {}/\nautosave_interval 1\nlog_dest file {}/mosquitto.log\n{user}",
        dir.display(),
        dir.display()
    );
    std::fs::write(&conf, text).expect("mosquitto.conf");
    let exe = if Path::new("/usr/sbin/mosquitto").exists() {
        PathBuf::from("/usr/sbin/mosquitto")
    } else {
        PathBuf::from("mosquitto")
    };
    let c = Command::new(exe)
        .arg("-c")
        .arg(&conf)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("start mosquitto (apt-get install mosquitto)");
    let end = Instant::now() + Duration::from_secs(10);
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(Instant::now() < end, "mosquitto did not listen on {port}");
        std::thread::sleep(Duration::from_millis(20));
    }
    c
}

fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    l.local_addr().expect("addr").port()
}

fn rig_config(dir: &Path, link: &Path, port: u16) -> PathBuf {
    let text = format!(
        r#"[input]
port = "{}"
format = "text"
columns = "t,x,y,z"
id_line = "^# id: (\\S+)"
exclusive = false
reconnect_max_s = 0.1

[fit]
g = 9.80665

[output]
file = "params.json"
socket = "events.sock"
dir = "units"

[state]
path = "state.json"

[archive]
path = "archive.sqlite"
rig = "bench-1"

[mqtt]
url = "mqtt://127.0.0.1:{port}"
site = "lab"
rig = "bench-1"
reconnect_max_s = 0.5
"#,
        link.display()
    );
    let p = dir.join("accelcal.toml");
    std::fs::write(&p, text).expect("config");
    p
}

/// The processes the run kills and restarts, each lifetime with its own log.
struct Procs {
    bin: PathBuf,
    dir: PathBuf,
    cfg: PathBuf,
    broker: u16,
    daemon: Option<Child>,
    collector: Option<Child>,
    lives: usize,
}

impl Procs {
    fn spawn(&mut self, daemon: bool) -> Child {
        self.lives += 1;
        let name = if daemon { "daemon" } else { "collect" };
        let log = std::fs::File::create(self.dir.join(format!("{name}.{}.log", self.lives)))
            .expect("log");
        let mut c = Command::new(&self.bin);
        if daemon {
            c.arg("run").arg("--config").arg(&self.cfg);
        } else {
            c.args(["collect", "--broker"])
                .arg(format!("mqtt://127.0.0.1:{}", self.broker))
                .arg("--archive")
                .arg(self.dir.join("lab.sqlite"));
        }
        c.stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .expect("spawn")
    }

    /// `kill -9`, reaped, and started again.
    fn kill(&mut self, daemon: bool) {
        let slot = if daemon {
            &mut self.daemon
        } else {
            &mut self.collector
        };
        if let Some(mut c) = slot.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        let next = Some(self.spawn(daemon));
        if daemon {
            self.daemon = next;
        } else {
            self.collector = next;
        }
    }

    fn stop(&mut self) {
        for c in [self.daemon.as_mut(), self.collector.as_mut()]
            .into_iter()
            .flatten()
        {
            // SAFETY: kill(2) on our own child.
            unsafe {
                libc::kill(c.id() as i32, libc::SIGTERM);
            }
            let end = Instant::now() + Duration::from_secs(15);
            while !matches!(c.try_wait(), Ok(Some(_))) && Instant::now() < end {
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The simulator, one unit after another; `started` counts the units begun and `at` holds
/// when the current one began.
fn drive(p: Plan, link: PathBuf, started: Arc<AtomicUsize>, at: Arc<Mutex<Instant>>) {
    let t0 = Instant::now();
    for u in 0..p.units {
        journal(
            &p.dir,
            &format!(
                "{:.3} s (driver): {} starts\n",
                t0.elapsed().as_secs_f64(),
                unit_name(u)
            ),
        );
        *at.lock().unwrap_or_else(|e| e.into_inner()) = Instant::now();
        started.store(u + 1, Ordering::SeqCst);
        let st = Command::new(&p.bin)
            .args([
                "simulate",
                "--seed",
                &(p.seed * 1000 + u as u64).to_string(),
            ])
            .args(["--poses", &p.poses.to_string()])
            .args(["--hold-s", &p.hold_s.to_string()])
            .args(["--speed", &p.speed.to_string()])
            .args(["--id", &unit_name(u)])
            .arg("--link")
            .arg(&link)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
        if !st.as_ref().is_ok_and(|s| s.success()) {
            eprintln!("kill_run: the simulator of {} failed: {st:?}", unit_name(u));
        }
    }
}

/// A line in `kill_run.log` (the run's moments, for a post-mortem).
fn journal(dir: &Path, line: &str) {
    use std::io::Write;
    if let Ok(mut f) = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(dir.join("kill_run.log"))
    {
        let _ = f.write_all(line.as_bytes());
    }
}

pub fn unit_name(u: usize) -> String {
    format!("U-{:04}", u + 1)
}

/// Runs the plan; never panics on a missing row (the outcome says so).
pub fn run(p: &Plan) -> Outcome {
    let t0 = Instant::now();
    let port = free_port();
    let mq_dir = p.dir.join("mosquitto");
    std::fs::create_dir_all(&mq_dir).expect("broker dir");
    let mut broker = mosquitto(&mq_dir, port);
    let link = p.dir.join("ttyACM0");
    let cfg = rig_config(&p.dir, &link, port);
    let mut procs = Procs {
        bin: p.bin.clone(),
        dir: p.dir.clone(),
        cfg,
        broker: port,
        daemon: None,
        collector: None,
        lives: 0,
    };
    procs.collector = Some(procs.spawn(false));
    procs.daemon = Some(procs.spawn(true));
    // A unit's length on the wall clock: its holds and moves, sped up.
    let unit_s = (p.poses as f64 * (p.hold_s + 0.6) + 3.0) / p.speed;
    let kills = schedule(p, unit_s);
    let started = Arc::new(AtomicUsize::new(0));
    let at = Arc::new(Mutex::new(Instant::now()));
    let driver = {
        let (p, link, s, a) = (p.clone(), link.clone(), started.clone(), at.clone());
        std::thread::spawn(move || drive(p, link, s, a))
    };
    let mut out = Outcome {
        units: p.units,
        ..Outcome::default()
    };
    for k in &kills {
        loop {
            let u = started.load(Ordering::SeqCst);
            let since = at.lock().unwrap_or_else(|e| e.into_inner()).elapsed();
            if u > k.unit + 1 || (u == k.unit + 1 && since >= k.after) || driver.is_finished() {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        procs.kill(k.daemon);
        let line = format!(
            "{:.3} s: kill -9 of the {} during {} (+{:.3} s planned)\n",
            t0.elapsed().as_secs_f64(),
            if k.daemon { "daemon" } else { "collector" },
            unit_name(started.load(Ordering::SeqCst).saturating_sub(1)),
            k.after.as_secs_f64()
        );
        journal(&p.dir, &line);
        if k.daemon {
            out.daemon_kills += 1;
        } else {
            out.collector_kills += 1;
        }
    }
    let _ = driver.join();
    settle(p, &mut out, t0);
    procs.stop();
    let _ = broker.kill();
    let _ = broker.wait();
    // After the stops: a late row would show here.
    count(p, &mut out);
    out.wall = t0.elapsed();
    out
}

/// Waits (bounded by the plan's deadline) until both archives hold every unit.
fn settle(p: &Plan, out: &mut Outcome, t0: Instant) {
    loop {
        count(p, out);
        if out.ok() {
            return;
        }
        if t0.elapsed() > p.max {
            out.error = Some(format!(
                "gave up after {:.0} s: rig {:?}, lab {:?}, mismatched {}",
                p.max.as_secs_f64(),
                out.rig,
                out.lab,
                out.lab_mismatched
            ));
            return;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn rows(db: &Path) -> Vec<Row> {
    Archive::open_existing(db)
        .and_then(|a| a.list(&Filter::default()))
        .unwrap_or_default()
}

/// The row holds a parameters document (the calibration had a fit).
fn has_doc(r: &Row) -> bool {
    let d = r.record.document.trim();
    !d.is_empty() && d != "{}" && d != "null"
}

fn count_of(p: &Plan, rows: &[Row], skip: &[String]) -> Count {
    let mut per: BTreeMap<&str, usize> = BTreeMap::new();
    for r in rows {
        *per.entry(r.record.device.as_str()).or_insert(0) += 1;
    }
    let missing: Vec<String> = (0..p.units)
        .map(unit_name)
        .filter(|n| !skip.contains(n) && !per.contains_key(n.as_str()))
        .collect();
    Count {
        rows: rows.len(),
        duplicates: per.values().map(|n| n.saturating_sub(1)).sum(),
        lost: missing.len(),
        missing,
    }
}

fn count(p: &Plan, out: &mut Outcome) {
    let rig = rows(&p.dir.join("archive.sqlite"));
    let lab = rows(&p.dir.join("lab.sqlite"));
    out.no_fit = rig
        .iter()
        .filter(|r| !has_doc(r))
        .map(|r| r.record.device.clone())
        .collect();
    out.rig = count_of(p, &rig, &[]);
    out.lab = count_of(p, &lab, &out.no_fit);
    out.lab_mismatched = rig
        .iter()
        .filter(|r| has_doc(r))
        .filter(|r| {
            !lab.iter()
                .any(|l| l.record.key == r.record.key && l.record.poses == r.record.poses)
        })
        .count();
}
