//! The streaming core end to end on simulator bytes: decoder → detector → pose set → fit.
//! Truth known, realistic motion between holds, hand shake, noise; deterministic seeds.

use accelcal::decode::{Columns, FormatSpec, TextSpec};
use accelcal::model::Params;
use accelcal::pipeline::{Core, CoreConfig, Event, PoseAction};
use accelcal::simulate::device::Units;
use accelcal::simulate::encode::Format;
use accelcal::simulate::script::{HoldSpec, ScriptSpec};
use accelcal::simulate::{SimConfig, Simulator};
use rand::{Rng, SeedableRng};

fn spec_for(sim: &SimConfig) -> FormatSpec {
    match sim.format {
        Format::Text => FormatSpec::Text(TextSpec::new(Columns::parse("t,x,y,z").unwrap())),
        Format::TextNotime => FormatSpec::Text(TextSpec {
            rate_hz: Some(sim.rate_hz),
            ..TextSpec::new(Columns::parse("x,y,z").unwrap())
        }),
        Format::Witmotion => FormatSpec::WitMotion {
            rate_hz: sim.rate_hz,
        },
        Format::Mavlink => FormatSpec::Mavlink(accelcal::decode::MavlinkSpec::default()),
        Format::Xsens => FormatSpec::Xsens { rate_hz: None },
        Format::Vectornav => FormatSpec::Vectornav { rate_hz: None },
        Format::Mip => FormatSpec::Mip { rate_hz: None },
    }
}

/// The bytes a simulated session produces, and its truth.
fn session(sim: SimConfig) -> (Vec<u8>, Params, f64) {
    let mut s = Simulator::new(sim).expect("valid simulator config");
    let truth = s.truth().params;
    let g = s.truth().g;
    let mut bytes = Vec::new();
    while let Some(c) = s.next_chunk() {
        bytes.extend_from_slice(&c.bytes);
    }
    (bytes, truth, g)
}

fn core_for(sim: &SimConfig, g: f64) -> Core {
    let mut cfg = CoreConfig {
        format: spec_for(sim),
        min_poses: 12,
        ..CoreConfig::default()
    };
    cfg.fit.g = g;
    Core::new(cfg)
}

fn run(core: &mut Core, bytes: &[u8], chunk: usize) -> Vec<Event> {
    let mut ev = Vec::new();
    for c in bytes.chunks(chunk.max(1)) {
        core.feed_into(c, &mut ev);
    }
    ev.extend(core.finish());
    ev
}

fn z_scores(core: &Core, truth: &Params) -> [f64; 9] {
    let f = core.fit().expect("a published fit");
    let (t, e) = (truth.to_array(), f.params.to_array());
    std::array::from_fn(|k| (e[k] - t[k]) / f.sigma[k])
}

fn assert_within(core: &Core, truth: &Params, k: f64, what: &str) {
    let z = z_scores(core, truth);
    for (i, zi) in z.iter().enumerate() {
        assert!(
            zi.abs() <= k,
            "{what}: {} is {zi:.2} σ from the truth ({z:?})",
            Params::NAMES[i]
        );
    }
}

fn spread(poses: usize, hold_s: f64) -> ScriptSpec {
    ScriptSpec::Spread { poses, hold_s }
}

#[test]
fn recovers_truth_through_the_whole_core() {
    for (seed, units, format) in [
        (1, Units::Ms2, Format::Text),
        (2, Units::Counts, Format::Text),
        (3, Units::Counts, Format::TextNotime),
        (4, Units::G, Format::Witmotion),
    ] {
        let sim = SimConfig {
            seed,
            units,
            format,
            script: spread(24, 4.0),
            ..SimConfig::default()
        };
        let (bytes, truth, g) = session(sim.clone());
        let mut core = core_for(&sim, g);
        let ev = run(&mut core, &bytes, 4096);
        let added = ev
            .iter()
            .filter(|e| matches!(e, Event::Pose(p) if p.action == PoseAction::Added))
            .count();
        assert_eq!(added, 24, "seed {seed}: one pose per hold");
        assert_within(
            &core,
            &truth,
            4.0,
            &format!("seed {seed} {units:?} {format:?}"),
        );
        assert!(ev.iter().any(|e| matches!(e, Event::Fit(_))));
    }
}

#[test]
fn any_chunking_gives_bit_identical_parameters() {
    let sim = SimConfig {
        seed: 9,
        units: Units::Counts,
        script: spread(16, 2.5),
        ..SimConfig::default()
    };
    let (bytes, _, g) = session(sim.clone());
    let mut whole = core_for(&sim, g);
    run(&mut whole, &bytes, bytes.len());
    let reference = whole.fit().expect("fit").params;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    for _ in 0..3 {
        let mut core = core_for(&sim, g);
        let mut ev = Vec::new();
        let mut rest = &bytes[..];
        while !rest.is_empty() {
            let n = rng.random_range(1..3000).min(rest.len());
            core.feed_into(&rest[..n], &mut ev);
            rest = &rest[n..];
        }
        core.finish();
        assert_eq!(
            core.fit().expect("fit").params,
            reference,
            "bit-identical whatever the chunking"
        );
    }
}

