//! Soak test of the real daemon binary. Not part of `cargo test`:
//!
//! ```text
//! cargo run --release --example soak -- --hours 24
//! ```
//!
//! Pushes `hours` of a 100 Hz text stream from the simulator (segments of 26 spread holds of
//! 3 s, a new seed each, one sensor) as fast as the daemon reads it, through a pty behind a
//! symlink, while unplugging the pty, reloading the configuration with SIGHUP, killing the
//! daemon with SIGKILL and restarting it, and running socket clients that connect and
//! disconnect, plus one per daemon lifetime that never reads. At the end it checks that no
//! announced pose was lost, the parameters file always parsed, RSS and open fds stayed flat
//! and the log has no ERROR or panic, prints a report and exits 0 only if every check passed.
//!
//! The soak config keeps the default `[poses] merge_deg = 0.5` and `max_poses = 200` (a day of
//! random holds offers ~19 000 new orientations; the cap keeps the set, each save and each
//! refit bounded), and during every unplug `--storm` clients connect and hang up at once while
//! no events flow. It sets `exclusive = false`
//! (the harness holds the pty slave open so the pty survives `kill -9`; a dead daemon's
//! TIOCEXCL would otherwise lock its successor out), `reconnect_max_s = 0.1` and
//! `client_queue = 64` (so the stalled client is dropped early).

#[path = "common/release_bin.rs"]
mod release_bin;
use accelcal::params_doc::ParamsDoc;
use accelcal::params_file::ParamsDocFile;
use accelcal::simulate::encode::text_line;
use accelcal::simulate::script::ScriptSpec;
use accelcal::simulate::sink::replace_symlink;
use accelcal::simulate::{SimConfig, Simulator};
use clap::Parser;
use release_bin::release_bin;
use serde_json::Value;
use serialport::SerialPort;
use std::io::{BufRead, BufReader, Read, Write};
use std::os::fd::AsRawFd;
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU64, AtomicUsize, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

#[derive(Parser, Debug)]
#[command(about = "Soak test of `accelcal run`")]
struct Args {
    /// Hours of 100 Hz stream to push (simulated time).
    #[arg(long, default_value_t = 2.0)]
    hours: f64,
    /// The daemon binary; default: build and use target/release/accelcal.
    #[arg(long)]
    bin: Option<PathBuf>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Unplug every this many simulated minutes.
    #[arg(long, default_value_t = 5.0)]
    unplug_every_min: f64,
    /// SIGHUP reload every this many simulated minutes.
    #[arg(long, default_value_t = 17.0)]
    reload_every_min: f64,
    /// kill -9 and restart every this many simulated minutes.
    #[arg(long, default_value_t = 40.0)]
    kill_every_min: f64,
    /// `[poses] merge_deg` of the soak config.
    #[arg(long, default_value_t = 0.5)]
    merge_deg: f64,
    /// RSS/fd sampling period (wall seconds; a simulated day takes about a wall minute).
    #[arg(long, default_value_t = 0.25)]
    sample_s: f64,
    /// Give up (and fail) after this many wall minutes.
    #[arg(long, default_value_t = 60.0)]
    max_wall_min: f64,
    /// Keep the temp dir (logs, state, config) and print its path.
    #[arg(long)]
    keep: bool,
    /// Clients that connect and hang up at once during each unplug, while no events flow.
    #[arg(long, default_value_t = 200)]
    storm: usize,
}

const RATE_HZ: f64 = 100.0;
const WAIT: Duration = Duration::from_secs(15);

/// Everything the observing client has seen (it reconnects after each restart).
#[derive(Default, Debug)]
struct Seen {
    events: u64,
    statuses: u64,
    set_changes: u64,
    fits: u64,
    last_status_poses: Option<u64>,
    last_min_poses: Option<u64>,
    last_connection: String,
    disconnected_statuses: u64,
    connected_statuses: u64,
    /// Pose count of every status, with when it was seen.
    poses_at: Vec<(Instant, u64)>,
    connects: u64,
    eofs: u64,
    /// Why each connection ended ("eof" or the error kind), counted.
    ends: std::collections::BTreeMap<String, u64>,
    /// When each connection ended, why, and how many lines it had carried.
    end_log: Vec<(Instant, String, u64)>,
    bad_lines: u64,
}

