use super::hold::PoseAcc;
use super::turn::Tilt;
use super::window::Sample;
use super::*;
use crate::frame::Frame;
use crate::model::Params;
use crate::pose::Pose;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const G: f64 = crate::model::STANDARD_GRAVITY;

/// A 16-bit unsigned-count sensor: mid-scale offset, 1 g ≈ 16384 counts, slightly skewed.
fn sensor() -> Params {
    Params {
        offset: [32768.0 + 120.0, 32768.0 - 250.0, 32768.0 + 400.0],
        scale: [1670.7, 1675.0, 1668.0],
        phi_rad: 1.5693,
        psi_rad: 1.5719,
        theta_rad: 1.5690,
    }
}

fn unit(v: [f64; 3]) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    v.map(|c| c / n)
}

fn slerp(a: [f64; 3], b: [f64; 3], s: f64) -> [f64; 3] {
    let dot: f64 = (0..3).map(|i| a[i] * b[i]).sum();
    let om = dot.clamp(-1.0, 1.0).acos();
    if om < 1e-9 {
        return a;
    }
    let (wa, wb) = (((1.0 - s) * om).sin() / om.sin(), (s * om).sin() / om.sin());
    unit(std::array::from_fn(|i| wa * a[i] + wb * b[i]))
}

#[derive(Clone, Copy)]
enum Seg {
    Hold {
        dur_s: f64,
    },
    /// Smooth (smoothstep-eased) rotation of the up direction.
    Turn {
        to: [f64; 3],
        dur_s: f64,
    },
    /// A spike of `amp_g` along x+y for `dur_s`, after which the up direction is `then`.
    Knock {
        dur_s: f64,
        amp_g: f64,
        then: [f64; 3],
    },
}

/// The true still intervals and their noise-free raw readings.
#[derive(Debug, Clone, Copy)]
struct Truth {
    t0_s: f64,
    t1_s: f64,
    raw: [f64; 3],
}

struct Sim {
    frames: Vec<Frame>,
    holds: Vec<Truth>,
    knocks: Vec<(f64, f64)>,
}

fn simulate(start: [f64; 3], segs: &[Seg], rate_hz: f64, sigma: f64, seed: u64) -> Sim {
    let p = sensor();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, sigma).unwrap();
    let mut frames = Vec::new();
    let mut holds = Vec::new();
    let mut knocks = Vec::new();
    let mut up = unit(start);
    let mut t0 = 0.0;
    let mut i: u64 = 0;
    for seg in segs {
        let dur = match *seg {
            Seg::Hold { dur_s } | Seg::Turn { dur_s, .. } | Seg::Knock { dur_s, .. } => dur_s,
        };
        let t1 = t0 + dur;
        if let Seg::Hold { .. } = seg {
            let a = up.map(|c| c * G);
            holds.push(Truth {
                t0_s: t0,
                t1_s: t1,
                raw: p.invert(a).unwrap(),
            });
        }
        if let Seg::Knock { .. } = seg {
            knocks.push((t0, t1));
        }
        loop {
            let t = i as f64 / rate_hz;
            if t >= t1 {
                break;
            }
            let a = match *seg {
                Seg::Hold { .. } => up.map(|c| c * G),
                Seg::Turn { to, .. } => {
                    let tau = ((t - t0) / dur).clamp(0.0, 1.0);
                    let s = tau * tau * (3.0 - 2.0 * tau);
                    slerp(up, unit(to), s).map(|c| c * G)
                }
                Seg::Knock { amp_g, .. } => {
                    let k = amp_g * G / 2f64.sqrt();
                    [up[0] * G + k, up[1] * G + k, up[2] * G]
                }
            };
            let clean = p.invert(a).unwrap();
            let raw = clean.map(|c| c + noise.sample(&mut rng));
            frames.push(Frame {
                t_s: t,
                raw,
                temp_c: None,
                gyro_rad_s: None,
            });
            i += 1;
        }
        match *seg {
            Seg::Turn { to, .. } => up = unit(to),
            Seg::Knock { then, .. } => up = unit(then),
            Seg::Hold { .. } => {}
        }
        t0 = t1;
    }
    Sim {
        frames,
        holds,
        knocks,
    }
}

