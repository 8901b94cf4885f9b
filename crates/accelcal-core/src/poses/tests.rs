use super::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Unsigned counts, 1 g = 16384.
fn raw_of(up: [f64; 3]) -> [f64; 3] {
    let u = up.map(|c| c / norm(up));
    u.map(|c| 32768.0 + 16384.0 * c)
}

fn pose_at(up: [f64; 3], var: f64, n: u64) -> Pose {
    Pose::from_mean(raw_of(up), [var; 3], n)
}

fn tilt(deg: f64) -> [f64; 3] {
    let r = deg.to_radians();
    [r.sin(), 0.0, r.cos()]
}

const DIR: &dyn Fn([f64; 3]) -> [f64; 3] = &nominal_direction;

#[test]
fn poses_near_duplicates_of_one_position_are_averaged() {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let noise = Normal::new(0.0, 20.0 / 10.0).unwrap(); // σ of a 100-sample mean
    let mut set = PoseSet::new(PoseSetConfig::default());
    let truth = raw_of([0.0, 0.0, 1.0]);
    let mut total = 0;
    for _ in 0..8 {
        let mean = truth.map(|c| c + noise.sample(&mut rng));
        let offer = set.offer(Pose::from_mean(mean, [400.0; 3], 100), DIR);
        total += 100;
        if set.len() == 1 && total > 100 {
            assert!(
                matches!(
                    offer,
                    Offer::Merged {
                        index: 0,
                        how: MergeHow::Averaged,
                        ..
                    }
                ),
                "{offer:?}"
            );
        }
    }
    assert_eq!(set.len(), 1);
    let p = set.poses()[0];
    assert_eq!(p.n, 800);
    for i in 0..3 {
        assert!((p.mean[i] - truth[i]).abs() < 4.0 * 20.0 / 800f64.sqrt());
        assert!((p.var[i] - 400.0).abs() < 100.0, "{:?}", p.var);
    }
}

/// Mean and sample variance per axis of `xs`, the way the detector summarises a hold.
fn summary(xs: &[[f64; 3]]) -> ([f64; 3], [f64; 3]) {
    let n = xs.len() as f64;
    let m: [f64; 3] = std::array::from_fn(|i| xs.iter().map(|x| x[i]).sum::<f64>() / n);
    let v =
        std::array::from_fn(|i| xs.iter().map(|x| (x[i] - m[i]).powi(2)).sum::<f64>() / (n - 1.0));
    (m, v)
}

/// Two holds of one position averaged: the gyro's mean and variance are those of the union
/// of their samples (weighted by n, pooled with the spread between the two means), as for
/// the readings; a hold without a gyro makes the union one without.
#[test]
fn poses_merge_pools_the_gyro_like_the_readings() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let noise = Normal::new(0.0, 1e-3).unwrap();
    let raw = raw_of([0.0, 0.0, 1.0]);
    let acc = Normal::new(0.0, 20.0).unwrap();
    let hold = |rng: &mut ChaCha8Rng, n: usize, bias: [f64; 3]| -> (Vec<[f64; 3]>, Pose) {
        let xs: Vec<[f64; 3]> = (0..n)
            .map(|_| std::array::from_fn(|i| raw[i] + acc.sample(rng)))
            .collect();
        let ws: Vec<[f64; 3]> = (0..n)
            .map(|_| std::array::from_fn(|i| bias[i] + noise.sample(rng)))
            .collect();
        let (m, v) = summary(&xs);
        let (gm, gv) = summary(&ws);
        let mut p = Pose::from_mean(m, v, n as u64);
        p.gyro_mean_rad_s = Some(gm);
        p.gyro_var = Some(gv);
        (ws, p)
    };
    // Different biases (drift between the two holds) so the between-means term matters.
    let (wa, a) = hold(&mut rng, 300, [0.010, -0.020, 0.003]);
    let (wb, b) = hold(&mut rng, 100, [0.012, -0.019, 0.001]);
    let mut set = PoseSet::new(PoseSetConfig::default());
    set.offer(a, DIR);
    let offer = set.offer(b, DIR);
    assert!(
        matches!(
            offer,
            Offer::Merged {
                how: MergeHow::Averaged,
                ..
            }
        ),
        "{offer:?}"
    );
    let merged = set.poses()[0];
    assert_eq!(merged.n, 400);
    let union: Vec<[f64; 3]> = wa.iter().chain(&wb).copied().collect();
    let (um, uv) = summary(&union);
    let (gm, gv) = merged.gyro().expect("both had a gyro");
    for i in 0..3 {
        assert!((gm[i] - um[i]).abs() < 1e-15, "{gm:?} vs {um:?}");
        assert!((gv[i] - uv[i]).abs() < 1e-12 * uv[i], "{gv:?} vs {uv:?}");
    }
    // The variance of the union is more than the pooled noise: the means differed.
    assert!(gv[2] > 1.5e-6, "{gv:?}");

    let mut plain = b;
    plain.gyro_mean_rad_s = None;
    plain.gyro_var = None;
    let mut set = PoseSet::new(PoseSetConfig::default());
    set.offer(a, DIR);
    set.offer(plain, DIR);
    assert_eq!(set.len(), 1);
    assert_eq!(set.poses()[0].n, 400);
    assert_eq!(set.poses()[0].gyro(), None);
}

