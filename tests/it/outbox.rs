//! Nothing lost on the way out: finished calibrations wait in the rig's outbox until the
//! archive has them. The real binary, the simulator's real ptys, a real SQLite file held by a
//! real `sqlite3` process (`BEGIN EXCLUSIVE`), a garbage file in place of the archive, and
//! `kill -9` of the daemon while the archive is away.

use crate::common;

use accelcal::testdata;
use common::sqlite_lock::Lock;
use common::*;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(90);

fn rig_config(dir: &Path, link: &Path) -> PathBuf {
    let text = format!(
        r#"[input]
port = "{}"
format = "text"
columns = "t,x,y,z"
id_line = "^# id: (\\S+)"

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
"#,
        link.display()
    );
    let p = dir.join("accelcal.toml");
    std::fs::write(&p, text).expect("config");
    p
}

fn rows(db: &Path) -> Vec<accelcal::archive::Row> {
    accelcal::archive::Archive::open_existing(db)
        .and_then(|a| a.list(&Default::default()))
        .unwrap_or_default()
}

fn archive_pending(v: &Value) -> Option<u64> {
    v["outbox"]["archive"]["pending"].as_u64()
}

/// The stream times between consecutive fits of `device` as the client received them.
fn fit_gaps(c: &mut Client, device: &str, fits: usize) -> Vec<f64> {
    let mut at = Vec::new();
    while at.len() < fits {
        c.wait("a fit", T, |v| is_event(v, "fit") && v["device"] == device);
        at.push(Instant::now());
    }
    at.windows(2).map(|w| (w[1] - w[0]).as_secs_f64()).collect()
}

/// Runs one unit and returns the largest wall-clock gap between its first 8 fits.
fn paced_unit(d: &Path, locked: bool) -> (f64, Option<Lock>, Daemon, Client) {
    let link = d.join("ttyACM0");
    let cfg = rig_config(d, &link);
    let db = d.join("archive.sqlite");
    accelcal::archive::Archive::open(&db).expect("archive");
    let lock = if locked { Lock::take(&db) } else { None };
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.join("events.sock"));
    let l = link.clone();
    let sim = std::thread::spawn(move || sim_unit(&l, "U-A", 21));
    let gaps = fit_gaps(&mut c, "U-A", 8);
    sim.join().expect("simulator");
    let worst = gaps.iter().cloned().fold(0.0, f64::max);
    (worst, lock, daemon, c)
}

#[test]
fn outbox_a_locked_archive_costs_the_pipeline_nothing_and_every_unit_arrives_after() {
    if testdata::tool("sqlite3", &["sqlite3"]).is_none() {
        return;
    }
    // The same unit, the same seed, side by side: the archive free, then held by another
    // process for the whole unit.
    let free = tempdir();
    let (free_gap, _, daemon, _) = paced_unit(free.path(), false);
    assert!(daemon.stop().success());
    let held = tempdir();
    let (held_gap, lock, daemon, mut c) = paced_unit(held.path(), true);
    eprintln!(
        "largest gap between fits: {free_gap:.3} s with the archive free, {held_gap:.3} s with it locked"
    );
    // The SQLite busy timeout is 5 s: a write on the pipeline's task would show as gaps of 5 s.
    assert!(
        held_gap < 2.0 * free_gap + 1.0,
        "fits slowed by the locked archive: {held_gap:.3} s vs {free_gap:.3} s"
    );
    // A second unit closes the first while the archive is still held.
    let link = held.path().join("ttyACM0");
    sim_unit(&link, "U-B", 22);
    let st = c.wait("the outbox shows both units pending", T, |v| {
        is_event(v, "status") && v["device"] == "U-B" && archive_pending(v) >= Some(2)
    });
    assert!(
        st["outbox"]["archive"]["last_error"]
            .as_str()
            .is_some_and(|e| e.contains("locked")),
        "{st}"
    );
    let db = held.path().join("archive.sqlite");
    lock.expect("lock").release();
    // Nothing new arrives to trigger a status: the rows are the evidence.
    let got = eventually("both units archived after the lock is gone", T, || {
        let r = rows(&db);
        (r.len() == 2).then_some(r)
    });
    let a = got.iter().find(|r| r.record.device == "U-A").expect("U-A");
    assert!(a.record.finished_utc.is_some(), "U-A closed: {a:?}");
    assert!(a.record.reason.as_deref().unwrap_or("").contains("U-B"));
    let poses = accelcal::archive::Archive::open_existing(&db)
        .expect("archive")
        .poses_of(&a.record.key)
        .expect("poses");
    assert_eq!(poses.len() as i64, a.record.poses, "{poses:?}");
    assert!(daemon.stop().success());
    let outbox = held.path().join("state.json.outbox");
    let left: Vec<_> = std::fs::read_dir(&outbox).expect("outbox").collect();
    assert_eq!(
        left.len(),
        1,
        "only the open calibration (U-B) stays in the outbox"
    );
}

