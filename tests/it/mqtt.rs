//! The fleet on a real mosquitto: the daemon's retained topics and Last Will, a broker that is
//! down, restarted or stopped (SIGSTOP), the collector's persistent session and idempotent
//! archive, `fleet --json`, and the metrics checked by `promtool`. Real binaries, real ptys,
//! real SQLite; loopback only.

use crate::common;

use accelcal::archive::{Archive, Filter};
use accelcal::mqtt::message::{ParamsEnvelope, PARAMS_SCHEMA};
use accelcal::params_doc::ParamsDoc;
use accelcal::params_file::ParamsDocFile;
use accelcal::timestamp::utc_ms;
use common::broker::{free_port, Broker};
use common::*;
use serde_json::Value;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

const T: Duration = Duration::from_secs(60);

fn append(path: &Path, text: &str) {
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .expect("config");
    f.write_all(text.as_bytes()).expect("append");
}

fn mqtt_table(url: &str, extra: &str) -> String {
    format!("\n[mqtt]\nurl = \"{url}\"\nsite = \"lab A\"\nrig = \"bench-1\"\nreconnect_max_s = 0.5\n{extra}\n")
}

const PREFIX: &str = "accelcal/v1/lab_A/bench-1";

fn topic(leaf: &str) -> String {
    format!("{PREFIX}/{leaf}")
}

/// `accelcal collect` as a child, its log in a file; killed when dropped.
struct Collector {
    child: Child,
    log: PathBuf,
}

impl Collector {
    fn start(dir: &Path, url: &str, archive: &Path, n: usize) -> Collector {
        let log = dir.join(format!("collect.{n}.log"));
        let child = Command::new(BIN)
            .args(["collect", "--broker", url, "--archive"])
            .arg(archive)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).expect("log"))
            .spawn()
            .expect("spawn collector");
        let c = Collector { child, log };
        eventually("the collector's connection", T, || {
            c.log_text().contains("connected").then_some(())
        });
        c
    }

    fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    fn archived(&self) -> usize {
        self.log_text().matches("INFO archived").count()
    }

    fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child's pid.
        unsafe {
            libc::kill(self.child.id() as i32, sig);
        }
    }
}

