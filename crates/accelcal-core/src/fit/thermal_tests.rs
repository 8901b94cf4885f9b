//! The thermal fits on synthetic data with a known truth (seeded, deterministic).

use super::fit_poses;
use crate::fit::FitOptions;
use crate::frame::Frame;
use crate::model::Params;
use crate::pose::Pose;
use crate::thermal::soak::{fit_frames, SoakBins};
use crate::thermal::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

const NOISE_MS2: f64 = 0.01;

/// A warm-up from `t0` to `t1` °C (first order, τ = 15 min) over `dur_s` at 50 Hz, one
/// orientation (z up), offsets drifting by `c` per axis.
fn soak_frames(
    c: [[f64; 3]; 3],
    t_ref: f64,
    t0: f64,
    t1: f64,
    dur_s: f64,
    seed: u64,
) -> Vec<Frame> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let p = Params::orthogonal([0.1, -0.2, 0.3], [1.01, 0.99, 1.0]);
    let clean = p.invert([0.0, 0.0, 9.80665]).expect("geometry");
    let n = (dur_s * 50.0) as usize;
    (0..n)
        .map(|k| {
            let t_s = k as f64 / 50.0;
            let temp = t1 - (t1 - t0) * (-t_s / 900.0).exp();
            let d = temp - t_ref;
            let raw = std::array::from_fn(|i| {
                let e: f64 = StandardNormal.sample(&mut rng);
                clean[i] + poly::eval_no_constant(&c[i], d) + NOISE_MS2 * e
            });
            Frame {
                t_s,
                raw,
                temp_c: Some((temp * 100.0).round() / 100.0),
                gyro_rad_s: None,
            }
        })
        .collect()
}

const CUBIC: [[f64; 3]; 3] = [
    [0.012, -4e-4, 2.0e-5],
    [-0.015, 3e-4, -1.5e-5],
    [0.008, 5e-4, 2.5e-5],
];

#[test]
fn soak_recovers_a_cubic_within_4_sigma_and_picks_order_3() {
    let opts = ThermalOptions {
        t_ref_c: Some(32.5),
        ..ThermalOptions::default()
    };
    let f = fit_frames(&soak_frames(CUBIC, 32.5, 20.0, 45.0, 5400.0, 11), &opts).expect("fit");
    assert_eq!(f.model.order, [3, 3, 3], "{:?}", f.bic);
    for i in 0..3 {
        for k in 0..3 {
            let (est, s) = (
                f.model.offset_raw_per_c_k[i][k],
                f.model.offset_sigma_raw_per_c_k[i][k],
            );
            assert!(
                s > 0.0 && (est - CUBIC[i][k]).abs() < 4.0 * s,
                "axis {i} c{}: {est} ± {s} vs {}",
                k + 1,
                CUBIC[i][k]
            );
        }
    }
    assert!(f.model.check().is_ok());
    assert!(f.model.scale_slope_per_c.is_none() && !f.model.notes.is_empty());
}

#[test]
fn soak_picks_order_1_for_a_linear_drift() {
    let lin = [[0.015, 0.0, 0.0], [-0.01, 0.0, 0.0], [0.02, 0.0, 0.0]];
    let f = fit_frames(
        &soak_frames(lin, 30.0, 20.0, 42.0, 3600.0, 5),
        &ThermalOptions::default(),
    )
    .expect("fit");
    assert_eq!(f.model.order, [1, 1, 1], "{:?}", f.bic);
    for i in 0..3 {
        let (est, s) = (
            f.model.offset_raw_per_c_k[i][0],
            f.model.offset_sigma_raw_per_c_k[i][0],
        );
        assert!((est - lin[i][0]).abs() < 4.0 * s, "axis {i}: {est} ± {s}");
        assert_eq!(f.model.offset_raw_per_c_k[i][1..], [0.0, 0.0]);
    }
}

