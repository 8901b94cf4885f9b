//! How much of a log's held-out error the pose geometry alone explains. Not part of
//! `cargo test` (a figure, not a check):
//!
//! ```text
//! cargo run --release --example holdout_noise -- ../shared/data/mpu6050-tomisuarez/example_data_calibration.csv
//! ```
//!
//! The log is calibrated as `accelcal fit` does it. Then its own poses are simulated many
//! times: the fitted parameters as the truth, each pose at its own direction with its own
//! sample count and variance, plus a per-pose error of a given RMS along `|a|` (what a hold's
//! mean misses by: creep, misfit, a segmentation that lands a little off). Each simulated set is
//! fitted like the log and its held-out RMS recorded. If the log's held-out figure sits inside
//! the simulated spread at the per-pose error the fit itself measures, that figure says what
//! ten poses in that geometry give, not how well the holds were cut; and the rows with smaller
//! per-pose errors say how good every pose mean would have to be to reach a target.
//!
//! With `--recut N`, a second table: how much the figure depends on where the poses are cut.
//! N times, each of the log's poses is replaced by a random stretch of its own samples (at
//! least `min_hold_s` long, anywhere inside the pose: every one a segmentation the data does
//! not rule out), and the set is fitted like the log. A figure that moves over that spread
//! cannot rank one segmentation method above another. With `--trim-samples K` as well, each
//! pose instead loses 0 to K samples at each end: how much a few samples at the hold edges move
//! the figure. Re-cut poses are plain means: the turn the detector measures inside a hold,
//! which the fit puts back, is left out (on the MPU-6050 recording it moves a pose's magnitude
//! by at most 4e-5 of g).

use accelcal::cmd::fit::run_files;
use accelcal::fit::{direction_with, fit};
use accelcal::pipeline::CoreConfig;
use accelcal::pose::Pose;
use clap::Parser;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::path::PathBuf;

#[derive(Parser, Debug)]
struct Args {
    /// The log (any format `accelcal fit` detects).
    log: PathBuf,
    /// Simulated pose sets per row.
    #[arg(long, default_value_t = 2000)]
    trials: usize,
    /// Per-pose errors to simulate, m/s² RMS along |a| (comma-separated); the fit's own
    /// model-error estimate is always added as the first row.
    #[arg(long, value_delimiter = ',', default_value = "0,1e-4,3e-4")]
    errors: Vec<f64>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Re-cut trials: each pose replaced by a random stretch of its own samples (0: none).
    #[arg(long, default_value_t = 0)]
    recut: usize,
    /// With `--recut`: instead of any stretch, move each pose's two ends inward by 0 to this
    /// many samples each (the spread a few samples at the hold edges make).
    #[arg(long, default_value_t = 0)]
    trim_samples: usize,
}

/// The pose of `frames` (consecutive samples), as the detector would report it.
fn pose_of(frames: &[accelcal::frame::Frame]) -> Pose {
    let n = frames.len() as f64;
    let mean: [f64; 3] = std::array::from_fn(|i| frames.iter().map(|f| f.raw[i]).sum::<f64>() / n);
    let var: [f64; 3] = std::array::from_fn(|i| {
        frames
            .iter()
            .map(|f| (f.raw[i] - mean[i]).powi(2))
            .sum::<f64>()
            / (n - 1.0).max(1.0)
    });
    let mut p = Pose::from_mean(mean, var, frames.len() as u64);
    p.t_start_s = frames[0].t_s;
    p.t_end_s = frames[frames.len() - 1].t_s;
    p
}

