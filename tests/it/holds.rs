//! Pose capture on the simulator's realistic motion, judged against its truth: short holds
//! kept at every rate, no motion in a pose mean, knocks kept out of the fit, poison frames
//! that change nothing afterwards, and truth recovered from short holds through the core.

use accelcal::decode::{Columns, FormatSpec, TextSpec};
use accelcal::frame::Frame;
use accelcal::model::Params;
use accelcal::pipeline::{Core, CoreConfig};
use accelcal::pose::Pose;
use accelcal::simulate::device::Units;
use accelcal::simulate::faults::{FaultConfig, Settle};
use accelcal::simulate::script::{HoldSpec, ScriptSpec, SETTLE_S};
use accelcal::simulate::{SimConfig, SimEvent, Simulator};
use accelcal::still::{DiscardKind, StillConfig, StillDetector, StillEvent};
use rand::{Rng, SeedableRng};

/// A true hold: from its start (settling wobble included) to its end, and the noise-free reading.
#[derive(Debug, Clone, Copy)]
struct TrueHold {
    start_s: f64,
    end_s: f64,
    raw: [f64; 3],
}

struct Run {
    holds: Vec<TrueHold>,
    poses: Vec<Pose>,
    knocks: Vec<(f64, f64)>,
    /// Holds the detector threw away: when, and why.
    discarded: Vec<(f64, DiscardKind)>,
}

/// Directions from a spread script of `seed`; the first hold 6 s (the floor is learned
/// there), the others `SETTLE_S + still_s`.
fn listed(seed: u64, holds: usize, still_s: impl Fn(usize) -> f64) -> ScriptSpec {
    let dirs = Simulator::new(SimConfig {
        seed,
        script: ScriptSpec::Spread {
            poses: holds,
            hold_s: 1.0,
        },
        ..SimConfig::default()
    })
    .unwrap()
    .holds()
    .to_vec();
    ScriptSpec::Listed(
        dirs.iter()
            .enumerate()
            .map(|(i, h)| HoldSpec {
                up: h.up,
                hold_s: if i == 0 { 6.0 } else { SETTLE_S + still_s(i) },
            })
            .collect(),
    )
}

fn detect(sim: SimConfig) -> Run {
    let mut s = Simulator::new(sim).unwrap();
    let truth = *s.truth();
    let mut det = StillDetector::new(StillConfig::default());
    let mut out = Vec::new();
    let mut run = Run {
        holds: Vec::new(),
        poses: Vec::new(),
        knocks: Vec::new(),
        discarded: Vec::new(),
    };
    while let Some(c) = s.next_chunk() {
        for e in &c.events {
            match *e {
                SimEvent::HoldStart { t_s, up, .. } => run.holds.push(TrueHold {
                    start_s: t_s,
                    end_s: f64::INFINITY,
                    raw: truth.params.invert(up.map(|u| u * truth.g)).unwrap(),
                }),
                SimEvent::HoldEnd { t_s, .. } => run.holds.last_mut().unwrap().end_s = t_s,
                SimEvent::Knock {
                    t_s, duration_s, ..
                } => run.knocks.push((t_s, t_s + duration_s)),
                _ => {}
            }
        }
        if let Some(smp) = c.sample {
            let f = Frame {
                t_s: smp.t_s,
                raw: smp.raw,
                temp_c: None,
                gyro_rad_s: None,
            };
            det.push(&f, &mut out);
        }
    }
    det.finish(&mut out);
    run.poses = out
        .iter()
        .filter_map(|e| match e {
            StillEvent::Final { pose } => Some(*pose),
            _ => None,
        })
        .collect();
    run.discarded = out
        .iter()
        .filter_map(|e| match e {
            StillEvent::Discarded { t_s, kind, .. } => Some((*t_s, *kind)),
            _ => None,
        })
        .collect();
    run
}

impl Run {
    /// The hold a pose overlaps most.
    fn hold_of(&self, p: &Pose) -> Option<usize> {
        let overlap = |h: &TrueHold| p.t_end_s.min(h.end_s) - p.t_start_s.max(h.start_s);
        (0..self.holds.len())
            .filter(|&k| overlap(&self.holds[k]) > 0.0)
            .max_by(|&a, &b| overlap(&self.holds[a]).total_cmp(&overlap(&self.holds[b])))
    }

    /// Seconds of samples per hold (0 when no pose), first hold excluded.
    fn kept_s(&self, rate_hz: f64) -> Vec<f64> {
        let mut kept = vec![0.0; self.holds.len()];
        for p in &self.poses {
            if let Some(k) = self.hold_of(p) {
                kept[k] += p.n as f64 / rate_hz;
            }
        }
        kept.split_off(1)
    }

