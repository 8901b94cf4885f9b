//! `accelcal fit` and `bound` as a user runs them: the real binary, real files.

use std::path::Path;
use std::process::Command;

fn accelcal(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_accelcal"))
        .args(args)
        .output()
        .expect("run accelcal");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn shared(rel: &str) -> Option<String> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(rel);
    if p.exists() {
        Some(p.display().to_string())
    } else {
        eprintln!("skipping: {} not present", p.display());
        None
    }
}

#[test]
fn missing_file_is_one_line_naming_it() {
    let (code, out, err) = accelcal(&["fit", "/nonexistent/log.csv"]);
    assert_eq!(code, 2);
    assert!(out.is_empty());
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.starts_with("accelcal: /nonexistent/log.csv"), "{err}");
}

#[test]
fn empty_and_header_only_files_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty.csv");
    std::fs::write(&empty, b"").unwrap();
    let (code, _, err) = accelcal(&["fit", empty.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("empty.csv") && err.contains("empty"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");

    let headers = dir.path().join("headers.csv");
    std::fs::write(&headers, b"# a comment\nt,x,y,z\nFs,100\n").unwrap();
    let (code, _, err) = accelcal(&["fit", headers.to_str().unwrap(), "--columns", "t,x,y,z"]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("headers.csv") && err.contains("no samples"),
        "{err}"
    );
}

#[test]
fn non_finite_numbers_are_named_by_line() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("nan.csv");
    std::fs::write(&f, b"t,x,y,z\n0.00,1,2,3\n0.01,NaN,2,3\n0.02,1,inf,3\n").unwrap();
    let (code, _, err) = accelcal(&["fit", f.to_str().unwrap(), "--columns", "t,x,y,z"]);
    assert_ne!(code, 0);
    assert!(err.contains("nan.csv"), "{err}");
    assert!(err.contains("line 3"), "first bad line named: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn xsens_recording_calibrates() {
    let Some(p) = shared("imu_tk/xsens_acc.mat") else {
        return;
    };
    let (code, out, err) = accelcal(&["fit", &p, "--g", "9.81744", "--json"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("one JSON object");
    for key in [
        "model",
        "g",
        "offset",
        "scale",
        "angles",
        "matrix",
        "sigma",
        "poses",
        "rejected",
        "rms_residual",
        "max_relative_error",
        "holdout_relative_error",
        "six_param",
        "skew_significant",
    ] {
        assert!(v.get(key).is_some(), "missing key {key}");
    }
    assert_eq!(v["model"], "seed9");
    assert!(v["poses"].as_u64().unwrap() >= 30, "{}", v["poses"]);
    let rms = v["rms_residual"].as_f64().unwrap();
    assert!(rms < 2e-3, "per-pose RMS {rms} m/s²");
    let scale = v["scale"][0].as_f64().unwrap();
    assert!(
        (405.0..425.0).contains(&scale),
        "about 414 counts per m/s²: {scale}"
    );
}

#[test]
fn one_pose_log_is_refused_with_missing_orientations() {
    let Some(p) = shared("mpu6050-tomisuarez/imu_static_test.csv") else {
        return;
    };
    let (code, _, err) = accelcal(&["fit", &p]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("need at least 10"), "{err}");
    assert!(err.contains("no pose with −Z near up"), "{err}");
}

#[test]
fn mpu6050_session_is_barely_enough() {
    let Some(p) = shared("mpu6050-tomisuarez/example_data_calibration.csv") else {
        return;
    };
    let (code, out, err) = accelcal(&["fit", &p]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("barely enough"), "{out}");
    assert!(err.contains("rate 100 Hz from metadata"), "{err}");
}

#[test]
fn bound_reproduces_the_seed_estimate() {
    let (code, out, _) = accelcal(&["bound", "--max-skew-deg", "1.8", "--g", "9.8", "--json"]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!((v["max_error"].as_f64().unwrap() - 0.312817).abs() < 5e-6);
    assert!((v["position_error_m"].as_f64().unwrap() - 15.6409).abs() < 1e-3);
}