/// `frames` without the `drop` single-sample spikes the core removed before its detector:
/// the frames that stand furthest from both neighbours (in noise σ per axis, from the median
/// absolute successive difference of the stretch).
fn without_spikes(frames: &[accelcal::frame::Frame], drop: usize) -> Vec<accelcal::frame::Frame> {
    if drop == 0 || frames.len() < 3 {
        return frames.to_vec();
    }
    let sigma: [f64; 3] = std::array::from_fn(|i| {
        let mut d: Vec<f64> = frames
            .windows(2)
            .map(|w| (w[1].raw[i] - w[0].raw[i]).abs())
            .collect();
        d.sort_by(f64::total_cmp);
        (d[d.len() / 2] * 1.4826 / std::f64::consts::SQRT_2).max(1e-300)
    });
    let score = |j: usize| {
        if j == 0 || j + 1 == frames.len() {
            return 0.0;
        }
        (0..3)
            .map(|i| {
                let a = (frames[j].raw[i] - frames[j - 1].raw[i]).abs();
                let b = (frames[j].raw[i] - frames[j + 1].raw[i]).abs();
                a.min(b) / sigma[i]
            })
            .fold(0.0, f64::max)
    };
    let mut order: Vec<usize> = (0..frames.len()).collect();
    order.sort_by(|&x, &y| score(y).total_cmp(&score(x)));
    let gone: std::collections::HashSet<usize> = order.into_iter().take(drop).collect();
    (0..frames.len())
        .filter(|j| !gone.contains(j))
        .map(|j| frames[j])
        .collect()
}

