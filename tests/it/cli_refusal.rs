//! `accelcal fit` on a log that cannot calibrate: one line saying why and what to do, and
//! with `--json` a refusal document on stdout; exit 1 either way.

use accelcal::simulate::encode::Format;
use accelcal::simulate::script::{HoldSpec, ScriptSpec, SETTLE_S};
use accelcal::simulate::{SimConfig, Simulator};
use std::process::Command;

/// A log without a time column: one long hold, then eleven of 0.4 s of stillness.
fn short_holds_log(dir: &std::path::Path) -> std::path::PathBuf {
    let ups = [
        [0.0, 0.0, 1.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [-1.0, 0.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, -1.0],
    ];
    let holds: Vec<HoldSpec> = (0..12)
        .map(|i| HoldSpec {
            up: ups[i % 6],
            hold_s: if i == 0 { 6.0 } else { SETTLE_S + 0.4 },
        })
        .collect();
    let mut s = Simulator::new(SimConfig {
        seed: 5,
        format: Format::TextNotime,
        script: ScriptSpec::Listed(holds),
        ..SimConfig::default()
    })
    .unwrap();
    let mut bytes = Vec::new();
    while let Some(c) = s.next_chunk() {
        bytes.extend_from_slice(&c.bytes);
    }
    let p = dir.join("short.csv");
    std::fs::write(&p, bytes).unwrap();
    p
}

fn fit(args: &[&str]) -> (i32, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_accelcal"))
        .arg("fit")
        .args(args)
        .output()
        .unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn short_holds_are_refused_with_the_reason_and_the_assumed_rate() {
    let dir = tempfile::tempdir().unwrap();
    let log = short_holds_log(dir.path());
    let path = log.to_str().unwrap();
    let (code, _, err) = fit(&[path, "--columns", "x,y,z"]);
    assert_eq!(code, 1, "{err}");
    let line = err
        .lines()
        .find(|l| l.contains("cannot calibrate"))
        .unwrap_or_else(|| panic!("{err}"));
    assert_eq!(
        line,
        format!(
            "accelcal: {path}: cannot calibrate: 1 usable pose of the 10 needed for a first fit: \
             add 9 more in new orientations, first with +X, −X, +Y, −Y and −Z up \
             (no pose within 60° of them yet); \
             11 holds were shorter than 1.0 s of stillness; \
             hold each orientation longer, or pass --min-hold-s below 1.0; assumed 100 Hz; pass --rate"
        )
    );

    let (code, out, _) = fit(&[path, "--columns", "x,y,z", "--json"]);
    assert_eq!(code, 1);
    let doc: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(doc["refused"], true);
    assert_eq!(doc["poses"], 1);
    assert_eq!(doc["discarded_holds"]["too_short"], 11);
    assert_eq!(doc["assumed_rate_hz"], 100.0);
    assert_eq!(doc["missing"].as_array().unwrap().len(), 5);

    // With the rate given and a shorter minimum, the same log says something else.
    let (code, out, _) = fit(&[
        path,
        "--columns",
        "x,y,z",
        "--rate",
        "100",
        "--min-hold-s",
        "0.3",
        "--json",
    ]);
    assert_eq!(code, 1);
    let doc: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(doc["assumed_rate_hz"], serde_json::Value::Null);
    assert!(doc["poses"].as_u64().unwrap() > 1, "{doc}");
}