fn run(det: &mut StillDetector, frames: &[Frame]) -> Vec<StillEvent> {
    let mut out = Vec::new();
    for f in frames {
        det.push(f, &mut out);
    }
    det.finish(&mut out);
    out
}

fn finals(ev: &[StillEvent]) -> Vec<Pose> {
    ev.iter()
        .filter_map(|e| match e {
            StillEvent::Final { pose } => Some(*pose),
            _ => None,
        })
        .collect()
}

/// Each pose lies inside one true hold and its mean is within noise of that hold's truth.
fn check_against_truth(poses: &[Pose], sim: &Sim, sigma: f64) {
    for p in poses {
        let h = sim
            .holds
            .iter()
            // The first samples of a smooth turn may join while they are within noise
            // (the mean is checked below).
            .find(|h| p.t_start_s >= h.t0_s && p.t_end_s < h.t1_s + 0.05)
            .unwrap_or_else(|| panic!("pose {p:?} is not inside a true hold"));
        let tol = 6.0 * sigma / (p.n as f64).sqrt() + 1e-6;
        for i in 0..3 {
            assert!(
                (p.mean[i] - h.raw[i]).abs() < tol,
                "axis {i}: {} vs {} (tol {tol})",
                p.mean[i],
                h.raw[i]
            );
            assert!(p.var[i] < 2.0 * sigma * sigma, "var {:?}", p.var);
        }
    }
}

const X: [f64; 3] = [1.0, 0.0, 0.0];
const Y: [f64; 3] = [0.0, 1.0, 0.0];
const Z: [f64; 3] = [0.0, 0.0, 1.0];
const NX: [f64; 3] = [-1.0, 0.0, 0.0];
const NY: [f64; 3] = [0.0, -1.0, 0.0];
const XZ: [f64; 3] = [0.7, 0.1, 0.7];

fn tour() -> (Vec<Seg>, usize) {
    let mut segs = vec![Seg::Hold { dur_s: 5.0 }];
    for to in [X, Y, NX, NY, XZ, Z] {
        segs.push(Seg::Turn { to, dur_s: 1.5 });
        segs.push(Seg::Hold { dur_s: 3.0 });
    }
    (segs, 7)
}

/// Readings on an arc of a sphere (a device turning at a steady rate inside a hold): the
/// mean sits inside by `R(1 − sinc(Δ/2))`, and the turn the pose carries puts it back on
/// the sphere (`|x̄|² + tr C = R²`) to within a few percent of that shortfall.
#[test]
fn still_tilt_of_an_arc_puts_its_mean_back_on_the_sphere() {
    let (r, span_rad, rate_hz, hold_s) = (16384.0, 0.05, 100.0, 4.0);
    let mut acc = PoseAcc::new(0.25);
    let n = (hold_s * rate_hz) as usize;
    for k in 0..n {
        let a = span_rad * (k as f64 / (n - 1) as f64 - 0.5);
        acc.add(
            &Sample {
                t_s: k as f64 / rate_hz,
                raw: [r * a.sin(), 0.0, r * a.cos()],
            },
            None,
        );
    }
    let pose = acc.pose();
    let norm2 = |m: &[f64; 3]| m.iter().map(|v| v * v).sum::<f64>();
    let shortfall = r - norm2(&pose.mean).sqrt();
    let expected = r * (1.0 - (span_rad / 2.0).sin() / (span_rad / 2.0));
    assert!(
        (shortfall - expected).abs() < 0.01 * expected,
        "{shortfall} vs {expected}"
    );
    let fixed = Tilt::of(&acc.blocks, &pose).applied(pose);
    let c = fixed.tilt_cov;
    let left = r - (norm2(&fixed.mean) + c[0] + c[1] + c[2]).sqrt();
    assert!(left.abs() < 0.05 * expected, "{left} of {expected} left");
    // The turn is about y: all of it in x and z, none in y.
    assert!(c[1] == 0.0 && c[3] == 0.0 && c[5] == 0.0, "{c:?}");
    assert!(fixed.var.iter().all(|v| *v < pose.var[0] * 0.05));
}

