//! What the commands print, over the real binary: `fit`'s readable TOML and notes, `--json` on
//! every command that prints results, the refusal of logs that are not an accelerometer's, and
//! `replay` waiting for its first client.

use std::io::{BufRead, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_accelcal");

fn run(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(BIN).args(args).output().expect("run accelcal");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A simulated session (known truth, 16 holds) as a text log.
fn sim_log(dir: &Path) -> std::path::PathBuf {
    let log = dir.join("session.csv");
    let (code, _, err) = run(&[
        "simulate",
        "--seed",
        "4",
        "--poses",
        "16",
        "--output",
        log.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    log
}

#[test]
fn output_fit_prints_readable_toml_notes_and_degrees() {
    let d = tempfile::tempdir().unwrap();
    let log = sim_log(d.path());
    let (code, out, err) = run(&["fit", log.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    // stdout is one TOML document (the summary is comments) with the matrix one row per line.
    let t: toml::Table = toml::from_str(&out).unwrap_or_else(|e| panic!("{e}\n{out}"));
    assert_eq!(t["model"].as_str(), Some("seed9"));
    let rows: Vec<&str> = out.lines().filter(|l| l.starts_with("    [")).collect();
    assert_eq!(rows.len(), 3, "{out}");
    assert!(
        rows.iter()
            .all(|r| r.trim_end_matches(',').matches(',').count() == 2),
        "{out}"
    );
    let phi = out
        .lines()
        .find(|l| l.starts_with("phi = "))
        .unwrap_or_else(|| panic!("{out}"));
    let rad: f64 = phi[6..].split_whitespace().next().unwrap().parse().unwrap();
    assert!(
        phi.ends_with(&format!("# {:.6}°", rad.to_degrees())),
        "degrees beside radians: {phi}"
    );
    assert!(out.contains("# angles between the axes: φ(x,y) "), "{out}");
    assert!(out.contains("16 poses used"), "{out}");
    // On success stderr has notes, never the error format.
    assert!(!err.lines().any(|l| l.starts_with("accelcal:")), "{err}");
    assert!(
        err.lines()
            .any(|l| l.starts_with("note: ") && l.contains("read as text")),
        "{err}"
    );
}

/// A gyroscope in raw counts (bias near mid-scale, 27 counts of noise): still at its bias,
/// turned at up to 1 rad/s (≈ 4800 counts) between the holds, as an IMU's second triad logs it.
fn gyro_log(dir: &Path) -> std::path::PathBuf {
    let p = dir.join("gyro.txt");
    let mut f = std::io::BufWriter::new(std::fs::File::create(&p).unwrap());
    let bias = [32786.0, 32429.0, 32499.0];
    let mut t = 0.0;
    let mut k: u64 = 0;
    let mut noise = || {
        // A deterministic, zero-mean jitter of ±27 counts.
        k = k
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((k >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 54.0
    };
    for hold in 0..8 {
        let secs = if hold == 0 { 8.0 } else { 3.0 };
        for _ in 0..(secs * 100.0) as usize {
            let r: Vec<f64> = bias.iter().map(|b| (b + noise()).round()).collect();
            writeln!(f, "{t:.4e} {:.7e} {:.7e} {:.7e}", r[0], r[1], r[2]).unwrap();
            t += 0.01;
        }
        for i in 0..150 {
            let s = (std::f64::consts::PI * i as f64 / 150.0).sin();
            let axis = hold % 3;
            let mut r: Vec<f64> = bias.iter().map(|b| b + noise()).collect();
            r[axis] += 4800.0 * s * if hold % 2 == 0 { 1.0 } else { -1.0 };
            writeln!(
                f,
                "{t:.4e} {:.7e} {:.7e} {:.7e}",
                r[0].round(),
                r[1].round(),
                r[2].round()
            )
            .unwrap();
            t += 0.01;
        }
    }
    p
}

#[test]
fn output_a_gyroscope_log_is_refused_as_not_an_accelerometer() {
    let d = tempfile::tempdir().unwrap();
    let log = gyro_log(d.path());
    let (code, out, err) = run(&["fit", log.to_str().unwrap(), "--json"]);
    assert_eq!(code, 1, "{err}");
    let line = err
        .lines()
        .find(|l| l.contains("cannot calibrate"))
        .unwrap_or_else(|| panic!("{err}"));
    assert!(
        line.contains("cannot calibrate: looks like a gyroscope: near 0 at rest"),
        "{line}"
    );
    assert!(!line.contains("new orientations"), "{line}");
    let doc: serde_json::Value = serde_json::from_str(&out).expect("refusal JSON");
    assert_eq!(doc["refused"], true);
    assert!(doc["not_accelerometer"].is_string(), "{doc}");
}

#[test]
fn output_a_phone_gps_export_is_refused_as_not_an_accelerometer() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("Raw Data.csv");
    let mut s = String::from(
        "\"Time (s)\",\"Latitude (°)\",\"Longitude (°)\",\"Altitude (m)\",\"Altitude WGS84 (m)\",\"Speed (m/s)\",\"Direction (°)\",\"Distance (km)\",\"Horizontal Accuracy (m)\",\"Vertical Accuracy (m)\",\"Satellites\"\n",
    );
    for i in 0..50 {
        s += &format!(
            "{:.9E},5.077860000E1,6.061220000E0,2.100000000E2,2.600000000E2,0.0E0,0.0E0,0.0E0,4.0E0,3.0E0,1.2E1\n",
            i as f64
        );
    }
    std::fs::write(&p, s).unwrap();
    let (code, out, err) = run(&["fit", p.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(out.is_empty(), "{out}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.starts_with(&format!(
            "accelcal: {}: not an accelerometer log: a GPS (location) export",
            p.display()
        )),
        "{err}"
    );
}

#[test]
fn output_check_config_and_simulate_take_json() {
    let d = tempfile::tempdir().unwrap();
    let cfg = d.path().join("rig.toml");
    std::fs::write(
        &cfg,
        "[input]\nport = \"/dev/ttyACM0\"\nformat = \"text\"\ncolumns = \"t,x,y,z\"\n\n[output]\nfile = \"p.json\"\n\n[state]\npath = \"s.json\"\n",
    )
    .unwrap();
    let (code, out, err) = run(&["check-config", cfg.to_str().unwrap(), "--json"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("JSON");
    assert_eq!(v["ok"], true);
    assert_eq!(v["input"], "port:/dev/ttyACM0");
    assert!(v["state"].as_str().unwrap().ends_with("s.json"));
    std::fs::write(
        &cfg,
        "[input]\nport = \"/dev/ttyACM0\"\nformat = \"text\"\ncolumns = \"t,x,y,z\"\nbaud = 0\n\n[output]\nfile = \"p.json\"\n\n[state]\npath = \"s.json\"\n",
    )
    .unwrap();
    let (code, out, err) = run(&["check-config", cfg.to_str().unwrap(), "--json"]);
    assert_eq!(code, 2);
    assert_eq!(err.lines().count(), 1, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("JSON");
    assert_eq!(v["ok"], false);
    assert_eq!(v["error"]["key"], "input.baud");
    assert_eq!(v["error"]["line"], 5);

    let log = d.path().join("s.csv");
    let (code, out, err) = run(&[
        "simulate",
        "--poses",
        "3",
        "--output",
        log.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("JSON summary");
    assert!(v["samples"].as_u64().unwrap() > 100, "{v}");
    assert_eq!(v["interrupted"], false);
    // With the stream on stdout, the summary goes to stderr.
    let o = Command::new(BIN)
        .args(["simulate", "--poses", "2", "--output", "-", "--json"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    let last = err.lines().last().unwrap_or_default();
    let v: serde_json::Value = serde_json::from_str(last).expect("summary on stderr");
    assert!(
        v["bytes"].as_u64().unwrap() as usize == o.stdout.len(),
        "{v}"
    );
}

#[test]
fn output_replay_waits_for_its_first_client_and_reports_json() {
    let d = tempfile::tempdir().unwrap();
    let log = sim_log(d.path());
    let sock = d.path().join("events.sock");
    let child = Command::new(BIN)
        .args([
            "replay",
            log.to_str().unwrap(),
            "--socket",
            sock.to_str().unwrap(),
            "--pace",
            "fast",
            "--json",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Connect late: a fast replay must not have started without us.
    let end = Instant::now() + Duration::from_secs(20);
    while !sock.exists() {
        assert!(Instant::now() < end, "no socket");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(500));
    let s = std::os::unix::net::UnixStream::connect(&sock).unwrap();
    let mut events = Vec::new();
    for line in std::io::BufReader::new(s).lines() {
        let Ok(line) = line else { break };
        let v: serde_json::Value = serde_json::from_str(&line).unwrap();
        events.push(v);
    }
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(events[0]["event"], "hello");
    assert_eq!(events[1]["event"], "status");
    assert_eq!(
        events[1]["poses"], 0,
        "nothing was read before the client came"
    );
    let added = events
        .iter()
        .filter(|e| e["event"] == "pose" && e["action"] == "added")
        .count();
    assert_eq!(added, 16, "every pose seen by the late client");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("replay --json");
    assert_eq!(v["poses"], 16);
    assert!(v["params"]["offset"].is_array(), "{v}");

    // --no-wait with no client: it runs to the end alone.
    let sock2 = d.path().join("e2.sock");
    let (code, out, err) = run(&[
        "replay",
        log.to_str().unwrap(),
        "--socket",
        sock2.to_str().unwrap(),
        "--pace",
        "fast",
        "--no-wait",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("16 poses"), "{out}");
}
