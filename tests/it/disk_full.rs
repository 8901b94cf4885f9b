//! A full disk under the rig and under the lab: a real 1 MiB tmpfs holding the rig's state,
//! outbox, archive and unit files (or the collector's SQLite), a filler file taking every free
//! byte, units finishing meanwhile on the simulator's real ptys, then the space given back.
//! Nothing is lost, nothing is stored twice, nothing is acknowledged before it is on disk.

use crate::common;

use common::broker::Broker;
use common::tmpfs::Tmpfs;
use common::*;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

const T: Duration = Duration::from_secs(90);
const FILLER: &str = "filler";

/// The rig with everything it writes on `fs` (the socket and its log beside the config).
fn rig_config(dir: &Path, fs: &Path, link: &Path) -> PathBuf {
    let text = format!(
        r#"[input]
port = "{link}"
format = "text"
columns = "t,x,y,z"
id_line = "^# id: (\\S+)"

[fit]
g = 9.80665

[output]
file = "{fs}/params.json"
socket = "events.sock"
dir = "{fs}/units"

[state]
path = "{fs}/state.json"

[archive]
path = "{fs}/archive.sqlite"
rig = "bench-1"
"#,
        link = link.display(),
        fs = fs.display()
    );
    let p = dir.join("accelcal.toml");
    std::fs::write(&p, text).expect("config");
    p
}

fn rows(db: &Path) -> Vec<accelcal::archive::Row> {
    read_rows(db).unwrap_or_default()
}

/// The archive's rows, or `None` when this read failed: on a full disk the daemon's own
/// connection may hold the file's lock for a moment (a write that then fails), and a reader
/// without a busy wait is refused meanwhile; "no rows" must not be read from that.
fn read_rows(db: &Path) -> Option<Vec<accelcal::archive::Row>> {
    accelcal::archive::Archive::open_existing(db)
        .and_then(|a| a.list(&Default::default()))
        .ok()
}

/// Rows per device.
fn per_device(rows: &[accelcal::archive::Row]) -> BTreeMap<String, usize> {
    let mut m = BTreeMap::new();
    for r in rows {
        *m.entry(r.record.device.clone()).or_insert(0) += 1;
    }
    m
}

fn outbox_problem(v: &Value) -> bool {
    v["problems"].as_array().is_some_and(|p| {
        p.iter()
            .any(|p| p.as_str().is_some_and(|s| s.contains("outbox not written")))
    })
}