#[test]
fn poses_a_different_position_is_not_averaged() {
    // With a neighbourhood wider than the same-position tolerance.
    let mut set = PoseSet::new(PoseSetConfig {
        merge_deg: 10.0,
        ..PoseSetConfig::default()
    });
    set.offer(pose_at(tilt(0.0), 400.0, 100), DIR);
    // 5° away and measured better (more samples): it replaces the old one, unaveraged.
    let better = pose_at(tilt(5.0), 400.0, 400);
    match set.offer(better, DIR) {
        Offer::Merged {
            index: 0,
            angle_deg,
            how: MergeHow::ReplacedByNew,
        } => assert!((angle_deg - 5.0).abs() < 0.01),
        o => panic!("{o:?}"),
    }
    assert_eq!(set.poses(), &[better]);
    // 5° away and measured worse: ignored.
    let worse = pose_at(tilt(0.0), 900.0, 50);
    assert!(matches!(
        set.offer(worse, DIR),
        Offer::Merged {
            how: MergeHow::KeptBetter,
            ..
        }
    ));
    assert_eq!(set.poses(), &[better]);
}

#[test]
fn poses_the_cap_keeps_the_set_bounded_spread_and_recent() {
    use rand::Rng;
    let mut set = PoseSet::new(PoseSetConfig {
        max_poses: 40,
        ..PoseSetConfig::default()
    });
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let n = Normal::new(0.0, 1.0).expect("normal");
    for k in 0..2000 {
        let up = [n.sample(&mut rng), n.sample(&mut rng), n.sample(&mut rng)];
        // Alike measured, except for a few long holds.
        let samples = if rng.random_range(0..50) == 0 {
            5000
        } else {
            300
        };
        let mut p = pose_at(up, 400.0, samples);
        p.t_end_s = k as f64;
        set.offer(p, DIR);
        assert!(set.len() <= 40);
    }
    assert_eq!(set.len(), 40);
    // Spread: every reference direction stays within 30° of a pose (40 poses evenly
    // spread are ~32° apart) and the scatter is near 1/3.
    let cov = set.coverage(DIR);
    assert!(
        cov.missing
            .iter()
            .all(|m| m.nearest_deg.is_some_and(|a| a < 30.0)),
        "{:?}",
        cov.missing
    );
    assert!(cov.spread > 0.25, "spread {}", cov.spread);
    // Among alike poses the older go first: most of the set is from the second half
    // (28 of 40 with this seed).
    let recent = set.poses().iter().filter(|p| p.t_end_s >= 1000.0).count();
    assert!(recent > 24, "{recent} of 40 from the second half");
}

#[test]
fn poses_the_cap_drops_the_less_well_measured_of_the_closest_pair() {
    let mut set = PoseSet::new(PoseSetConfig {
        max_poses: 3,
        ..PoseSetConfig::default()
    });
    set.offer(pose_at(tilt(0.0), 400.0, 1000), DIR);
    set.offer(pose_at(tilt(90.0), 400.0, 100), DIR);
    set.offer(pose_at(tilt(180.0), 400.0, 100), DIR);
    // 10° from the well-measured first pose and worse measured: it is the one dropped.
    let o = set.offer(pose_at(tilt(10.0), 400.0, 100), DIR);
    assert!(
        matches!(
            o,
            Offer::Merged {
                index: 0,
                how: MergeHow::KeptBetter,
                ..
            }
        ),
        "{o:?}"
    );
    // Better measured than the first: the first goes.
    let o = set.offer(pose_at(tilt(10.0), 400.0, 5000), DIR);
    assert!(
        matches!(
            o,
            Offer::Added {
                index: 2,
                evicted: Some(Evicted { index: 0, .. })
            }
        ),
        "{o:?}"
    );
    assert_eq!(set.len(), 3);
    assert_eq!(set.poses()[2].n, 5000);
}

