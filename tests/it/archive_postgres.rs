//! The PostgreSQL archive against a real server (a throwaway cluster on loopback): the same
//! calls give the same rows as SQLite, the migrations run once however many openers race on
//! an empty database, a newer schema is refused, and a refused connection says why without
//! showing the password.

use crate::common;

// The lab's lightweight rig: here only its envelope.
use crate::lab_rig;

use accelcal::archive::{Archive, Filter, Location, PgUrl, Record, Row};
use accelcal::params_doc::{DocState, ParamsDoc};
use accelcal::publish::outbox::Entry;
use common::pg::{Postgres, PASSWORD};
use common::BIN;
use std::process::Command;

fn doc(state: DocState, poses: usize) -> ParamsDoc {
    ParamsDoc {
        state: Some(state),
        poses,
        rms_residual: Some(0.003),
        ..ParamsDoc::default()
    }
}

fn pg_archive(pg: &Postgres, db: &str) -> Archive {
    let url = PgUrl::parse(&pg.create_db(db)).expect("url");
    Archive::connect(&Location::Postgres(url))
        .expect("connect")
        .0
}

/// An outbox entry closed with two poses (one rejected by its fit) and a refusal.
fn closed_entry() -> Entry {
    let pose = |i: f64| {
        serde_json::json!({"mean": [i, 2.0, 3.0], "var": [0.1, 0.2, 0.3], "n": 200,
                           "t_start_s": i, "t_end_s": i + 1.5, "temp_c": 24.5,
                           "tilt_cov": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]})
    };
    let mut d = doc(DocState::Calibrating, 2);
    d.rejected = vec![accelcal::params_doc::Rejected {
        pose: 1,
        reason: "an outlier".into(),
    }];
    serde_json::from_value(serde_json::json!({
        "key": "u3@t2#3", "device": "u3", "rig": "rig", "started_utc": "2026-12-15T08:00:00Z",
        "updated_utc": "2026-12-15T08:02:00Z", "version": 4, "doc_version": 2,
        "document": d, "finished_utc": "2026-12-15T08:03:00Z", "reason": "device changed",
        "refusal": {"reason": "too few poses", "missing": ["+X"]},
        "poses": [pose(1.0), pose(5.0)], "pose_count": 2
    }))
    .expect("entry")
}

/// A stored pose as compared: index, status, mean, samples.
type PoseKey = (i64, String, [f64; 3], i64);

/// The archive's life as the daemon and the collector use it, on either engine.
fn exercise(a: &mut Archive) -> (Vec<Row>, Vec<PoseKey>) {
    let t0 = "2026-12-13T12:00:00Z";
    let rec = |d: &ParamsDoc| Record::from_doc("u1@t0#1", "u1", "rig", t0, t0, d);
    let id = a
        .upsert(&rec(&doc(DocState::Calibrating, 12)))
        .expect("insert");
    assert_eq!(
        a.upsert(&rec(&doc(DocState::Converged, 14)))
            .expect("again"),
        id
    );
    a.upsert(&rec(&doc(DocState::Calibrating, 15)))
        .expect("worse");
    a.close("u1@t0#1", "2026-12-13T12:05:00Z", "next unit")
        .expect("close");
    a.upsert(&rec(&doc(DocState::Converged, 20)))
        .expect("after close");
    let r2 = Record::from_doc(
        "u2@t1#2",
        "u2",
        "rig",
        "2026-12-14T08:00:00Z",
        t0,
        &doc(DocState::Calibrating, 11),
    );
    // A batch with a redelivery inside it: one row.
    a.upsert_batch(&[r2.clone(), r2.clone()]).expect("batch");
    a.close("u2@t1#2", "2026-12-14T08:01:00Z", "device changed to u3")
        .expect("close");
    let e = closed_entry();
    let id3 = a.store(&e).expect("store");
    assert_eq!(a.store(&e).expect("store again"), id3, "idempotent");
    let rows = a.list(&Filter::default()).expect("list");
    assert_eq!(
        a.get(id).expect("get").record.poses,
        14,
        "a finished row is not reopened"
    );
    let since = Filter {
        device: None,
        since_utc: Some("2026-12-14".into()),
    };
    assert_eq!(a.list(&since).expect("since").len(), 2);
    let by_device = Filter {
        device: Some("u3".into()),
        since_utc: None,
    };
    assert_eq!(a.list(&by_device).expect("device").len(), 1);
    let poses = a
        .poses_of("u3@t2#3")
        .expect("poses")
        .into_iter()
        .map(|p| (p.index, p.status, p.mean, p.n))
        .collect();
    (rows, poses)
}