#[test]
fn disk_full_the_rig_keeps_calibrating_and_every_unit_is_archived_once_when_space_returns() {
    let d = tempdir();
    let Some(fs) = Tmpfs::mount(&d.path().join("fs"), "1m") else {
        return;
    };
    let link = d.path().join("ttyACM0");
    let cfg = rig_config(d.path(), &fs.dir, &link);
    let db = fs.dir.join("archive.sqlite");
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    sim_unit(&link, "U-1", 51);
    c.wait("U-1's fit", T, |v| {
        is_event(v, "fit") && v["device"] == "U-1"
    });
    eventually("U-1 in the archive", T, || {
        (rows(&db).len() == 1).then_some(())
    });

    let took = fs.fill(FILLER);
    assert!(fs.is_full(), "the filler left room ({took} bytes taken)");
    let units = ["U-2", "U-3", "U-4"];
    for (k, id) in units.iter().enumerate() {
        sim_unit(&link, id, 52 + k as u64);
        c.wait("the unit's fit, disk full", T, |v| {
            is_event(v, "fit") && v["device"] == *id
        });
    }
    // U-1..U-3 are closed, each in memory only: the status says so.
    let st = c.wait("the status naming the unwritten outbox", T, |v| {
        is_event(v, "status")
            && v["device"] == "U-4"
            && outbox_problem(v)
            && v["outbox"]["archive"]["pending"].as_u64() >= Some(3)
    });
    let archive = &st["outbox"]["archive"];
    eprintln!("disk full: outbox {archive}; problems {}", st["problems"]);
    assert!(archive["unwritten"].as_u64() >= Some(2), "{st}");
    assert!(
        archive["last_error"]
            .as_str()
            .is_some_and(|e| e.contains("full") || e.contains("space") || e.contains("I/O")),
        "{st}"
    );
    assert!(
        daemon.log_text().contains("No space left on device"),
        "{}",
        daemon.log_text()
    );
    // A write the full disk refused can leave a hot journal, which a reader must roll back
    // (writing) before it may read: the file may be unreadable until there is room again.
    if let Some(stored) = read_rows(&db) {
        assert_eq!(stored.len(), 1, "nothing new could be stored");
    }

    fs.free(FILLER);
    let got = eventually("every unit archived once the space is back", T, || {
        let r = rows(&db);
        (r.len() == 4 && r.iter().filter(|r| r.record.finished_utc.is_some()).count() == 3)
            .then_some(r)
    });
    let counts = per_device(&got);
    assert_eq!(
        counts,
        [("U-1", 1), ("U-2", 1), ("U-3", 1), ("U-4", 1)]
            .map(|(k, v)| (k.to_string(), v))
            .into(),
        "one row per unit"
    );
    let a = accelcal::archive::Archive::open_existing(&db).expect("archive");
    for r in got.iter().filter(|r| r.record.finished_utc.is_some()) {
        let poses = a.poses_of(&r.record.key).expect("poses");
        assert_eq!(poses.len() as i64, r.record.poses, "{}", r.record.device);
        assert!(r.record.poses >= 12, "{r:?}");
    }
    drop(a);
    // The units finished on the full disk have their files now.
    for id in ["U-1", "U-2", "U-3"] {
        let p = fs.dir.join("units").join(format!("{id}.json"));
        let doc = eventually("the unit's file", T, || std::fs::read(&p).ok());
        let v: Value = serde_json::from_slice(&doc).expect("the unit's file parses");
        assert_eq!(v["device"], id, "{v}");
    }
    assert!(
        !daemon.log_text().contains("panicked"),
        "{}",
        daemon.log_text()
    );
    assert!(daemon.stop().success());
    let left: Vec<_> = std::fs::read_dir(fs.dir.join("state.json.outbox"))
        .expect("outbox")
        .filter_map(|e| e.ok())
        .collect();
    assert_eq!(left.len(), 1, "only the open U-4 stays: {left:?}");
    // A restart delivers nothing twice.
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    c.wait("a status", T, |v| is_event(v, "status"));
    assert!(daemon.stop().success());
    let after = rows(&db);
    assert_eq!(after.len(), 4, "no duplicate after a restart");
    eprintln!(
        "units finished 4 (3 on the full disk), rows {}, duplicates 0, lost 0",
        after.len()
    );
}

/// `accelcal collect` with its log in `dir`.
fn collector(dir: &Path, url: &str, db: &Path, n: usize) -> (Child, PathBuf) {
    let log = dir.join(format!("collect.{n}.log"));
    let child = Command::new(BIN)
        .args(["collect", "--broker", url, "--archive"])
        .arg(db)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).expect("log"))
        .spawn()
        .expect("collector");
    eventually("the collector's connection", T, || {
        read(&log).contains("connected").then_some(())
    });
    (child, log)
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_default()
}

fn envelope(rig: &str, key: &str) -> String {
    use accelcal::mqtt::message::{ParamsEnvelope, PARAMS_SCHEMA};
    let mut doc =
        accelcal::params_doc::ParamsDoc::from_params(&truth(), 9.80665, "standard gravity");
    doc.poses = 20;
    doc.device = Some(format!("U-{rig}"));
    serde_json::to_string(&ParamsEnvelope {
        schema: PARAMS_SCHEMA.into(),
        site: "lab".into(),
        rig: rig.into(),
        device: format!("U-{rig}"),
        key: key.into(),
        started_utc: "2026-12-15T09:00:00Z".into(),
        seq: 1,
        ts: accelcal::timestamp::utc_ms(std::time::SystemTime::now()),
        state: "converged".into(),
        reduced_chi2: Some(1.0),
        worst_sigma_ratio: Some(0.5),
        params: doc,
    })
    .expect("envelope")
}

fn lab_rows(db: &Path) -> Vec<String> {
    let mut k: Vec<String> = rows(db).into_iter().map(|r| r.record.key).collect();
    k.sort();
    k
}

