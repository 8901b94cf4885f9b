//! Pose capture against the simulator's truth: how many holds become poses, how many seconds
//! of samples each keeps, and whether any motion leaks into a pose mean. Not part of
//! `cargo test` (a figure, not a check):
//!
//! ```text
//! cargo run --release --example holds_table
//! cargo run --release --example holds_table -- --rates 50,100,200,400,1000 --trials 8
//! ```
//!
//! Each trial is one simulated session (16-bit counts, noise 0.01 m/s² ≈ 4 counts, the
//! simulator's eased moves with hand tremor and linear acceleration between holds, and the
//! decaying wobble at the start of each hold): a 6 s first hold, then 24 holds of
//! `SETTLE_S + L` seconds, so each has `L` seconds of true stillness after the wobble has
//! died out. The first hold (where the noise floor is learned) is not counted. A hold is
//! *captured* when a final pose lies inside it; *kept* is the pose's span in seconds. The bias
//! check takes every final pose: its mean must be within 3 σ of the mean (σ² = var/n from the
//! pose's own samples) of the true still reading on every axis, and a pose outside every hold
//! counts as a failure.

use accelcal::frame::Frame;
use accelcal::simulate::device::Units;
use accelcal::simulate::script::{HoldSpec, ScriptSpec, SETTLE_S};
use accelcal::simulate::{SimConfig, SimEvent, Simulator};
use accelcal::still::{StillConfig, StillDetector, StillEvent};
use clap::Parser;

#[derive(Parser, Debug)]
struct Args {
    /// Sample rates (Hz), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "50,200,1000")]
    rates: Vec<f64>,
    /// Seconds of true stillness per hold, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1.0,1.2,1.5,2.0,3.0")]
    holds: Vec<f64>,
    /// Sessions per cell (24 counted holds each).
    #[arg(long, default_value_t = 4)]
    trials: u64,
    #[arg(long)]
    window_s: Option<f64>,
    #[arg(long)]
    min_hold_s: Option<f64>,
    #[arg(long)]
    k: Option<f64>,
}

const HOLDS_PER_TRIAL: usize = 24;

#[derive(Default)]
struct Cell {
    holds: usize,
    captured: usize,
    kept_s: f64,
    poses: usize,
    within_3sigma: usize,
    /// Samples of true stillness (after the wobble) in the captured holds.
    still_samples: f64,
    /// Of those, the samples inside a final pose of the hold.
    kept_still_samples: f64,
    discarded: std::collections::BTreeMap<String, usize>,
}

struct TrueHold {
    still_from_s: f64,
    end_s: f64,
    raw: [f64; 3],
}