fn observer(sock: PathBuf, seen: Arc<Mutex<Seen>>, stop: Arc<AtomicBool>) {
    while !stop.load(Ordering::Relaxed) {
        let Ok(s) = UnixStream::connect(&sock) else {
            std::thread::sleep(Duration::from_millis(5));
            continue;
        };
        let _ = s.set_read_timeout(Some(Duration::from_millis(200)));
        lock(&seen).connects += 1;
        let mut lines = 0u64;
        let why: String;
        let mut r = BufReader::new(s);
        // Bytes, not a String: a read timeout may split a multi-byte character (σ, ×).
        let mut line = Vec::new();
        loop {
            if stop.load(Ordering::Relaxed) {
                return;
            }
            match r.read_until(b'\n', &mut line) {
                Ok(0) => {
                    why = "eof".into();
                    break;
                }
                Ok(_) if line.ends_with(b"\n") => {
                    let v: Option<Value> = serde_json::from_slice(&line).ok();
                    line.clear();
                    lines += 1;
                    let mut g = lock(&seen);
                    let Some(v) = v else {
                        g.bad_lines += 1;
                        continue;
                    };
                    g.events += 1;
                    match v["event"].as_str() {
                        Some("status") => {
                            g.statuses += 1;
                            let p = v["poses"].as_u64();
                            g.last_status_poses = p;
                            if let Some(p) = p {
                                g.poses_at.push((Instant::now(), p));
                            }
                            g.last_min_poses = v["min_poses"].as_u64();
                            let c = v["connection"].as_str().unwrap_or("").to_string();
                            if c.starts_with("disconnected") {
                                g.disconnected_statuses += 1;
                            } else if c.starts_with("connected") {
                                g.connected_statuses += 1;
                            }
                            g.last_connection = c;
                        }
                        Some("pose") if v["action"] == "added" || v["action"] == "merged" => {
                            g.set_changes += 1
                        }
                        Some("fit") => g.fits += 1,
                        _ => {}
                    }
                }
                Ok(_) => {} // partial line (timeout mid-line): keep reading into it
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                Err(e) => {
                    why = format!("{:?}", e.kind());
                    break;
                }
            }
        }
        let mut g = lock(&seen);
        g.eofs += 1;
        *g.ends.entry(why.clone()).or_default() += 1;
        g.end_log.push((Instant::now(), why, lines));
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Clients that connect, read a little (a `hello`, then a status or fit) and go away.
#[derive(Default, Debug)]
struct Churn {
    connects: u64,
    refused: u64,
    first_line_ok: u64,
    first_line_bad: u64,
}

fn churn(sock: PathBuf, st: Arc<Mutex<Churn>>, stop: Arc<AtomicBool>, seed: u64) {
    let mut k = seed;
    while !stop.load(Ordering::Relaxed) {
        k = k
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        std::thread::sleep(Duration::from_millis(20 + (k >> 33) % 150));
        let Ok(s) = UnixStream::connect(&sock) else {
            lock(&st).refused += 1;
            continue;
        };
        lock(&st).connects += 1;
        let _ = s.set_read_timeout(Some(Duration::from_secs(3)));
        let mut r = BufReader::new(s);
        let mut line = String::new();
        let event = |l: &str| {
            serde_json::from_str::<Value>(l)
                .ok()
                .and_then(|v| v["event"].as_str().map(str::to_string))
        };
        // Every connection starts with a `hello`, then the latest status (or fit).
        let hello = r.read_line(&mut line).is_ok() && event(&line).as_deref() == Some("hello");
        if hello {
            line.clear();
        }
        let ok = hello
            && r.read_line(&mut line).is_ok()
            && matches!(event(&line).as_deref(), Some("status" | "fit"));
        // A daemon killed right then closes the socket: not a failure of the daemon.
        if ok {
            lock(&st).first_line_ok += 1;
        } else if !line.is_empty() {
            lock(&st).first_line_bad += 1;
        }
        for _ in 0..(k >> 40) % 20 {
            line.clear();
            if r.read_line(&mut line).map(|n| n == 0).unwrap_or(true) {
                break;
            }
        }
    }
}

#[derive(Default, Debug)]
struct ParamsPoll {
    ok: u64,
    absent: u64,
    failed: u64,
    first_failure: Option<String>,
}

fn poll_params(path: PathBuf, st: Arc<Mutex<ParamsPoll>>, stop: Arc<AtomicBool>) {
    while !stop.load(Ordering::Relaxed) {
        let r = ParamsDoc::load(&path);
        let mut g = lock(&st);
        match r {
            Ok(_) => g.ok += 1,
            Err(_) if !path.exists() => g.absent += 1,
            Err(e) => {
                g.failed += 1;
                g.first_failure.get_or_insert_with(|| e.to_string());
            }
        }
        drop(g);
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[derive(Debug, Clone, Copy)]
struct Sample {
    life: usize,
    rss_kb: u64,
    fds: u64,
}

fn proc_sample(pid: i32) -> Option<(u64, u64)> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let rss = status
        .lines()
        .find(|l| l.starts_with("VmRSS:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()?;
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count() as u64;
    Some((rss, fds))
}

/// Samples RSS and fds every `period`, except while a storm is on: its own clients are not the
/// daemon's level, and that a storm is freed is checked after each one. `storm` counts storm
/// starts and ends (odd while one is on); a sample is kept only if the count was even and
/// unchanged across it, since a whole storm can start and end within one reading of
/// `/proc/PID/fd`.
fn monitor(
    pid: Arc<AtomicI32>,
    life: Arc<AtomicUsize>,
    out: Arc<Mutex<Vec<Sample>>>,
    stop: Arc<AtomicBool>,
    storm: Arc<AtomicU64>,
    period: Duration,
) {
    while !stop.load(Ordering::Relaxed) {
        let p = pid.load(Ordering::Relaxed);
        let storms = storm.load(Ordering::SeqCst);
        if p > 0 && storms.is_multiple_of(2) {
            let s = proc_sample(p);
            if let Some((rss_kb, fds)) = s.filter(|_| storm.load(Ordering::SeqCst) == storms) {
                lock(&out).push(Sample {
                    life: life.load(Ordering::Relaxed),
                    rss_kb,
                    fds,
                });
            }
        }
        let end = Instant::now() + period;
        while Instant::now() < end && !stop.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// A pty whose slave is behind `link`. The slave is held open so the pty outlives a killed
/// daemon; dropping the device removes the link, then closes the master: an unplug. The
/// link goes first: the kernel hands a closed pty's `/dev/pts` number to the next pty anyone
/// opens, and a link left pointing at it would lead the daemon into another process's
/// terminal.
struct Device {
    master: serialport::TTYPort,
    slave: serialport::TTYPort,
    link: PathBuf,
    name: String,
}

impl Drop for Device {
    fn drop(&mut self) {
        // Runs before the fields (the ptys) are closed.
        if std::fs::read_link(&self.link).is_ok_and(|t| t == Path::new(&self.name)) {
            let _ = std::fs::remove_file(&self.link);
        }
    }
}

impl Device {
    fn plug(link: &Path) -> Device {
        let (mut master, slave) = serialport::TTYPort::pair().expect("pty pair");
        // posix_openpt does not set O_CLOEXEC: a daemon spawned later would inherit the
        // master and the pty would never hang up.
        for fd in [master.as_raw_fd(), slave.as_raw_fd()] {
            // SAFETY: fcntl on fds we own.
            unsafe {
                libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC);
            }
        }
        master
            .set_timeout(Duration::from_millis(100))
            .expect("pty timeout");
        let name = slave.name().expect("pty slave name");
        replace_symlink(Path::new(&name), link).expect("repoint the symlink");
        Device {
            master,
            slave,
            link: link.to_path_buf(),
            name,
        }
    }

    /// Bytes written but not yet read by the daemon.
    fn unread(&self) -> usize {
        let mut n: libc::c_int = 0;
        // SAFETY: FIONREAD into a c_int on an fd we own.
        let r = unsafe { libc::ioctl(self.slave.as_raw_fd(), libc::FIONREAD, &mut n) };
        if r < 0 {
            usize::MAX
        } else {
            n as usize
        }
    }

    /// Until the daemon has read everything (several quiet looks: the pty's flip buffer is
    /// pushed to the slave asynchronously).
    fn drain(&self, t: Duration) -> bool {
        let end = Instant::now() + t;
        let mut quiet = 0;
        while Instant::now() < end {
            if self.unread() == 0 {
                quiet += 1;
                if quiet >= 3 {
                    return true;
                }
            } else {
                quiet = 0;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        false
    }

    /// Write everything; false if the daemon stopped reading for `stall`.
    fn write_all(&mut self, mut b: &[u8], stall: Duration) -> bool {
        let mut last = Instant::now();
        while !b.is_empty() {
            match self.master.write(b) {
                Ok(n) => {
                    b = &b[n..];
                    last = Instant::now();
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::Interrupted
                    ) => {}
                Err(e) => panic!("pty write: {e}"),
            }
            if last.elapsed() > stall {
                return false;
            }
        }
        true
    }
}

/// A block of stream: bytes and how many frames, up to simulated time `t_end_s`.
struct Block {
    bytes: Vec<u8>,
    frames: u64,
    t_end_s: f64,
}

/// Segments of 26 spread holds (a new seed each, the same sensor), timestamps continuous.
fn generate(seed: u64, total_frames: u64, tx: mpsc::SyncSender<Block>, stop: Arc<AtomicBool>) {
    let base = SimConfig {
        seed,
        script: ScriptSpec::Spread {
            poses: 26,
            hold_s: 3.0,
        },
        rate_hz: RATE_HZ,
        ..SimConfig::default()
    };
    let first = Simulator::new(base.clone()).expect("simulator");
    let params = first.truth().params;
    let decimals = first.truth().units.text_decimals();
    let mut sent = 0u64;
    let mut offset_s = 0.0;
    let mut seg = 0u64;
    let mut block = Block {
        bytes: Vec::with_capacity(64 << 10),
        frames: 0,
        t_end_s: 0.0,
    };
    while sent < total_frames && !stop.load(Ordering::Relaxed) {
        let mut sim = Simulator::new(SimConfig {
            seed: seed.wrapping_add(seg),
            params: Some(params),
            ..base.clone()
        })
        .expect("simulator segment");
        seg += 1;
        let mut last_t = 0.0;
        while let Some(c) = sim.next_chunk() {
            let Some(s) = c.sample else { continue };
            last_t = s.t_s;
            let t = offset_s + s.t_s;
            block
                .bytes
                .extend_from_slice(&text_line(Some(t), s.raw, decimals));
            block.frames += 1;
            block.t_end_s = t;
            sent += 1;
            if block.frames >= 1000 || sent >= total_frames {
                let b = std::mem::replace(
                    &mut block,
                    Block {
                        bytes: Vec::with_capacity(64 << 10),
                        frames: 0,
                        t_end_s: t,
                    },
                );
                if tx.send(b).is_err() {
                    return;
                }
                if sent >= total_frames {
                    return;
                }
            }
        }
        offset_s += last_t + 1.0 / RATE_HZ;
    }
}

fn write_config(
    path: &Path,
    link: &Path,
    merge_deg: f64,
    min_poses: usize,
    angle_deg: f64,
) -> std::io::Result<()> {
    let text = format!(
        r#"# accelcal soak (examples/soak.rs)
[input]
port = "{}"
format = "text"
columns = "t,x,y,z"
rate_hz = 100.0
time_unit = "s"
exclusive = false
reconnect_max_s = 0.1

[poses]
merge_deg = {merge_deg}

[fit]
g = 9.80665
min_poses = {min_poses}

[targets]
sigma_angle_deg = {angle_deg}

[output]
file = "params.json"
socket = "events.sock"
client_queue = 64

[state]
path = "state.json"

[log]
level = "info"
"#,
        link.display()
    );
    let tmp = path.with_extension("toml.tmp");
    std::fs::write(&tmp, text)?;
    std::fs::rename(&tmp, path)
}

fn state_poses(path: &Path) -> Result<usize, String> {
    let t = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let v: Value = serde_json::from_slice(&t).map_err(|e| format!("state does not parse: {e}"))?;
    v["poses"]
        .as_array()
        .map(|a| a.len())
        .ok_or_else(|| "state has no poses array".into())
}

fn spawn_daemon(bin: &Path, cfg: &Path, log: &Path) -> Child {
    let f = std::fs::File::create(log).expect("daemon log file");
    Command::new(bin)
        .arg("run")
        .arg("--config")
        .arg(cfg)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(f)
        .spawn()
        .expect("spawn the daemon")
}

fn wait_child(c: &mut Child, t: Duration) -> Option<std::process::ExitStatus> {
    let end = Instant::now() + t;
    while Instant::now() < end {
        if let Ok(Some(s)) = c.try_wait() {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    None
}

fn wait_for(t: Duration, mut f: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + t;
    while Instant::now() < end {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    f()
}

/// `resuming poses=N` from a log, once it is there (a state with no poses file may not say).
fn resumed(log: &Path) -> Option<usize> {
    let mut out = None;
    wait_for(Duration::from_secs(10), || {
        let text = std::fs::read_to_string(log).unwrap_or_default();
        if let Some(i) = text.find("resuming poses=") {
            out = text[i + 15..]
                .split(|c: char| !c.is_ascii_digit())
                .next()
                .and_then(|s| s.parse().ok());
            return true;
        }
        text.contains("listening")
    });
    out
}

/// The stalled client: drain what the kernel buffered for it without blocking; dropped by
/// the daemon means EOF after the data.
fn stalled_was_dropped(s: &mut UnixStream) -> bool {
    if s.set_nonblocking(true).is_err() {
        return false;
    }
    let mut buf = vec![0u8; 1 << 16];
    loop {
        match s.read(&mut buf) {
            Ok(0) => return true,
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(_) => return false,
        }
    }
}

struct Lifetime {
    log: PathBuf,
    resumed: Option<usize>,
    stalled_dropped: Option<bool>,
}

fn main() {
    let a = Args::parse();
    let bin = release_bin(a.bin.as_deref());

    assert!(bin.exists(), "no daemon binary at {}", bin.display());
    // From here: the build is not part of the soak's wall time.
    let wall0 = Instant::now();
    let deadline = wall0 + Duration::from_secs_f64(a.max_wall_min * 60.0);
    let mut tmp = tempfile::Builder::new()
        .prefix("accelcal-soak")
        .tempdir()
        .expect("temp dir");
    if a.keep {
        tmp.disable_cleanup(true);
    }
    let d = tmp.path().to_path_buf();
    let link = d.join("ttyUSB-soak");
    let cfg = d.join("soak.toml");
    let sock = d.join("events.sock");
    let state = d.join("state.json");
    let params = d.join("params.json");
    let total_frames = (a.hours * 3600.0 * RATE_HZ).round() as u64;
    println!(
        "soak: {} h = {total_frames} frames at 100 Hz, daemon {}, dir {}",
        a.hours,
        bin.display(),
        d.display()
    );

    let mut min_poses = 12;
    let mut angle = 0.05;
    write_config(&cfg, &link, a.merge_deg, min_poses, angle).expect("write config");
    let mut dev = Device::plug(&link);

    let stop = Arc::new(AtomicBool::new(false));
    let seen = Arc::new(Mutex::new(Seen::default()));
    let churn_st = Arc::new(Mutex::new(Churn::default()));
    let pp = Arc::new(Mutex::new(ParamsPoll::default()));
    let samples = Arc::new(Mutex::new(Vec::new()));
    let pid = Arc::new(AtomicI32::new(0));
    let life = Arc::new(AtomicUsize::new(0));
    let storm_on = Arc::new(AtomicU64::new(0));
    let (btx, brx) = mpsc::sync_channel::<Block>(32);
    let gen_stop = stop.clone();
    let seed = a.seed;
    let gen = std::thread::spawn(move || generate(seed, total_frames, btx, gen_stop));

    let mut lifetimes: Vec<Lifetime> = Vec::new();
    let mut failures: Vec<String> = Vec::new();
    let log0 = d.join("daemon.0.log");
    let mut child = spawn_daemon(&bin, &cfg, &log0);
    pid.store(child.id() as i32, Ordering::Relaxed);
    let mut threads = Vec::new();
    {
        let (s, st, sp) = (sock.clone(), seen.clone(), stop.clone());
        threads.push(std::thread::spawn(move || observer(s, st, sp)));
        let (s, st, sp) = (sock.clone(), churn_st.clone(), stop.clone());
        threads.push(std::thread::spawn(move || churn(s, st, sp, seed)));
        let (p, st, sp) = (params.clone(), pp.clone(), stop.clone());
        threads.push(std::thread::spawn(move || poll_params(p, st, sp)));
        let (p, l, o, sp) = (pid.clone(), life.clone(), samples.clone(), stop.clone());
        let st = storm_on.clone();
        let period = Duration::from_secs_f64(a.sample_s.max(0.05));
        threads.push(std::thread::spawn(move || monitor(p, l, o, sp, st, period)));
    }
    let connect_stalled = || {
        let mut s = None;
        wait_for(WAIT, || {
            s = UnixStream::connect(&sock).ok();
            s.is_some()
        });
        s
    };
    let mut stalled = connect_stalled();
    lifetimes.push(Lifetime {
        log: log0,
        resumed: resumed(&d.join("daemon.0.log")),
        stalled_dropped: None,
    });

    let (mut unplugs, mut kills, mut reloads, mut reloads_seen) = (0u64, 0u64, 0u64, 0u64);
    let mut storm_clients = 0u64;
    let mut storm_settle_max = Duration::ZERO;
    let mut kill_checks: Vec<String> = Vec::new();
    let mut kill_at: Vec<Instant> = Vec::new();
    // Kills after which the state had fewer poses than the very last status seen: a save
    // still in flight (the state is written by a background task after the announcement).
    let mut strict_behind = 0u64;
    let unplug_s = a.unplug_every_min * 60.0;
    let reload_s = a.reload_every_min * 60.0;
    let kill_s = a.kill_every_min * 60.0;
    let (mut next_unplug, mut next_reload, mut next_kill) = (unplug_s, reload_s, kill_s);
    let mut frames = 0u64;
    let mut last_progress = Instant::now();
    let push_start = Instant::now();

    for b in brx.iter() {
        if Instant::now() > deadline {
            failures.push(format!(
                "wall-clock limit of {} min reached",
                a.max_wall_min
            ));
            break;
        }
        if !dev.write_all(&b.bytes, WAIT) {
            failures.push(format!("the daemon stopped reading at frame {frames}"));
            break;
        }
        frames += b.frames;
        let t = b.t_end_s;

        if t >= next_unplug {
            next_unplug += unplug_s;
            if !dev.drain(WAIT) {
                failures.push(format!(
                    "unplug at {t:.0} s: the daemon did not drain the pty"
                ));
            }
            let before = lock(&seen).disconnected_statuses;
            drop(dev);
            if !wait_for(WAIT, || lock(&seen).disconnected_statuses > before) {
                failures.push(format!("unplug at {t:.0} s: no disconnected status"));
            }
            // A storm of clients that connect and drop while nothing flows: each must be
            // freed promptly, with no event to write to them (the daemon's fds return to
            // where they were within 5 s; the lifetime's RSS and fd checks cover the rest).
            let fd_count = |pid: u32| {
                std::fs::read_dir(format!("/proc/{pid}/fd"))
                    .map(|d| d.count())
                    .unwrap_or(0)
            };
            let pid = child.id();
            storm_on.fetch_add(1, Ordering::SeqCst);
            let fds_before = fd_count(pid);
            let t_storm = Instant::now();
            for _ in 0..a.storm {
                if let Ok(s) = UnixStream::connect(&sock) {
                    drop(s);
                    storm_clients += 1;
                }
            }
            if wait_for(Duration::from_secs(5), || fd_count(pid) <= fds_before + 2) {
                storm_settle_max = storm_settle_max.max(t_storm.elapsed());
            } else {
                failures.push(format!(
                    "storm at {t:.0} s: fds {fds_before} → {} after 5 s",
                    fd_count(pid)
                ));
            }
            storm_on.fetch_add(1, Ordering::SeqCst);
            let before = lock(&seen).connected_statuses;
            dev = Device::plug(&link);
            if !wait_for(WAIT, || lock(&seen).connected_statuses > before) {
                failures.push(format!("replug at {t:.0} s: no connected status"));
            }
            unplugs += 1;
        }
        if t >= next_reload {
            next_reload += reload_s;
            min_poses = if min_poses == 12 { 15 } else { 12 };
            angle = if angle == 0.05 { 0.06 } else { 0.05 };
            write_config(&cfg, &link, a.merge_deg, min_poses, angle).expect("rewrite config");
            // SAFETY: kill(2) on our own child.
            unsafe {
                libc::kill(child.id() as i32, libc::SIGHUP);
            }
            reloads += 1;
            if wait_for(WAIT, || {
                lock(&seen).last_min_poses == Some(min_poses as u64)
            }) {
                reloads_seen += 1;
            } else {
                failures.push(format!(
                    "reload at {t:.0} s: no status with min_poses {min_poses}"
                ));
            }
        }
        if t >= next_kill && frames < total_frames {
            next_kill += kill_s;
            let (seen_before, grace_before) = {
                let g = lock(&seen);
                let cut = Instant::now() - Duration::from_millis(200);
                let grace = g
                    .poses_at
                    .iter()
                    .rev()
                    .find(|(at, _)| *at <= cut)
                    .map(|x| x.1);
                (g.last_status_poses, grace)
            };
            if let Some(s) = stalled.as_mut() {
                lifetimes.last_mut().expect("a lifetime").stalled_dropped =
                    Some(stalled_was_dropped(s));
            }
            // Before the signal: the observer may see the EOF before this thread runs again.
            kill_at.push(Instant::now());
            // SAFETY: kill(2) on our own child.
            unsafe {
                libc::kill(child.id() as i32, libc::SIGKILL);
            }
            pid.store(0, Ordering::Relaxed);
            if wait_child(&mut child, WAIT).is_none() {
                failures.push("kill -9: the daemon did not die".into());
                break;
            }
            kills += 1;
            if params.exists() {
                if let Err(e) = ParamsDoc::load(&params) {
                    failures.push(format!("kill {kills}: parameters file: {e}"));
                }
            }
            let on_disk = match state_poses(&state) {
                Ok(n) => n,
                Err(e) => {
                    failures.push(format!("kill {kills}: {e}"));
                    0
                }
            };
            let seen_n = seen_before.unwrap_or(0) as usize;
            let grace_n = grace_before.unwrap_or(0) as usize;
            kill_checks.push(format!(
                "kill {kills} at {:.1} h: state {on_disk}, last status {seen_n}, status ≥0.2 s before kill {grace_n}",
                t / 3600.0
            ));
            if on_disk < seen_n {
                strict_behind += 1;
            }
            if on_disk < grace_n {
                failures.push(format!(
                    "kill {kills}: state has {on_disk} poses, {grace_n} were announced ≥ 0.2 s before"
                ));
            }
            let n = lifetimes.len();
            let log = d.join(format!("daemon.{n}.log"));
            life.store(n, Ordering::Relaxed);
            child = spawn_daemon(&bin, &cfg, &log);
            pid.store(child.id() as i32, Ordering::Relaxed);
            let r = resumed(&log);
            if r != Some(on_disk) && !(on_disk == 0 && r.is_none()) {
                failures.push(format!(
                    "kill {kills}: resumed {r:?} poses, the state file had {on_disk}"
                ));
            }
            stalled = connect_stalled();
            lifetimes.push(Lifetime {
                log,
                resumed: r,
                stalled_dropped: None,
            });
        }
        if last_progress.elapsed() > Duration::from_secs(10) {
            last_progress = Instant::now();
            let g = lock(&seen);
            println!(
                "  {:.2} h pushed ({frames} frames, {:.0} frames/s), {} poses, {unplugs} unplugs, {kills} kills, {reloads} reloads",
                t / 3600.0,
                frames as f64 / push_start.elapsed().as_secs_f64(),
                g.last_status_poses.unwrap_or(0)
            );
        }
    }
    let push_wall = push_start.elapsed();

    // The end: drain, unplug (a hold in progress becomes a pose), compare, stop.
    if !dev.drain(WAIT) {
        failures.push("end: the daemon did not drain the pty".into());
    }
    let before = lock(&seen).disconnected_statuses;
    drop(dev);
    if !wait_for(WAIT, || lock(&seen).disconnected_statuses > before) {
        failures.push("end: no disconnected status".into());
    }
    // The last status after the unplug is final: wait for the writer to have saved it.
    std::thread::sleep(Duration::from_millis(300));
    let final_seen = lock(&seen).last_status_poses.unwrap_or(0) as usize;
    if !wait_for(WAIT, || state_poses(&state) == Ok(final_seen)) {
        failures.push(format!(
            "end: state has {:?} poses, the last status said {final_seen}",
            state_poses(&state)
        ));
    }
    if let Some(s) = stalled.as_mut() {
        lifetimes.last_mut().expect("a lifetime").stalled_dropped = Some(stalled_was_dropped(s));
    }
    std::thread::sleep(Duration::from_secs_f64(a.sample_s.max(0.05) * 1.5));
    stop.store(true, Ordering::Relaxed);
    for t in threads {
        let _ = t.join();
    }
    // SAFETY: kill(2) on our own child.
    unsafe {
        libc::kill(child.id() as i32, libc::SIGTERM);
    }
    match wait_child(&mut child, WAIT) {
        Some(st) if st.success() => {}
        Some(st) => failures.push(format!("SIGTERM: exit status {st}")),
        None => {
            failures.push("SIGTERM: the daemon did not stop".into());
            let _ = child.kill();
            let _ = child.wait();
        }
    }
    drop(brx);
    let _ = gen.join();
    let end_state = state_poses(&state);
    if end_state != Ok(final_seen) {
        failures.push(format!(
            "after stop: state {end_state:?}, last status {final_seen}"
        ));
    }
    if frames < total_frames {
        failures.push(format!("only {frames} of {total_frames} frames pushed"));
    }

    // Report.
    let g = lock(&seen);
    let c = lock(&churn_st);
    let p = lock(&pp);
    let smp = lock(&samples);
    println!();
    println!("== accelcal soak report ==");
    println!(
        "frames {frames} ({:.2} h at 100 Hz), pushed in {:.1} s ({:.0} frames/s), total wall {:.1} s",
        frames as f64 / RATE_HZ / 3600.0,
        push_wall.as_secs_f64(),
        frames as f64 / push_wall.as_secs_f64(),
        wall0.elapsed().as_secs_f64()
    );
    println!(
        "unplugs {unplugs} (with {storm_clients} clients connecting and dropping while unplugged; fds back within {:.0} ms of each storm at worst), kill -9 + restart {kills}, SIGHUP reloads {reloads} ({reloads_seen} confirmed by status)",
        storm_settle_max.as_secs_f64() * 1e3
    );
    println!(
        "observer: {} connects (ends of stream: {} {:?}), {} events ({} status: {} disconnected, {} connected; {} pose set changes, {} fits), {} unparsable lines",
        g.connects,
        g.eofs,
        g.ends,
        g.events,
        g.statuses,
        g.disconnected_statuses,
        g.connected_statuses,
        g.set_changes,
        g.fits,
        g.bad_lines
    );
    println!(
        "churn clients: {} connected ({} refused while restarting), hello then status/fit {}, bad {}",
        c.connects, c.refused, c.first_line_ok, c.first_line_bad
    );
    if c.first_line_bad > 0 {
        failures.push(format!(
            "{} churn clients got a bad first line",
            c.first_line_bad
        ));
    }
    if g.bad_lines > 0 {
        failures.push(format!("{} unparsable event lines", g.bad_lines));
    }
    // The observer reads promptly: only a kill may end its connection (within a second; a
    // reconnect that lands in the dying daemon's backlog is reset, a second end).
    let unexplained: Vec<String> = g
        .end_log
        .iter()
        .filter(|(at, _, _)| {
            !kill_at
                .iter()
                .any(|k| *at >= *k && at.duration_since(*k) < Duration::from_secs(1))
        })
        .map(|(at, why, lines)| {
            format!(
                "{why} after {lines} lines at {:.3} s",
                at.duration_since(wall0).as_secs_f64()
            )
        })
        .collect();
    if !unexplained.is_empty() {
        failures.push(format!(
            "the observer's connection ended {} times ({:?}), {kills} kills; not at a kill: {unexplained:?}",
            g.eofs, g.ends
        ));
    }
    println!(
        "parameters file polls: {} parsed, {} absent (before the first fit), {} failed{}",
        p.ok,
        p.absent,
        p.failed,
        p.first_failure
            .as_ref()
            .map(|f| format!(" (first: {f})"))
            .unwrap_or_default()
    );
    if p.failed > 0 {
        failures.push(format!("{} parameter file reads failed", p.failed));
    }
    println!("poses: final status {final_seen}, state file {end_state:?}");
    println!(
        "kills with the state behind the last status seen (a save in flight): {strict_behind} of {kills}"
    );
    for k in &kill_checks {
        println!("  {k}");
    }
    let mut stalled_total = 0;
    let mut stalled_dropped = 0;
    for (i, l) in lifetimes.iter().enumerate() {
        let s: Vec<&Sample> = smp.iter().filter(|s| s.life == i).collect();
        let log = std::fs::read_to_string(&l.log).unwrap_or_default();
        let errors: Vec<&str> = log
            .lines()
            .filter(|x| x.contains("ERROR") || x.contains("panicked"))
            .collect();
        let warns = log.lines().filter(|x| x.contains("WARN")).count();
        let drops = log.matches("client is not reading: dropped").count();
        let disc = log.matches("disconnected").count();
        let dropped = l.stalled_dropped;
        if let Some(d) = dropped {
            stalled_total += 1;
            stalled_dropped += usize::from(d);
        }
        if s.is_empty() {
            println!("life {i}: no samples; resumed {:?}", l.resumed);
            continue;
        }
        let rss: Vec<u64> = s.iter().map(|x| x.rss_kb).collect();
        let fds: Vec<u64> = s.iter().map(|x| x.fds).collect();
        let peak = |v: &[u64]| v.iter().copied().max().unwrap_or(0);
        let minv = |v: &[u64]| v.iter().copied().min().unwrap_or(0);
        println!(
            "life {i}: {} samples; RSS kB first {} last {} peak {}; fds first {} last {} peak {} min {}; resumed {:?}; stalled client dropped {:?}; log: {warns} WARN ({drops} client drops, {disc} disconnect lines), {} ERROR/panic",
            s.len(),
            rss[0],
            rss[rss.len() - 1],
            peak(&rss),
            fds[0],
            fds[fds.len() - 1],
            peak(&fds),
            minv(&fds),
            l.resumed,
            dropped,
            errors.len()
        );
        for e in errors.iter().take(5) {
            println!("    {e}");
        }
        if !errors.is_empty() {
            failures.push(format!(
                "life {i}: {} ERROR/panic lines in the log",
                errors.len()
            ));
        }
        // The stalled client is the only one that does not read.
        if drops > 1 {
            failures.push(format!(
                "life {i}: {drops} clients dropped for not reading (only the stalled one may be)"
            ));
        }
        // Flat: after a warm-up quarter (the first sample may be taken before the daemon has
        // opened its port and socket), RSS grows by at most 20 % + 4 MB, and the fd count
        // ends within 4 of its median and never exceeds it by more than 16 (clients come
        // and go). No sample is taken during a storm; that a storm is freed is checked after
        // each one.
        if rss.len() >= 5 {
            let base = rss[rss.len() / 4];
            let last = rss[rss.len() - 1];
            if last > base + base / 5 + 4096 {
                failures.push(format!("life {i}: RSS grew from {base} kB to {last} kB"));
            }
        }
        let median = {
            let mut v = fds.clone();
            v.sort_unstable();
            v[v.len() / 2]
        };
        if fds[fds.len() - 1] > median + 4 || peak(&fds) > median + 16 {
            failures.push(format!("life {i}: fds {fds:?}"));
        }
    }
    println!("stalled clients: {stalled_dropped} of {stalled_total} dropped by the daemon");
    if stalled_dropped < stalled_total {
        failures.push(format!(
            "{} stalled clients were not dropped",
            stalled_total - stalled_dropped
        ));
    }
    if a.keep {
        println!("kept {}", d.display());
    }
    if failures.is_empty() {
        println!("PASS: every check passed");
    } else {
        println!("FAIL:");
        for f in &failures {
            println!("  - {f}");
        }
        std::process::exit(1);
    }
}
