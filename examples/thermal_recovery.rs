//! How well the thermal fits recover a known thermal truth. Not part of `cargo test` (a
//! figure, not a check):
//!
//! ```text
//! cargo run --release --example thermal_recovery -- --seeds 50
//! ```
//!
//! Per seed, two simulated units with the simulator's drawn parameters and thermal truth
//! (`accelcal_sim::thermal::draw`: offset drift within ±2 mg/°C, ±0.02 mg/°C², ±5e-4 mg/°C³,
//! scale slope within ±300 ppm/°C, reference 30 °C):
//!
//! - a **soak**: one hold with +Z up for an hour while the unit warms from 15 °C towards 45 °C
//!   (τ = 15 min), 20 Hz; binned and fitted by `thermal::soak`. In one orientation the scale
//!   slope is part of the offset's c1 (`k_i·b_i·(e_i·a)`), so the truth it is held against is
//!   that effective c1.
//! - a **rig**: 16 well-spread holds of 4 s at 100 Hz, collected three times over while the
//!   temperature rises 5 °C/min
//!   from 18 °C; each hold's samples after the first second are its pose (mean, variance,
//!   mean temperature); fitted by `fit::thermal` with the nine parameters.
//!
//! For every coefficient: the fraction of seeds whose estimate is within 4σ of the truth
//! among the seeds whose chosen order fitted it ("fitted": a term the order left out has no
//! σ to judge it by), the Monte-Carlo spread of the error against the mean σ,
//! and the held-out error before and after the model: the soak's odd bins from a fit of its
//! even bins (reading − reading at `T_ref`, mg), the rig's every fourth pose from a fit of the
//! others (`|a| − g`, mg; before: the nine-parameter fit of the same poses ignoring
//! temperature).

// Axis × coefficient tables are indexed as the model writes them (`[axis][k]`).
#![allow(clippy::needless_range_loop)]

use accelcal::fit::thermal::fit_poses;
use accelcal::fit::{fit, FitOptions};
use accelcal::frame::Frame;
use accelcal::model::{Params, STANDARD_GRAVITY};
use accelcal::pose::Pose;
use accelcal::simulate::script::{spread_directions, HoldSpec, ScriptSpec};
use accelcal::simulate::thermal::{draw, Thermal, ThermalTruth, Warmup};
use accelcal::simulate::{SimConfig, Simulator, Temperature};
use accelcal::thermal::soak::{fit_soak, SoakBins};
use accelcal::thermal::{ThermalModel, ThermalOptions};
use clap::Parser;
use rand::SeedableRng;

#[derive(Parser, Debug)]
struct Args {
    /// Seeds (simulated soaks and rigs each).
    #[arg(long, default_value_t = 50)]
    seeds: u64,
}

const T_REF_C: f64 = 30.0;
const MG: f64 = STANDARD_GRAVITY * 1e-3;

fn sim(
    seed: u64,
    script: ScriptSpec,
    rate_hz: f64,
    temp: Temperature,
    warmup: Option<Warmup>,
) -> (Simulator, ThermalTruth) {
    let th = draw(seed, T_REF_C);
    let cfg = SimConfig {
        seed,
        rate_hz,
        temperature: temp,
        thermal: Thermal {
            truth: Some(th),
            warmup,
        },
        script,
        ..SimConfig::default()
    };
    (Simulator::new(cfg).expect("simulator"), th)
}

/// One soak: estimates and σ of c1..c3 per axis against the effective truth (raw units), and
/// the held-out RMS before/after (mg).
struct Outcome {
    err_sigma: Vec<(usize, f64, f64)>,
    before_mg: f64,
    after_mg: f64,
    orders: [u8; 3],
}

fn coef_errors(m: &ThermalModel, truth: &[[f64; 3]; 3]) -> Vec<(usize, f64, f64)> {
    let mut out = Vec::new();
    for i in 0..3 {
        for k in 0..3 {
            let (e, s) = (m.offset_raw_per_c_k[i][k], m.offset_sigma_raw_per_c_k[i][k]);
            // A term the chosen order left out has no σ: counted under "fitted", not judged.
            let s = if s > 0.0 { s } else { f64::NAN };
            out.push((3 * k + i, e - truth[i][k], s));
        }
    }
    out
}

