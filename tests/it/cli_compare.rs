//! `accelcal compare` as a user runs it: the real binary on real files. The verdict judges the
//! worst-case error of `|a|` as well as σ.

use accelcal::model::Params;
use accelcal::params_doc::{ParamsDoc, Sigma};
use std::path::Path;
use std::process::Command;

fn compare(truth: &Path, est: &Path, extra: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_accelcal"))
        .arg("compare")
        .arg(truth)
        .arg(est)
        .args(extra)
        .output()
        .expect("run accelcal");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
    )
}

/// A calibration 4 % of g wrong in its worst direction whose σ were inflated by the same misfit
/// (two sensors pooled): every parameter is within 4 σ, and the verdict still fails on the
/// absolute error, printing both; a looser `--max-error` lets it pass.
#[test]
fn a_wrong_fit_with_inflated_sigma_fails_on_absolute_error() {
    let dir = tempfile::tempdir().unwrap();
    let truth = Params::orthogonal([0.1, -0.2, 0.3], [1.0; 3]);
    let mut est = truth;
    est.scale[0] = 1.0 / 1.04; // |a| 4 % high along x
    let tp = dir.path().join("truth.json");
    let ep = dir.path().join("est.json");
    std::fs::write(&tp, ParamsDoc::from_params(&truth, 9.80665, "t").to_json()).unwrap();
    let mut doc = ParamsDoc::from_params(&est, 9.80665, "e");
    doc.sigma = Some(Sigma::from_array(&[0.02; 9]));
    std::fs::write(&ep, doc.to_json()).unwrap();

    let (code, out) = compare(&tp, &ep, &[]);
    assert_eq!(code, 1, "{out}");
    let verdict = out.lines().find(|l| l.starts_with("verdict:")).unwrap();
    assert_eq!(
        verdict,
        "verdict: FAIL: within 4 σ; worst-case error 4.0000 % of g > 0.1 % (NOT within the absolute limit)"
    );

    let (code, out) = compare(&tp, &ep, &["--max-error", "5", "--json"]);
    assert_eq!(code, 0, "{out}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["within"], true);
    assert_eq!(v["error_ok"], true);
    assert_eq!(v["passed"], true);
    assert!((v["worst_relative_error"].as_f64().unwrap() - 0.04).abs() < 1e-9);

    // The σ test still fails on its own.
    let (code, out) = compare(&tp, &ep, &["--max-error", "5", "--max-sigma", "1"]);
    assert_eq!(code, 1, "{out}");
    assert!(out.contains("verdict: FAIL: NOT within 1 σ"), "{out}");

    let (code, _) = compare(&tp, &ep, &["--max-error", "0"]);
    assert_eq!(code, 2);
}

/// A good calibration passes both: σ honest, error far inside 0.1 % of g.
#[test]
fn a_good_fit_passes_both() {
    let dir = tempfile::tempdir().unwrap();
    let truth = Params::orthogonal([0.1, -0.2, 0.3], [1.0; 3]);
    let mut est = truth;
    est.offset[1] += 0.001;
    let tp = dir.path().join("truth.json");
    let ep = dir.path().join("est.json");
    std::fs::write(&tp, ParamsDoc::from_params(&truth, 9.80665, "t").to_json()).unwrap();
    let mut doc = ParamsDoc::from_params(&est, 9.80665, "e");
    doc.sigma = Some(Sigma::from_array(&[0.001; 9]));
    std::fs::write(&ep, doc.to_json()).unwrap();
    let (code, out) = compare(&tp, &ep, &[]);
    assert_eq!(code, 0, "{out}");
    assert!(
        out.contains("verdict: pass: within 4 σ; worst-case error 0.0102 % of g ≤ 0.1 %"),
        "{out}"
    );
}
