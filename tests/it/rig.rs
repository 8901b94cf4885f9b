//! A calibration rig: units one after another on one link, each with its identity, an archive
//! row per calibration, acceptance limits. The real binary, real ptys (the simulator's own),
//! a real SQLite file read back with the `sqlite3` tool, `kill -9` of the real daemon.

use crate::common;

use accelcal::params_doc::ParamsDoc;
use accelcal::params_file::ParamsDocFile;
use common::*;
use serde_json::Value;
use serialport::SerialPort;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const T: Duration = Duration::from_secs(60);

fn accelcal(args: &[&str]) -> (i32, String, String) {
    let o = Command::new(BIN).args(args).output().expect("run accelcal");
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn path_str(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// `|estimate − truth| ≤ k σ` for each of the 9 parameters.
fn within(est: &ParamsDoc, truth: &ParamsDoc, k: f64) -> Result<(), String> {
    let (e, t) = (est.params().to_array(), truth.params().to_array());
    let s = est.sigma.ok_or("no σ")?.to_array();
    for i in 0..9 {
        let z = (e[i] - t[i]).abs() / s[i];
        if z.is_nan() || z > k {
            return Err(format!(
                "{}: {} vs truth {} is {z:.1} σ",
                accelcal::model::Params::NAMES[i],
                e[i],
                t[i]
            ));
        }
    }
    Ok(())
}

/// A unit's log through `simulate` (its truth written next to it), with the given offsets.
fn unit_log(dir: &Path, name: &str, offset_ms2: [f64; 3]) -> PathBuf {
    // A part that reports m/s² (Android, Adafruit unified sensor): scales near 1.
    let scale = [1.012, 0.991, 1.004];
    let p = accelcal::model::Params {
        offset: std::array::from_fn(|k| offset_ms2[k] * scale[k]),
        scale,
        ..truth()
    };
    let doc = ParamsDoc::from_params(&p, 9.80665, "standard gravity");
    let truth_path = dir.join(format!("{name}-truth.json"));
    std::fs::write(&truth_path, doc.to_json()).expect("truth");
    let log = dir.join(format!("{name}.csv"));
    let (code, _, err) = accelcal(&[
        "simulate",
        "--params",
        path_str(&truth_path),
        "--units",
        "ms2",
        "--poses",
        "26",
        "--seed",
        "5",
        "--output",
        path_str(&log),
        "--fast",
    ]);
    assert_eq!(code, 0, "{err}");
    log
}

#[test]
fn rig_fit_accept_passes_a_good_unit_and_fails_one_on_offset() {
    let d = tempdir();
    let limits = d.path().join("limits.toml");
    std::fs::write(
        &limits,
        "[accept]\nmax_offset_ms2 = 0.3\nmax_angle_deg = 1.0\nmax_rms_ms2 = 0.5\n",
    )
    .expect("limits");
    let good = unit_log(d.path(), "good", [0.07, -0.05, 0.12]);
    let bad = unit_log(d.path(), "bad", [0.07, -0.61, 0.12]);
    let fit = |log: &Path| {
        accelcal(&[
            "fit",
            path_str(log),
            "--columns",
            "t,x,y,z",
            "--accept",
            path_str(&limits),
            "--json",
        ])
    };
    let (code, out, err) = fit(&good);
    assert_eq!(code, 0, "{err}");
    let v: Value = serde_json::from_str(&out).expect("json");
    assert_eq!(v["verdict"]["result"], "pass", "{out}");
    assert_eq!(v["schema"], "accelcal.params/2");
    assert!(v["calibrated_at"]
        .as_str()
        .is_some_and(|s| s.ends_with('Z')));
    let (code, out, err) = fit(&bad);
    assert_eq!(code, 3, "a failed unit exits 3: {err}");
    let v: Value = serde_json::from_str(&out).expect("json");
    assert_eq!(v["verdict"]["result"], "fail", "{out}");
    let failed = v["verdict"]["failed"].as_array().expect("failed limits");
    assert_eq!(failed.len(), 1, "{out}");
    assert_eq!(failed[0]["limit"], "max_offset_ms2");
    assert_eq!(failed[0]["what"], "y");
    let y = failed[0]["value"].as_f64().expect("value");
    assert!((y - 0.61).abs() < 0.02, "measured |offset y| {y}");
    assert!(err.contains("fail: max_offset_ms2 y"), "{err}");
    // The documents still read as truth/estimate for `compare`.
    let est = d.path().join("bad-est.json");
    std::fs::write(&est, &out).expect("estimate");
    let truth = d.path().join("bad-truth.json");
    let (code, _, err) = accelcal(&["compare", path_str(&truth), path_str(&est)]);
    assert_eq!(code, 0, "{err}");
}

fn rig_config(dir: &Path, link: &Path, extra: &str) -> PathBuf {
    let text = format!(
        r#"[input]
port = "{}"
format = "text"
columns = "t,x,y,z"
id_line = "^# id: (\\S+)"
{extra}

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

[accept]
max_offset_ms2 = 1.0
"#,
        link.display()
    );
    let p = dir.join("accelcal.toml");
    std::fs::write(&p, text).expect("config");
    std::fs::create_dir_all(dir.join("units")).expect("units dir");
    p
}

/// `sqlite3 FILE SQL`, rows split on `|`; `None` (with a note) when the tool is missing.
fn sqlite3(db: &Path, sql: &str) -> Option<Vec<Vec<String>>> {
    if Command::new("sqlite3").arg("-version").output().is_err() {
        eprintln!("note: no sqlite3 command-line tool (apt-get install sqlite3): check skipped");
        return None;
    }
    let o = Command::new("sqlite3")
        .arg(db)
        .arg(sql)
        .stdin(Stdio::null())
        .output()
        .expect("the sqlite3 command-line tool (apt-get install sqlite3)");
    assert!(
        o.status.success(),
        "sqlite3: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    Some(
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .map(|l| l.split('|').map(str::to_string).collect())
            .collect(),
    )
}

/// Every row, through the library (what `accelcal results` reads).
fn archive_rows(db: &Path) -> Vec<accelcal::archive::Row> {
    if !db.exists() {
        return Vec::new();
    }
    accelcal::archive::Archive::open_existing(db)
        .expect("archive opens")
        .list(&Default::default())
        .expect("rows")
}

#[test]
fn rig_three_units_in_turn_give_three_archive_rows_each_near_its_own_truth() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let cfg = rig_config(d.path(), &link, "");
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    let units = ["U-0001", "U-0002", "U-0003"];
    let mut truths = Vec::new();
    for (k, id) in units.iter().enumerate() {
        let truth = d.path().join(format!("truth-{id}.json"));
        let seed = (11 + k).to_string();
        let mut sim = Command::new(BIN)
            .args([
                "simulate", "--seed", &seed, "--poses", "26", "--fast", "--id", id,
            ])
            .args(["--link", path_str(&link), "--truth", path_str(&truth)])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("simulate");
        // The simulator ends once the daemon has read every byte.
        let st = wait_timeout(&mut sim, T).expect("simulator ends");
        assert!(st.success());
        c.wait("the unit's last fit", T, |v| {
            is_event(v, "fit") && v["device"] == *id
        });
        truths.push(ParamsDoc::load(&truth).expect("truth"));
    }
    c.wait("disconnected after the last unit", T, |v| {
        is_event(v, "status")
            && v["device"] == units[2]
            && connection(v).starts_with("disconnected")
    });
    let changes: Vec<(String, String)> = c
        .seen
        .iter()
        .filter(|v| is_event(v, "device_changed"))
        .map(|v| {
            (
                v["from"].as_str().unwrap_or("").into(),
                v["to"].as_str().unwrap_or("").into(),
            )
        })
        .collect();
    assert_eq!(
        changes
            .iter()
            .filter(|(_, to)| to.starts_with("U-"))
            .count(),
        3,
        "{changes:?}"
    );
    assert!(daemon.stop().success());

    let db = d.path().join("archive.sqlite");
    let rows = archive_rows(&db);
    assert_eq!(rows.len(), 3, "{rows:?}");
    if let Some(cli) = sqlite3(
        &db,
        "SELECT id, device, state FROM calibrations ORDER BY id",
    ) {
        let ids: Vec<&str> = cli.iter().map(|r| r[1].as_str()).collect();
        assert_eq!(ids, units, "the sqlite3 tool reads the same rows");
    }
    let (code, out, err) = accelcal(&["results", "--archive", path_str(&db), "--json"]);
    assert_eq!(code, 0, "{err}");
    let listed: Vec<Value> = serde_json::from_str(&out).expect("results --json");
    assert_eq!(listed.len(), 3);
    for (k, id) in units.iter().enumerate() {
        let r = &listed[k];
        assert_eq!(r["device"], *id);
        assert_eq!(r["rig"], "bench-1");
        assert_eq!(r["verdict"], "pass");
        assert_eq!(
            rows[k].record.finished_utc.is_some(),
            k < 2,
            "closed when the next unit came: {rows:?}"
        );
        let doc: ParamsDoc = serde_json::from_value(r["document"].clone()).expect("document");
        assert_eq!(doc.device.as_deref(), Some(*id));
        within(&doc, &truths[k], 4.0).unwrap_or_else(|e| panic!("{id}: {e}"));
        // The unit's own document, and `compare` against its truth.
        let own = d.path().join("units").join(format!("{id}.json"));
        let own_doc = ParamsDoc::load(&own).expect("per-unit document");
        assert_eq!(own_doc.device.as_deref(), Some(*id));
        within(&own_doc, &truths[k], 4.0).unwrap_or_else(|e| panic!("{id} file: {e}"));
        let truth = d.path().join(format!("truth-{id}.json"));
        let (code, _, err) = accelcal(&["compare", path_str(&truth), path_str(&own)]);
        assert_eq!(code, 0, "{err}");
    }
    let (code, out, err) = accelcal(&["results", "--archive", path_str(&db), "show", "2"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("U-0002") && out.contains("\"schema\""),
        "{out}"
    );
    let (code, out, _) = accelcal(&[
        "results",
        "--archive",
        path_str(&db),
        "--csv",
        "--device",
        "U-0003",
    ]);
    assert_eq!(code, 0);
    assert_eq!(out.lines().count(), 2, "{out}");
}

#[test]
fn rig_kill_nine_never_loses_or_duplicates_a_calibration() {
    use rand::{Rng, SeedableRng};
    use std::collections::BTreeMap;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let mut dev = Device::plug(&link);
    dev.master
        .set_timeout(Duration::from_millis(50))
        .expect("timeout");
    let cfg = rig_config(d.path(), &link, "exclusive = false\nrate_hz = 200.0");
    let db = d.path().join("archive.sqlite");
    let mut daemon = Daemon::start(&cfg, &[]);
    let stop = Arc::new(AtomicBool::new(false));
    let writer = {
        let stop = stop.clone();
        let mut m = dev.master.try_clone_native().expect("clone master");
        std::thread::spawn(move || {
            let mut g = Gen::new(21, 200.0);
            let dirs = directions();
            for unit in 0.. {
                // A unit announces itself before every hold, as `simulate --id` does.
                for dir in &dirs {
                    let mut b = format!("# id: K-{unit:03}\n").into_bytes();
                    g.move_to(*dir, 0.6, &mut b);
                    g.hold(2.5, &mut b);
                    if !write_until(&mut m, &b, &stop) {
                        return unit;
                    }
                }
            }
            unreachable!()
        })
    };
    let converged = |db: &Path| -> BTreeMap<String, String> {
        archive_rows(db)
            .into_iter()
            .filter(|r| r.record.state == "converged")
            .map(|r| (r.record.key, r.record.device))
            .collect()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let mut seen = BTreeMap::new();
    for k in 0..12 {
        std::thread::sleep(Duration::from_millis(rng.random_range(50..600)));
        daemon.signal(libc::SIGKILL);
        wait_timeout(&mut daemon.child, Duration::from_secs(5)).expect("killed");
        let now = converged(&db);
        for key in seen.keys() {
            assert!(now.contains_key(key), "kill {k}: converged {key} lost");
        }
        seen = now;
        daemon = Daemon::start(&cfg, &[]);
    }
    stop.store(true, Ordering::Relaxed);
    let units = writer.join().expect("writer");
    assert!(daemon.stop().success());
    let mut per_device = BTreeMap::new();
    for r in archive_rows(&db) {
        *per_device.entry(r.record.device).or_insert(0) += 1;
    }
    eprintln!(
        "{units} units written, rows per device: {per_device:?}, converged {}",
        seen.len()
    );
    for (unit, n) in &per_device {
        assert_eq!(*n, 1, "{unit} has {n} calibrations: {per_device:?}");
    }
    let end = converged(&db);
    for key in seen.keys() {
        assert!(end.contains_key(key), "converged {key} lost at the end");
    }
    assert!(
        end.len() >= 2,
        "too few converged units to mean anything: {end:?}"
    );
    if let Some(integrity) = sqlite3(&db, "PRAGMA integrity_check") {
        assert_eq!(integrity, [["ok"]]);
        let n = sqlite3(&db, "SELECT count(*) FROM calibrations").expect("count");
        assert_eq!(n[0][0], per_device.values().sum::<usize>().to_string());
    }
}

/// A unit's session from the simulator, as `t,x,y,z` lines with its clock from `t0_s`; its
/// truth written to `truth` (for `compare`).
fn sim_unit(seed: u64, t0_s: f64, truth: &Path) -> (Vec<u8>, f64) {
    use accelcal::simulate::{script::ScriptSpec, SimConfig, Simulator};
    let mut s = Simulator::new(SimConfig {
        seed,
        script: ScriptSpec::Spread {
            poses: 26,
            hold_s: 3.0,
        },
        ..SimConfig::default()
    })
    .expect("simulator");
    let doc = ParamsDoc::from_params(&s.truth().params, s.truth().g, "standard gravity");
    std::fs::write(truth, doc.to_json()).expect("truth");
    let (mut bytes, mut end) = (Vec::new(), t0_s);
    while let Some(c) = s.next_chunk() {
        if let Some(smp) = c.sample {
            end = t0_s + smp.t_s;
            bytes.extend(accelcal::simulate::encode::text_line(Some(end), smp.raw, 4));
        }
    }
    (bytes, end)
}

#[test]
fn rig_three_units_without_identities_are_told_apart_by_their_poses() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let cfg = rig_config(d.path(), &link, "exclusive = false");
    let text = std::fs::read_to_string(&cfg).expect("config");
    let text: String = text
        .lines()
        .filter(|l| !l.starts_with("id_line"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&cfg, text).expect("config without id_line");
    let truths: Vec<PathBuf> = (0..3)
        .map(|k| d.path().join(format!("truth-{k}.json")))
        .collect();
    let (u1, _) = sim_unit(11, 0.0, &truths[0]);
    let (u2, end2) = sim_unit(12, 0.0, &truths[1]);
    let (u3, _) = sim_unit(13, end2 + 2.0, &truths[2]);

    let mut dev = Device::plug(&link);
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    let drain = |dev: &Device| eventually("the pty drained", T, || dev.drained().then_some(()));
    // Unit 1, then unplugged; unit 2 on the replugged link (a swap after a disconnect), then
    // unit 3 straight after it on the same link (a swap without one).
    dev.write(&u1);
    drain(&dev);
    drop(dev);
    c.wait("disconnected after unit 1", T, |v| {
        is_event(v, "status") && connection(v).starts_with("disconnected")
    });
    let mut dev = Device::plug(&link);
    dev.write(&u2);
    dev.write(&u3);
    drain(&dev);
    drop(dev);
    c.wait("the second device change", T, |v| {
        is_event(v, "device_changed") && v["reason"].as_str().unwrap_or("").contains("without")
    });
    c.wait("disconnected after unit 3", T, |v| {
        is_event(v, "status") && connection(v).starts_with("disconnected")
    });
    assert!(daemon.stop().success());

    let changes: Vec<&Value> = c
        .seen
        .iter()
        .filter(|v| is_event(v, "device_changed"))
        .collect();
    assert_eq!(changes.len(), 2, "{changes:?}");
    assert!(
        changes[0]["reason"]
            .as_str()
            .is_some_and(|r| r.contains("after a disconnect")),
        "{}",
        changes[0]
    );
    let devices: Vec<String> = std::iter::once(changes[0]["from"].as_str().unwrap_or(""))
        .chain(changes.iter().map(|v| v["to"].as_str().unwrap_or("")))
        .map(str::to_string)
        .collect();
    assert!(
        devices[1] != devices[0] && devices[2] != devices[1],
        "{devices:?}"
    );
    let truth_docs: Vec<ParamsDoc> = truths
        .iter()
        .map(|p| ParamsDoc::load(p).expect("truth"))
        .collect();
    // No published fit ever mixed two units: each is within 4 σ of its own unit's truth.
    let mut fits = 0;
    for v in c.seen.iter().filter(|v| is_event(v, "fit")) {
        let dev = v["device"].as_str().unwrap_or("");
        let k = devices.iter().position(|x| x == dev).expect("a known unit");
        let doc: ParamsDoc = serde_json::from_value(v["params"].clone()).expect("document");
        within(&doc, &truth_docs[k], 4.0).unwrap_or_else(|e| panic!("fit of unit {k}: {e}"));
        fits += 1;
    }
    assert!(fits >= 30, "{fits} fits");
    // Three rows, each unit's own document within 4 σ, and `compare` agrees.
    let db = d.path().join("archive.sqlite");
    let rows = archive_rows(&db);
    assert_eq!(rows.len(), 3, "{rows:?}");
    for (k, r) in rows.iter().enumerate() {
        assert_eq!(r.record.device, devices[k]);
        let doc: ParamsDoc = serde_json::from_str(&r.record.document).expect("document");
        within(&doc, &truth_docs[k], 4.0).unwrap_or_else(|e| panic!("row {k}: {e}"));
        let own = d.path().join("units").join(format!(
            "{}.json",
            accelcal::identity::file_stem(&devices[k])
        ));
        let (code, out, err) = accelcal(&["compare", path_str(&truths[k]), path_str(&own)]);
        assert_eq!(code, 0, "unit {k}: {out}{err}");
        assert!(out.contains("within 4 σ"), "unit {k}: {out}");
    }
    assert!(rows[0].record.finished_utc.is_some() && rows[1].record.finished_utc.is_some());
}

#[test]
fn rig_an_identity_line_over_the_limit_is_said_and_its_unit_calibrated_apart() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let cfg = rig_config(d.path(), &link, "exclusive = false");
    let mut dev = Device::plug(&link);
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    let mut g = Gen::new(31, 200.0);
    let dirs = directions();
    let mut bytes = b"# id: U-0001\n".to_vec();
    g.session(&dirs[..4], &mut bytes);
    // A second unit whose firmware prints its identity with a long build string.
    let long = format!("# id: U-0002-{}\r\n", "b".repeat(300));
    bytes.extend_from_slice(long.as_bytes());
    g.session(&dirs[4..8], &mut bytes);
    dev.write(&bytes);
    eventually("the pty drained", T, || dev.drained().then_some(()));
    let changed = c.wait("the unreadable unit", T, |v| {
        is_event(v, "device_changed")
            && v["to"]
                .as_str()
                .is_some_and(|s| s.starts_with("unreadable-id-"))
    });
    assert_eq!(changed["from"], "U-0001", "{changed}");
    let reason = changed["reason"].as_str().unwrap_or("");
    assert!(
        reason.contains(&format!("{} bytes", long.len() - 2)) && reason.contains("256-byte limit"),
        "{reason}"
    );
    let warning = c.wait("the warning", T, |v| is_event(v, "warning"));
    assert_eq!(warning["what"], "id_line_too_long", "{warning}");
    drop(dev);
    let st = c.wait("disconnected", T, |v| {
        is_event(v, "status") && connection(v).starts_with("disconnected")
    });
    let hints = st["hints"].to_string();
    assert!(
        hints.contains("256-byte limit") && hints.contains("1 such lines"),
        "{st}"
    );
    assert_eq!(st["device"], changed["to"], "{st}");
    let log = daemon.log_text();
    assert!(log.contains("256-byte limit"), "{log}");
    assert!(daemon.stop().success());
}
