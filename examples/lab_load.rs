//! A lab across the bridge, bounded in time, loopback only. Not part of `cargo test`:
//!
//! ```text
//! cargo run --release --example lab_load -- --rigs 1000
//! ```
//!
//! Starts a throwaway PostgreSQL (initdb in a temp dir, a free loopback port, the server's
//! default durability: fsync on), a central mosquitto, a site mosquitto bridged to it by the
//! shipped `config/mosquitto-site-bridge.conf`, and `--collectors` `accelcal collect`
//! processes sharing one subscription into the PostgreSQL archive. Then `--rigs` lightweight
//! rigs in this process, each its own MQTT connection to the site broker, publish their status
//! and one parameters envelope (a real `accelcal fit` document), retained, at QoS 1, at random
//! moments within `--spread-s`. A poller reads the archive's keys every 5 ms and notes when
//! each calibration's row appears. Reports: rows (must be exactly one per rig), units per
//! second, publish → row latency p50/p99/max, the collectors' CPU time and peak RSS. Exits 1
//! if a calibration is missing or duplicated.

#[path = "common/lab_rig.rs"]
mod lab_rig;
// The test harness's cluster; the load run uses part of it.
#[path = "common/load.rs"]
mod load;
#[allow(dead_code)]
#[path = "../tests/it/common/pg.rs"]
mod pg;
use load::{free_port, percentile, real_doc, usage};
#[path = "common/release_bin.rs"]
mod release_bin;

use clap::Parser;
use lab_rig::{LabRig, Published};
use rand::{Rng, SeedableRng};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

#[derive(Parser, Debug)]
struct Args {
    #[arg(long, default_value_t = 1000)]
    rigs: usize,
    /// `accelcal collect` processes in the share group.
    #[arg(long, default_value_t = 2)]
    collectors: usize,
    /// The rigs publish at random moments within this window (s).
    #[arg(long, default_value_t = 5.0)]
    spread_s: f64,
    /// Give up after this long (s).
    #[arg(long, default_value_t = 120.0)]
    max_s: f64,
    /// The accelcal binary; default: build and use target/release/accelcal.
    #[arg(long)]
    bin: Option<PathBuf>,
}

fn mosquitto(dir: &Path, port: u16, extra: &str) -> Child {
    std::fs::create_dir_all(dir).expect("broker dir");
    // SAFETY: geteuid(2) has no preconditions.
    let user = if unsafe { libc::geteuid() } == 0 {
        "user root\n"
    } else {
        ""
    };
    let conf = dir.join("mosquitto.conf");
    std::fs::write(
        &conf,
        format!(
            "listener {port} 127.0.0.1\nallow_anonymous true\npersistence true\n\
             persistence_location {}/\n{user}{extra}",
            dir.display()
        ),
    )
    .expect("conf");
    let exe = if Path::new("/usr/sbin/mosquitto").exists() {
        PathBuf::from("/usr/sbin/mosquitto")
    } else {
        PathBuf::from("mosquitto")
    };
    let child = Command::new(exe)
        .arg("-c")
        .arg(&conf)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("start mosquitto (apt-get install mosquitto)");
    let end = Instant::now() + Duration::from_secs(10);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(Instant::now() < end, "mosquitto did not listen");
        std::thread::sleep(Duration::from_millis(20));
    }
    child
}