    /// Poses whose mean is within 3σ (σ² = var/n, its own) of the truth on every axis.
    fn unbiased(&self) -> (usize, usize) {
        let ok = self
            .poses
            .iter()
            .filter(|p| {
                self.hold_of(p).is_some_and(|k| {
                    let h = &self.holds[k];
                    (0..3).all(|i| {
                        (p.mean[i] - h.raw[i]).abs() <= 3.0 * (p.var[i] / p.n as f64).sqrt()
                    })
                })
            })
            .count();
        (ok, self.poses.len())
    }
}

fn sim(seed: u64, rate_hz: f64, script: ScriptSpec) -> SimConfig {
    SimConfig {
        seed,
        units: Units::Counts,
        rate_hz,
        noise_ms2: 0.01,
        script,
        ..SimConfig::default()
    }
}

#[test]
fn short_holds_become_poses_at_every_rate_without_motion_in_the_mean() {
    let (mut ok, mut all) = (0, 0);
    for (i, rate) in [50.0, 100.0, 200.0, 400.0, 1000.0].into_iter().enumerate() {
        let seed = 10 + i as u64;
        let r = detect(sim(seed, rate, listed(seed, 25, |_| 1.2)));
        let kept = r.kept_s(rate);
        let captured = kept.iter().filter(|&&k| k > 0.0).count();
        assert!(
            captured * 100 >= 95 * kept.len(),
            "{rate} Hz: {captured} of {} holds of 1.2 s became poses",
            kept.len()
        );
        let (o, a) = r.unbiased();
        ok += o;
        all += a;

        let r = detect(sim(seed, rate, listed(seed, 25, |_| 2.0)));
        for (k, s) in r.kept_s(rate).iter().enumerate() {
            assert!(
                *s >= 1.5,
                "{rate} Hz: hold {} of 2.0 s kept {s:.3} s",
                k + 1
            );
        }
        let (o, a) = r.unbiased();
        ok += o;
        all += a;
    }
    // Pure noise alone fails this per-axis 3σ test for 0.8 % of poses, so with ~250 poses
    // the bound is 97 %; the README's figure over 3742 poses is 99.1 %.
    assert!(
        ok * 100 >= 97 * all,
        "{ok} of {all} pose means within 3σ of the truth"
    );
}

#[test]
fn a_knock_ends_the_hold_and_no_pose_spans_it() {
    for rate in [50.0, 200.0, 1000.0] {
        let cfg = SimConfig {
            faults: FaultConfig {
                knocks: 6,
                ..FaultConfig::default()
            },
            ..sim(3, rate, listed(3, 12, |_| 3.0))
        };
        let r = detect(cfg);
        assert_eq!(r.knocks.len(), 6);
        for p in &r.poses {
            for &(k0, k1) in &r.knocks {
                assert!(
                    p.t_end_s < k0 || p.t_start_s > k1,
                    "{rate} Hz: pose {:.3}..{:.3} spans the knock at {k0:.3}",
                    p.t_start_s,
                    p.t_end_s
                );
            }
        }
        let (ok, all) = r.unbiased();
        assert!(ok + 1 >= all, "{rate} Hz: {ok} of {all} unbiased");
    }
}