#[test]
fn still_one_pose_per_hold_with_means_within_noise() {
    let (segs, holds) = tour();
    let sigma = 20.0;
    let sim = simulate(Z, &segs, 100.0, sigma, 1);
    let mut det = StillDetector::new(StillConfig::default());
    let ev = run(&mut det, &sim.frames);
    let poses = finals(&ev);
    assert_eq!(poses.len(), holds, "{ev:#?}");
    check_against_truth(&poses, &sim, sigma);
    let floor = det.noise_floor().unwrap();
    for v in floor {
        assert!(
            v > 0.5 * sigma * sigma && v < 1.5 * sigma * sigma,
            "{floor:?}"
        );
    }
    // Every pose was announced as captured first, with the same start.
    let captured = ev
        .iter()
        .filter(|e| matches!(e, StillEvent::Captured { .. }))
        .count();
    assert_eq!(captured, holds);
}

/// A pose's gyro mean and variance are over exactly the samples of its reading mean (the
/// edges located and cut alike): with a rate that ramps with time, any sample more or less
/// would move the mean. A hold where one frame lacks the rate has no gyro; the others do.
#[test]
fn still_gyro_is_over_exactly_the_pose_samples() {
    let (segs, holds) = tour();
    let sim = simulate(Z, &segs, 100.0, 20.0, 12);
    let rate = |t: f64| [0.01 + 1e-3 * t, -0.02 + 3e-4 * (7.0 * t).sin(), 5e-4 * t];
    let mut frames = sim.frames.clone();
    for f in &mut frames {
        f.gyro_rad_s = Some(rate(f.t_s));
    }
    let poses = finals(&run(
        &mut StillDetector::new(StillConfig::default()),
        &frames,
    ));
    assert_eq!(poses.len(), holds);
    for p in &poses {
        let inside: Vec<[f64; 3]> = frames
            .iter()
            .filter(|f| f.t_s >= p.t_start_s && f.t_s <= p.t_end_s)
            .map(|f| rate(f.t_s))
            .collect();
        assert_eq!(inside.len() as u64, p.n);
        let n = inside.len() as f64;
        let (m, v) = p.gyro().expect("every sample had a rate");
        for i in 0..3 {
            let want = inside.iter().map(|w| w[i]).sum::<f64>() / n;
            let var = inside.iter().map(|w| (w[i] - want).powi(2)).sum::<f64>() / (n - 1.0);
            assert!((m[i] - want).abs() < 1e-14, "{m:?} vs {want}");
            assert!(
                (v[i] - var).abs() <= 1e-9 * var.max(1e-300),
                "{v:?} vs {var}"
            );
        }
    }
    // One frame without a rate in the second hold: that pose alone has no gyro.
    let mid = 0.5 * (poses[1].t_start_s + poses[1].t_end_s);
    if let Some(f) = frames.iter_mut().find(|f| f.t_s >= mid) {
        f.gyro_rad_s = None;
    }
    let again = finals(&run(
        &mut StillDetector::new(StillConfig::default()),
        &frames,
    ));
    assert_eq!(again.len(), holds);
    for (k, p) in again.iter().enumerate() {
        assert_eq!(p.gyro().is_some(), k != 1, "pose {k}");
        assert_eq!(p.mean, poses[k].mean, "the readings are untouched");
    }
}