/// The held-out RMS (% of g) of the log's poses re-cut `trials` times; prints the table.
fn recut(
    log: &std::path::Path,
    spec: &accelcal::decode::FormatSpec,
    poses: &[Pose],
    opts: &accelcal::fit::FitOptions,
    min_hold_s: f64,
    (trials, trim_samples): (usize, usize),
    rng: &mut ChaCha8Rng,
) -> anyhow::Result<()> {
    use rand::Rng;
    let bytes = std::fs::read(log)?;
    let mut dec = accelcal::decode::decoder_for(spec);
    let mut frames = Vec::new();
    dec.feed(&bytes, &mut frames);
    dec.finish(&mut frames);
    let spans: Vec<Vec<accelcal::frame::Frame>> = poses
        .iter()
        .map(|p| {
            let a = frames.partition_point(|f| f.t_s < p.t_start_s);
            let b = frames.partition_point(|f| f.t_s <= p.t_end_s);
            without_spikes(&frames[a..b], (b - a).saturating_sub(p.n as usize))
        })
        .collect();
    for (p, s) in poses.iter().zip(&spans) {
        anyhow::ensure!(
            s.len() as u64 == p.n,
            "pose at {:.2} s: {} samples in the log, {} in the pose",
            p.t_start_s,
            s.len(),
            p.n
        );
    }
    let mut held = Vec::with_capacity(trials);
    let mut refused = 0usize;
    for _ in 0..trials {
        let set: Vec<Pose> = spans
            .iter()
            .map(|s| {
                if trim_samples > 0 {
                    let k = trim_samples.min(s.len().saturating_sub(2) / 2);
                    let head = rng.random_range(0..=k);
                    let tail = rng.random_range(0..=k);
                    return pose_of(&s[head..s.len() - tail]);
                }
                let t0 = s[0].t_s;
                let min_n = s
                    .partition_point(|f| f.t_s < t0 + min_hold_s)
                    .clamp(2, s.len());
                let len = rng.random_range(min_n..=s.len());
                let start = rng.random_range(0..=s.len() - len);
                pose_of(&s[start..start + len])
            })
            .collect();
        match fit(&set, opts, None) {
            Ok(r) if r.holdout.rms.is_finite() => held.push(100.0 * r.holdout.rms),
            _ => refused += 1,
        }
    }
    held.sort_by(f64::total_cmp);
    println!();
    println!("| re-cut sets | refused | held-out RMS: median | 10 % | 90 % | min | max | sets ≤ 0.02 % |");
    println!("|---|---|---|---|---|---|---|---|");
    if held.is_empty() {
        println!("| 0 | {refused} | — | — | — | — | — | — |");
        return Ok(());
    }
    let below = held.iter().filter(|h| **h <= 0.02).count() as f64;
    println!(
        "| {} | {refused} | {:.4} % | {:.4} % | {:.4} % | {:.4} % | {:.4} % | {:.0} % |",
        held.len(),
        quantile(&held, 0.5),
        quantile(&held, 0.1),
        quantile(&held, 0.9),
        held[0],
        held[held.len() - 1],
        100.0 * below / held.len() as f64
    );
    Ok(())
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let head = accelcal::log_format::read_head(&a.log)?;
    let d = accelcal::log_format::resolve(&a.log, &head, accelcal::log_format::FormatArg::Auto)?;
    let spec = d.spec.clone();
    let cfg = CoreConfig {
        format: d.spec,
        ..CoreConfig::default()
    };
    let min_hold_s = cfg.still.min_hold_s;
    let opts = cfg.fit.clone();
    let run = run_files(std::slice::from_ref(&a.log), cfg, |_| {})?;
    let poses: Vec<Pose> = run.core.poses().to_vec();
    let f = fit(&poses, &opts, None)?;
    let g = f.g;
    let truth = f.params;
    let dir = direction_with(Some(&truth));
    let used: Vec<Pose> = f.used.iter().map(|&i| poses[i]).collect();
    println!(
        "{}: {} poses, RMS |a|−g {:.2e} m/s², model error {:.2e} m/s², held-out RMS {:.4} % of g",
        a.log.display(),
        used.len(),
        f.rms_residual,
        f.model_error,
        100.0 * f.holdout.rms
    );
    println!();
    println!("| per-pose error (m/s²) | sets | held-out RMS: median | 10 % | 90 % | sets ≥ the log's | sets ≤ 0.02 % |");
    println!("|---|---|---|---|---|---|---|");
    let mut rng = ChaCha8Rng::seed_from_u64(a.seed);
    let unit = Normal::new(0.0, 1.0)?;
    let mut rows = vec![f.model_error];
    rows.extend(&a.errors);
    for err in rows {
        let mut held = Vec::with_capacity(a.trials);
        for _ in 0..a.trials {
            let sim: Vec<Pose> = used
                .iter()
                .map(|p| {
                    let u = dir(p.mean);
                    let e = err * unit.sample(&mut rng);
                    let m = g + e;
                    let raw = truth
                        .invert([u[0] * m, u[1] * m, u[2] * m])
                        .expect("the fitted calibration inverts");
                    let vm = p.var_of_mean();
                    let mean: [f64; 3] =
                        std::array::from_fn(|k| raw[k] + vm[k].sqrt() * unit.sample(&mut rng));
                    Pose::from_mean(mean, p.var, p.n)
                })
                .collect();
            if let Ok(s) = fit(&sim, &opts, Some(&truth)) {
                if s.holdout.rms.is_finite() {
                    held.push(100.0 * s.holdout.rms);
                }
            }
        }
        held.sort_by(f64::total_cmp);
        if held.is_empty() {
            println!("| {err:.1e} | 0 | — | — | — | — | — |");
            continue;
        }
        let n = held.len() as f64;
        let above = held.iter().filter(|h| **h >= 100.0 * f.holdout.rms).count() as f64;
        let target = held.iter().filter(|h| **h <= 0.02).count() as f64;
        println!(
            "| {err:.1e} | {} | {:.4} % | {:.4} % | {:.4} % | {:.0} % | {:.0} % |",
            held.len(),
            quantile(&held, 0.5),
            quantile(&held, 0.1),
            quantile(&held, 0.9),
            100.0 * above / n,
            100.0 * target / n
        );
    }
    if a.recut > 0 {
        recut(
            &a.log,
            &spec,
            &used,
            &opts,
            min_hold_s,
            (a.recut, a.trim_samples),
            &mut rng,
        )?;
    }
    Ok(())
}