/// Holds that arrive tilted by 1.1° (the MPU-6050 recording's creep) and ease back to rest
/// with a time constant of 0.2–0.6 s, and holds that turn throughout at 0.3, 0.7 and 1.1 °/s,
/// in raw counts with offsets of ~30000 (so a correction that assumed the ellipsoid centred
/// on zero would be 10× too small). The fit uses only `|a|`, so a pose must be right in
/// magnitude, not in direction: every settling hold and every hold turning at 0.3 °/s is kept
/// (at least 2 s of 3), and the magnitude of each pose, as the fit measures it through the
/// simulator's true calibration, is within 3σ of g (σ from its own n and var) for ≥ 97 % of
/// poses, none beyond 5σ. Without the turn put back, 405 of 470 are, the worst 33σ inside.
#[test]
fn settling_and_creeping_holds_give_poses_right_in_magnitude() {
    let (mut ok, mut all) = (0, 0);
    let mut worst: f64 = 0.0;
    let mut creeping = 0;
    let mut judge = |r: &Run, truth: &Params, g: f64| {
        for p in &r.poses {
            let z = magnitude_z(p, truth, g);
            worst = worst.max(z);
            ok += usize::from(z <= 3.0);
            all += 1;
        }
        creeping += r
            .discarded
            .iter()
            .filter(|(_, k)| *k == DiscardKind::Creeping)
            .count();
    };
    for (i, rate) in [50.0, 100.0, 200.0, 400.0, 1000.0].into_iter().enumerate() {
        for (j, tau_s) in [0.2, 0.4, 0.6].into_iter().enumerate() {
            let seed = 40 + 3 * i as u64 + j as u64;
            let cfg = settling(seed, rate, 0.02, tau_s, 0.0, 2.0 + 8.0 * tau_s);
            let (r, truth, g) = detect_with_truth(cfg);
            let kept = r.kept_s(rate);
            assert!(
                kept.iter().all(|&k| k > 0.0),
                "{rate} Hz, τ {tau_s} s: settling holds not kept: {kept:?} ({:?})",
                r.discarded
            );
            judge(&r, &truth, g);
        }
        for (j, (creep, hold_s)) in [(0.005, 3.0), (0.012, 4.0), (0.02, 6.0)]
            .into_iter()
            .enumerate()
        {
            let seed = 60 + 2 * i as u64 + j as u64;
            let (r, truth, g) = detect_with_truth(settling(seed, rate, 0.0, 1.0, creep, hold_s));
            if creep < 0.01 {
                let kept = r.kept_s(rate);
                assert!(
                    kept.iter().all(|&k| k >= 2.0),
                    "{rate} Hz: holds creeping at {creep} rad/s not kept whole: {kept:?} ({:?})",
                    r.discarded
                );
            }
            judge(&r, &truth, g);
        }
    }
    eprintln!(
        "settling and creeping holds: {ok} of {all} pose magnitudes within 3σ of g, worst {worst:.1}σ; {creeping} holds discarded as creeping"
    );
    assert!(all >= 200, "only {all} poses");
    assert!(
        ok * 100 >= 97 * all,
        "{ok} of {all} pose magnitudes within 3σ of g"
    );
    assert!(worst <= 5.0, "a pose magnitude {worst:.1}σ off g");
}

/// A simulated session in raw counts whose holds (all but the first) arrive tilted by
/// `tilt_rad`, ease back with `tau_s`, and turn at `creep_rad_per_s` throughout.
fn settling(
    seed: u64,
    rate_hz: f64,
    tilt_rad: f64,
    tau_s: f64,
    creep_rad_per_s: f64,
    hold_s: f64,
) -> SimConfig {
    SimConfig {
        faults: FaultConfig {
            settle: Some(Settle {
                tilt_rad,
                tau_s,
                creep_rad_per_s,
            }),
            ..FaultConfig::default()
        },
        ..sim(seed, rate_hz, listed(seed, 16, |_| hold_s))
    }
}

fn detect_with_truth(cfg: SimConfig) -> (Run, Params, f64) {
    let truth = *Simulator::new(cfg.clone()).unwrap().truth();
    (detect(cfg), truth.params, truth.g)
}

/// `| |a| − g |` of a pose through the true calibration, as the fit measures it (the turn
/// inside the hold put back), in standard errors of that magnitude (its own var/n carried
/// through the calibration).
fn magnitude_z(p: &Pose, truth: &Params, g: f64) -> f64 {
    let a = truth.apply(p.mean).unwrap();
    let m = truth.matrix().unwrap();
    let norm = truth.calibration().unwrap().pose_magnitude(p);
    let var: f64 = (0..3)
        .map(|j| {
            let d: f64 = (0..3).map(|i| a[i] / norm * m[(i, j)]).sum();
            d * d * p.var[j] / p.n as f64
        })
        .sum();
    (norm - g).abs() / var.sqrt()
}

/// The bytes of a clean simulated session (text, t,x,y,z in m/s²).
fn clean_session() -> Vec<u8> {
    let mut s = Simulator::new(SimConfig {
        seed: 21,
        script: listed(21, 12, |i| 1.5 + 0.1 * i as f64),
        ..SimConfig::default()
    })
    .unwrap();
    let mut bytes = Vec::new();
    while let Some(c) = s.next_chunk() {
        bytes.extend_from_slice(&c.bytes);
    }
    bytes
}

fn poses_of(bytes: &[u8]) -> (Vec<Pose>, accelcal::still::FrameRejects) {
    let mut core = Core::new(CoreConfig {
        format: FormatSpec::Text(TextSpec::new(Columns::parse("t,x,y,z").unwrap())),
        ..CoreConfig::default()
    });
    core.feed(bytes);
    core.finish();
    (core.poses().to_vec(), core.frame_rejects())
}

