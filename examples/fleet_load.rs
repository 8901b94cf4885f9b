//! A lab of rigs on one broker, bounded in time, loopback only. Not part of `cargo test`:
//!
//! ```text
//! cargo run --release --example fleet_load -- --rigs 100
//! ```
//!
//! Starts a private mosquitto on a free loopback port and one `accelcal collect` process, then
//! `--rigs` simulated rigs in this process, each with its own real MQTT client (`rumqttc`, its
//! own connection, Last Will and all): each publishes its retained status, `--events` events
//! and one retained parameters envelope (a real `accelcal fit` document, renamed per rig) at a
//! random moment within `--spread-s`. A poller reads the collector's SQLite archive every
//! millisecond and notes when each calibration's row appears. Then every rig publishes its
//! envelope once more (a duplicate). An observer subscribed to every rig's `events` counts
//! the event lines it receives against those the rigs' clients sent (and the broker's
//! PUBACKs against the publishes), so a loss is reported, not assumed away. Reports: rows
//! (must be exactly one per rig), publish →
//! archive latency p50/p99/max, the collector's messages per second over the burst, its CPU
//! time and peak RSS. Exits 1 if a calibration is missing or duplicated.

#[path = "common/load.rs"]
mod load;
use load::{free_port, percentile, real_doc, usage};
#[path = "common/release_bin.rs"]
mod release_bin;
use accelcal::mqtt::message::{ParamsEnvelope, StatusMsg, PARAMS_SCHEMA};
use accelcal::params_doc::ParamsDoc;
use accelcal::timestamp::utc_ms;
use clap::Parser;
use rand::{Rng, SeedableRng};
use release_bin::release_bin;
use rumqttc::{AsyncClient, LastWill, MqttOptions, QoS};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant, SystemTime};

#[derive(Parser, Debug)]
struct Args {
    #[arg(long, default_value_t = 100)]
    rigs: usize,
    /// Events each rig publishes before its parameters.
    #[arg(long, default_value_t = 10)]
    events: usize,
    /// The rigs' parameters are published at random moments within this window (s).
    #[arg(long, default_value_t = 2.0)]
    spread_s: f64,
    /// Give up after this long (s).
    #[arg(long, default_value_t = 60.0)]
    max_s: f64,
    /// The accelcal binary; default: build and use target/release/accelcal.
    #[arg(long)]
    bin: Option<PathBuf>,
    /// CPU-bound competitors: this many threads spinning for the whole burst (a build or a
    /// `stress --cpu N` on the same cores).
    #[arg(long, default_value_t = 0)]
    busy: usize,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// `n` threads that spin until `stop` is set.
fn competitors(
    n: usize,
    stop: &Arc<std::sync::atomic::AtomicBool>,
) -> Vec<std::thread::JoinHandle<()>> {
    (0..n)
        .map(|_| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let mut x = 0u64;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    for _ in 0..10_000 {
                        x = std::hint::black_box(
                            x.wrapping_mul(6364136223846793005).wrapping_add(1),
                        );
                    }
                }
            })
        })
        .collect()
}

fn build(a: &Args) -> PathBuf {
    release_bin(a.bin.as_deref())
}