impl Drop for Collector {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn rows(path: &Path) -> Vec<accelcal::archive::Row> {
    match Archive::open_existing(path) {
        Ok(a) => a.list(&Filter::default()).unwrap_or_default(),
        Err(_) => Vec::new(),
    }
}

fn json(s: &str) -> Value {
    serde_json::from_str(s).expect("json")
}

#[test]
fn mqtt_retained_params_will_shutdown_collector_and_fleet_snapshot() {
    let d = tempdir();
    let Some(broker) = Broker::start(d.path()) else {
        return;
    };
    let fleet_db = d.path().join("fleet.sqlite");
    let collector = Collector::start(d.path(), &broker.url(), &fleet_db, 0);
    let link = d.path().join("ttyACM0");
    let mut dev = Device::plug(&link);
    let cfg = config(d.path(), &link, "", "");
    append(
        &cfg,
        &format!(
            "\n[archive]\npath = \"archive.sqlite\"\nrig = \"bench-1\"\n{}",
            mqtt_table(&broker.url(), "")
        ),
    );
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    c.wait("connected status", T, |v| {
        is_event(v, "status") && connection(v).starts_with("connected")
    });
    let dirs = directions();
    let mut bytes = Vec::new();
    Gen::new(11, 200.0).session(&dirs, &mut bytes);
    dev.write(&bytes);
    let fit = c.wait("the fit with every pose", T, |v| {
        is_event(v, "fit") && v["params"]["poses"].as_u64() == Some(dirs.len() as u64)
    });
    let file = eventually("the parameters file", T, || {
        let doc = ParamsDoc::load(&d.path().join("params.json")).ok()?;
        (doc.poses == dirs.len()).then_some(doc)
    });

    // A subscriber that comes after the fit gets the retained envelope: the file's document.
    let env = broker.retained_until(&topic("params"), T, |v| {
        v["params"]["poses"].as_u64() == Some(dirs.len() as u64)
    });
    assert_eq!(env["schema"], PARAMS_SCHEMA);
    assert_eq!(env["rig"], "bench-1");
    assert_eq!(env["params"], serde_json::to_value(&file).expect("doc"));
    assert_eq!(env["params"], fit["params"]);
    assert_eq!(env["state"], fit["state"]);
    let own = eventually("the rig's archive row", T, || {
        rows(&d.path().join("archive.sqlite"))
            .into_iter()
            .find(|r| r.record.poses == dirs.len() as i64)
    });
    assert_eq!(env["key"], own.record.key.as_str(), "the archive's key");
    let status = broker.retained_until(&topic("status"), T, |v| v["online"] == true);
    assert_eq!(status["device"], env["device"]);
    assert_eq!(status["version"], env!("CARGO_PKG_VERSION"));
    let state = broker.retained_until(&topic("state"), T, |v| {
        v["poses"].as_u64() == Some(dirs.len() as u64)
    });
    assert_eq!(state["event"], "status");
    assert_eq!(state["rig"], "bench-1");
    assert!(state["mqtt"]["dropped_events"].is_u64(), "{state}");

    // The collector wrote the same calibration into the lab's archive, once.
    let lab = eventually("the collector's row", T, || {
        let r = rows(&fleet_db);
        r.iter()
            .any(|r| r.record.poses == dirs.len() as i64)
            .then_some(r)
    });
    assert_eq!(lab.len(), 1, "one calibration, one row");
    assert_eq!(lab[0].record.key, own.record.key);
    assert_eq!(lab[0].record.state, own.record.state);
    assert_eq!(json(&lab[0].record.document), json(&own.record.document));

    // `fleet --json`: one snapshot from the retained topics.
    let o = Command::new(BIN)
        .args(["fleet", "--broker", &broker.url(), "--json"])
        .output()
        .expect("fleet");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let snap: Value = serde_json::from_slice(&o.stdout).expect("fleet json");
    let row = &snap.as_array().expect("array")[0];
    assert_eq!(
        (row["site"].as_str(), row["rig"].as_str()),
        (Some("lab_A"), Some("bench-1"))
    );
    assert_eq!(row["online"], true);
    assert_eq!(row["poses"].as_u64(), Some(dirs.len() as u64));
    assert_eq!(row["last_fit"], env["ts"]);
    assert_eq!(row["device"], env["device"]);

    // kill -9: the broker publishes the will, retained.
    daemon.signal(libc::SIGKILL);
    let will = broker.retained_until(&topic("status"), T, |v| v["online"] == false);
    assert_eq!(will["reason"], "connection lost");
    drop(daemon);

    // Back: online again (published anew), then a clean stop says why it went.
    let daemon = Daemon::start(&cfg, &[]);
    let back = broker.retained_until(&topic("status"), T, |v| v["online"] == true);
    assert_ne!(
        back["ts"], status["ts"],
        "published again by the new session"
    );
    let st = daemon.stop();
    assert!(st.success(), "exit status {st:?}");
    let bye = broker.retained_until(&topic("status"), T, |v| v["online"] == false);
    assert_eq!(bye["reason"], "shutdown");

    // The restarted daemon re-published the same calibration: still one row.
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(rows(&fleet_db).len(), 1);
    collector.signal(libc::SIGTERM);
}

#[test]
fn mqtt_broker_down_at_start_then_restarted_leaves_outputs_alone() {
    let d = tempdir();
    let Some(mut broker) = Broker::reserve(d.path()) else {
        return;
    };
    let link = d.path().join("ttyACM0");
    let mut dev = Device::plug(&link);
    let cfg = config(d.path(), &link, "", "");
    append(&cfg, &mqtt_table(&broker.url(), ""));
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    let dirs = directions();
    let mut bytes = Vec::new();
    Gen::new(12, 200.0).session(&dirs, &mut bytes);
    dev.write(&bytes);
    // Without a broker the socket and the file are exactly as usual.
    let fit = c.wait("the fit with every pose", T, |v| {
        is_event(v, "fit") && v["params"]["poses"].as_u64() == Some(dirs.len() as u64)
    });
    let file = eventually("the parameters file", T, || {
        let doc = ParamsDoc::load(&d.path().join("params.json")).ok()?;
        (doc.poses == dirs.len()).then_some(doc)
    });
    assert_eq!(serde_json::to_value(&file).expect("doc"), fit["params"]);
    let st = c.wait("a status", T, |v| is_event(v, "status"));
    assert_eq!(st["mqtt"]["connected"], false, "{st}");

    // The broker comes up: the daemon connects and publishes what it has.
    broker.up();
    let env = broker.retained_until(&topic("params"), T, |v| {
        v["params"]["poses"].as_u64() == Some(dirs.len() as u64)
    });
    assert_eq!(env["params"], fit["params"]);
    let s1 = broker.retained_until(&topic("status"), T, |v| v["online"] == true);

    // Restarted, with its persistence: the daemon reconnects and publishes again.
    broker.down();
    broker.up();
    let s2 = broker.retained_until(&topic("status"), T, |v| {
        v["online"] == true && v["ts"] != s1["ts"]
    });
    assert_eq!(s2["device"], s1["device"]);
    let env2 = broker.retained_until(&topic("params"), T, |v| v["seq"] != Value::Null);
    assert_eq!(env2["params"], fit["params"]);
    eventually("the second session in the log", T, || {
        daemon
            .log_text()
            .contains("mqtt: connected session=2")
            .then_some(())
    });
    let st = daemon.stop();
    assert!(st.success(), "exit status {st:?}");
}

/// GET /metrics over plain TCP.
fn scrape(port: u16) -> String {
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).expect("metrics port");
    s.set_read_timeout(Some(Duration::from_secs(5)))
        .expect("timeout");
    s.write_all(b"GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n")
        .expect("request");
    let mut out = String::new();
    s.read_to_string(&mut out).expect("response");
    let (head, body) = out.split_once("\r\n\r\n").expect("http");
    assert!(head.starts_with("HTTP/1.1 200"), "{head}");
    body.to_string()
}

