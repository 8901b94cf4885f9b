//! A simulated unit with a gyroscope, through the real core: text lines with `gx,gy,gz` →
//! still holds → each pose's gyro mean → the parameters document's gyro bias, checked against
//! the simulator's truth (the bias within 4σ per seed, σ against the spread over many seeds),
//! and the poses' temperatures against the simulated ones.

use accelcal_core::decode::{Columns, FormatSpec, TextSpec};
use accelcal_core::params_doc::{GyroBiasRadS, ParamsDoc};
use accelcal_core::pipeline::{Core, CoreConfig, Event, PoseAction};
use accelcal_core::pose::Pose;
use accelcal_sim::device::Units;
use accelcal_sim::script::ScriptSpec;
use accelcal_sim::{Gyro, SimConfig, Simulator, Temperature};

const START_C: f64 = 21.0;
const DRIFT_C_PER_MIN: f64 = 0.8;

fn sim(seed: u64, poses: usize, hold_s: f64) -> SimConfig {
    SimConfig {
        seed,
        units: Units::Ms2,
        temperature: Temperature {
            start_c: START_C,
            drift_c_per_min: DRIFT_C_PER_MIN,
            text_column: true,
        },
        gyro: Gyro {
            text_columns: true,
            ..Gyro::default()
        },
        script: ScriptSpec::Spread { poses, hold_s },
        ..SimConfig::default()
    }
}

struct Run {
    truth_bias: [f64; 3],
    doc: ParamsDoc,
    /// Every hold that became a pose, as the pose event reported it (before any merge).
    poses: Vec<Pose>,
}

fn run(cfg: SimConfig) -> Run {
    let mut s = Simulator::new(cfg).expect("simulator");
    let truth_bias = s.truth().gyro_bias_rad_s.expect("a simulated gyro");
    let mut core = Core::new(CoreConfig {
        format: FormatSpec::Text(TextSpec::new(
            Columns::parse("t,x,y,z,temp,gx,gy,gz").expect("columns"),
        )),
        ..CoreConfig::default()
    });
    let mut ev = Vec::new();
    while let Some(c) = s.next_chunk() {
        core.feed_into(&c.bytes, &mut ev);
    }
    ev.extend(core.finish());
    let poses = ev
        .iter()
        .filter_map(|e| match e {
            Event::Pose(p) if matches!(p.action, PoseAction::Added | PoseAction::Merged) => p.pose,
            _ => None,
        })
        .collect();
    let doc = core.fit_event().expect("a fit").params.clone();
    Run {
        truth_bias,
        doc,
        poses,
    }
}

fn bias(r: &Run) -> GyroBiasRadS {
    r.doc
        .gyro_bias_rad_s
        .unwrap_or_else(|| panic!("no gyro bias: {:?}", r.doc.unavailable))
}

/// The document's bias is within 4σ of the truth on every axis, for several seeds; the truth
/// file carries the bias; every pose carries a gyro mean near it and its temperature.
#[test]
fn gyro_bias_of_a_24_pose_log_is_within_4_sigma() {
    for seed in 1..=5 {
        let r = run(sim(seed, 24, 3.0));
        let b = bias(&r);
        assert!(
            b.holds >= 20 && b.holds <= r.doc.poses,
            "{b:?}, {} poses",
            r.doc.poses
        );
        for i in 0..3 {
            let z = (b.value[i] - r.truth_bias[i]) / b.sigma[i];
            assert!(z.abs() < 4.0, "seed {seed} axis {i}: z = {z:.2}, {b:?}");
            // The noise-only σ of 1e-3 rad/s over the holds' samples is the floor.
            assert!(b.sigma[i] > 0.0 && b.sigma[i] < 1e-4, "{b:?}");
        }
        assert_eq!(r.doc.unavailable.get("gyro_bias_rad_s"), None);
        // Each hold's mean is the bias within the noise of its mean.
        for p in &r.poses {
            let (m, v) = p.gyro().expect("every pose has a gyro");
            for i in 0..3 {
                let se = (v[i] / p.n as f64).sqrt();
                assert!((m[i] - r.truth_bias[i]).abs() < 5.0 * se, "{p:?}");
                assert!((v[i].sqrt() / 1e-3 - 1.0).abs() < 0.25, "{v:?}");
            }
        }
        let truth = Simulator::new(sim(seed, 24, 3.0))
            .expect("sim")
            .truth()
            .doc();
        let t = truth
            .gyro_bias_rad_s
            .expect("the truth file carries the gyro bias");
        assert_eq!(t.value, r.truth_bias);
        assert_eq!(t.sigma, [0.0; 3]);
    }
}