fn trial(rate_hz: f64, still_s: f64, seed: u64, cfg: &StillConfig, cell: &mut Cell) {
    // Directions from a spread script of the same seed, durations set here.
    let dirs = {
        let sc = SimConfig {
            seed,
            script: ScriptSpec::Spread {
                poses: HOLDS_PER_TRIAL + 1,
                hold_s: 1.0,
            },
            ..SimConfig::default()
        };
        Simulator::new(sc).expect("simulator").holds().to_vec()
    };
    let listed: Vec<HoldSpec> = dirs
        .iter()
        .enumerate()
        .map(|(i, h)| HoldSpec {
            up: h.up,
            hold_s: if i == 0 { 6.0 } else { SETTLE_S + still_s },
        })
        .collect();
    let sc = SimConfig {
        seed,
        units: Units::Counts,
        rate_hz,
        noise_ms2: 0.01,
        script: ScriptSpec::Listed(listed),
        ..SimConfig::default()
    };
    let mut sim = Simulator::new(sc).expect("simulator");
    let truth = *sim.truth();
    let mut det = StillDetector::new(cfg.clone());
    let mut out = Vec::new();
    let mut holds: Vec<TrueHold> = Vec::new();
    let mut poses = Vec::new();
    while let Some(c) = sim.next_chunk() {
        for e in &c.events {
            match *e {
                SimEvent::HoldStart {
                    still_from_s, up, ..
                } => holds.push(TrueHold {
                    still_from_s,
                    end_s: f64::INFINITY,
                    raw: truth
                        .params
                        .invert(up.map(|u| u * truth.g))
                        .expect("valid sensor"),
                }),
                SimEvent::HoldEnd { t_s, .. } => {
                    if let Some(h) = holds.last_mut() {
                        h.end_s = t_s;
                    }
                }
                _ => {}
            }
        }
        if let Some(s) = c.sample {
            det.push(
                &Frame {
                    t_s: s.t_s,
                    raw: s.raw,
                    temp_c: None,
                    gyro_rad_s: None,
                },
                &mut out,
            );
        }
        for e in out.drain(..) {
            match e {
                StillEvent::Final { pose } => poses.push(pose),
                StillEvent::Discarded { reason, .. }
                    if std::env::var_os("HOLDS_DEBUG").is_some() =>
                {
                    let key: String = reason.chars().take(24).collect();
                    *cell.discarded.entry(key).or_default() += 1;
                    eprintln!("t={:.2} {reason}", c.t_s);
                }
                _ => {}
            }
        }
    }
    det.finish(&mut out);
    for e in out.drain(..) {
        if let StillEvent::Final { pose } = e {
            poses.push(pose);
        }
    }
    let mut captured = vec![0.0f64; holds.len()];
    let mut kept_still = vec![0.0f64; holds.len()];
    for p in &poses {
        cell.poses += 1;
        // The hold it overlaps most (a sample or two into the move is judged by the bias).
        let overlap =
            |h: &TrueHold| p.t_end_s.min(h.end_s) - p.t_start_s.max(h.still_from_s - SETTLE_S);
        let Some(k) = (0..holds.len())
            .filter(|&k| overlap(&holds[k]) > 0.0)
            .max_by(|&a, &b| overlap(&holds[a]).total_cmp(&overlap(&holds[b])))
        else {
            if std::env::var_os("HOLDS_DEBUG").is_some() {
                let h = holds
                    .iter()
                    .min_by(|a, b| {
                        (a.still_from_s - p.t_start_s)
                            .abs()
                            .total_cmp(&(b.still_from_s - p.t_start_s).abs())
                    })
                    .expect("a hold");
                eprintln!(
                    "outside every hold: pose {:.3}..{:.3}, hold {:.3}..{:.3}",
                    p.t_start_s,
                    p.t_end_s,
                    h.still_from_s - SETTLE_S,
                    h.end_s
                );
            }
            continue;
        };
        captured[k] += p.t_end_s - p.t_start_s + 1.0 / rate_hz;
        let h = &holds[k];
        // Samples on both sides of the hold's end are one sample apart; the last still one
        // is a sample before `end_s`.
        let inside = p.t_end_s.min(h.end_s - 1.0 / rate_hz) - p.t_start_s.max(h.still_from_s);
        if inside >= 0.0 {
            kept_still[k] += (inside * rate_hz).round() + 1.0;
        }
        let ok = (0..3).all(|i| {
            let sd = (p.var[i] / p.n as f64).sqrt();
            (p.mean[i] - h.raw[i]).abs() <= 3.0 * sd
        });
        if ok {
            cell.within_3sigma += 1;
        } else if std::env::var_os("HOLDS_DEBUG").is_some() {
            let z: Vec<f64> = (0..3)
                .map(|i| (p.mean[i] - h.raw[i]) / (p.var[i] / p.n as f64).sqrt())
                .collect();
            eprintln!(
                "bias: pose {:.3}..{:.3} in hold {:.3}..{:.3}: z {z:.1?}",
                p.t_start_s, p.t_end_s, h.still_from_s, h.end_s
            );
        }
    }
    for (k, c) in captured.iter().enumerate().skip(1) {
        let h = &holds[k];
        if h.end_s.is_finite() && *c > 0.0 {
            cell.still_samples += ((h.end_s - h.still_from_s) * rate_hz).round();
            cell.kept_still_samples += kept_still[k];
        }
        cell.holds += 1;
        if *c > 0.0 {
            cell.captured += 1;
            cell.kept_s += c;
        }
    }
}

fn main() {
    let a = Args::parse();
    let mut cfg = StillConfig::default();
    if let Some(w) = a.window_s {
        cfg.window_s = w;
    }
    if let Some(m) = a.min_hold_s {
        cfg.min_hold_s = m;
    }
    if let Some(k) = a.k {
        cfg.k = k;
    }
    println!(
        "detector: {cfg:?}; {} sessions × {HOLDS_PER_TRIAL} holds per cell",
        a.trials
    );
    print!("| rate |");
    for l in &a.holds {
        print!(" {l:.1} s still |");
    }
    println!();
    print!("|---|");
    for _ in &a.holds {
        print!("---|");
    }
    println!();
    let (mut all_poses, mut all_ok) = (0usize, 0usize);
    let mut still_rows = Vec::new();
    for &rate in &a.rates {
        let mut still_row = format!("| {rate} Hz |");
        print!("| {rate} Hz |");
        for &l in &a.holds {
            let mut cell = Cell::default();
            for seed in 1..=a.trials {
                trial(rate, l, seed, &cfg, &mut cell);
            }
            if !cell.discarded.is_empty() {
                eprintln!("{rate} Hz {l} s: discarded {:?}", cell.discarded);
            }
            all_poses += cell.poses;
            all_ok += cell.within_3sigma;
            let holds = cell.captured.max(1) as f64;
            still_row += &format!(
                " {:.0} of {:.0} ({:.1} %) |",
                cell.kept_still_samples / holds,
                cell.still_samples / holds,
                100.0 * cell.kept_still_samples / cell.still_samples.max(1.0)
            );
            let kept = if cell.captured > 0 {
                cell.kept_s / cell.captured as f64
            } else {
                0.0
            };
            print!(
                " {:.0} % · {kept:.2} s |",
                100.0 * cell.captured as f64 / cell.holds.max(1) as f64
            );
        }
        println!();
        still_rows.push(still_row);
    }
    println!();
    println!("per captured hold: samples of true stillness in its pose, of those the hold has:");
    for r in &still_rows {
        println!("{r}");
    }
    println!(
        "pose means within 3σ of the truth on every axis: {all_ok} of {all_poses} ({:.2} %)",
        100.0 * all_ok as f64 / all_poses.max(1) as f64
    );
}