fn metric(body: &str, name: &str) -> f64 {
    body.lines()
        .find_map(|l| l.strip_prefix(name)?.strip_prefix(' ')?.parse().ok())
        .unwrap_or_else(|| panic!("no {name} in\n{body}"))
}

/// `promtool check metrics` on a body, if promtool is installed (a failure under CI).
fn promtool_check(body: &str) {
    let Some(tool) = accelcal::testdata::tool("promtool", &["promtool"]) else {
        return;
    };
    let mut c = Command::new(tool)
        .args(["check", "metrics"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("promtool");
    c.stdin
        .take()
        .expect("stdin")
        .write_all(body.as_bytes())
        .expect("write");
    let o = c.wait_with_output().expect("promtool");
    assert!(
        o.status.success(),
        "promtool: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// How long the broker is stopped. Ten seconds is longer than any queue fills at this
/// stream's event rate, so it shows the pipeline does not wait for it.
const STALL: Duration = Duration::from_secs(10);

#[test]
fn mqtt_stalled_broker_leaves_frame_rate_and_params_alone() {
    let d = tempdir();
    let Some(broker) = Broker::start(d.path()) else {
        return;
    };
    let link = d.path().join("ttyACM0");
    let mut dev = Device::plug(&link);
    let cfg = config(d.path(), &link, "", "");
    let mport = free_port();
    append(
        &cfg,
        &format!(
            "{}\n[metrics]\nlisten = \"127.0.0.1:{mport}\"\ntextfile = \"accelcal.prom\"\ntextfile_interval_s = 1\n",
            mqtt_table(&broker.url(), "events = [\"pose\", \"fit\", \"hold\", \"still\", \"moving\"]\nqueue = 16")
        ),
    );
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    let dirs = directions();
    let mut gen = Gen::new(13, 200.0);
    let mut bytes = Vec::new();
    gen.session(&dirs[..13], &mut bytes);
    dev.write(&bytes);
    c.wait("the first fit", T, |v| is_event(v, "fit"));
    broker.retained_until(&topic("params"), T, |v| v["params"]["poses"] == 13);

    // The rest at the device's own pace, 200 lines a second, from a thread.
    let stop = Arc::new(AtomicBool::new(false));
    let mut m = dev.master.try_clone_native().expect("clone pty");
    let (stop2, rest) = (stop.clone(), dirs[13..].to_vec());
    let writer = std::thread::spawn(move || {
        let mut b = Vec::new();
        gen.session(&rest, &mut b);
        let t0 = Instant::now();
        for (i, line) in b.split_inclusive(|c| *c == b'\n').enumerate() {
            let due = t0 + Duration::from_secs_f64(i as f64 / 200.0);
            if let Some(w) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(w);
            }
            if !write_until(&mut m, line, &stop2) {
                return;
            }
        }
    });
    let frames_at = |port| {
        let b = scrape(port);
        (Instant::now(), metric(&b, "accelcal_frames_total"))
    };
    let rate = |a: (Instant, f64), b: (Instant, f64)| (b.1 - a.1) / (b.0 - a.0).as_secs_f64();
    // The burst above is counted within a sampling period (1 s); measure after it.
    std::thread::sleep(Duration::from_secs(2));
    let a = frames_at(mport);
    std::thread::sleep(Duration::from_secs(4));
    let b = frames_at(mport);
    let before = rate(a, b);

    broker.signal(libc::SIGSTOP);
    let poses_at_stop = ParamsDoc::load(&d.path().join("params.json"))
        .expect("params")
        .poses;
    std::thread::sleep(STALL);
    let e = frames_at(mport);
    let during = rate(b, e);
    let poses_after = ParamsDoc::load(&d.path().join("params.json"))
        .expect("params")
        .poses;
    let body = scrape(mport);
    broker.signal(libc::SIGCONT);

    assert!(
        (0.9..=1.1).contains(&(during / before)),
        "frame rate {before:.1}/s before, {during:.1}/s with the broker stopped"
    );
    assert!(
        (180.0..=220.0).contains(&during),
        "{during:.1} frames/s for a 200 Hz stream"
    );
    assert!(
        poses_after > poses_at_stop,
        "the parameters file kept being updated ({poses_at_stop} → {poses_after} poses)"
    );
    // Once the broker runs again it gets the newest parameters.
    broker.retained_until(&topic("params"), T, |v| {
        v["params"]["poses"].as_u64() >= Some(poses_after as u64)
    });
    promtool_check(&body);
    for name in [
        "accelcal_build_info{version=",
        "accelcal_input_connected 1",
        "accelcal_mqtt_dropped_events_total",
        "accelcal_fits_total{result=\"published\"}",
        "accelcal_state{state=\"calibrating\"}",
        "accelcal_fit_duration_seconds_count",
        "accelcal_socket_clients 1",
    ] {
        assert!(body.contains(name), "no {name} in\n{body}");
    }
    assert!(metric(&body, "accelcal_poses") >= poses_after as f64);
    stop.store(true, Ordering::Relaxed);
    let _ = writer.join();
    let st = daemon.stop();
    assert!(st.success(), "exit status {st:?}");
    let text = std::fs::read_to_string(d.path().join("accelcal.prom")).expect("textfile");
    promtool_check(&text);
    assert!(text.contains("accelcal_frames_total"), "{text}");
}

fn envelope(rig: &str, key: &str, poses: usize) -> String {
    let mut doc = ParamsDoc::from_params(&truth(), 9.80665, "standard gravity");
    doc.poses = poses;
    doc.device = Some(format!("U-{rig}"));
    let e = ParamsEnvelope {
        schema: PARAMS_SCHEMA.into(),
        site: "lab".into(),
        rig: rig.into(),
        device: format!("U-{rig}"),
        key: key.into(),
        started_utc: "2026-12-15T09:00:00Z".into(),
        seq: 1,
        ts: utc_ms(SystemTime::now()),
        state: "converged".into(),
        reduced_chi2: Some(1.0),
        worst_sigma_ratio: Some(0.5),
        params: doc,
    };
    serde_json::to_string(&e).expect("envelope")
}

#[test]
fn mqtt_collector_restart_loses_nothing_and_duplicates_are_one_row() {
    let d = tempdir();
    let Some(broker) = Broker::start(d.path()) else {
        return;
    };
    let db = d.path().join("lab.sqlite");
    let c = Collector::start(d.path(), &broker.url(), &db, 0);
    let e1 = envelope("r1", "U-r1@2026-12-15T09:00:00Z#1", 20);
    // The same calibration twice (a QoS 1 redelivery, a rig publishing it again).
    broker.publish("accelcal/v1/lab/r1/params", &e1, true);
    broker.publish("accelcal/v1/lab/r1/params", &e1, true);
    eventually("both messages archived", T, || {
        (c.archived() >= 2).then_some(())
    });
    assert_eq!(rows(&db).len(), 1, "one calibration, one row");

    // Killed: the broker keeps the session's messages; a non-retained one proves it.
    c.signal(libc::SIGKILL);
    drop(c);
    let e2 = envelope("r2", "U-r2@2026-12-15T09:05:00Z#2", 22);
    broker.publish("accelcal/v1/lab/r2/params", &e2, false);
    let c = Collector::start(d.path(), &broker.url(), &db, 1);
    let r = eventually("the calibration published while it was down", T, || {
        let r = rows(&db);
        (r.len() >= 2).then_some(r)
    });
    std::thread::sleep(Duration::from_millis(300));
    let r2 = rows(&db);
    assert_eq!(
        r2.len(),
        2,
        "{:?}",
        r.iter().map(|r| &r.record.key).collect::<Vec<_>>()
    );
    assert!(r2
        .iter()
        .any(|r| r.record.key.starts_with("U-r2") && r.record.poses == 22));
    // A payload that is not an envelope is logged and skipped, not fatal.
    broker.publish("accelcal/v1/lab/r3/params", "{not json", false);
    eventually("the rejection", T, || {
        c.log_text()
            .contains("not a parameters envelope")
            .then_some(())
    });
    assert_eq!(rows(&db).len(), 2);
    c.signal(libc::SIGTERM);
}

/// The lines of `log` that say the collector (re)connected.
fn connections(c: &Collector) -> usize {
    c.log_text().matches("INFO connected").count()
}

#[test]
fn mqtt_oversized_messages_are_dropped_by_the_broker_and_the_lab_goes_on() {
    let d = tempdir();
    let Some(broker) = Broker::start(d.path()) else {
        return;
    };
    let db = d.path().join("lab.sqlite");
    let c = Collector::start(d.path(), &broker.url(), &db, 0);
    // What a real document needs, against the limit.
    let good = envelope("r1", "U-r1@2026-12-15T09:00:00Z#1", 40);
    assert!(
        good.len() * 30 < accelcal::mqtt::MAX_MESSAGE_BYTES,
        "a 40-pose envelope is {} bytes",
        good.len()
    );
    // 10 MB on a rig's topic, as QoS 1 retained and QoS 0: anyone who can publish can do it.
    let big = d.path().join("big.json");
    let mut payload = String::from("{\"pad\":\"");
    payload.push_str(&"x".repeat(10 << 20));
    payload.push_str("\"}");
    std::fs::write(&big, &payload).expect("big payload");
    broker.publish_file("accelcal/v1/lab/evil/params", &big, 1, true);
    broker.publish_file("accelcal/v1/lab/evil/params", &big, 0, false);
    // A bad retained document beside it.
    broker.publish("accelcal/v1/lab/r3/params", "{not json", true);
    broker.publish("accelcal/v1/lab/r1/params", &good, true);
    eventually("the good calibration archived", T, || {
        (rows(&db).len() == 1).then_some(())
    });
    // A restart gets the retained topics again: still no loop.
    c.signal(libc::SIGTERM);
    drop(c);
    let c = Collector::start(d.path(), &broker.url(), &db, 1);
    let e2 = envelope("r2", "U-r2@2026-12-15T09:05:00Z#2", 22);
    broker.publish("accelcal/v1/lab/r2/params", &e2, false);
    eventually("the next calibration archived", T, || {
        (rows(&db).len() == 2).then_some(())
    });
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(connections(&c), 1, "{}", c.log_text());
    assert!(!c.log_text().contains("not reachable"), "{}", c.log_text());

    // `fleet --json` sees every rig, shows the bad document, and is not stopped by the big one.
    let o = Command::new(BIN)
        .args(["fleet", "--broker", &broker.url(), "--json"])
        .output()
        .expect("fleet");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let snap: Value = serde_json::from_slice(&o.stdout).expect("fleet json");
    let rigs: Vec<&str> = snap
        .as_array()
        .expect("array")
        .iter()
        .filter_map(|r| r["rig"].as_str())
        .collect();
    assert!(rigs.contains(&"r1") && rigs.contains(&"r3"), "{snap}");
    let r3 = snap
        .as_array()
        .expect("array")
        .iter()
        .find(|r| r["rig"] == "r3")
        .expect("r3");
    assert!(
        r3["problem"]
            .as_str()
            .is_some_and(|p| p.starts_with("params:")),
        "{r3}"
    );
    c.signal(libc::SIGTERM);
}

#[test]
fn mqtt_the_collector_acknowledges_only_what_it_stored() {
    let d = tempdir();
    let Some(broker) = Broker::start(d.path()) else {
        return;
    };
    let db = d.path().join("lab.sqlite");
    Archive::open(&db).expect("archive");
    let Some(lock) = common::sqlite_lock::Lock::take(&db) else {
        return;
    };
    let c = Collector::start(d.path(), &broker.url(), &db, 0);
    // Non-retained: only a redelivery of an unacknowledged message can bring them back.
    let e1 = envelope("r1", "U-r1@2026-12-15T09:00:00Z#1", 20);
    broker.publish("accelcal/v1/lab/r1/params", &e1, false);
    eventually("the failed commit said", T, || {
        c.log_text().contains("not stored; retrying").then_some(())
    });
    let e2 = envelope("r2", "U-r2@2026-12-15T09:01:00Z#2", 21);
    broker.publish("accelcal/v1/lab/r2/params", &e2, false);
    // Killed while the archive is locked: neither message was acknowledged.
    c.signal(libc::SIGKILL);
    drop(c);
    lock.release();
    let c = Collector::start(d.path(), &broker.url(), &db, 1);
    let e3 = envelope("r3", "U-r3@2026-12-15T09:02:00Z#3", 22);
    broker.publish("accelcal/v1/lab/r3/params", &e3, false);
    let r = eventually("all three calibrations", T, || {
        let r = rows(&db);
        (r.len() >= 3).then_some(r)
    });
    let mut keys: Vec<_> = r.iter().map(|r| r.record.key.clone()).collect();
    keys.sort();
    assert_eq!(
        keys,
        [
            "U-r1@2026-12-15T09:00:00Z#1",
            "U-r2@2026-12-15T09:01:00Z#2",
            "U-r3@2026-12-15T09:02:00Z#3"
        ]
    );
    c.signal(libc::SIGTERM);
}

/// A rig config with units (an id line per unit), its own archive and the broker.
fn rig_units_config(dir: &Path, link: &Path, url: &str) -> PathBuf {
    let cfg = config(
        dir,
        link,
        "id_line = \"^# id: (\\\\S+)\"",
        "dir = \"units\"",
    );
    append(
        &cfg,
        &format!(
            "\n[archive]\npath = \"archive.sqlite\"\nrig = \"bench-1\"\n{}",
            mqtt_table(url, "")
        ),
    );
    cfg
}

#[test]
fn mqtt_units_finished_while_the_broker_is_down_all_reach_the_collector() {
    let d = tempdir();
    let Some(mut broker) = Broker::start(d.path()) else {
        return;
    };
    let lab = d.path().join("lab.sqlite");
    let collector = Collector::start(d.path(), &broker.url(), &lab, 0);
    let link = d.path().join("ttyACM0");
    let cfg = rig_units_config(d.path(), &link, &broker.url());
    let daemon = Daemon::start(&cfg, &[]);
    broker.retained_until(&topic("status"), T, |v| v["online"] == true);
    broker.down();
    // Two units while the broker is away; the second stays open (no unit follows it).
    sim_unit(&link, "U-A", 41);
    sim_unit(&link, "U-B", 42);
    eventually("both units in the rig's archive", T, || {
        (rows(&d.path().join("archive.sqlite")).len() >= 2).then_some(())
    });
    broker.up();
    // Every calibration of the rig's own archive reaches the lab's, at its latest version.
    let got = eventually(
        "both units in the lab's archive, as the rig has them",
        T,
        || {
            let own = rows(&d.path().join("archive.sqlite"));
            let lab = rows(&lab);
            let same = own.len() == 2
                && own.iter().all(|r| {
                    lab.iter()
                        .any(|g| g.record.key == r.record.key && g.record.poses == r.record.poses)
                });
            same.then_some(lab)
        },
    );
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(rows(&lab).len(), got.len(), "no late duplicates");
    let devices: Vec<&str> = got.iter().map(|r| r.record.device.as_str()).collect();
    assert!(
        devices.contains(&"U-A") && devices.contains(&"U-B"),
        "{devices:?}"
    );
    let mut keys: Vec<_> = got.iter().map(|r| r.record.key.clone()).collect();
    keys.dedup();
    assert_eq!(keys.len(), got.len(), "each calibration once");
    // The retained document is the newest unit's.
    let env = broker.retained_until(&topic("params"), T, |v| v["device"].is_string());
    assert_eq!(env["device"], "U-B", "{env}");
    drop(daemon);
    collector.signal(libc::SIGTERM);
}

#[test]
fn mqtt_rigs_whose_names_clean_up_alike_do_not_fight_the_second_refuses() {
    let d = tempdir();
    let Some(broker) = Broker::start(d.path()) else {
        return;
    };
    let start = |name: &str, rig: &str| {
        let dir = d.path().join(name);
        std::fs::create_dir_all(&dir).expect("dir");
        let link = dir.join("ttyACM0");
        let dev = Device::plug(&link);
        let cfg = config(&dir, &link, "", "");
        append(
            &cfg,
            &format!(
                "\n[mqtt]\nurl = \"{}\"\nsite = \"lab\"\nrig = \"{rig}\"\nreconnect_max_s = 0.5\n",
                broker.url()
            ),
        );
        (Daemon::start(&cfg, &[]), dev, dir)
    };
    let (first, _dev1, _) = start("one", "bench 1");
    let own = broker.retained_until("accelcal/v1/lab/bench_1/status", T, |v| v["online"] == true);
    assert_eq!(own["rig"], "bench 1");
    let (second, _dev2, _) = start("two", "bench/1");
    let why = eventually("the second daemon's refusal", T, || {
        second
            .log_text()
            .lines()
            .find(|l| l.contains("mqtt: refused"))
            .map(str::to_string)
    });
    assert!(why.contains("rig `bench 1`"), "{why}");
    assert!(why.contains("[mqtt] rig"), "says what to change: {why}");
    // The first keeps its one session and its topics; nothing flips.
    std::thread::sleep(Duration::from_secs(2));
    assert_eq!(
        first.log_text().matches("mqtt: connected").count(),
        1,
        "{}",
        first.log_text()
    );
    let now = broker.retained_until("accelcal/v1/lab/bench_1/status", T, |v| v["online"] == true);
    assert_eq!(
        now["owner"], own["owner"],
        "still the first daemon's status"
    );
    // The client ids differ: the broker never dropped one for the other.
    assert_ne!(own["owner"].as_str(), Some(""), "an owner is named: {own}");
    assert!(
        !broker.log_text().contains("already connected"),
        "no takeover"
    );
    let st = second.stop();
    assert!(st.success(), "{st:?}");
    let after = broker.retained_until("accelcal/v1/lab/bench_1/status", T, |v| v["online"] == true);
    assert_eq!(
        after["owner"], own["owner"],
        "the refused one left no status behind"
    );
    drop(first);
}
