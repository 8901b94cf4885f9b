//! The README's figures on the real recordings, asserted as a user reproduces them: the real
//! binary on the files in `../shared/data` (see `accelcal::testdata`).
//!
//! Every figure and its tolerance is one row of the table in `tests/README.md`; the tests read
//! it from there, so a figure that changes is a one-line edit of that table (and of the README
//! sentence quoting it), and the list of what is asserted cannot drift from what the tests do.

use crate::common;

use accelcal::testdata;
use common::figures::{check, check_bool, check_text, figures};
use serde_json::Value;
use std::process::Command;

const THIS_FILE: &str = include_str!("figures.rs");
/// The test files that assert rows of the table, by the name the table's test column uses.
const TEST_FILES: &[(&str, &str)] = &[
    ("figures", THIS_FILE),
    ("session", include_str!("session.rs")),
    ("sim_daemon", include_str!("sim_daemon.rs")),
];

/// Every recording in the data folder and the test that covers it; a new file in the folder
/// fails `every_recording_in_the_shared_folder_has_a_figure_test` until it is listed here.
const RECORDINGS: &[(&str, &str)] = &[
    ("imu_tk/xsens_acc.mat", "xsens_acc_figures_match_the_readme"),
    ("imu_tk/xsens_gyro.mat", "xsens_gyro_recording_is_refused"),
    (
        "mpu6050-tomisuarez/example_data_calibration.csv",
        "mpu6050_session_figures_match_the_readme",
    ),
    (
        "mpu6050-tomisuarez/imu_static_test.csv",
        "one_pose_mpu6050_log_is_refused_naming_the_missing_faces",
    ),
];

struct Run {
    code: i32,
    stdout: String,
    stderr: String,
}