#[test]
fn still_events_are_paired() {
    let (segs, _) = tour();
    let sim = simulate(Z, &segs, 100.0, 20.0, 2);
    let ev = run(&mut StillDetector::new(StillConfig::default()), &sim.frames);
    let mut open = false;
    let mut ended = true;
    for e in &ev {
        match e {
            StillEvent::Still { .. } => {
                assert!(!open && ended);
                open = true;
                ended = false;
            }
            StillEvent::Moving { .. } => {
                assert!(open);
                open = false;
            }
            StillEvent::Final { .. } | StillEvent::Discarded { .. } => {
                assert!(!open && !ended);
                ended = true;
            }
            StillEvent::Captured { .. } => assert!(open),
        }
    }
    assert!(!open && ended);
}

#[test]
fn still_rate_does_not_change_the_poses() {
    let (segs, holds) = tour();
    let sigma = 20.0;
    let mut all = Vec::new();
    for (rate, seed) in [(50.0, 3), (100.0, 4), (1000.0, 5)] {
        let sim = simulate(Z, &segs, rate, sigma, seed);
        let poses = finals(&run(
            &mut StillDetector::new(StillConfig::default()),
            &sim.frames,
        ));
        assert_eq!(poses.len(), holds, "at {rate} Hz");
        check_against_truth(&poses, &sim, sigma);
        all.push(poses);
    }
    // Same intervals (edges within a few 50 Hz samples).
    for k in 0..holds {
        for r in 1..3 {
            assert!((all[r][k].t_start_s - all[0][k].t_start_s).abs() < 0.1);
            assert!((all[r][k].t_end_s - all[0][k].t_end_s).abs() < 0.1);
        }
    }
}

#[test]
fn still_knock_splits_the_hold() {
    let tilted = unit([0.03, 0.0, 1.0]); // the knock shifts the device by ~1.7°
    let segs = [
        Seg::Hold { dur_s: 6.0 },
        Seg::Knock {
            dur_s: 0.05,
            amp_g: 0.5,
            then: tilted,
        },
        Seg::Hold { dur_s: 4.0 },
        Seg::Knock {
            dur_s: 0.05,
            amp_g: 0.5,
            then: tilted,
        },
        Seg::Hold { dur_s: 4.0 },
    ];
    let sigma = 20.0;
    for rate in [50.0, 100.0, 1000.0] {
        let sim = simulate(Z, &segs, rate, sigma, 6);
        let poses = finals(&run(
            &mut StillDetector::new(StillConfig::default()),
            &sim.frames,
        ));
        assert_eq!(poses.len(), 3, "at {rate} Hz: {poses:#?}");
        // Inside one hold each (so neither pre- and post-knock mixed nor the spike), and
        // ending close to the knock: only what the data shows to be motion is dropped.
        check_against_truth(&poses, &sim, sigma);
        for p in &poses {
            for &(k0, k1) in &sim.knocks {
                assert!(p.t_end_s < k0 || p.t_start_s > k1, "{p:?}");
            }
        }
        for (k, &(k0, _)) in sim.knocks.iter().enumerate() {
            assert!(poses[k].t_end_s > k0 - 0.1, "{:?} knock at {k0}", poses[k]);
        }
    }
}

#[test]
fn still_motion_at_stream_start_makes_no_pose() {
    // Start in motion — fast and slow turns — then two holds.
    let segs = [
        Seg::Turn { to: X, dur_s: 1.0 },
        Seg::Turn { to: Y, dur_s: 4.0 },
        Seg::Turn { to: XZ, dur_s: 0.7 },
        Seg::Turn { to: Z, dur_s: 6.0 },
        Seg::Hold { dur_s: 5.0 },
        Seg::Turn { to: X, dur_s: 1.5 },
        Seg::Hold { dur_s: 3.0 },
    ];
    let sim = simulate(NY, &segs, 100.0, 20.0, 7);
    let mut det = StillDetector::new(StillConfig::default());
    let poses = finals(&run(&mut det, &sim.frames));
    assert_eq!(poses.len(), 2, "{poses:#?}");
    check_against_truth(&poses, &sim, 20.0);

    // Only motion: nothing, and no floor learned.
    let slow = [
        Seg::Turn { to: X, dur_s: 9.0 },
        Seg::Turn { to: Y, dur_s: 12.0 },
        Seg::Turn {
            to: NX,
            dur_s: 10.0,
        },
    ];
    let sim = simulate(Z, &slow, 100.0, 20.0, 8);
    let mut det = StillDetector::new(StillConfig::default());
    let ev = run(&mut det, &sim.frames);
    assert!(finals(&ev).is_empty(), "{ev:#?}");
    assert!(det.noise_floor().is_none());
}