/// σ means what it says: over 60 seeds (a different unit, bias and session each), the errors
/// in units of their σ have an RMS near 1 on every axis. A σ from the scatter alone or the
/// noise alone would pass too here (the simulator has no Earth rate); one off by a factor of
/// two fails.
#[test]
fn gyro_bias_sigma_matches_the_spread_over_seeds() {
    let seeds = 60;
    let mut z2 = [0.0; 3];
    for seed in 100..100 + seeds {
        let r = run(sim(seed, 24, 2.5));
        let b = bias(&r);
        for (i, z) in z2.iter_mut().enumerate() {
            *z += ((b.value[i] - r.truth_bias[i]) / b.sigma[i]).powi(2);
        }
    }
    for (i, z) in z2.iter().enumerate() {
        let rms = (z / seeds as f64).sqrt();
        assert!(
            (0.6..=1.6).contains(&rms),
            "axis {i}: RMS(error/σ) = {rms:.3}"
        );
    }
}

/// Each pose's temperature is the simulated one over its samples: a linear drift averages to
/// its value at the middle of the hold, and the printed two decimals are the only error.
#[test]
fn pose_temperatures_are_the_simulated_ones() {
    let r = run(sim(3, 24, 3.0));
    assert!(r.poses.len() >= 20, "{}", r.poses.len());
    for p in &r.poses {
        let mid_s = 0.5 * (p.t_start_s + p.t_end_s);
        let want = START_C + DRIFT_C_PER_MIN * mid_s / 60.0;
        let t = p.temp_c.expect("temperature");
        assert!(
            (t - want).abs() <= 0.005 + 1e-9,
            "{t} vs {want} at {mid_s} s"
        );
    }
    let t = r.doc.temperature_c.expect("the document's temperature");
    let span_s = r.poses.last().map(|p| p.t_end_s).unwrap_or(0.0);
    assert!(t.min >= START_C - 0.005 && t.max <= START_C + DRIFT_C_PER_MIN * span_s / 60.0 + 0.005);
    assert!(t.span() > 0.5 * DRIFT_C_PER_MIN * span_s / 60.0, "{t:?}");
}

/// Without gyro columns nothing changes: no gyro in the poses, none in the document, nothing
/// said about it; the truth file has none either.
#[test]
fn no_gyro_columns_no_gyro_anywhere() {
    let mut cfg = sim(2, 14, 2.5);
    cfg.gyro.text_columns = false;
    let s = Simulator::new(cfg.clone()).expect("sim");
    assert_eq!(s.truth().gyro_bias_rad_s, None);
    assert_eq!(s.truth().doc().gyro_bias_rad_s, None);
    let mut core = Core::new(CoreConfig {
        format: FormatSpec::Text(TextSpec::new(
            Columns::parse("t,x,y,z,temp").expect("columns"),
        )),
        ..CoreConfig::default()
    });
    let mut ev = Vec::new();
    for c in s {
        core.feed_into(&c.bytes, &mut ev);
    }
    ev.extend(core.finish());
    let doc = &core.fit_event().expect("a fit").params;
    assert_eq!(doc.gyro_bias_rad_s, None);
    assert!(!doc.unavailable.contains_key("gyro_bias_rad_s"));
    assert!(!doc.to_json().contains("gyro"));
    for e in &ev {
        assert!(!e.to_json_line().contains("gyro"), "{}", e.to_json_line());
    }
}

/// The same gyro columns read with the gyro skipped give the very same calibration: the gyro
/// rides along and changes nothing of the accelerometer's.
#[test]
fn gyro_columns_do_not_change_the_calibration() {
    let cfg = sim(4, 16, 2.5);
    let bytes: Vec<u8> = Simulator::new(cfg)
        .expect("sim")
        .flat_map(|c| c.bytes)
        .collect();
    let fit = |cols: &str| {
        let mut core = Core::new(CoreConfig {
            format: FormatSpec::Text(TextSpec::new(Columns::parse(cols).expect("columns"))),
            ..CoreConfig::default()
        });
        let mut ev = Vec::new();
        core.feed_into(&bytes, &mut ev);
        core.finish();
        core.fit_event().expect("a fit").params.clone()
    };
    let with = fit("t,x,y,z,temp,gx,gy,gz");
    let mut without = fit("t,x,y,z,temp,_,_,_");
    assert!(with.gyro_bias_rad_s.is_some());
    assert_eq!(without.gyro_bias_rad_s, None);
    without.gyro_bias_rad_s = with.gyro_bias_rad_s;
    assert_eq!(with, without);
}
