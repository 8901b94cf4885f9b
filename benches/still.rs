//! Throughput of the stillness detector's hot path (`push`), in frames per second.
//!
//! The stream alternates 3 s holds and 1.5 s turns at 100 Hz, in unsigned counts with σ = 20,
//! so it exercises the window, the delay line, pose accumulation and the state changes.

use accelcal::frame::Frame;
use accelcal::still::{StillConfig, StillDetector};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use std::hint::black_box;

fn stream(n: usize) -> Vec<Frame> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let noise = Normal::new(0.0, 20.0).unwrap();
    let dirs = [
        [0.0, 0.0, 1.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [-1.0, 0.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, -1.0],
    ];
    (0..n)
        .map(|i| {
            let t = i as f64 / 100.0;
            let cycle = t / 4.5;
            let k = cycle.floor() as usize;
            let phase = (cycle - k as f64) * 4.5;
            let (a, b) = (dirs[k % 6], dirs[(k + 1) % 6]);
            let s = ((phase - 3.0) / 1.5).clamp(0.0, 1.0);
            let raw = std::array::from_fn(|j| {
                32768.0 + 16384.0 * ((1.0 - s) * a[j] + s * b[j]) + noise.sample(&mut rng)
            });
            Frame {
                t_s: t,
                raw,
                temp_c: None,
                gyro_rad_s: None,
            }
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let frames = stream(1 << 20);
    let mut g = c.benchmark_group("still");
    g.throughput(Throughput::Elements(frames.len() as u64));
    g.sample_size(20);
    g.bench_function("push", |b| {
        let mut out = Vec::with_capacity(64);
        b.iter(|| {
            let mut det = StillDetector::new(StillConfig::default());
            for f in &frames {
                det.push(black_box(f), &mut out);
                out.clear();
            }
            det.finish(&mut out);
            black_box(out.len())
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