#[test]
fn still_counts_near_mid_scale_with_tiny_noise() {
    let (segs, holds) = tour();
    let sigma = 3.0;
    let sim = simulate(Z, &segs, 200.0, sigma, 9);
    // Quantise as a real 16-bit sensor would.
    let frames: Vec<Frame> = sim
        .frames
        .iter()
        .map(|f| Frame {
            raw: f.raw.map(f64::round),
            ..*f
        })
        .collect();
    let mut det = StillDetector::new(StillConfig::default());
    let poses = finals(&run(&mut det, &frames));
    assert_eq!(poses.len(), holds);
    // Rounding adds 1/12 count² of noise and a bias of at most a fraction of a count.
    check_against_truth(&poses, &sim, sigma + 0.5);
    let floor = det.noise_floor().unwrap();
    for v in floor {
        assert!(v > 4.0 && v < 14.0, "{floor:?}");
    }
}

#[test]
fn still_gap_and_time_jump_end_the_hold() {
    let segs = [Seg::Hold { dur_s: 14.0 }];
    let sim = simulate(Z, &segs, 100.0, 20.0, 10);
    // A 3 s gap at t = 6 s, with the device turned meanwhile (the later part reads X up).
    let p = sensor();
    let other = p.invert(X.map(|c| c * G)).unwrap();
    let mut frames = Vec::new();
    for f in &sim.frames {
        if f.t_s < 6.0 {
            frames.push(*f);
        } else if f.t_s >= 9.0 {
            let clean = p.invert(Z.map(|c| c * G)).unwrap();
            let raw = std::array::from_fn(|i| f.raw[i] - clean[i] + other[i]);
            frames.push(Frame { raw, ..*f });
        }
    }
    let mut det = StillDetector::new(StillConfig::default());
    let poses = finals(&run(&mut det, &frames));
    assert_eq!(poses.len(), 2, "{poses:#?}");
    assert!(poses[0].t_end_s < 6.0 && poses[1].t_start_s >= 9.0);
    assert!((poses[1].mean[0] - other[0]).abs() < 10.0);

    // Time going backwards by 2 s in the middle of a hold.
    let mut frames = sim.frames.clone();
    for f in frames.iter_mut().filter(|f| f.t_s >= 7.0) {
        f.t_s -= 2.0;
    }
    let ev = run(&mut StillDetector::new(StillConfig::default()), &frames);
    let poses = finals(&ev);
    assert_eq!(poses.len(), 2, "{ev:#?}");
    for p in &poses {
        assert!(p.t_end_s >= p.t_start_s);
    }
    assert!(poses[0].t_end_s < 7.0 && poses[1].t_start_s >= 5.0);
}

#[test]
fn still_reset_stream_forgets_the_hold_but_keeps_the_floor() {
    let segs = [Seg::Hold { dur_s: 8.0 }];
    let sim = simulate(Z, &segs, 100.0, 20.0, 11);
    let mut det = StillDetector::new(StillConfig::default());
    let mut out = Vec::new();
    for f in sim.frames.iter().filter(|f| f.t_s < 5.0) {
        det.push(f, &mut out);
    }
    assert!(matches!(det.state(), StillState::Holding { .. }));
    assert!(det.hold_progress().unwrap() > 0.99);
    det.reset_stream();
    assert_eq!(det.state(), StillState::Moving);
    assert!(det.hold_progress().is_none());
    assert!(det.noise_floor().is_some());
    out.clear();
    // The next hold starts right after the window warms up: no second learning period.
    for f in sim.frames.iter().filter(|f| f.t_s >= 5.0) {
        det.push(f, &mut out);
    }
    match out.first() {
        Some(StillEvent::Still { t_s }) => assert!(*t_s < 5.6, "{t_s}"),
        e => panic!("{e:?}"),
    }
    det.finish(&mut out);
    let poses = finals(&out);
    assert_eq!(poses.len(), 1);
    assert!(poses[0].t_start_s >= 5.0);
}