fn main() {
    let a = Args::parse();
    let bin = release_bin::release_bin(a.bin.as_deref());
    let Some(pg) = pg::Postgres::start(&[("max_connections", "50")]) else {
        eprintln!("no PostgreSQL server binaries: apt-get install postgresql");
        std::process::exit(2);
    };
    let url = pg.create_db("lab");
    let tmp = tempfile::Builder::new()
        .prefix("accelcal-lab-load")
        .tempdir()
        .expect("temp dir");
    let d = tmp.path().to_path_buf();
    let doc = real_doc(&bin, &d);
    let centre_port = free_port();
    let mut centre = mosquitto(
        &d.join("centre"),
        centre_port,
        "max_queued_messages 100000\n",
    );
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/mosquitto-site-bridge.conf");
    let bridge = std::fs::read_to_string(shipped)
        .expect("config/mosquitto-site-bridge.conf")
        .replace("centre.lab:1883", &format!("127.0.0.1:{centre_port}"))
        .replace("SITE", "load");
    let site_port = free_port();
    let mut site = mosquitto(&d.join("site"), site_port, &bridge);

    let mut collectors: Vec<Child> = (0..a.collectors)
        .map(|k| {
            let log = d.join(format!("collect.{k}.log"));
            let c = Command::new(&bin)
                .args([
                    "collect",
                    "--broker",
                    &format!("mqtt://127.0.0.1:{centre_port}"),
                ])
                .args(["--archive", &url, "--share-group", "lab"])
                .args(["--client-id", &format!("lab-load-{k}")])
                .stderr(std::fs::File::create(&log).expect("log"))
                .spawn()
                .expect("start a collector");
            let end = Instant::now() + Duration::from_secs(30);
            while !std::fs::read_to_string(&log)
                .unwrap_or_default()
                .contains("INFO connected")
            {
                assert!(Instant::now() < end, "collector {k} did not connect");
                std::thread::sleep(Duration::from_millis(10));
            }
            c
        })
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    let cpu0: f64 = collectors.iter().map(|c| usage(c.id()).0).sum();

    let n = a.rigs;
    let seen: Arc<Mutex<HashMap<String, Instant>>> = Arc::default();
    let poll = {
        let (seen, mut client) = (seen.clone(), pg.client("lab"));
        let deadline = Instant::now() + Duration::from_secs_f64(a.max_s);
        std::thread::spawn(move || {
            while Instant::now() < deadline {
                let keys: Vec<String> = client
                    .query("SELECT key FROM calibrations", &[])
                    .map(|rows| rows.iter().filter_map(|r| r.try_get(0).ok()).collect())
                    .unwrap_or_default();
                let now = Instant::now();
                let mut s = seen.lock().unwrap_or_else(|e| e.into_inner());
                for k in keys {
                    s.entry(k).or_insert(now);
                }
                if s.len() >= n {
                    return;
                }
                drop(s);
                std::thread::sleep(Duration::from_millis(5));
            }
        })
    };

    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1000);
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let published: Published = Arc::default();
    let t0 = Instant::now();
    let tasks: Vec<_> = (0..n)
        .map(|i| {
            let delay = Duration::from_secs_f64(rng.random_range(0.0..a.spread_s));
            let r = LabRig::new("load", i, site_port, &doc, delay);
            rt.spawn(r.run(published.clone(), stop_rx.clone()))
        })
        .collect();
    let _ = poll.join();
    let t_all = t0.elapsed();
    let usage_now: Vec<(f64, u64)> = collectors.iter().map(|c| usage(c.id())).collect();
    let cpu1: f64 = usage_now.iter().map(|u| u.0).sum();
    let rss_kb = usage_now.iter().map(|u| u.1).max().unwrap_or(0);
    stop_tx.send_replace(true);
    rt.block_on(async {
        for t in tasks {
            let _ = tokio::time::timeout(Duration::from_secs(5), t).await;
        }
    });
    let pubs = published.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let seen = seen.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let mut lat_ms: Vec<f64> = pubs
        .iter()
        .filter_map(|(k, t)| Some(seen.get(k)?.saturating_duration_since(*t).as_secs_f64() * 1e3))
        .collect();
    lat_ms.sort_by(f64::total_cmp);
    let first = pubs.values().min().copied();
    let last_row = seen.values().max().copied();
    let span = match (first, last_row) {
        (Some(f), Some(l)) => l.saturating_duration_since(f).as_secs_f64(),
        _ => f64::NAN,
    };
    std::thread::sleep(Duration::from_millis(500));
    for c in &mut collectors {
        // SAFETY: kill(2) on our own child.
        unsafe {
            libc::kill(c.id() as i32, libc::SIGTERM);
        }
        let _ = c.wait();
    }
    let _ = site.kill();
    let _ = site.wait();
    let _ = centre.kill();
    let _ = centre.wait();
    let rows = pg.count("lab", "SELECT count(*) FROM calibrations");
    let keys = pg.count("lab", "SELECT count(DISTINCT key) FROM calibrations");
    let archived_lines: usize = (0..a.collectors)
        .map(|k| {
            std::fs::read_to_string(d.join(format!("collect.{k}.log")))
                .unwrap_or_default()
                .matches("INFO archived")
                .count()
        })
        .collect::<Vec<_>>()
        .iter()
        .sum();
    println!(
        "rigs: {n} through one site broker bridged to the centre, {} collectors sharing one \
         subscription, PostgreSQL (fsync on); spread {} s",
        a.collectors, a.spread_s
    );
    println!(
        "archived: {} of {n}; PostgreSQL rows: {rows} ({keys} distinct keys); envelopes stored by the collectors: {archived_lines}",
        seen.len()
    );
    println!(
        "units/s: {:.0} ({n} units from the first publish to the last row in {span:.2} s; all done {:.2} s after the start)",
        n as f64 / span,
        t_all.as_secs_f64()
    );
    println!(
        "publish → row: p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms",
        percentile(&lat_ms, 0.5),
        percentile(&lat_ms, 0.99),
        lat_ms.last().copied().unwrap_or(f64::NAN)
    );
    println!(
        "collectors: CPU {:.2} s in all over the run, peak RSS {:.1} MiB (the larger)",
        cpu1 - cpu0,
        rss_kb as f64 / 1024.0
    );
    let ok = seen.len() == n && rows == n as i64 && keys == n as i64;
    if !ok {
        eprintln!("FAILED: every calibration must be archived exactly once");
        std::process::exit(1);
    }
}
