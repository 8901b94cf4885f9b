//! A lab beyond one machine, with real parts on loopback: a site's mosquitto bridged to a
//! central one by the shipped `config/mosquitto-site-bridge.conf`, two `accelcal collect`
//! processes sharing one subscription (`--share-group`) into one real PostgreSQL, and
//! lightweight rigs publishing a unit each, at the site and directly at the centre. A
//! collector and the site broker are killed with SIGKILL mid-run; every unit is still
//! archived exactly once.

use crate::common;

use crate::lab_rig;

use accelcal::params_doc::ParamsDoc;
use common::broker::Broker;
use common::pg::{Postgres, PASSWORD};
use common::*;
use lab_rig::{LabRig, Published};
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

const T: Duration = Duration::from_secs(90);

/// `accelcal collect` into PostgreSQL as a child, its log in a file; killed when dropped.
struct Collector {
    child: Child,
    log: PathBuf,
}

impl Collector {
    fn start(dir: &Path, broker: &Broker, archive: &str, id: &str, run: usize) -> Collector {
        let log = dir.join(format!("{id}.{run}.log"));
        let child = Command::new(BIN)
            .args(["collect", "--broker", &broker.url(), "--archive", archive])
            .args(["--share-group", "lab", "--client-id", id])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).expect("log"))
            .spawn()
            .expect("spawn collector");
        let c = Collector { child, log };
        eventually("the collector's connection", T, || {
            c.log_text().contains("INFO connected").then_some(())
        });
        c
    }

    fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    fn archived(&self) -> usize {
        self.log_text().matches("INFO archived").count()
    }

    fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Collector {
    fn drop(&mut self) {
        self.kill();
    }
}

/// The shipped bridge configuration for `site`, pointed at the centre on loopback.
fn bridge_conf(site: &str, centre_port: u16) -> String {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/mosquitto-site-bridge.conf");
    std::fs::read_to_string(shipped)
        .expect("config/mosquitto-site-bridge.conf")
        .replace("centre.lab:1883", &format!("127.0.0.1:{centre_port}"))
        .replace("SITE", site)
}

fn a_document() -> ParamsDoc {
    let mut doc = ParamsDoc::from_params(&truth(), 9.80665, "standard gravity");
    doc.poses = 26;
    doc
}

/// Rows in the archive, and distinct keys (-1 while the table is not there yet).
fn counts(pg: &Postgres) -> (i64, i64) {
    (
        pg.count("lab", "SELECT count(*) FROM calibrations"),
        pg.count("lab", "SELECT count(DISTINCT key) FROM calibrations"),
    )
}

fn rows_at_least(pg: &Postgres, n: i64, what: &str) {
    eventually(what, T, || (counts(pg).0 >= n).then_some(()));
}