#[test]
fn outbox_a_corrupt_archive_is_set_aside_and_the_rig_keeps_calibrating() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let cfg = rig_config(d.path(), &link);
    let db = d.path().join("archive.sqlite");
    let garbage = b"this is not a database, but someone's notes\n".repeat(200);
    std::fs::write(&db, &garbage).expect("garbage");
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    sim_unit(&link, "U-C", 23);
    c.wait("a fit", T, |v| is_event(v, "fit") && v["device"] == "U-C");
    let got = eventually("the unit archived in a fresh archive", T, || {
        let r = rows(&db);
        (r.len() == 1).then_some(r)
    });
    assert_eq!(got[0].record.device, "U-C");
    let aside: Vec<PathBuf> = std::fs::read_dir(d.path())
        .expect("dir")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("archive.sqlite.corrupt-"))
        })
        .collect();
    assert_eq!(aside.len(), 1, "{aside:?}");
    assert_eq!(std::fs::read(&aside[0]).expect("kept"), garbage);
    let log = eventually("the log names the file set aside", T, || {
        let l = daemon.log_text();
        l.contains("set aside as").then_some(l)
    });
    assert!(log.contains("not a database"), "{log}");
    assert!(daemon.stop().success());
}

#[test]
fn outbox_units_finished_while_the_archive_is_away_survive_kill_9() {
    if testdata::tool("sqlite3", &["sqlite3"]).is_none() {
        return;
    }
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let cfg = rig_config(d.path(), &link);
    let db = d.path().join("archive.sqlite");
    accelcal::archive::Archive::open(&db).expect("archive");
    let lock = Lock::take(&db).expect("lock");
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    for (k, id) in ["U-1", "U-2", "U-3"].iter().enumerate() {
        sim_unit(&link, id, 30 + k as u64);
        c.wait("the unit's fit", T, |v| {
            is_event(v, "fit") && v["device"] == *id
        });
    }
    c.wait("the outbox holds all three", T, |v| {
        is_event(v, "status") && archive_pending(v) >= Some(3)
    });
    daemon.signal(9);
    drop(daemon);
    lock.release();
    let daemon = Daemon::start(&cfg, &[]);
    let got = eventually("every unit archived once after the restart", T, || {
        let r = rows(&db);
        (r.len() == 3).then_some(r)
    });
    let mut devices: Vec<&str> = got.iter().map(|r| r.record.device.as_str()).collect();
    devices.sort();
    assert_eq!(devices, ["U-1", "U-2", "U-3"]);
    assert_eq!(
        got.iter()
            .filter(|r| r.record.finished_utc.is_some())
            .count(),
        2,
        "U-1 and U-2 closed, U-3 open: {got:?}"
    );
    assert!(daemon.stop().success());
    assert_eq!(rows(&db).len(), 3, "no duplicate after a second stop");
}

/// A unit that ends with too few poses for a first fit (no `refused` event: the core only
/// says so in its status) keeps why in its archive row, with the directions it lacked.
#[test]
fn a_unit_ended_with_too_few_poses_keeps_its_refusal_in_the_archive() {
    let Some(sqlite3) = testdata::tool("sqlite3", &["sqlite3"]) else {
        return;
    };
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let mut dev = Device::plug(&link);
    let cfg = rig_config(d.path(), &link);
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    let dirs = directions();
    let mut gen = Gen::new(91, 200.0);
    let mut bytes = b"# id: U-1\n".to_vec();
    gen.session(&dirs[..4], &mut bytes);
    bytes.extend_from_slice(b"# id: U-2\n");
    gen.session(&dirs[..1], &mut bytes);
    dev.write(&bytes);
    c.wait("U-2 on the link", T, |v| {
        is_event(v, "device_changed") && v["to"] == "U-2"
    });
    let db = d.path().join("archive.sqlite");
    let refusal = eventually("U-1's row closed", T, || {
        let out = std::process::Command::new(&sqlite3)
            .arg(&db)
            .arg("SELECT state, poses, refusal FROM calibrations WHERE device = 'U-1' AND finished_utc IS NOT NULL")
            .output()
            .ok()?;
        let text = String::from_utf8_lossy(&out.stdout).trim().to_string();
        (!text.is_empty()).then_some(text)
    });
    assert!(refusal.starts_with("abandoned|4|"), "{refusal}");
    assert!(
        refusal.contains("4 usable poses of the ") && refusal.contains("needed for a first fit"),
        "{refusal}"
    );
    assert!(
        refusal.contains("missing"),
        "the directions it lacked: {refusal}"
    );
    assert!(daemon.stop().success());
}