#[test]
fn disk_full_the_collector_acknowledges_nothing_before_commit_and_stores_each_once_after() {
    let d = tempdir();
    let Some(broker) = Broker::start(d.path()) else {
        return;
    };
    let Some(fs) = Tmpfs::mount(&d.path().join("fs"), "1m") else {
        return;
    };
    let db = fs.dir.join("lab.sqlite");
    let (mut c, log) = collector(d.path(), &broker.url(), &db, 0);
    let key = |i: usize| format!("U-r{i}@2026-12-15T09:0{i}:00Z#{i}");
    let publish = |i: usize| {
        broker.publish(
            &format!("accelcal/v1/lab/r{i}/params"),
            &envelope(&format!("r{i}"), &key(i)),
            false,
        )
    };
    publish(1);
    eventually("the first calibration", T, || {
        (lab_rows(&db).len() == 1).then_some(())
    });

    // Full: two calibrations fail to commit; the same collector stores them once there is room.
    fs.fill(FILLER);
    publish(2);
    publish(3);
    eventually("the failed commit", T, || {
        read(&log).contains("not stored; retrying").then_some(())
    });
    // A write the full disk refused can leave a hot journal, which a reader must roll back
    // (writing) before it may read: the file may be unreadable until there is room again.
    if let Some(stored) = read_rows(&db) {
        assert_eq!(stored.len(), 1, "nothing stored on the full disk");
    }
    fs.free(FILLER);
    eventually("both stored after retrying", T, || {
        (lab_rows(&db).len() == 3).then_some(())
    });
    assert!(
        read(&log).contains("stored after retrying"),
        "{}",
        read(&log)
    );

    // Full again, and the collector killed before the space returns: neither message was
    // acknowledged, so the broker hands both to the next collector (non-retained: only a
    // redelivery can bring them back).
    fs.fill(FILLER);
    publish(4);
    publish(5);
    eventually("the second failed commit", T, || {
        (read(&log).matches("not stored; retrying").count() >= 2).then_some(())
    });
    assert_eq!(lab_rows(&db).len(), 3);
    let _ = c.kill();
    let _ = c.wait();
    fs.free(FILLER);
    let (mut c, log1) = collector(d.path(), &broker.url(), &db, 1);
    let got = eventually("all five calibrations", T, || {
        let k = lab_rows(&db);
        (k.len() >= 5).then_some(k)
    });
    // A few deliveries more would show as rows more: there are none.
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(lab_rows(&db), got);
    assert_eq!(got, (1..=5).map(key).collect::<Vec<_>>());
    assert!(!read(&log).contains("panicked") && !read(&log1).contains("panicked"));
    // SAFETY: kill(2) on our own child.
    unsafe {
        libc::kill(c.id() as i32, libc::SIGTERM);
    }
    assert!(wait_timeout(&mut c, Duration::from_secs(10)).is_some_and(|s| s.success()));
    eprintln!("published 5 (4 on the full disk), rows 5, duplicates 0, lost 0");
}

#[test]
fn disk_full_units_closed_in_memory_reach_the_disk_when_space_returns_and_survive_kill_9() {
    if accelcal::testdata::tool("sqlite3", &["sqlite3"]).is_none() {
        return;
    }
    let d = tempdir();
    let Some(fs) = Tmpfs::mount(&d.path().join("fs"), "1m") else {
        return;
    };
    let link = d.path().join("ttyACM0");
    let cfg = rig_config(d.path(), &fs.dir, &link);
    let db = fs.dir.join("archive.sqlite");
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    sim_unit(&link, "U-1", 61);
    c.wait("U-1's fit", T, |v| {
        is_event(v, "fit") && v["device"] == "U-1"
    });
    eventually("U-1 in the archive", T, || {
        (rows(&db).len() == 1).then_some(())
    });
    // The archive away too, so only the outbox can keep the closes: U-1's file on disk is
    // its open version, and its close (with the poses) is refused by the full disk.
    let lock = common::sqlite_lock::Lock::take(&db).expect("lock");
    fs.fill(FILLER);
    for (k, id) in ["U-2", "U-3"].iter().enumerate() {
        sim_unit(&link, id, 62 + k as u64);
        c.wait("the unit's fit, disk full", T, |v| {
            is_event(v, "fit") && v["device"] == *id
        });
    }
    c.wait("U-1 and U-2 closed in memory only", T, |v| {
        is_event(v, "status") && v["outbox"]["archive"]["unwritten"].as_u64() >= Some(2)
    });
    fs.free(FILLER);
    c.wait(
        "every version on disk again, the archive still away",
        T,
        |v| {
            is_event(v, "status")
                && v["outbox"]["archive"]["pending"].as_u64() >= Some(3)
                && v["outbox"]["archive"].get("unwritten").is_none()
                && !outbox_problem(v)
        },
    );
    daemon.signal(9);
    drop(daemon);
    lock.release();
    let daemon = Daemon::start(&cfg, &[]);
    let got = eventually(
        "the closes archived from the outbox after the restart",
        T,
        || {
            let r = rows(&db);
            (r.len() == 3 && r.iter().filter(|r| r.record.finished_utc.is_some()).count() == 2)
                .then_some(r)
        },
    );
    let a = accelcal::archive::Archive::open_existing(&db).expect("archive");
    for r in got.iter().filter(|r| r.record.finished_utc.is_some()) {
        assert!(["U-1", "U-2"].contains(&r.record.device.as_str()), "{r:?}");
        let poses = a.poses_of(&r.record.key).expect("poses");
        assert!(r.record.poses >= 12, "{r:?}");
        assert_eq!(poses.len() as i64, r.record.poses, "{}", r.record.device);
    }
    drop(a);
    assert!(daemon.stop().success());
    assert_eq!(per_device(&rows(&db)).values().sum::<usize>(), 3);
    assert!(per_device(&rows(&db)).values().all(|n| *n == 1));
    eprintln!("units finished 3 (2 closed on the full disk), rows 3, duplicates 0, lost 0");
}