#[test]
fn still_absolute_threshold_needs_no_learning() {
    let segs = [Seg::Hold { dur_s: 3.0 }];
    let sim = simulate(Z, &segs, 100.0, 20.0, 12);
    let cfg = StillConfig {
        abs_threshold: Some(9.0 * 400.0),
        ..StillConfig::default()
    };
    let fixed = finals(&run(&mut StillDetector::new(cfg), &sim.frames));
    assert_eq!(fixed.len(), 1);
    // With the learner, the first hold starts only once the floor is known, about four
    // windows into the stream (its start is then located up to the delay line back).
    let learned = finals(&run(
        &mut StillDetector::new(StillConfig::default()),
        &sim.frames,
    ));
    assert_eq!(learned.len(), 1);
    assert!(fixed[0].t_start_s < 0.6, "{fixed:?}");
    assert!(learned[0].t_start_s > 1.0, "{learned:?}");
}

#[test]
fn still_short_hold_is_discarded_and_nan_frames_ignored() {
    let segs = [
        Seg::Hold { dur_s: 5.0 },
        Seg::Turn { to: X, dur_s: 1.0 },
        Seg::Hold { dur_s: 0.6 }, // quiet, but shorter than min_hold_s
        Seg::Turn { to: Z, dur_s: 1.0 },
    ];
    let sim = simulate(Z, &segs, 100.0, 20.0, 13);
    let mut frames = sim.frames.clone();
    frames[100].raw[1] = f64::NAN;
    frames[200].t_s = f64::INFINITY;
    let mut det = StillDetector::new(StillConfig::default());
    let ev = run(&mut det, &frames);
    assert_eq!(det.rejected_frames(), 2);
    assert_eq!(finals(&ev).len(), 1);
    assert!(ev
        .iter()
        .any(|e| matches!(e, StillEvent::Discarded { reason, .. } if reason.contains("short"))));
}

#[test]
fn still_config_validation_and_serde() {
    assert!(StillConfig::default().validate().is_ok());
    let bad = StillConfig {
        window_s: -1.0,
        ..StillConfig::default()
    };
    assert!(bad.validate().is_err());
    assert_eq!(StillDetector::new(bad).config().window_s, 0.5);
    let c: StillConfig = toml::from_str("k = 6.0").unwrap();
    assert_eq!(c.k, 6.0);
    assert_eq!(c.window_s, 0.5);
    assert!(toml::from_str::<StillConfig>("kk = 6.0").is_err());
}

#[test]
fn still_memory_is_bounded_at_very_high_rates() {
    // 200 kHz: the ring caps at MAX_RING_SAMPLES, the detector keeps working.
    let segs = [Seg::Hold { dur_s: 4.0 }];
    let sim = simulate(Z, &segs, 200_000.0, 20.0, 14);
    let mut det = StillDetector::new(StillConfig::default());
    let ev = run(&mut det, &sim.frames);
    assert!(det.ring.len() <= MAX_RING_SAMPLES);
    let poses = finals(&ev);
    assert_eq!(poses.len(), 1);
    check_against_truth(&poses, &sim, 20.0);
}