fn main() {
    let a = Args::parse();
    let bin = build(&a);
    let tmp = tempfile::Builder::new()
        .prefix("accelcal-fleet-load")
        .tempdir()
        .expect("temp dir");
    let d = tmp.path().to_path_buf();
    let doc = real_doc(&bin, &d);
    let port = free_port();
    let conf = d.join("mosquitto.conf");
    std::fs::write(
        &conf,
        format!("listener {port} 127.0.0.1\nallow_anonymous true\nmax_queued_messages 100000\n"),
    )
    .expect("conf");
    let mosq = if Path::new("/usr/sbin/mosquitto").exists() {
        PathBuf::from("/usr/sbin/mosquitto")
    } else {
        PathBuf::from("mosquitto")
    };
    let mut broker = Command::new(mosq)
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
    let db = d.join("lab.sqlite");
    let clog = d.join("collect.log");
    let mut collector = Command::new(&bin)
        .args([
            "collect",
            "--broker",
            &format!("mqtt://127.0.0.1:{port}"),
            "--archive",
        ])
        .arg(&db)
        .stderr(std::fs::File::create(&clog).expect("log"))
        .spawn()
        .expect("start the collector");
    let end = Instant::now() + Duration::from_secs(10);
    while !std::fs::read_to_string(&clog)
        .unwrap_or_default()
        .contains("connected")
    {
        assert!(Instant::now() < end, "the collector did not connect");
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(200));
    let (cpu0, _) = usage(collector.id());

    let published: Arc<Mutex<HashMap<String, Instant>>> = Arc::default();
    let seen: Arc<Mutex<HashMap<String, Instant>>> = Arc::default();
    let n = a.rigs;
    // The poller: when each row first appears.
    let poll = {
        let (db, seen) = (db.clone(), seen.clone());
        let deadline = Instant::now() + Duration::from_secs_f64(a.max_s);
        std::thread::spawn(move || {
            let c = loop {
                if let Ok(c) = rusqlite::Connection::open_with_flags(
                    &db,
                    rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY,
                ) {
                    break c;
                }
                std::thread::sleep(Duration::from_millis(5));
            };
            while Instant::now() < deadline {
                let keys: Vec<String> = c
                    .prepare_cached("SELECT key FROM calibrations")
                    .and_then(|mut s| {
                        s.query_map([], |r| r.get(0))?
                            .collect::<Result<Vec<String>, _>>()
                    })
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
                std::thread::sleep(Duration::from_millis(1));
            }
        })
    };

    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    let stop_busy = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let busy = competitors(a.busy, &stop_busy);
    let t0 = Instant::now();
    let (received, observer) = rt.block_on(observe_events(port));
    let sent = rt.block_on(async {
        let mut tasks = Vec::new();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for i in 0..n {
            let delay = Duration::from_secs_f64(rng.random_range(0.0..a.spread_s));
            let (doc, published, events) = (doc.clone(), published.clone(), a.events);
            tasks.push(tokio::spawn(async move {
                rig(i, port, delay, doc, events, published).await
            }));
        }
        let mut total = Sent::default();
        for t in tasks {
            total += t.await.expect("rig task");
        }
        total
    });
    let _ = poll.join();
    let t_burst = t0.elapsed();
    // The observer's last lines: until it has as many as were sent, or 5 s.
    let end = Instant::now() + Duration::from_secs(5);
    while lock(&received).lines.len() < sent.events && Instant::now() < end {
        std::thread::sleep(Duration::from_millis(10));
    }
    observer.abort();
    stop_busy.store(true, std::sync::atomic::Ordering::Relaxed);
    for b in busy {
        let _ = b.join();
    }
    let (cpu1, rss_kb) = usage(collector.id());
    let pubs = published.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let seen = seen.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let mut lat_ms: Vec<f64> = pubs
        .iter()
        .filter_map(|(k, t)| Some(seen.get(k)?.saturating_duration_since(*t).as_secs_f64() * 1e3))
        .collect();
    lat_ms.sort_by(f64::total_cmp);

    // Every envelope once more: duplicates must not add rows.
    rt.block_on(async {
        let mut tasks = Vec::new();
        for i in 0..n {
            let doc = doc.clone();
            tasks.push(tokio::spawn(async move {
                rig(i, port, Duration::ZERO, doc, 0, Arc::default()).await
            }));
        }
        for t in tasks {
            let _ = t.await;
        }
    });
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: kill(2) on our own child.
    unsafe {
        libc::kill(collector.id() as i32, libc::SIGTERM);
    }
    let _ = collector.wait();
    let _ = broker.kill();
    let _ = broker.wait();
    let c = rusqlite::Connection::open(&db).expect("archive");
    let (rows, keys): (i64, i64) = c
        .query_row(
            "SELECT count(*), count(DISTINCT key) FROM calibrations",
            [],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
        .expect("count");
    let log = std::fs::read_to_string(&clog).unwrap_or_default();
    let messages: u64 = log
        .lines()
        .rev()
        .find_map(|l| {
            let i = l.find("messages=")?;
            l[i + 9..].split_whitespace().next()?.parse().ok()
        })
        .unwrap_or(0);
    // What the rigs' clients sent in the burst, as counted, not as planned.
    let burst_msgs = sent.publishes as f64;
    let got = lock(&received);
    let event_lost = sent.events.saturating_sub(got.lines.len());
    println!(
        "rigs: {n}, events per rig: {}, spread: {} s, CPU-bound competitor threads: {}",
        a.events, a.spread_s, a.busy
    );
    println!(
        "archived: {} of {n} within the burst; rows after a duplicate of every envelope: {rows} ({keys} distinct keys)",
        seen.len()
    );
    println!(
        "publish → archive latency: p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms",
        percentile(&lat_ms, 0.5),
        percentile(&lat_ms, 0.99),
        lat_ms.last().copied().unwrap_or(f64::NAN)
    );
    println!(
        "collector: {:.0} messages/s over the burst ({burst_msgs} messages in {:.2} s; {messages} received in all), \
         CPU {:.2} s during the burst, peak RSS {:.1} MiB",
        burst_msgs / t_burst.as_secs_f64(),
        t_burst.as_secs_f64(),
        cpu1 - cpu0,
        rss_kb as f64 / 1024.0
    );
    println!(
        "event lines: sent {} (of {} planned), received by an observer {} ({} repeats, {} unreadable), lost {event_lost}; \
         broker PUBACKs {} of {} publishes",
        sent.events,
        n * a.events,
        got.lines.len(),
        got.repeats,
        got.unreadable,
        sent.acked,
        sent.publishes
    );
    let ok = seen.len() == n && rows == n as i64 && keys == n as i64;
    if event_lost > 0 || sent.acked < sent.publishes {
        eprintln!("note: event lines or acknowledgements missing (counted above)");
    }
    if !ok {
        eprintln!("FAILED: every calibration must be archived exactly once");
        std::process::exit(1);
    }
}

/// What one rig's client sent: publishes it accepted, event lines among them, and the
/// broker's acknowledgements (PUBACK) it got back before leaving.
#[derive(Debug, Default, Clone, Copy)]
struct Sent {
    publishes: usize,
    events: usize,
    acked: usize,
}

impl std::ops::AddAssign for Sent {
    fn add_assign(&mut self, o: Sent) {
        self.publishes += o.publishes;
        self.events += o.events;
        self.acked += o.acked;
    }
}

/// One rig: connect, status, `events` events, then its envelope after `delay`; returns what
/// it sent and what the broker acknowledged (it waits up to 5 s for the PUBACKs).
async fn rig(
    i: usize,
    port: u16,
    delay: Duration,
    mut doc: ParamsDoc,
    events: usize,
    published: Arc<Mutex<HashMap<String, Instant>>>,
) -> Sent {
    let rig = format!("rig-{i:03}");
    let prefix = format!("accelcal/v1/load/{rig}");
    let mut o = MqttOptions::new(format!("load-{rig}"), "127.0.0.1", port);
    o.set_max_packet_size(256 * 1024, 256 * 1024);
    o.set_last_will(LastWill::new(
        format!("{prefix}/status"),
        StatusMsg::offline("load", &rig, "connection lost", false).to_json(),
        QoS::AtLeastOnce,
        true,
    ));
    let (client, mut el) = AsyncClient::new(o, 64);
    let acks = Arc::new(AtomicUsize::new(0));
    let pump = {
        let acks = acks.clone();
        tokio::spawn(async move {
            while let Ok(ev) = el.poll().await {
                match ev {
                    rumqttc::Event::Incoming(rumqttc::Packet::PubAck(_)) => {
                        acks.fetch_add(1, Ordering::Relaxed);
                    }
                    rumqttc::Event::Outgoing(rumqttc::Outgoing::Disconnect) => break,
                    _ => {}
                }
            }
        })
    };
    let mut sent = Sent::default();
    let device = format!("U-{i:03}");
    let q = QoS::AtLeastOnce;
    let st = StatusMsg::online("load", &rig, &device).to_json();
    if client
        .publish(format!("{prefix}/status"), q, true, st)
        .await
        .is_ok()
    {
        sent.publishes += 1;
    }
    for k in 0..events {
        let e = format!(
            "{{\"event\":\"pose\",\"action\":\"added\",\"t_s\":{k}.0,\"poses\":{},\"device\":\"{device}\",\"rig\":\"{rig}\",\"seq\":{k},\"ts\":\"{}\"}}",
            k + 1,
            utc_ms(SystemTime::now())
        );
        if client
            .publish(format!("{prefix}/events"), q, false, e)
            .await
            .is_ok()
        {
            sent.publishes += 1;
            sent.events += 1;
        }
    }
    tokio::time::sleep(delay).await;
    doc.device = Some(device.clone());
    let key = format!("{device}@2026-12-15T09:00:00Z#{i:08x}");
    let env = ParamsEnvelope {
        schema: PARAMS_SCHEMA.into(),
        site: "load".into(),
        rig: rig.clone(),
        device,
        key: key.clone(),
        started_utc: "2026-12-15T09:00:00Z".into(),
        seq: events as u64 + 1,
        ts: utc_ms(SystemTime::now()),
        state: "converged".into(),
        reduced_chi2: Some(1.0),
        worst_sigma_ratio: Some(0.4),
        params: doc,
    };
    let body = serde_json::to_string(&env).expect("envelope");
    published
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .insert(key, Instant::now());
    if client
        .publish(format!("{prefix}/params"), q, true, body)
        .await
        .is_ok()
    {
        sent.publishes += 1;
    }
    // Leave only once the broker has acknowledged everything (or 5 s went by: counted).
    let end = Instant::now() + Duration::from_secs(5);
    while acks.load(Ordering::Relaxed) < sent.publishes && Instant::now() < end {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    sent.acked = acks.load(Ordering::Relaxed);
    let _ = client.disconnect().await;
    let _ = tokio::time::timeout(Duration::from_secs(5), pump).await;
    sent
}

/// Every event line on the broker, as a lab's observer sees it: a QoS 1 subscription to all
/// rigs' `events`, each line counted by (topic, `seq`), repeats apart. Subscribed before it
/// returns.
async fn observe_events(port: u16) -> (Arc<Mutex<Received>>, tokio::task::JoinHandle<()>) {
    let mut o = MqttOptions::new("load-observer", "127.0.0.1", port);
    o.set_max_packet_size(256 * 1024, 256 * 1024);
    let (client, mut el) = AsyncClient::new(o, 1024);
    client
        .subscribe("accelcal/v1/load/+/events", QoS::AtLeastOnce)
        .await
        .expect("subscribe");
    let got: Arc<Mutex<Received>> = Arc::default();
    let (subscribed_tx, subscribed_rx) = tokio::sync::oneshot::channel::<()>();
    let task = {
        let got = got.clone();
        tokio::spawn(async move {
            let mut subscribed = Some(subscribed_tx);
            while let Ok(ev) = el.poll().await {
                match ev {
                    rumqttc::Event::Incoming(rumqttc::Packet::SubAck(_)) => {
                        if let Some(t) = subscribed.take() {
                            let _ = t.send(());
                        }
                    }
                    rumqttc::Event::Incoming(rumqttc::Packet::Publish(p)) => {
                        let seq = serde_json::from_slice::<serde_json::Value>(&p.payload)
                            .ok()
                            .and_then(|v| v["seq"].as_u64());
                        let mut g = got.lock().unwrap_or_else(|e| e.into_inner());
                        match seq {
                            Some(seq) if !g.lines.insert((p.topic.clone(), seq)) => g.repeats += 1,
                            Some(_) => {}
                            None => g.unreadable += 1,
                        }
                    }
                    _ => {}
                }
            }
        })
    };
    let _ = tokio::time::timeout(Duration::from_secs(10), subscribed_rx).await;
    (got, task)
}

/// The observer's count.
#[derive(Debug, Default)]
struct Received {
    lines: std::collections::HashSet<(String, u64)>,
    repeats: usize,
    unreadable: usize,
}