#[test]
fn lab_bridged_site_two_shared_collectors_postgres_every_unit_once_through_kills() {
    let Some(pg) = Postgres::start(&[("fsync", "off")]) else {
        return;
    };
    let url = pg.create_db("lab");
    let d = tempdir();
    let Some(centre) = Broker::start(&d.path().join("centre")) else {
        return;
    };
    let Some(mut site) = Broker::reserve(&d.path().join("site")) else {
        return;
    };
    let conf = site.dir.join("mosquitto.conf");
    let mut text = std::fs::read_to_string(&conf).expect("site conf");
    text.push_str(&bridge_conf("north", centre.port));
    std::fs::write(&conf, text).expect("site conf");
    site.up();
    eventually("the bridge at the centre", T, || {
        centre
            .log_text()
            .contains("as accelcal-bridge-north")
            .then_some(())
    });

    let mut c1 = Collector::start(d.path(), &centre, &url, "lab-c1", 0);
    let c2 = Collector::start(d.path(), &centre, &url, "lab-c2", 0);

    // 70 rigs at the site (through the bridge), 30 at the centre itself, under another site
    // with the same rig names: their topics and rows must stay apart. Seeded start times
    // spread over 3 s.
    let doc = a_document();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(30);
    let mut rigs = Vec::new();
    for i in 0..70 {
        let delay = Duration::from_secs_f64(rng.random_range(0.0..3.0));
        rigs.push(LabRig::new("north", i, site.port, &doc, delay));
    }
    for i in 0..30 {
        let delay = Duration::from_secs_f64(rng.random_range(0.0..3.0));
        rigs.push(LabRig::new("south", i, centre.port, &doc, delay));
    }
    let n = rigs.len() as i64;
    let keys: Vec<String> = rigs.iter().map(|r| r.key.clone()).collect();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let published: Published = Default::default();
    let tasks: Vec<_> = rigs
        .into_iter()
        .map(|r| rt.spawn(r.run(published.clone(), stop_rx.clone())))
        .collect();

    // Mid-run: one collector killed; the other goes on archiving.
    rows_at_least(&pg, 8, "the first units archived");
    c1.kill();
    assert!(counts(&pg).0 < n / 2, "the collector is killed mid-run");
    let before = counts(&pg).0;
    rows_at_least(&pg, before + 5, "the surviving collector archiving alone");
    assert!(c2.archived() > 0, "{}", c2.log_text());

    // Then the site broker, killed and started again (what it had not saved is gone): its
    // rigs reconnect and publish again, the bridge reconnects to the centre.
    let at_site_kill = counts(&pg).0;
    site.kill();
    assert!(at_site_kill < n, "the site broker is killed mid-run");
    site.up();
    // The dead collector comes back, as its service manager restarts it: what the broker
    // kept for its session (its share while it was away) is delivered now.
    let c1 = Collector::start(d.path(), &centre, &url, "lab-c1", 1);
    let end = std::time::Instant::now() + T;
    while counts(&pg).0 < n {
        if std::time::Instant::now() > end {
            let stored: Vec<String> = pg
                .client("lab")
                .query("SELECT key FROM calibrations", &[])
                .map(|r| r.iter().map(|r| r.get(0)).collect())
                .unwrap_or_default();
            let missing: Vec<&String> = keys.iter().filter(|k| !stored.contains(k)).collect();
            let keep = d.path().to_path_buf();
            std::mem::forget(d);
            panic!(
                "timed out: {} of {n} rows; missing {missing:?}; c1 archived {}, c2 {}; logs in {}",
                stored.len(),
                c1.archived(),
                c2.archived(),
                keep.display()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }

    // Exactly once, each unit by its own key; the collectors may have seen some twice.
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(counts(&pg), (n, n), "one row per unit");
    let mut stored: Vec<String> = pg
        .client("lab")
        .query("SELECT key FROM calibrations ORDER BY key", &[])
        .expect("keys")
        .iter()
        .map(|r| r.get(0))
        .collect();
    let mut want = keys.clone();
    want.sort();
    stored.sort();
    assert_eq!(stored, want);
    assert_eq!(
        pg.count("lab", "SELECT count(*) FROM devices"),
        n,
        "the devices view"
    );
    let seen = c1.archived() + c2.archived();
    assert!(seen >= n as usize, "archived lines {seen}");

    // The site's retained documents reached the centre.
    let retained = centre
        .sub_one("accelcal/v1/north/rig-0007/params", Duration::from_secs(5))
        .expect("a site's retained envelope at the centre");
    assert!(retained.contains("U-north-0007"), "{retained}");

    // `results` reads the same archive, and never shows the password.
    let o = Command::new(BIN)
        .args(["results", "--archive", &url, "--json"])
        .output()
        .expect("results");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    assert_eq!(v.as_array().map(Vec::len), Some(n as usize));
    for text in [
        String::from_utf8_lossy(&o.stderr).to_string(),
        c1.log_text(),
        c2.log_text(),
    ] {
        assert!(!text.contains(PASSWORD), "the password shown: {text}");
    }

    stop_tx.send_replace(true);
    rt.block_on(async {
        for t in tasks {
            let _ = tokio::time::timeout(Duration::from_secs(5), t).await;
        }
    });
    drop(site);
}
