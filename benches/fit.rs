//! Fit latency on 30 pose means: the fit the core runs on every pose change (outliers, σ,
//! 10-fold held-out, six-parameter model), cold and warm-started after one more pose.
//!
//! `cargo bench --bench fit`. Before timing it prints the fit's accuracy on the same 30 poses
//! in m/s² and in raw 16-bit counts. The side-by-side with the Rust peer `imu-calib` is not
//! built here: imu-calib needs nalgebra 0.35, the core's reference solver in tests
//! (`levenberg-marquardt`) needs 0.34, and the lock carries one nalgebra.

use accelcal::fit::{fit, FitOptions};
use accelcal::model::Params;
use accelcal::pose::Pose;
use criterion::{criterion_group, criterion_main, Criterion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::hint::black_box;

const G: f64 = 9.80665;

fn truth(counts: bool) -> Params {
    let r = std::f64::consts::FRAC_PI_2;
    let (d1, d2, d3) = (
        0.8f64.to_radians(),
        -1.2f64.to_radians(),
        0.5f64.to_radians(),
    );
    if counts {
        Params {
            offset: [30950.0, 29420.0, 31810.0],
            scale: [414.0, 409.7, 419.2],
            phi_rad: r + d1,
            psi_rad: r + d2,
            theta_rad: r + d3,
        }
    } else {
        Params {
            offset: [0.31, -0.22, 0.45],
            scale: [1.012, 0.987, 1.004],
            phi_rad: r + d1,
            psi_rad: r + d2,
            theta_rad: r + d3,
        }
    }
}

fn poses(p: &Params, n: usize, seed: u64) -> Vec<Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = 0.01 * p.scale[0];
    let nd = Normal::new(0.0, noise / 10.0).unwrap();
    (0..n)
        .map(|_| {
            let u = loop {
                let v: [f64; 3] = [
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                ];
                let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                if l > 0.2 && l < 1.0 {
                    break [v[0] / l, v[1] / l, v[2] / l];
                }
            };
            let raw = p.invert([u[0] * G, u[1] * G, u[2] * G]).unwrap();
            Pose::from_mean(
                [
                    raw[0] + nd.sample(&mut rng),
                    raw[1] + nd.sample(&mut rng),
                    raw[2] + nd.sample(&mut rng),
                ],
                [noise * noise; 3],
                100,
            )
        })
        .collect()
}

/// RMS of |a| − g over the poses for a calibration.
fn rms(p: &Params, ps: &[Pose]) -> f64 {
    let c = p.calibration().unwrap();
    (ps.iter()
        .map(|q| (c.magnitude(q.mean) - G).powi(2))
        .sum::<f64>()
        / ps.len() as f64)
        .sqrt()
}

fn accuracy_table() {
    println!("accuracy on 30 poses (σ = 0.01 m/s² per sample, 100 samples per pose):");
    for (label, counts) in [("m/s²", false), ("raw counts", true)] {
        let t = truth(counts);
        let ps = poses(&t, 30, 1);
        let ours = fit(&ps, &opts(), None).map(|f| rms(&f.params, &ps));
        println!(
            "  {label:11} accelcal             RMS |a|−g = {}",
            ours.map(|v| format!("{v:.2e} m/s²"))
                .unwrap_or("failed".into())
        );
    }
}

fn opts() -> FitOptions {
    FitOptions {
        g: G,
        ..FitOptions::default()
    }
}

fn benches(c: &mut Criterion) {
    accuracy_table();
    let t = truth(false);
    let ps = poses(&t, 31, 2);
    let thirty = &ps[..30];
    let prev = fit(thirty, &opts(), None).unwrap().params;
    let mut g = c.benchmark_group("fit_30_poses");
    // `accelcal fit` on a log: one fit from nothing at the end.
    g.bench_function("accelcal_full_report", |b| {
        b.iter(|| fit(black_box(thirty), &opts(), None))
    });
    // What the core does when a pose arrives: the same fit of 31 poses, warm-started from the
    // 30-pose solution.
    g.bench_function("accelcal_full_report_one_more_pose", |b| {
        b.iter(|| fit(black_box(&ps), &opts(), Some(&prev)))
    });
    g.finish();
}

criterion_group!(fit_benches, benches);
criterion_main!(fit_benches);
