//! Every parameters document accelcal writes, accelcal reads back: a figure the fit cannot
//! compute is absent with a reason in `unavailable`, never a NaN (which JSON writes as `null`,
//! and no `f64` reader accepts).

use accelcal::fit::{fit, FitOptions, FitResult};
use accelcal::model::{Params, STANDARD_GRAVITY};
use accelcal::params_doc::ParamsDoc;
use accelcal::params_file::ParamsDocFile;
use accelcal::pose::Pose;
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::process::Command;

const G: f64 = STANDARD_GRAVITY;

fn truth() -> Params {
    let r = std::f64::consts::FRAC_PI_2;
    Params {
        offset: [0.12, -0.08, 0.2],
        scale: [1.01, 0.99, 1.003],
        phi_rad: r + 0.01,
        psi_rad: r - 0.007,
        theta_rad: r + 0.004,
    }
}

/// The six faces, then cube corners, `n` directions in all.
fn directions(n: usize) -> Vec<[f64; 3]> {
    let c = 1.0 / 3f64.sqrt();
    let mut d = vec![
        [1.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, -1.0],
    ];
    for sx in [1.0, -1.0] {
        for sy in [1.0, -1.0] {
            for sz in [1.0, -1.0] {
                d.push([sx * c, sy * c, sz * c]);
            }
        }
    }
    d.truncate(n);
    d
}

/// Pose means of `truth` at `n` directions: 100 samples of σ = 0.01 m/s² each.
fn poses(n: usize, seed: u64) -> Vec<Pose> {
    let t = truth();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, 0.01 / 10.0).unwrap();
    directions(n)
        .into_iter()
        .map(|u| {
            let raw = t.invert([G * u[0], G * u[1], G * u[2]]).unwrap();
            let mean = raw.map(|x| x + noise.sample(&mut rng));
            Pose::from_mean(mean, [1e-4; 3], 100)
        })
        .collect()
}

fn fit_with_folds(n: usize, folds: usize) -> FitResult {
    let opts = FitOptions {
        g: G,
        folds,
        ..FitOptions::default()
    };
    fit(&poses(n, 1), &opts, None).expect("fit")
}

#[test]
fn two_fold_document_has_no_holdout_and_compare_reads_it() {
    // Ten poses in two folds: each fold trains on five, fewer than the nine parameters.
    let f = fit_with_folds(10, 2);
    assert!(f.holdout.rms.is_nan(), "{:?}", f.holdout);
    let doc = f.to_doc("test");
    assert!(doc.all_finite());
    assert_eq!(doc.holdout_relative_error, None);
    assert!(doc.unavailable["holdout"].contains("fold"), "{doc:?}");
    let json = doc.to_json();
    assert!(!json.contains("null"), "{json}");
    assert_eq!(ParamsDoc::from_json(&json, "<text>").unwrap(), doc);

    let dir = tempfile::tempdir().unwrap();
    let truth_path = dir.path().join("truth.json");
    let est_path = dir.path().join("estimate.json");
    std::fs::write(
        &truth_path,
        ParamsDoc::from_params(&truth(), G, "test").to_json(),
    )
    .unwrap();
    std::fs::write(&est_path, &json).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_accelcal"))
        .arg("compare")
        .args([&truth_path, &est_path])
        .output()
        .expect("run accelcal compare");
    let stderr = String::from_utf8_lossy(&out.stderr);
    // 0: within 4 σ, 1: not; 2 would be a document it cannot read.
    assert!(
        matches!(out.status.code(), Some(0 | 1)),
        "{:?}: {stderr}",
        out.status
    );
    assert!(!out.stdout.is_empty(), "{stderr}");
}

#[test]
fn ten_fold_document_keeps_every_figure() {
    let doc = fit_with_folds(14, 10).to_doc("test");
    assert!(doc.holdout_relative_error.is_some());
    assert!(doc.six_param.is_some());
    assert!(doc.sigma.is_some());
    assert!(doc.unavailable.is_empty(), "{:?}", doc.unavailable);
}

/// A figure: finite, or one of the values a failed computation leaves.
fn figure() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -1e3f64..1e3,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn any_fit_result_writes_a_document_that_reads_back(
        holdout in (figure(), figure()),
        six in figure(),
        rms in figure(),
        max in figure(),
        sigma_k in 0usize..9,
        sigma_v in figure(),
    ) {
        let mut f = fit_with_folds(14, 10);
        f.holdout.rms = holdout.0;
        f.holdout.max = holdout.1;
        f.six_param_rms_residual = six;
        f.rms_residual = rms;
        f.max_relative_error = max;
        f.sigma[sigma_k] = sigma_v;
        let doc = f.to_doc("proptest");
        prop_assert!(doc.all_finite(), "{doc:?}");
        let json = doc.to_json();
        prop_assert!(!json.contains("null"), "{json}");
        prop_assert_eq!(&ParamsDoc::from_json(&json, "<text>").unwrap(), &doc);
        prop_assert_eq!(&ParamsDoc::parse(&doc.to_toml(), true).unwrap(), &doc);
        // Absent exactly when not computable, and then named with a reason.
        let fin = |v: f64| v.is_finite();
        prop_assert_eq!(doc.holdout_relative_error.is_none(), !(fin(holdout.0) && fin(holdout.1)));
        prop_assert_eq!(doc.unavailable.contains_key("holdout"), doc.holdout_relative_error.is_none());
        prop_assert_eq!(doc.six_param.is_none(), !fin(six));
        prop_assert_eq!(doc.unavailable.contains_key("six_param"), !fin(six));
        prop_assert_eq!(doc.sigma.is_none(), !fin(sigma_v));
        prop_assert_eq!(doc.unavailable.contains_key("sigma"), !fin(sigma_v));
        prop_assert_eq!(doc.rms_residual.is_none(), !fin(rms));
        prop_assert_eq!(doc.max_relative_error.is_none(), !fin(max));
        prop_assert!(doc.unavailable.values().all(|r| !r.is_empty()));
    }
}