fn soak(seed: u64) -> Outcome {
    let temp = Temperature {
        start_c: 15.0,
        drift_c_per_min: 0.0,
        text_column: true,
    };
    let script = ScriptSpec::Listed(vec![HoldSpec {
        up: [0.0, 0.0, 1.0],
        hold_s: 3600.0,
    }]);
    let (mut s, th) = sim(
        seed,
        script,
        20.0,
        temp,
        Some(Warmup {
            end_c: 45.0,
            tau_s: 900.0,
        }),
    );
    let p = s.truth().params;
    let mut all = SoakBins::new(0.5);
    while let Some(c) = s.next_chunk() {
        let Some(x) = c.sample else { continue };
        all.push(&Frame {
            t_s: x.t_s,
            raw: x.raw,
            temp_c: x.temp_c,
            gyro_rad_s: None,
        });
    }
    let opts = ThermalOptions {
        t_ref_c: Some(T_REF_C),
        ..ThermalOptions::default()
    };
    let bins = all.bins(opts.min_bin_samples);
    let f = fit_soak(&bins, &opts).expect("soak fit");
    let clean = p.invert([0.0, 0.0, STANDARD_GRAVITY]).expect("geometry");
    let truth: [[f64; 3]; 3] = std::array::from_fn(|i| {
        let b = p.scale[i].abs();
        let c = th.offset_ms2_per_c_k[i];
        [
            b * c[0] + th.scale_slope_per_c[i] * (clean[i] - p.offset[i]),
            b * c[1],
            b * c[2],
        ]
    });
    // Held out: fit the even bins, predict the odd ones.
    let (train, test): (Vec<_>, Vec<_>) = bins.iter().enumerate().partition(|(k, _)| k % 2 == 0);
    let train: Vec<_> = train.into_iter().map(|(_, b)| *b).collect();
    let h = fit_soak(&train, &opts).expect("even bins");
    let (mut before, mut after, mut n) = (0.0, 0.0, 0.0);
    for (_, b) in test {
        let d = h.model.offset_drift(b.temp_c);
        for i in 0..3 {
            let dev = b.mean[i] - h.reading_at_ref[i];
            before += (dev / p.scale[i].abs() / MG).powi(2);
            after += ((dev - d[i]) / p.scale[i].abs() / MG).powi(2);
            n += 1.0;
        }
    }
    Outcome {
        err_sigma: coef_errors(&f.model, &truth),
        before_mg: (before / n).sqrt(),
        after_mg: (after / n).sqrt(),
        orders: f.model.order,
    }
}

/// Each hold's samples after its first second: its pose at its mean temperature.
fn rig_poses(s: &mut Simulator) -> Vec<Pose> {
    let mut groups: Vec<Vec<(f64, [f64; 3], f64)>> = Vec::new();
    let mut start = Vec::new();
    while let Some(c) = s.next_chunk() {
        let Some(x) = c.sample else { continue };
        let Some(h) = x.hold else { continue };
        if groups.len() <= h {
            groups.resize(h + 1, Vec::new());
            start.resize(h + 1, x.t_s);
        }
        if x.t_s - start[h] >= 1.0 {
            groups[h].push((x.t_s, x.raw, x.temp_c.unwrap_or(f64::NAN)));
        }
    }
    groups
        .iter()
        .filter(|g| g.len() > 10)
        .map(|g| {
            let n = g.len() as f64;
            let mean: [f64; 3] = std::array::from_fn(|i| g.iter().map(|s| s.1[i]).sum::<f64>() / n);
            let var = std::array::from_fn(|i| {
                g.iter().map(|s| (s.1[i] - mean[i]).powi(2)).sum::<f64>() / (n - 1.0)
            });
            Pose {
                t_start_s: g[0].0,
                t_end_s: g[g.len() - 1].0,
                temp_c: Some(g.iter().map(|s| s.2).sum::<f64>() / n),
                ..Pose::from_mean(mean, var, g.len() as u64)
            }
        })
        .collect()
}

fn abs_a_error_mg(p: &Params, m: Option<&ThermalModel>, pose: &Pose) -> f64 {
    let x = match (m, pose.temp_c) {
        (Some(m), Some(t)) => m.correct(p, pose.mean, t),
        _ => pose.mean,
    };
    let cal = p.calibration().expect("calibration");
    (cal.magnitude(x) - STANDARD_GRAVITY) / MG
}