#[test]
fn still_long_stream_of_large_swings_keeps_the_variance_exact() {
    // 20 min at 1 kHz of ±0.5 g swings (±8192 counts around 32768), then a hold with σ = 3
    // counts: the re-centred sums must see 9 counts², not rounding debris of 1e8-size terms.
    let p = sensor();
    let mut rng = ChaCha8Rng::seed_from_u64(15);
    let noise = Normal::new(0.0, 3.0).unwrap();
    let mut det = StillDetector::new(StillConfig::default());
    let mut out = Vec::new();
    let rate = 1000.0;
    let n_move = (1200.0 * rate) as u64;
    for i in 0..n_move + (6.0 * rate) as u64 {
        let t = i as f64 / rate;
        let up = if i < n_move {
            let a = 2.0 * std::f64::consts::PI * 0.7 * t;
            unit([0.5 * a.sin(), 0.5 * a.cos(), 1.0])
        } else {
            Z
        };
        let clean = p.invert(up.map(|c| c * G)).unwrap();
        let raw = clean.map(|c| c + noise.sample(&mut rng));
        det.push(
            &Frame {
                t_s: t,
                raw,
                temp_c: None,
                gyro_rad_s: None,
            },
            &mut out,
        );
    }
    det.finish(&mut out);
    let poses = finals(&out);
    assert_eq!(poses.len(), 1, "{out:#?}");
    let floor = det.noise_floor().unwrap();
    for v in floor {
        assert!((v - 9.0).abs() < 1.5, "{floor:?}");
    }
    let truth = p.invert(Z.map(|c| c * G)).unwrap();
    for i in 0..3 {
        assert!((poses[0].mean[i] - truth[i]).abs() < 0.5);
    }
}

#[test]
fn still_progress_runs_from_settling_to_holding() {
    let sim = simulate(Z, &[Seg::Hold { dur_s: 6.0 }], 100.0, 20.0, 16);
    let mut det = StillDetector::new(StillConfig::default());
    let mut out = Vec::new();
    let mut seen = (false, false);
    let mut last = 0.0;
    for f in &sim.frames {
        det.push(f, &mut out);
        match det.state() {
            StillState::Settling { .. } => {
                seen.0 = true;
                assert_eq!(det.hold_progress(), Some(0.0));
                assert!(det.current_pose().is_none());
            }
            StillState::Holding { held_s, .. } => {
                seen.1 = true;
                let p = det.hold_progress().unwrap();
                assert!(p >= last && p <= 1.0);
                assert!((p - (held_s / 1.0).min(1.0)).abs() < 1e-12);
                last = p;
                assert!(det.current_pose().is_some());
            }
            StillState::Moving => assert!(det.hold_progress().is_none()),
        }
    }
    assert!(seen.0 && seen.1 && last == 1.0);
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
    /// Arbitrary junk — NaN, infinities, time going back and forth, huge values — never
    /// panics, and the events stay well-formed.
    #[test]
    fn still_never_panics_on_junk(
        steps in proptest::collection::vec(
            (-1.0f64..2.0, proptest::prelude::any::<u8>(), -1e6f64..1e6), 1..400)
    ) {
        let mut det = StillDetector::new(StillConfig::default());
        let mut out = Vec::new();
        let mut t = 0.0;
        for (dt, kind, v) in steps {
            t += dt * 0.02;
            let raw = match kind % 8 {
                0 => [f64::NAN, v, v],
                1 => [f64::INFINITY, 0.0, v],
                2 | 3 => [v, v, v],
                _ => [32768.0, 32768.0, 32768.0 + (kind as f64)],
            };
            let ts = if kind == 255 { f64::NAN } else { t };
            det.push(&Frame { t_s: ts, raw, temp_c: None, gyro_rad_s: None }, &mut out);
            let _ = det.state();
            let _ = det.hold_progress();
            if kind == 254 {
                det.reset_stream();
            }
        }
        det.finish(&mut out);
        for e in &out {
            if let StillEvent::Final { pose } = e {
                proptest::prop_assert!(pose.mean.iter().all(|m| m.is_finite()));
                proptest::prop_assert!(pose.t_end_s >= pose.t_start_s);
            }
        }
    }
}