#[test]
fn sample_rate_changes_the_result_only_within_noise() {
    // The same physical scenario (same seed → same truth and script) at three rates.
    let mut fits = Vec::new();
    for rate in [50.0, 100.0, 1000.0] {
        let sim = SimConfig {
            seed: 21,
            rate_hz: rate,
            script: spread(20, 4.0),
            ..SimConfig::default()
        };
        let (bytes, truth, g) = session(sim.clone());
        let mut core = core_for(&sim, g);
        run(&mut core, &bytes, 8192);
        assert_eq!(core.poses().len(), 20, "{rate} Hz: one pose per hold");
        assert_within(&core, &truth, 4.0, &format!("{rate} Hz"));
        fits.push((rate, core.fit().expect("fit").clone()));
    }
    // Same parameters within noise: each rate sees its own noise realisation, so the
    // difference of two estimates has σ_Δ = √(σ₁² + σ₂²). Its spread over the 9 parameters must
    // be that of a unit normal (RMS ≈ 1, nothing beyond 4).
    let (_, f50) = &fits[0];
    for (rate, f) in &fits[1..] {
        let (a, b) = (f50.params.to_array(), f.params.to_array());
        let z: Vec<f64> = (0..9)
            .map(|k| (a[k] - b[k]) / f50.sigma[k].hypot(f.sigma[k]))
            .collect();
        let rms = (z.iter().map(|v| v * v).sum::<f64>() / 9.0).sqrt();
        eprintln!("50 Hz vs {rate} Hz: Δ/σ_Δ = {z:.2?}, RMS {rms:.2}");
        assert!(z.iter().all(|v| v.abs() < 4.0), "50 Hz vs {rate} Hz: {z:?}");
        assert!(rms < 2.0, "50 Hz vs {rate} Hz: RMS {rms}");
    }
}

#[test]
fn near_duplicate_poses_are_merged_not_double_weighted() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(77);
    let dirs = accelcal::simulate::script::spread_directions(&mut rng, 24);
    let holds: Vec<HoldSpec> = dirs
        .iter()
        .map(|d| HoldSpec {
            up: *d,
            hold_s: 4.0,
        })
        .collect();
    let mut with_dups = holds.clone();
    // The phone-3 case: the same position taken again, 8 times.
    for i in 0..8 {
        with_dups.push(HoldSpec {
            up: dirs[i * 3],
            hold_s: 4.0,
        });
    }
    let base = SimConfig {
        seed: 31,
        units: Units::Ms2,
        script: ScriptSpec::Listed(holds),
        ..SimConfig::default()
    };
    let dup = SimConfig {
        script: ScriptSpec::Listed(with_dups),
        ..base.clone()
    };
    let (b1, truth, g) = session(base.clone());
    let (b2, truth2, _) = session(dup.clone());
    assert_eq!(truth, truth2);
    let mut c1 = core_for(&base, g);
    run(&mut c1, &b1, 4096);
    let mut c2 = core_for(&dup, g);
    let ev = run(&mut c2, &b2, 4096);
    let merged = ev
        .iter()
        .filter(|e| matches!(e, Event::Pose(p) if p.action == PoseAction::Merged))
        .count();
    assert_eq!(merged, 8);
    assert_eq!(c2.poses().len(), 24, "merged, not added");
    let worst = |c: &Core| {
        let f = c.fit().unwrap();
        accelcal::compare::worst_abs_a_error(&truth, &f.params, g)
            .unwrap()
            .max_abs_error
    };
    let (w1, w2) = (worst(&c1), worst(&c2));
    // The duplicates add samples to existing poses: no worse (allowing for noise) than without.
    assert!(
        w2 <= w1 * 1.25 + 1e-4,
        "worst |a| error {w2:.2e} with duplicates vs {w1:.2e} without"
    );
    assert_within(&c2, &truth, 4.0, "with duplicates");
}

#[test]
fn knocks_during_holds_do_not_reach_the_fit() {
    let mut sim = SimConfig {
        seed: 41,
        units: Units::Counts,
        script: spread(24, 4.0),
        ..SimConfig::default()
    };
    sim.faults.knocks = 5;
    let (bytes, truth, g) = session(sim.clone());
    let mut core = core_for(&sim, g);
    run(&mut core, &bytes, 4096);
    assert_within(&core, &truth, 4.0, "knocks");
    // Every pose used lies on the true ellipsoid to within its noise: no spike got in.
    let cal = truth.calibration().unwrap();
    let f = core.fit().unwrap();
    for &i in &f.used {
        let p = &core.poses()[i];
        let r = cal.magnitude(p.mean) - g;
        let sd = (0.01 * 0.01 / p.n as f64).sqrt();
        assert!(
            r.abs() < 6.0 * sd,
            "pose {i}: |a|−g = {r:.2e} under the truth (noise {sd:.1e})"
        );
    }
}

#[test]
fn clustered_session_is_refused_with_the_missing_orientations() {
    let sim = SimConfig {
        seed: 51,
        script: ScriptSpec::Clustered {
            poses: 16,
            hold_s: 2.5,
        },
        ..SimConfig::default()
    };
    let (bytes, _, g) = session(sim.clone());
    let mut core = core_for(&sim, g);
    let ev = run(&mut core, &bytes, 4096);
    let refused: Vec<&Event> = ev
        .iter()
        .filter(|e| matches!(e, Event::Refused { .. }))
        .collect();
    assert!(!refused.is_empty(), "a clustered set must be refused");
    assert!(core.fit().is_none(), "nothing published from a refused set");
    if let Some(Event::Refused {
        missing, reason, ..
    }) = refused.last()
    {
        assert!(missing.iter().any(|m| m.contains("−Z")), "{reason}");
        assert!(reason.contains("add poses with "), "{reason}");
    }
}