fn rig(seed: u64) -> Outcome {
    let temp = Temperature {
        start_c: 18.0,
        drift_c_per_min: 5.0,
        text_column: true,
    };
    // A rig's pose set, collected three times while the temperature rises.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let dirs = spread_directions(&mut rng, 16);
    let holds = (0..3)
        .flat_map(|_| dirs.iter().map(|&up| HoldSpec { up, hold_s: 4.0 }))
        .collect();
    let script = ScriptSpec::Listed(holds);
    let (mut s, th) = sim(seed, script, 100.0, temp, None);
    let p = s.truth().params;
    let poses = rig_poses(&mut s);
    let opts = ThermalOptions {
        t_ref_c: Some(T_REF_C),
        ..ThermalOptions::default()
    };
    let f = fit_poses(&poses, &opts, &FitOptions::default()).expect("rig fit");
    let truth: [[f64; 3]; 3] =
        std::array::from_fn(|i| th.offset_ms2_per_c_k[i].map(|c| c * p.scale[i].abs()));
    let mut err_sigma = coef_errors(&f.model, &truth);
    let slope = f
        .model
        .scale_slope_per_c
        .zip(f.model.scale_slope_sigma_per_c);
    for i in 0..3 {
        let (e, s) = slope.map_or((f64::NAN, f64::NAN), |(k, s)| (k[i], s[i]));
        err_sigma.push((9 + i, e - th.scale_slope_per_c[i], s));
    }
    let (train, test): (Vec<_>, Vec<_>) = poses.iter().enumerate().partition(|(k, _)| k % 4 != 0);
    let train: Vec<Pose> = train.into_iter().map(|(_, p)| *p).collect();
    let plain = fit(&train, &FitOptions::default(), None).expect("nine-parameter fit");
    let joint = fit_poses(&train, &opts, &FitOptions::default()).expect("held-out fit");
    let rms = |v: Vec<f64>| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let before = rms(test
        .iter()
        .map(|(_, q)| abs_a_error_mg(&plain.params, None, q))
        .collect());
    let after = rms(test
        .iter()
        .map(|(_, q)| abs_a_error_mg(&joint.params, Some(&joint.model), q))
        .collect());
    Outcome {
        err_sigma,
        before_mg: before,
        after_mg: after,
        orders: f.model.order,
    }
}

const NAMES: [&str; 12] = [
    "c1 x", "c1 y", "c1 z", "c2 x", "c2 y", "c2 z", "c3 x", "c3 y", "c3 z", "k x", "k y", "k z",
];

fn table(title: &str, outs: &[Outcome], rows: usize) {
    println!("\n{title} ({} seeds)\n", outs.len());
    println!("| coefficient | within 4σ | fitted | MC spread of error | mean σ | spread / σ |");
    println!("|---|---|---|---|---|---|");
    let (mut inside, mut total) = (0usize, 0usize);
    for r in 0..rows {
        let es: Vec<(f64, f64)> = outs
            .iter()
            .filter_map(|o| o.err_sigma.iter().find(|e| e.0 == r).map(|e| (e.1, e.2)))
            .collect();
        let fitted: Vec<&(f64, f64)> = es.iter().filter(|e| e.1.is_finite()).collect();
        let ok = fitted.iter().filter(|e| e.0.abs() <= 4.0 * e.1).count();
        inside += ok;
        total += fitted.len();
        let n = fitted.len().max(1) as f64;
        let mean_e = fitted.iter().map(|e| e.0).sum::<f64>() / n;
        let spread = (fitted.iter().map(|e| (e.0 - mean_e).powi(2)).sum::<f64>()
            / (n - 1.0).max(1.0))
        .sqrt();
        let mean_s = fitted.iter().map(|e| e.1).sum::<f64>() / n;
        println!(
            "| {} | {}/{} | {}/{} | {:.3e} | {:.3e} | {:.2} |",
            NAMES[r],
            ok,
            fitted.len(),
            fitted.len(),
            es.len(),
            spread,
            mean_s,
            spread / mean_s
        );
    }
    let (b, a) = (
        outs.iter().map(|o| o.before_mg).sum::<f64>() / outs.len() as f64,
        outs.iter().map(|o| o.after_mg).sum::<f64>() / outs.len() as f64,
    );
    let mut hist = [0usize; 4];
    outs.iter()
        .flat_map(|o| o.orders)
        .for_each(|k| hist[k as usize] += 1);
    println!(
        "\nall fitted coefficients within 4σ: {inside}/{total} ({:.1} %)",
        100.0 * inside as f64 / total.max(1) as f64
    );
    println!(
        "orders chosen (per axis): 0: {}, 1: {}, 2: {}, 3: {}",
        hist[0], hist[1], hist[2], hist[3]
    );
    println!("held-out RMS error, mean over seeds: before {b:.3} mg, after {a:.3} mg");
}

fn main() {
    let a = Args::parse();
    let soaks: Vec<Outcome> = (0..a.seeds).map(|s| soak(1000 + s)).collect();
    table(
        "Soak (one orientation, 15 → 45 °C warm-up, 1 h at 20 Hz); raw units are m/s²",
        &soaks,
        9,
    );
    let rigs: Vec<Outcome> = (0..a.seeds).map(|s| rig(2000 + s)).collect();
    table(
        "Rig (16 orientations × 3 passes, 4 s holds, from 18 °C at 5 °C/min, 100 Hz); k in 1/°C",
        &rigs,
        12,
    );
}
