//! The daemon as a black box: the real binary, a pty for the port, a real Unix socket, a real
//! file system in a temp dir. Waits are on events (socket lines, file contents), bounded.

mod common;

use accelcal::params_doc::ParamsDoc;
use common::*;
use std::path::Path;
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(20);

/// Each of the 9 parameters within `k` of its σ from the truth.
fn assert_within(doc: &ParamsDoc, k: f64) {
    let t = truth().to_array();
    let p = doc.params().to_array();
    let s = doc.sigma.expect("a fit has σ").to_array();
    for i in 0..9 {
        let z = (p[i] - t[i]).abs() / s[i];
        assert!(
            z <= k,
            "{}: {} vs truth {} is {z:.1} σ (σ = {})",
            accelcal::model::Params::NAMES[i],
            p[i],
            t[i],
            s[i]
        );
    }
}

fn load_params(path: &Path) -> ParamsDoc {
    ParamsDoc::load(path).expect("parameters file parses")
}

fn wait_connected(c: &mut Client) {
    c.wait("connected status", T, |v| {
        is_event(v, "status") && connection(v).starts_with("connected")
    });
}

#[test]
fn daemon_end_to_end_converges_and_streams_events() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let mut dev = Device::plug(&link);
    let cfg = config(d.path(), &link, "");
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    wait_connected(&mut c);

    let dirs = directions();
    let mut bytes = Vec::new();
    Gen::new(1, 200.0).session(&dirs, &mut bytes);
    dev.write(&bytes);

    let fit = c.wait("fit with every pose", T, |v| {
        is_event(v, "fit") && v["params"]["poses"].as_u64() == Some(dirs.len() as u64)
    });
    assert!(c.count("pose") >= dirs.len(), "pose events");
    let file = eventually("parameters file with every pose", T, || {
        let doc = ParamsDoc::load(&d.path().join("params.json")).ok()?;
        (doc.poses == dirs.len()).then_some(doc)
    });
    assert_eq!(
        serde_json::to_value(&file).expect("json"),
        fit["params"],
        "file = last fit event"
    );
    assert_within(&file, 4.0);
    assert_eq!(state_poses(&d.path().join("state.json")), Some(dirs.len()));
    let st = daemon.stop();
    assert!(st.success(), "exit status {st:?}");
    assert!(!d.path().join("events.sock").exists(), "socket removed");
}

#[test]
fn daemon_survives_unplug_replug_without_losing_poses() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let mut dev = Some(Device::plug(&link));
    let cfg = config(d.path(), &link, "");
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    wait_connected(&mut c);

    let dirs = directions();
    let mut gen = Gen::new(2, 200.0);
    let mut all = Vec::new();
    let groups: Vec<&[[f64; 3]]> = dirs.chunks(7).collect();
    let mut expected = 0;
    for (gi, g) in groups.iter().enumerate() {
        let mut bytes = Vec::new();
        gen.session(g, &mut bytes);
        all.extend_from_slice(&bytes);
        if let Some(dv) = dev.as_mut() {
            dv.write(&bytes);
        }
        expected += g.len();
        c.wait("the group's poses", T, |v| {
            is_set_change(v) && v["poses"].as_u64() == Some(expected as u64)
        });
        if gi + 1 == groups.len() {
            break;
        }
        // Unplug: the master closes, the path dangles.
        drop(dev.take());
        c.wait("disconnected status", T, |v| {
            is_event(v, "status") && connection(v).starts_with("disconnected since")
        });
        // Away for a while (the daemon backs off to its cap meanwhile).
        std::thread::sleep(Duration::from_millis(1200));
        dev = Some(Device::plug(&link));
        let back = Instant::now();
        wait_connected(&mut c);
        let took = back.elapsed();
        assert!(took < Duration::from_millis(1300), "reconnect took {took:?}");
        assert_eq!(state_poses(&d.path().join("state.json")), Some(expected));
    }
    let fit = c.wait("final fit", T, |v| {
        is_event(v, "fit") && v["params"]["poses"].as_u64() == Some(dirs.len() as u64)
    });
    let live: ParamsDoc = serde_json::from_value(fit["params"].clone()).expect("doc");

    // The same bytes without unplugs, through the core in-process.
    let config = accelcal::config::Config::load(&cfg).expect("config");
    let mut core = accelcal::pipeline::Core::new(config.core_config());
    core.feed(&all);
    core.finish();
    let reference = core.fit_event().expect("reference fit").params.clone();
    assert_eq!(reference.poses, live.poses);
    let (a, b) = (live.params().to_array(), reference.params().to_array());
    let s = reference.sigma.expect("σ").to_array();
    for i in 0..9 {
        assert!(
            (a[i] - b[i]).abs() <= s[i],
            "{}: {} with unplugs vs {} without (σ {})",
            accelcal::model::Params::NAMES[i],
            a[i],
            b[i],
            s[i]
        );
    }
    assert_within(&live, 4.0);
    assert!(daemon.log_text().contains("disconnected"), "logged");
    assert!(daemon.stop().success());
}