#[test]
fn archive_postgres_gives_the_rows_sqlite_gives() {
    let Some(pg) = Postgres::start(&[("fsync", "off")]) else {
        return;
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let mut lite = Archive::open(&dir.path().join("a.sqlite")).expect("sqlite");
    let mut post = pg_archive(&pg, "parity");
    assert_eq!(
        post.schema_version().expect("version"),
        lite.schema_version().expect("version")
    );
    let (lite_rows, lite_poses) = exercise(&mut lite);
    let (post_rows, post_poses) = exercise(&mut post);
    let records = |rows: Vec<Row>| rows.into_iter().map(|r| r.record).collect::<Vec<_>>();
    assert_eq!(records(post_rows), records(lite_rows));
    assert_eq!(post_poses, lite_poses);
    assert_eq!(post_poses.len(), 2);
    assert_eq!(post_poses[1].1, "rejected");
    let refusal: Option<String> = pg
        .client("parity")
        .query_one(
            "SELECT refusal FROM calibrations WHERE key = 'u3@t2#3'",
            &[],
        )
        .expect("refusal")
        .get(0);
    assert!(refusal.is_some_and(|r| r.contains("too few poses")));
    assert_eq!(pg.count("parity", "SELECT count(*) FROM devices"), 3);
}

#[test]
fn archive_postgres_migrates_once_under_racing_openers_and_refuses_a_newer_schema() {
    let Some(pg) = Postgres::start(&[("fsync", "off")]) else {
        return;
    };
    let url = pg.create_db("race");
    let openers: Vec<_> = (0..4)
        .map(|_| {
            let url = url.clone();
            std::thread::spawn(move || {
                let loc = Location::parse(&url).expect("url");
                Archive::connect(&loc)
                    .map(|(a, _)| a.schema_version().ok())
                    .map_err(|e| e.to_string())
            })
        })
        .collect();
    for o in openers {
        let v = o.join().expect("opener").expect("connect");
        assert_eq!(
            v,
            Some(accelcal::archive::schema::POSTGRES_MIGRATIONS.len() as i64)
        );
    }
    assert_eq!(pg.count("race", "SELECT count(*) FROM accelcal_schema"), 1);
    pg.client("race")
        .batch_execute("UPDATE accelcal_schema SET version = 99")
        .expect("bump");
    let e = Archive::connect(&Location::parse(&url).expect("url"))
        .err()
        .expect("newer")
        .to_string();
    assert!(e.contains("schema version 99"), "{e}");
    assert!(!e.contains(PASSWORD), "{e}");
}

#[test]
fn archive_postgres_refused_connections_say_why_without_the_password() {
    let Some(pg) = Postgres::start(&[("fsync", "off")]) else {
        return;
    };
    pg.create_db("lab");
    let wrong = format!(
        "postgres://accelcal:wrong-{PASSWORD}@127.0.0.1:{}/lab",
        pg.port
    );
    let nodb = pg.url("nosuchdb");
    for (url, why) in [
        (wrong.as_str(), "password authentication failed"),
        (nodb.as_str(), "does not exist"),
    ] {
        let o = Command::new(BIN)
            .args(["results", "--archive", url])
            .output()
            .expect("results");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{err}");
        assert!(err.starts_with("accelcal: ") && err.contains(why), "{err}");
        assert!(err.contains("check the URL"), "what to do: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(!err.contains(PASSWORD), "the password shown: {err}");
        let o = Command::new(BIN)
            .args([
                "collect",
                "--broker",
                "mqtt://127.0.0.1:1",
                "--archive",
                url,
            ])
            .output()
            .expect("collect");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(why), "{err}");
        assert!(!err.contains(PASSWORD), "the password shown: {err}");
    }
    // The password from a file instead of the URL.
    let dir = tempfile::tempdir().expect("tempdir");
    let pw = dir.path().join("pw");
    std::fs::write(&pw, format!("{PASSWORD}\n")).expect("pw");
    let bare = format!("postgres://accelcal@127.0.0.1:{}/lab", pg.port);
    let o = Command::new(BIN)
        .args([
            "collect",
            "--broker",
            "mqtt://127.0.0.1:1",
            "--archive",
            &bare,
        ])
        .arg("--archive-password-file")
        .arg(&pw)
        .stdin(std::process::Stdio::null())
        .spawn()
        .and_then(|mut c| {
            // Connected to the archive: the collector goes on to the (absent) broker.
            let t = std::time::Instant::now();
            while pg.count("lab", "SELECT count(*) FROM accelcal_schema") != 1
                && t.elapsed() < std::time::Duration::from_secs(30)
            {
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            let _ = c.kill();
            c.wait_with_output()
        })
        .expect("collect");
    let _ = o;
    assert_eq!(pg.count("lab", "SELECT count(*) FROM accelcal_schema"), 1);
}

#[test]
fn archive_postgres_a_rig_daemon_keeps_its_units_there() {
    let Some(pg) = Postgres::start(&[("fsync", "off")]) else {
        return;
    };
    pg.create_db("rig");
    let d = common::tempdir();
    std::fs::write(d.path().join("pg-password"), format!("{PASSWORD}\n")).expect("pw");
    let link = d.path().join("ttyACM0");
    let cfg = common::config(
        d.path(),
        &link,
        "id_line = \"^# id: (\\\\S+)\"",
        "dir = \"units\"",
    );
    let table = format!(
        "\n[archive]\nurl = \"postgres://accelcal@127.0.0.1:{}/rig\"\npassword_file = \"pg-password\"\nrig = \"bench-1\"\n",
        pg.port
    );
    let mut text = std::fs::read_to_string(&cfg).expect("config");
    text.push_str(&table);
    std::fs::write(&cfg, text).expect("config");
    let daemon = common::Daemon::start(&cfg, &[]);
    // Two units: the first is closed by the second's arrival, with its poses.
    common::sim_unit(&link, "U-A", 41);
    common::sim_unit(&link, "U-B", 42);
    let url = pg.url("rig");
    let loc = Location::parse(&url).expect("url");
    let rows = common::eventually(
        "both units in PostgreSQL",
        std::time::Duration::from_secs(60),
        || {
            let a = Archive::connect_existing(&loc).ok()?;
            let rows = a.list(&Filter::default()).ok()?;
            (rows.len() == 2 && rows.iter().any(|r| r.record.finished_utc.is_some()))
                .then_some(rows)
        },
    );
    let first = rows.iter().find(|r| r.record.device == "U-A").expect("U-A");
    assert_eq!(first.record.rig, "bench-1");
    assert!(
        first.record.finished_utc.is_some(),
        "closed by the next unit"
    );
    let a = Archive::connect_existing(&loc).expect("archive");
    let poses = common::eventually("U-A's poses", std::time::Duration::from_secs(30), || {
        let p = a.poses_of(&first.record.key).ok()?;
        (!p.is_empty()).then_some(p)
    });
    assert_eq!(poses.len() as i64, first.record.poses);
    assert!(rows.iter().any(|r| r.record.device == "U-B"));
    assert!(
        !daemon.log_text().contains(PASSWORD),
        "{}",
        daemon.log_text()
    );
}

/// `accelcal collect` into `url`, its log in `dir/collect.N.log`, once it is connected.
fn collector(
    dir: &std::path::Path,
    broker: &str,
    url: &str,
    n: usize,
) -> (std::process::Child, std::path::PathBuf) {
    let log = dir.join(format!("collect.{n}.log"));
    let child = Command::new(BIN)
        .args(["collect", "--broker", broker, "--archive", url])
        .stdin(std::process::Stdio::null())
        .stderr(std::fs::File::create(&log).expect("log"))
        .spawn()
        .expect("collect");
    common::eventually(
        "the collector connected",
        std::time::Duration::from_secs(60),
        || {
            std::fs::read_to_string(&log)
                .ok()?
                .contains("INFO connected")
                .then_some(())
        },
    );
    (child, log)
}

#[test]
fn archive_postgres_collector_retries_while_the_server_is_away_and_acks_only_what_it_stored() {
    let Some(mut pg) = Postgres::start(&[("fsync", "off")]) else {
        return;
    };
    let url = pg.create_db("lab");
    let d = common::tempdir();
    let Some(broker) = common::broker::Broker::start(d.path()) else {
        return;
    };
    let t = std::time::Duration::from_secs(60);
    let doc = ParamsDoc::from_params(&common::truth(), 9.80665, "standard gravity");
    let unit = |i: usize| lab_rig::LabRig::new("lab", i, broker.port, &doc, Default::default());
    let publish = |i: usize| {
        let u = unit(i);
        // Not retained: only a redelivery of an unacknowledged message can bring it back.
        broker.publish(
            &format!("accelcal/v1/lab/{}/params", u.rig),
            &u.envelope(),
            false,
        );
        u.key
    };
    let rows = |pg: &Postgres| pg.count("lab", "SELECT count(*) FROM calibrations");
    let (mut c, log) = collector(d.path(), &broker.url(), &url, 0);
    let log_text = |p: &std::path::Path| std::fs::read_to_string(p).unwrap_or_default();
    publish(0);
    common::eventually("the first row", t, || (rows(&pg) == 1).then_some(()));

    // The server away: the commit fails, is retried, and lands when the server is back.
    pg.down();
    publish(1);
    common::eventually("the failed commit said", t, || {
        log_text(&log)
            .contains("not stored; retrying")
            .then_some(())
    });
    pg.up();
    common::eventually("the retried commit", t, || (rows(&pg) == 2).then_some(()));
    assert!(
        log_text(&log).contains("stored after retrying"),
        "{}",
        log_text(&log)
    );

    // Away again, and the collector killed meanwhile: nothing was acknowledged, so the broker
    // delivers the message again to the next run.
    pg.down();
    let key = publish(2);
    common::eventually("the second failed commit said", t, || {
        (log_text(&log).matches("not stored; retrying").count() >= 2).then_some(())
    });
    let _ = c.kill();
    let _ = c.wait();
    pg.up();
    let (mut c, log) = collector(d.path(), &broker.url(), &url, 1);
    common::eventually("the redelivered unit", t, || (rows(&pg) == 3).then_some(()));
    let keys = pg.count(
        "lab",
        &format!("SELECT count(*) FROM calibrations WHERE key = '{key}'"),
    );
    assert_eq!(keys, 1);
    for text in [log_text(&log), log_text(&d.path().join("collect.0.log"))] {
        assert!(!text.contains(PASSWORD), "the password shown: {text}");
    }
    let _ = c.kill();
    let _ = c.wait();
}