#[test]
fn poses_distinct_poses_are_added() {
    let mut set = PoseSet::new(PoseSetConfig::default());
    for (k, deg) in [0.0, 30.0, 60.0, 90.0].into_iter().enumerate() {
        assert_eq!(
            set.offer(pose_at(tilt(deg), 400.0, 100), DIR),
            Offer::Added {
                index: k,
                evicted: None
            }
        );
    }
    assert_eq!(set.len(), 4);
}

#[test]
fn poses_nan_is_rejected_and_does_not_poison_the_set() {
    let mut set = PoseSet::new(PoseSetConfig::default());
    set.offer(pose_at(tilt(0.0), 400.0, 100), DIR);
    let mut bad = pose_at(tilt(0.1), 400.0, 100);
    bad.mean[1] = f64::NAN;
    assert!(matches!(set.offer(bad, DIR), Offer::Rejected { .. }));
    let mut bad = pose_at(tilt(0.1), 400.0, 100);
    bad.var[2] = f64::INFINITY;
    assert!(matches!(set.offer(bad, DIR), Offer::Rejected { .. }));
    let zero = Pose::from_mean([32768.0; 3], [1.0; 3], 10);
    assert!(matches!(set.offer(zero, DIR), Offer::Rejected { .. }));
    assert_eq!(set.poses(), &[pose_at(tilt(0.0), 400.0, 100)]);
    let restored = PoseSet::from_poses(vec![bad, pose_at(tilt(40.0), 1.0, 1)]);
    assert_eq!(restored.len(), 1);
    // A map that yields NaN for everything: nothing is added, nothing panics.
    let nan_map = |_: [f64; 3]| [f64::NAN; 3];
    assert!(matches!(
        set.offer(pose_at(tilt(50.0), 1.0, 10), &nan_map),
        Offer::Rejected { .. }
    ));
    let c = set.coverage(&nan_map);
    assert_eq!(c.covered.len(), 0);
    assert_eq!(c.spread, 0.0);
}

#[test]
fn poses_remove() {
    let mut set = PoseSet::new(PoseSetConfig::default());
    set.offer(pose_at(tilt(0.0), 1.0, 10), DIR);
    set.offer(pose_at(tilt(90.0), 1.0, 10), DIR);
    assert!(set.remove(5).is_none());
    assert_eq!(set.remove(0), Some(pose_at(tilt(0.0), 1.0, 10)));
    assert_eq!(set.len(), 1);
}

#[test]
fn poses_reference_directions_are_the_cube() {
    let r = reference_directions();
    for u in r {
        assert!((norm(u) - 1.0).abs() < 1e-15);
    }
    for i in 0..26 {
        for j in 0..i {
            assert!(angle_deg(r[i], r[j]) > 35.0, "{:?} {:?}", r[i], r[j]);
        }
    }
    let nz = |u: [f64; 3]| u.iter().filter(|c| **c != 0.0).count();
    assert!(r[..6].iter().all(|u| nz(*u) == 1));
    assert!(r[6..18].iter().all(|u| nz(*u) == 2));
    assert!(r[18..].iter().all(|u| nz(*u) == 3));
}

#[test]
fn poses_coverage_and_spread() {
    let faces = [
        [1.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, -1.0],
    ];
    let set = PoseSet::from_poses(faces.iter().map(|u| pose_at(*u, 1.0, 100)).collect());
    let c = set.coverage(DIR);
    assert_eq!(c.covered.len(), 6);
    assert_eq!(c.missing.len(), 20);
    assert!(c.covered.iter().all(|r| r.index < 6));
    for m in &c.missing {
        let a = m.nearest_deg.unwrap();
        assert!(a > 44.9, "{m:?}");
    }
    assert!((c.spread - 1.0 / 3.0).abs() < 1e-9, "{}", c.spread);

    // All in the x–z plane: spread 0.
    let plane = PoseSet::from_poses(
        (0..8)
            .map(|k| pose_at(tilt(45.0 * k as f64), 1.0, 100))
            .collect(),
    );
    assert!(plane.coverage(DIR).spread < 1e-9);

    let empty = PoseSet::new(PoseSetConfig::default()).coverage(DIR);
    assert_eq!(empty.missing.len(), 26);
    assert!(empty.missing.iter().all(|r| r.nearest_deg.is_none()));
    assert_eq!(empty.spread, 0.0);
}