/// The `unit_key` of the events about `device` (seen already, or the next one).
fn key_of(c: &mut Client, device: &str) -> String {
    let about = |v: &Value| v["device"] == device && v["unit_key"].is_string();
    let v = match c.seen.iter().rev().find(|v| about(v)) {
        Some(v) => v.clone(),
        None => c.wait("an event about the unit", T, about),
    };
    v["unit_key"].as_str().unwrap_or("").to_string()
}

fn state_unit(fs: &Path) -> Option<String> {
    let v: Value = serde_json::from_slice(&std::fs::read(fs.join("state.json")).ok()?).ok()?;
    v["unit"]["device"].as_str().map(str::to_string)
}

fn not_saved(v: &Value) -> bool {
    v["problems"].as_array().is_some_and(|p| {
        p.iter()
            .any(|p| p.as_str().is_some_and(|s| s.starts_with("state not saved")))
    })
}

/// Poses captured while the disk is full reach the state file once there is room again, with
/// no new pose to trigger a write (a still device may bring none for hours), and a restart
/// then resumes the unit with every pose.
#[test]
fn disk_full_poses_taken_meanwhile_reach_the_state_when_space_returns_and_a_restart_resumes_them() {
    let d = tempdir();
    let Some(fs) = Tmpfs::mount(&d.path().join("fs"), "1m") else {
        return;
    };
    let link = d.path().join("ttyACM0");
    let mut dev = Device::plug(&link);
    let cfg = rig_config(d.path(), &fs.dir, &link);
    let state = fs.dir.join("state.json");
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    let dirs = directions();
    let mut gen = Gen::new(71, 200.0);
    let mut bytes = b"# id: U-1\n".to_vec();
    gen.session(&dirs[..4], &mut bytes);
    dev.write(&bytes);
    eventually("4 poses on disk", T, || {
        (state_poses(&state) == Some(4)).then_some(())
    });
    let key = key_of(&mut c, "U-1");

    fs.fill(FILLER);
    let mut bytes = Vec::new();
    gen.session(&dirs[4..9], &mut bytes);
    dev.write(&bytes);
    c.wait("the 9th pose", T, |v| is_set_change(v) && v["poses"] == 9);
    assert!(
        c.seen.iter().any(|v| is_event(v, "status") && not_saved(v)),
        "the status says the state is not saved"
    );
    assert_eq!(state_poses(&state), Some(4), "the disk took nothing");

    // Room again, and nothing new on the link: the state catches up by itself.
    fs.free(FILLER);
    c.wait("the problem gone", T, |v| {
        is_event(v, "status") && !not_saved(v) && v["saved_poses"] == 9
    });
    assert_eq!(state_poses(&state), Some(9));
    daemon.signal(9);
    drop(daemon);

    let daemon = Daemon::start(&cfg, &[]);
    assert_eq!(resumed_poses(&daemon), 9, "{}", daemon.log_text());
    let mut c = Client::connect(&d.path().join("events.sock"));
    assert_eq!(key_of(&mut c, "U-1"), key, "the same calibration goes on");
    assert!(daemon.stop().success());
    eprintln!("poses 9 (5 on the full disk), on disk after the space returned 9, resumed 9");
}

