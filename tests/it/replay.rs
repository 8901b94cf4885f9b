//! The same bytes give bit-identical parameters through `accelcal fit` on a file and through
//! the daemon reading them live from a pseudo-terminal.

use crate::common;

use accelcal::simulate::device::Units;
use accelcal::simulate::script::ScriptSpec;
use accelcal::simulate::sink::{spawn_pty, Pacing, PtyOptions};
use accelcal::simulate::{SimConfig, Simulator};
use common::{connection, is_event, Client, Daemon};
use std::process::Command;
use std::time::Duration;

#[test]
fn fit_on_a_file_equals_the_daemon_on_a_pty() {
    let dir = common::tempdir();
    let sim = SimConfig {
        seed: 17,
        units: Units::Counts,
        script: ScriptSpec::Spread {
            poses: 16,
            hold_s: 4.0,
        },
        ..SimConfig::default()
    };

    // Offline: the generator's bytes in a file.
    let mut gen = Simulator::new(sim.clone()).expect("sim");
    let mut bytes = Vec::new();
    while let Some(c) = gen.next_chunk() {
        bytes.extend_from_slice(&c.bytes);
    }
    let log = dir.path().join("session.log");
    std::fs::write(&log, &bytes).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_accelcal"))
        .args([
            "fit",
            log.to_str().unwrap(),
            "--columns",
            "t,x,y,z",
            "--min-poses",
            "12",
            "--g",
            "9.80665",
            "--json",
        ])
        .output()
        .expect("run fit");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let offline: serde_json::Value = serde_json::from_slice(&out.stdout).expect("fit --json");

    // Live: the same generator on a pty behind a stable link, read by the daemon.
    let link = dir.path().join("ttyACM0");
    let cfg = common::config(dir.path(), &link, "", "");
    let daemon = Daemon::start(&cfg, &["--fresh"]);
    let mut client = Client::connect(&dir.path().join("events.sock"));
    let device = spawn_pty(
        sim,
        PtyOptions {
            link: Some(link.clone()),
            pacing: Pacing::Fast,
            ..PtyOptions::default()
        },
    )
    .expect("pty");
    // The simulator closes the pty only after the daemon has drained it; the daemon then
    // finalises the last hold and reports the disconnect.
    let report = device.wait().expect("simulator");
    assert!(
        report.drained,
        "the daemon took every byte before the pty closed"
    );
    client.wait(
        "the disconnect after the last byte",
        Duration::from_secs(30),
        |v| is_event(v, "status") && connection(v).starts_with("disconnected") && client_has_fit(v),
    );
    let live: serde_json::Value =
        common::eventually("the final parameters file", Duration::from_secs(10), || {
            let t = std::fs::read(dir.path().join("params.json")).ok()?;
            let v: serde_json::Value = serde_json::from_slice(&t).ok()?;
            (v["poses"] == offline["poses"]).then_some(v)
        });
    assert!(
        offline["offset"].is_array() && offline["sigma"].is_object(),
        "{offline}"
    );
    for key in [
        "offset",
        "scale",
        "angles",
        "matrix",
        "sigma",
        "rms_residual",
        "holdout_relative_error",
    ] {
        assert_eq!(live[key], offline[key], "{key}: live and replay differ");
    }
    drop(daemon);
}

fn client_has_fit(v: &serde_json::Value) -> bool {
    v["poses"].as_u64().unwrap_or(0) >= 12
}