fn accelcal(args: &[&str]) -> Run {
    let out = Command::new(env!("CARGO_BIN_EXE_accelcal"))
        .args(args)
        .output()
        .expect("run accelcal");
    Run {
        code: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// `accelcal fit FILE --json --events ARGS…`: the parameters document and how many holds the
/// core captured (each `pose` event with `action` `captured`, before merging).
fn fit_json(file: &str, extra: &[&str]) -> (Value, usize) {
    let mut args = vec!["fit", file, "--json", "--events"];
    args.extend_from_slice(extra);
    let r = accelcal(&args);
    assert_eq!(r.code, 0, "accelcal {args:?}: {}", r.stderr);
    let doc: Value = serde_json::from_str(&r.stdout).expect("one JSON document");
    let holds = r
        .stderr
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(|v| v["event"] == "pose" && v["action"] == "captured")
        .count();
    (doc, holds)
}

fn num(v: &Value, path: &[&str]) -> f64 {
    let mut x = v;
    for p in path {
        x = &x[*p];
    }
    x.as_f64()
        .unwrap_or_else(|| panic!("{path:?} is not a number in {v}"))
}

/// `|angle − 90°| / σ` of each angle (φ, ψ, θ).
fn skew_z(doc: &Value) -> [f64; 3] {
    ["phi", "psi", "theta"].map(|a| {
        let angle = num(doc, &["angles", a]);
        let sigma = num(doc, &["sigma", "angles", a]);
        (angle - std::f64::consts::FRAC_PI_2).abs() / sigma
    })
}

#[test]
fn xsens_acc_figures_match_the_readme() {
    let Some(p) = testdata::recording("imu_tk/xsens_acc.mat") else {
        return;
    };
    let (doc, holds) = fit_json(p.to_str().unwrap(), &["--g", "9.81744"]);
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
        assert!(doc.get(key).is_some(), "missing key {key}");
    }
    assert_eq!(doc["model"], "seed9");
    assert_eq!(num(&doc, &["g"]), 9.81744);
    check("xsens.holds", holds as f64);
    check("xsens.poses", num(&doc, &["poses"]));
    check("xsens.rms_ms2", num(&doc, &["rms_residual"]));
    check(
        "xsens.holdout_rms_pct",
        100.0 * num(&doc, &["holdout_relative_error", "rms"]),
    );
    check(
        "xsens.holdout_max_pct",
        100.0 * num(&doc, &["holdout_relative_error", "max"]),
    );
    check_bool(
        "xsens.skew_significant",
        doc["skew_significant"].as_bool().unwrap(),
    );
    check("xsens.theta_sigmas", skew_z(&doc)[2]);
    check(
        "xsens.six_param_rms_ms2",
        num(&doc, &["six_param", "rms_residual"]),
    );
    // The folder's README: about 410–420 counts per m/s².
    for i in 0..3 {
        let s = doc["scale"][i].as_f64().unwrap();
        assert!(
            (405.0..425.0).contains(&s),
            "scale {i}: {s} counts per m/s²"
        );
    }
}

/// The evidence for the default `merge_deg`: at 10° the holds collapse to fewer poses and the
/// held-out error is worse than with the default.
#[test]
fn xsens_acc_with_merge_deg_10_gives_the_readme_evidence() {
    let Some(p) = testdata::recording("imu_tk/xsens_acc.mat") else {
        return;
    };
    let file = p.to_str().unwrap();
    let (merged, _) = fit_json(file, &["--g", "9.81744", "--merge-deg", "10"]);
    let (default, _) = fit_json(file, &["--g", "9.81744"]);
    check("xsens.merge10.poses", num(&merged, &["poses"]));
    let merged_pct = 100.0 * num(&merged, &["holdout_relative_error", "rms"]);
    check("xsens.merge10.holdout_rms_pct", merged_pct);
    let default_pct = 100.0 * num(&default, &["holdout_relative_error", "rms"]);
    assert!(
        merged_pct > 1.5 * default_pct,
        "merging at 10° should cost held-out accuracy: {merged_pct} % vs {default_pct} % by default"
    );
}

#[test]
fn mpu6050_session_figures_match_the_readme() {
    let Some(p) = testdata::recording("mpu6050-tomisuarez/example_data_calibration.csv") else {
        return;
    };
    let file = p.to_str().unwrap();
    let (doc, _) = fit_json(file, &[]);
    check("mpu6050.poses", num(&doc, &["poses"]));
    check("mpu6050.rms_ms2", num(&doc, &["rms_residual"]));
    check(
        "mpu6050.holdout_rms_pct",
        100.0 * num(&doc, &["holdout_relative_error", "rms"]),
    );
    // The text summary says how thin the set is.
    let r = accelcal(&["fit", file]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    check_text("mpu6050.barely_enough", &r.stdout);
    // … and how much its holds turned.
    check_text("mpu6050.turned", &r.stdout);
    assert!(
        r.stderr.contains("rate 100 Hz from metadata"),
        "{}",
        r.stderr
    );
}

#[test]
fn one_pose_mpu6050_log_is_refused_naming_the_missing_faces() {
    let Some(p) = testdata::recording("mpu6050-tomisuarez/imu_static_test.csv") else {
        return;
    };
    let r = accelcal(&["fit", p.to_str().unwrap()]);
    check("mpu6050_static.exit_code", r.code as f64);
    check_text("mpu6050_static.poses", &r.stderr);
    check_text("mpu6050_static.missing", &r.stderr);
    assert!(r.stdout.is_empty(), "nothing published: {}", r.stdout);
}

/// A gyroscope recording is not an accelerometer: whatever the detector makes of it, the fit
/// must refuse rather than publish parameters.
#[test]
fn xsens_gyro_recording_is_refused() {
    let Some(p) = testdata::recording("imu_tk/xsens_gyro.mat") else {
        return;
    };
    let r = accelcal(&["fit", p.to_str().unwrap(), "--json"]);
    check("xsens_gyro.exit_code", r.code as f64);
    check_text("xsens_gyro.refusal", &r.stderr);
    check_text("xsens_gyro.holds", &r.stderr);
    // `--json` prints the refusal document on stdout, never a parameters document.
    let doc: Value = serde_json::from_str(&r.stdout).expect("a JSON refusal on stdout");
    assert_eq!(doc["refused"], Value::Bool(true), "{}", r.stdout);
    assert!(
        doc.get("offset").is_none(),
        "parameters published: {}",
        r.stdout
    );
    // The reason is the sensor, not the orientations: no advice to turn the device more.
    assert!(
        doc["not_accelerometer"]
            .as_str()
            .is_some_and(|w| w.starts_with("looks like a gyroscope")),
        "{}",
        r.stdout
    );
    assert!(!r.stderr.contains("new orientations"), "{}", r.stderr);
}

#[test]
fn seed_bound_matches_the_readme() {
    let r = accelcal(&["bound", "--max-skew-deg", "1.8", "--g", "9.8", "--json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let v: Value = serde_json::from_str(&r.stdout).unwrap();
    check("bound.max_error_ms2", num(&v, &["max_error"]));
    check("bound.position_error_m", num(&v, &["position_error_m"]));
}

#[test]
fn every_recording_in_the_shared_folder_has_a_figure_test() {
    let dir = testdata::data_dir();
    // The folder itself counts as a recording here: missing is a skip, or a failure under CI.
    if testdata::recording(RECORDINGS[0].0).is_none() {
        return;
    }
    let mut found = Vec::new();
    let mut stack = vec![dir.clone()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap_or_else(|e| panic!("{}: {e}", d.display())) {
            let p = e.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            if p.is_dir() {
                stack.push(p);
            } else if !(name == "LICENSE" || name.ends_with(".md")) {
                found.push(p.strip_prefix(&dir).unwrap().display().to_string());
            }
        }
    }
    found.sort();
    let listed: Vec<&str> = RECORDINGS.iter().map(|r| r.0).collect();
    for f in &found {
        assert!(
            listed.contains(&f.as_str()),
            "{f} in {} has no figure test: add it to RECORDINGS with one",
            dir.display()
        );
    }
    for (rec, test) in RECORDINGS {
        assert!(
            found.iter().any(|f| f == rec),
            "{rec} is listed but not in {}",
            dir.display()
        );
        assert!(
            THIS_FILE.contains(&format!("fn {test}()")),
            "{rec}: no test named {test}"
        );
    }
}

/// A row nobody checks would be a figure listed as asserted that is not: the test named in
/// every row exists, checks figures from the table, and (in this file, where keys are
/// literal) names the row's key.
#[test]
fn every_row_of_the_figures_table_is_checked_by_a_test() {
    let all = figures();
    assert!(
        all.len() >= 40,
        "{} rows read from tests/README.md",
        all.len()
    );
    for (key, f) in &all {
        let (file, test) = f
            .test
            .split_once("::")
            .unwrap_or_else(|| panic!("row `{key}`: test {:?} is not file::name", f.test));
        let src = TEST_FILES
            .iter()
            .find(|(name, _)| *name == file)
            .unwrap_or_else(|| panic!("row `{key}`: no test file {file} known here"))
            .1;
        let start = src
            .find(&format!("fn {test}()"))
            .unwrap_or_else(|| panic!("row `{key}`: tests/{file}.rs has no test {test}"));
        let body = &src[start..];
        let body = &body[..body.find("\n}\n").unwrap_or(body.len())];
        assert!(
            body.contains("check"),
            "row `{key}`: {file}::{test} checks no figure"
        );
        if file == "figures" {
            assert!(
                body.contains(&format!("\"{key}\"")),
                "row `{key}`: {test} does not check it"
            );
        }
    }
}

/// `--export kalibr` on both accelerometer recordings: the rate, the noise density (the holds'
/// shortcut: no noise record is given) and the random walk's upper bound that
/// docs/reports-and-exports.md quotes, read from the written `imu.yaml` as Kalibr would.
#[test]
fn kalibr_exports_of_the_recordings_match_the_docs() {
    let Some([rate, density, walk]) = kalibr_figures("imu_tk/xsens_acc.mat", &["--g", "9.81744"])
    else {
        return;
    };
    check("xsens.kalibr.rate_hz", rate);
    check("xsens.kalibr.noise_density", density);
    check("xsens.kalibr.random_walk", walk);
    let Some([rate, density, walk]) =
        kalibr_figures("mpu6050-tomisuarez/example_data_calibration.csv", &[])
    else {
        return;
    };
    check("mpu6050.kalibr.rate_hz", rate);
    check("mpu6050.kalibr.noise_density", density);
    check("mpu6050.kalibr.random_walk", walk);
}

/// `update_rate`, `accelerometer_noise_density` and `accelerometer_random_walk` of the
/// `imu.yaml` that `fit FILE --export kalibr` writes (None: the recording is not here).
fn kalibr_figures(file: &str, extra: &[&str]) -> Option<[f64; 3]> {
    let p = testdata::recording(file)?;
    let d = common::tempdir();
    let yaml = d.path().join("imu.yaml");
    let export = format!("kalibr={}", yaml.display());
    let mut args = vec!["fit", p.to_str().unwrap(), "--export", export.as_str()];
    args.extend_from_slice(extra);
    let r = accelcal(&args);
    assert_eq!(r.code, 0, "accelcal {args:?}: {}", r.stderr);
    let text = std::fs::read_to_string(&yaml).expect("imu.yaml written");
    assert!(
        text.contains("shortcut"),
        "the file says which shortcut: {text}"
    );
    let value = |name: &str| -> f64 {
        let line = text
            .lines()
            .find(|l| l.starts_with(&format!("{name}:")))
            .unwrap_or_else(|| panic!("{name} missing in {text}"));
        line[name.len() + 1..]
            .split('#')
            .next()
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or_else(|| panic!("{name}: not a number in {line}"))
    };
    Some([
        value("update_rate"),
        value("accelerometer_noise_density"),
        value("accelerometer_random_walk"),
    ])
}