/// A unit change while the disk is full: the calibration record's write is refused, the
/// state's later write goes through once there is room. The state names whose poses it holds,
/// so a restart resumes the new unit's calibration with them, not the old unit's record.
#[test]
fn disk_full_a_unit_changed_meanwhile_is_resumed_as_itself_after_a_restart() {
    let d = tempdir();
    let Some(fs) = Tmpfs::mount(&d.path().join("fs"), "1m") else {
        return;
    };
    let link = d.path().join("ttyACM0");
    let mut dev = Device::plug(&link);
    let cfg = rig_config(d.path(), &fs.dir, &link);
    let state = fs.dir.join("state.json");
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    let dirs = directions();
    let mut gen = Gen::new(72, 200.0);
    let mut bytes = b"# id: U-1\n".to_vec();
    gen.session(&dirs[..3], &mut bytes);
    dev.write(&bytes);
    eventually("U-1's poses on disk", T, || {
        (state_poses(&state) == Some(3)).then_some(())
    });

    fs.fill(FILLER);
    let mut bytes = b"# id: U-2\n".to_vec();
    gen.session(&dirs[3..8], &mut bytes);
    dev.write(&bytes);
    c.wait("U-2's 5th pose", T, |v| {
        is_set_change(v) && v["device"] == "U-2" && v["poses"] == 5
    });
    assert!(
        c.seen.iter().any(|v| is_event(v, "status") && not_saved(v)),
        "the status says the state is not saved"
    );
    let key = key_of(&mut c, "U-2");
    fs.free(FILLER);
    c.wait("U-2's poses saved", T, |v| {
        is_event(v, "status") && !not_saved(v) && v["saved_poses"] == 5
    });
    assert_eq!(state_poses(&state), Some(5));
    assert_eq!(state_unit(&fs.dir).as_deref(), Some("U-2"));
    daemon.signal(9);
    drop(daemon);

    let daemon = Daemon::start(&cfg, &[]);
    assert_eq!(resumed_poses(&daemon), 5, "{}", daemon.log_text());
    let mut c = Client::connect(&d.path().join("events.sock"));
    assert_eq!(
        key_of(&mut c, "U-2"),
        key,
        "U-2's poses resumed under U-2's calibration"
    );
    assert!(daemon.stop().success());
}

/// A closed unit's document the full disk refused waits for room; meanwhile the same unit is
/// calibrated again. Once there is room its file holds the newer calibration's document, never
/// the older one written late over it.
#[test]
fn disk_full_a_waiting_unit_document_never_overwrites_a_newer_one_of_the_same_unit() {
    let d = tempdir();
    let Some(fs) = Tmpfs::mount(&d.path().join("fs"), "1m") else {
        return;
    };
    let link = d.path().join("ttyACM0");
    let cfg = rig_config(d.path(), &fs.dir, &link);
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    sim_unit(&link, "U-1", 81);
    let first = c.wait("U-1's fit", T, |v| {
        is_event(v, "fit") && v["device"] == "U-1"
    });

    fs.fill(FILLER);
    sim_unit(&link, "U-2", 82);
    c.wait("U-2's fit", T, |v| {
        is_event(v, "fit") && v["device"] == "U-2"
    });
    sim_unit(&link, "U-1", 83);
    c.wait("U-1's second calibration ended on the link", T, |v| {
        is_event(v, "status")
            && v["device"] == "U-1"
            && v["unit_key"] != first["unit_key"]
            && connection(v).starts_with("disconnected")
    });
    let last = c
        .seen
        .iter()
        .rev()
        .find(|v| is_event(v, "fit") && v["device"] == "U-1" && v["unit_key"] != first["unit_key"])
        .cloned()
        .expect("U-1's second calibration has a fit");
    let file = fs.dir.join("units").join("U-1.json");
    fs.free(FILLER);
    let on_disk = eventually("U-1's newer document on disk", T, || {
        let v: Value = serde_json::from_slice(&std::fs::read(&file).ok()?).ok()?;
        (v["offset"] == last["params"]["offset"]).then_some(v)
    });
    assert_ne!(
        on_disk["offset"], first["params"]["offset"],
        "two calibrations of different truths"
    );
    // The older document was waiting too: it must not land afterwards (the outbox's
    // rewrites come with the same backoff).
    c.wait("the outbox written again", T, |v| {
        is_event(v, "status") && !outbox_problem(v)
    });
    let v: Value = serde_json::from_slice(&std::fs::read(&file).expect("file")).expect("json");
    assert_eq!(
        v["offset"], last["params"]["offset"],
        "the newer document stays"
    );
    assert!(daemon.stop().success());
}