#[test]
fn poison_frames_before_a_session_change_none_of_its_poses() {
    let clean = clean_session();
    let (want, none) = poses_of(&clean);
    assert_eq!(none.total(), 0);
    assert!(want.len() >= 10, "{} poses", want.len());
    let lines = |f: &dyn Fn(usize) -> String, n: usize| -> String {
        (0..n).map(|i| f(i) + "\n").collect::<String>()
    };
    let t = |i: usize| -3.0 + 0.01 * i as f64;
    let cases: Vec<(&str, String)> = vec![
        (
            "1e100",
            lines(&|i| format!("{:.2},1e100,1e100,1e100", t(i)), 3),
        ),
        (
            "1e40",
            lines(&|i| format!("{:.2},1e40,-1e40,1e40", t(i)), 3),
        ),
        (
            "1e308",
            lines(&|i| format!("{:.2},1e308,1e308,-1e308", t(i)), 3),
        ),
        ("stuck 0,0,0", lines(&|i| format!("{:.2},0,0,0", t(i)), 300)),
        (
            "repeated line",
            lines(&|_| "-3.00,0.1234,-0.2,9.81".into(), 300),
        ),
        (
            "frozen clock",
            lines(
                &|i| format!("-3.00,{:.4},0.01,9.8", 0.001 * (i % 7) as f64),
                300,
            ),
        ),
    ];
    for (what, prefix) in cases {
        let mut bytes = prefix.into_bytes();
        bytes.extend_from_slice(&clean);
        let (got, rejects) = poses_of(&bytes);
        assert!(rejects.total() > 0, "{what}: nothing counted");
        assert_eq!(got, want, "{what}");
    }
    // Mid-stream: a burst of absurd values inside a hold is skipped and counted; the poses
    // stay the same.
    let text = String::from_utf8(clean.clone()).unwrap();
    let mut out = String::new();
    for (k, l) in text.lines().enumerate() {
        out.push_str(l);
        out.push('\n');
        if k == 400 {
            let t0: f64 = l.split(',').next().unwrap().parse().unwrap();
            for j in 1..=3 {
                out.push_str(&format!("{:.3},1e100,1e100,1e100\n", t0 + 0.001 * j as f64));
            }
        }
    }
    let (got, rejects) = poses_of(out.as_bytes());
    assert_eq!(rejects.absurd, 3);
    assert_eq!(got.len(), want.len());
}

fn z_scores(core: &Core, truth: &Params) -> [f64; 9] {
    let f = core.fit().expect("a published fit");
    let (t, e) = (truth.to_array(), f.params.to_array());
    std::array::from_fn(|k| (e[k] - t[k]) / f.sigma[k])
}

#[test]
fn truth_from_short_holds_in_raw_counts_with_skewed_axes() {
    for (seed, rate) in [(31u64, 200.0), (32, 400.0)] {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let holds: Vec<f64> = (0..26).map(|_| rng.random_range(1.5..3.0)).collect();
        let cfg = sim(seed, rate, listed(seed, 26, |i| holds[i]));
        let mut s = Simulator::new(cfg).unwrap();
        let truth = s.truth().params;
        let skew = (truth.phi_rad - std::f64::consts::FRAC_PI_2)
            .abs()
            .max((truth.psi_rad - std::f64::consts::FRAC_PI_2).abs())
            .max((truth.theta_rad - std::f64::consts::FRAC_PI_2).abs());
        assert!(skew > 1e-3, "the simulated axes are skewed");
        let g = s.truth().g;
        let mut bytes = Vec::new();
        while let Some(c) = s.next_chunk() {
            bytes.extend_from_slice(&c.bytes);
        }
        let mut cc = CoreConfig {
            format: FormatSpec::Text(TextSpec::new(Columns::parse("t,x,y,z").unwrap())),
            ..CoreConfig::default()
        };
        cc.fit.g = g;
        let mut core = Core::new(cc);
        core.feed(&bytes);
        core.finish();
        assert!(
            core.poses().len() >= 24,
            "{rate} Hz: {} poses of 26 holds",
            core.poses().len()
        );
        let z = z_scores(&core, &truth);
        for (k, zk) in z.iter().enumerate() {
            assert!(
                zk.abs() <= 4.0,
                "{rate} Hz: {} is {zk:.2} σ from the truth ({z:?})",
                Params::NAMES[k]
            );
        }
    }
}