#[test]
fn poses_reference_names_are_what_describe_direction_says() {
    for r in reference_directions() {
        assert_eq!(reference_name(r), Some(describe_direction(r)), "{r:?}");
    }
}

#[test]
fn poses_describe_direction_in_words() {
    assert_eq!(describe_direction([1.0, 0.0, 0.0]), "+X up");
    assert_eq!(describe_direction([0.0, -2.0, 0.0]), "−Y up");
    assert_eq!(
        describe_direction([0.0, 1.0, 1.0]),
        "halfway between +Y up and +Z up"
    );
    assert_eq!(
        describe_direction([1.0, -1.0, 1.0]),
        "a corner up: +X, −Y and +Z equally up"
    );
    assert_eq!(describe_direction(tilt(3.0)), "+Z up");
    assert_eq!(describe_direction(tilt(15.0)), "15° from +Z up");
    assert_eq!(describe_direction([0.0; 3]), "an undefined direction");
    assert_eq!(
        describe_direction([f64::NAN, 0.0, 1.0]),
        "an undefined direction"
    );
    let names: std::collections::HashSet<String> = reference_directions()
        .into_iter()
        .map(describe_direction)
        .collect();
    assert_eq!(names.len(), 26);
}

#[test]
fn poses_nominal_direction_on_counts() {
    let d = nominal_direction([32768.0, 32768.0, 32768.0 + 16384.0]);
    assert_eq!(d, [0.0, 0.0, 1.0]);
    let d = nominal_direction([32768.0 - 16384.0, 32768.0, 32768.0]);
    assert_eq!(d, [-1.0, 0.0, 0.0]);
    // Signed counts / physical units: no offset.
    let d = nominal_direction([0.0, -16384.0, 10.0]);
    assert!((d[1] + 1.0).abs() < 1e-6);
    let d = nominal_direction([0.1, 0.2, 9.8]);
    assert!((d[2] - 0.9997).abs() < 1e-3);
    assert_eq!(nominal_direction([32768.0; 3]), [0.0; 3]);
    assert_eq!(nominal_direction([f64::NAN, 1.0, 1.0]), [0.0; 3]);
}

#[test]
fn poses_config_serde() {
    let c: PoseSetConfig = toml::from_str("merge_deg = 8.0").unwrap();
    assert_eq!(c.merge_deg, 8.0);
    assert_eq!(c.same_deg, 0.5);
    assert!(toml::from_str::<PoseSetConfig>("merge = 8.0").is_err());
}

/// One position held at 20 °C and again at 30 °C: averaged by direction alone, kept apart
/// under `merge_temp_c` (a rig measuring the drift), averaged again within the limit; a pose
/// without a temperature merges by direction.
#[test]
fn poses_at_different_temperatures_are_not_merged_under_merge_temp_c() {
    let raw = raw_of([0.0, 0.0, 1.0]);
    let at = |t: Option<f64>| {
        let mut p = Pose::from_mean(raw, [1e-4; 3], 200);
        p.temp_c = t;
        p
    };
    let offer = |limit: Option<f64>, second: Pose| {
        let mut set = PoseSet::new(PoseSetConfig {
            merge_temp_c: limit,
            ..PoseSetConfig::default()
        });
        set.offer(at(Some(20.0)), DIR);
        set.offer(second, DIR)
    };
    let averaged = |o: &Offer| {
        matches!(
            o,
            Offer::Merged {
                how: MergeHow::Averaged,
                ..
            }
        )
    };
    assert!(averaged(&offer(None, at(Some(30.0)))));
    let apart = offer(Some(1.0), at(Some(30.0)));
    assert!(matches!(apart, Offer::Added { index: 1, .. }), "{apart:?}");
    assert!(averaged(&offer(Some(1.0), at(Some(20.8)))));
    assert!(averaged(&offer(Some(1.0), at(None))));
}