#[test]
fn soak_refusals_say_the_span_and_the_missing_temperature() {
    let short = soak_frames(CUBIC, 25.0, 24.0, 30.0, 600.0, 3);
    let e = fit_frames(&short, &ThermalOptions::default()).expect_err("span");
    let msg = e.to_string();
    assert!(
        msg.contains("needs ≥ 10.0 °C") && msg.contains("°C (24."),
        "{msg}"
    );
    let mut none = short.clone();
    none.iter_mut().for_each(|f| f.temp_c = None);
    let e = fit_frames(&none, &ThermalOptions::default()).expect_err("no temperature");
    assert!(
        e.to_string().starts_with("no sample carries a temperature"),
        "{e}"
    );
    assert!(!e.to_string().contains('\n'));
}

#[test]
fn a_bin_where_the_unit_moved_is_left_out() {
    let mut frames = soak_frames(CUBIC, 30.0, 20.0, 40.0, 1800.0, 9);
    let mut b = SoakBins::new(0.5);
    frames.iter().for_each(|f| b.push(f));
    let clean = b.bins(50).len();
    let t = frames[40_000].temp_c;
    for f in frames.iter_mut().filter(|f| f.temp_c == t) {
        f.raw[0] += if (f.t_s as u64).is_multiple_of(2) {
            3.0
        } else {
            -3.0
        };
    }
    let mut b = SoakBins::new(0.5);
    frames.iter().for_each(|f| b.push(f));
    assert_eq!(b.bins(50).len(), clean - 1);
}

/// Unit directions, well spread (seeded normal draws).
fn directions(n: usize, rng: &mut ChaCha8Rng) -> Vec<[f64; 3]> {
    let mut v: Vec<[f64; 3]> = vec![
        [1.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, -1.0],
    ];
    while v.len() < n {
        let d: [f64; 3] = std::array::from_fn(|_| StandardNormal.sample(rng));
        let m = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        v.push([d[0] / m, d[1] / m, d[2] / m]);
    }
    v
}

/// A rig's poses: `per` orientations at each temperature, offsets drifting by `c`, scales by
/// `k`, the nine parameters `p` at 30 °C.
fn rig_poses(
    p: &Params,
    c: [[f64; 3]; 3],
    k: [f64; 3],
    temps: &[f64],
    per: usize,
    seed: u64,
) -> Vec<Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = 400u64;
    let mut out = Vec::new();
    for &t in temps {
        for d in directions(per, &mut rng) {
            let a = [9.80665 * d[0], 9.80665 * d[1], 9.80665 * d[2]];
            let clean = p.invert(a).expect("geometry");
            let dt = t - 30.0;
            let mean = std::array::from_fn(|i| {
                let e: f64 = StandardNormal.sample(&mut rng);
                let s = (clean[i] - p.offset[i]) * (1.0 + k[i] * dt);
                p.offset[i]
                    + s
                    + poly::eval_no_constant(&c[i], dt)
                    + NOISE_MS2 / (n as f64).sqrt() * e
            });
            out.push(Pose {
                temp_c: Some(t),
                ..Pose::from_mean(mean, [NOISE_MS2 * NOISE_MS2; 3], n)
            });
        }
    }
    out
}

fn truth_params() -> Params {
    Params {
        offset: [0.12, -0.08, 0.2],
        scale: [1.012, 0.991, 1.004],
        phi_rad: 1.5737,
        psi_rad: 1.5688,
        theta_rad: 1.5712,
    }
}

#[test]
fn rig_recovers_offset_drift_and_scale_slope_within_4_sigma() {
    let p = truth_params();
    let c = [[0.012, 0.0, 0.0], [-0.015, 0.0, 0.0], [0.009, 0.0, 0.0]];
    let k = [150e-6, -200e-6, 250e-6];
    let poses = rig_poses(&p, c, k, &[20.0, 25.0, 30.0, 35.0, 40.0], 14, 21);
    let opts = ThermalOptions {
        t_ref_c: Some(30.0),
        ..ThermalOptions::default()
    };
    let f = fit_poses(&poses, &opts, &FitOptions::default()).expect("fit");
    assert_eq!(f.model.order, [1, 1, 1], "{:?} {:?}", f.bic, f.model.notes);
    let (ks, kss) = (
        f.model.scale_slope_per_c.expect("slope"),
        f.model.scale_slope_sigma_per_c.expect("σ"),
    );
    for i in 0..3 {
        let (e, s) = (
            f.model.offset_raw_per_c_k[i][0],
            f.model.offset_sigma_raw_per_c_k[i][0],
        );
        assert!((e - c[i][0]).abs() < 4.0 * s, "c1 axis {i}: {e} ± {s}");
        assert!(
            (ks[i] - k[i]).abs() < 4.0 * kss[i],
            "k axis {i}: {} ± {}",
            ks[i],
            kss[i]
        );
        assert!((f.params.offset[i] - p.offset[i]).abs() < 4.0 * f.sigma9[i]);
    }
    assert!(f.reduced_chi2 < 2.0, "{}", f.reduced_chi2);
}

#[test]
fn rig_refusals_name_the_span_and_the_faces_missing_at_the_second_temperature() {
    let p = truth_params();
    let c = [[0.012, 0.0, 0.0]; 3];
    let one = rig_poses(&p, c, [0.0; 3], &[25.0, 25.4], 12, 3);
    let e = fit_poses(&one, &ThermalOptions::default(), &FitOptions::default()).expect_err("span");
    let msg = e.to_string();
    assert!(
        msg.contains("the poses cover 0.4 °C") && msg.contains("≥ 5.0 °C away"),
        "{msg}"
    );
    let mut none = one.clone();
    none.iter_mut().for_each(|p| p.temp_c = None);
    let e = fit_poses(&none, &ThermalOptions::default(), &FitOptions::default()).expect_err("none");
    assert!(
        e.to_string().starts_with("no pose carries a temperature"),
        "{e}"
    );
    // Warm poses with z down only: the offset drift is fitted, the slope is not, and the note
    // names the missing faces.
    let mut poses = rig_poses(&p, c, [0.0; 3], &[20.0], 16, 4);
    let warm = rig_poses(&p, c, [0.0; 3], &[35.0], 40, 5);
    poses.extend(warm.into_iter().filter(|q| q.mean[2] < -5.0));
    let f = fit_poses(&poses, &ThermalOptions::default(), &FitOptions::default()).expect("fit");
    assert!(f.model.scale_slope_per_c.is_none());
    assert!(
        f.model
            .notes
            .iter()
            .any(|n| n.contains("warmer half") && n.contains("near up")),
        "{:?}",
        f.model.notes
    );
}

#[test]
fn correct_brings_a_reading_back_to_the_reference_temperature() {
    let p = truth_params();
    let m = ThermalModel {
        t_ref_c: 30.0,
        t_min_c: 15.0,
        t_max_c: 45.0,
        source: ThermalSource::Poses,
        order: [3, 1, 0],
        criterion: CRITERION.into(),
        offset_raw_per_c_k: [[0.01, 1e-4, 1e-5], [-0.02, 0.0, 0.0], [0.0; 3]],
        offset_sigma_raw_per_c_k: [[1e-4; 3], [1e-4, 0.0, 0.0], [0.0; 3]],
        scale_slope_per_c: Some([1e-4, -2e-4, 3e-4]),
        scale_slope_sigma_per_c: Some([1e-5; 3]),
        notes: vec![],
    };
    assert!(m.check().is_ok());
    let a = [3.0, -4.0, 8.0];
    let at_ref = p.invert(a).expect("geometry");
    let hot = m.params_at(&p, 40.0).invert(a).expect("geometry");
    let back = m.correct(&p, hot, 40.0);
    for i in 0..3 {
        assert!((back[i] - at_ref[i]).abs() < 1e-12, "{back:?} {at_ref:?}");
    }
    // Held at the range's end beyond it, as the autopilots hold theirs.
    assert_eq!(m.offset_drift(60.0), m.offset_drift(45.0));
    let json = serde_json::to_string(&m).expect("json");
    assert_eq!(
        serde_json::from_str::<ThermalModel>(&json).expect("back"),
        m
    );
    let bad = ThermalModel {
        order: [0, 1, 0],
        ..m
    };
    assert!(bad.check().expect_err("order").contains("axis 0"));
}
