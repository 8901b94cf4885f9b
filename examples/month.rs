//! A permanently mounted sensor for a simulated month: random holds, one after another, through
//! the streaming core with the default pose settings (0.5° merge, `max_poses` 200). Prints,
//! per simulated day, the poses in the set, the state file's size (the JSON the daemon would
//! write), the process's RSS and the core's time per pose; at the end the first / last / peak
//! of each. The time is the wall time of the core's work on the frames of a hold (decoder,
//! detector, pose set, swap check and the full fit report), so it is the per-pose cost the
//! daemon pays; simulated time runs as fast as the core does.
//!
//! `cargo run --release --example month -- --days 30`

use accelcal::decode::{Columns, FormatSpec, TextSpec};
use accelcal::io::state::StateFile;
use accelcal::model::Params;
use accelcal::pipeline::{Core, CoreConfig, Event, PoseAction};
use clap::Parser;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::time::Instant;

#[derive(Parser)]
struct Args {
    /// Simulated days.
    #[arg(long, default_value_t = 30.0)]
    days: f64,
    /// Sample rate (Hz).
    #[arg(long, default_value_t = 50.0)]
    rate_hz: f64,
    /// Seconds of each hold.
    #[arg(long, default_value_t = 2.5)]
    hold_s: f64,
    /// Seconds of each move between holds.
    #[arg(long, default_value_t = 1.0)]
    move_s: f64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// `[poses] max_poses` (0: no cap).
    #[arg(long, default_value_t = 200)]
    max_poses: usize,
}

/// One simulated day: poses judged, poses in the set, state bytes, RSS KiB, µs per pose.
type Day = (u64, usize, usize, u64, f64);

fn rss_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse().ok())
        })
        .unwrap_or(0)
}

fn main() {
    let a = Args::parse();
    let mut rng = ChaCha8Rng::seed_from_u64(a.seed);
    let truth = Params {
        offset: [0.21, -0.13, 0.34],
        scale: [1.012, 0.991, 1.004],
        phi_rad: 90.4f64.to_radians(),
        psi_rad: 89.7f64.to_radians(),
        theta_rad: 90.2f64.to_radians(),
    };
    let g = 9.80665;
    let noise = Normal::new(0.0, 0.01).expect("normal");
    let mut cfg = CoreConfig {
        format: FormatSpec::Text(TextSpec::new(Columns::parse("t,x,y,z").expect("columns"))),
        ..CoreConfig::default()
    };
    cfg.poses.max_poses = a.max_poses;
    let format = cfg.format.clone();
    let mut core = Core::new(cfg);
    let dt = 1.0 / a.rate_hz;
    let (mut t, mut day, mut holds, mut poses_in) = (0.0f64, 0u64, 0u64, 0u64);
    // Per-pose times are summed per day, not kept: the example's own memory must not grow
    // with the month it measures.
    let (mut day_us, mut day_n) = (0.0f64, 0u64);
    let (mut first_us, mut first_n) = (0.0f64, 0u64);
    let mut day_rows: Vec<Day> = Vec::new();
    let mut ev = Vec::new();
    let mut line = String::new();
    let mut bytes = Vec::with_capacity(1 << 16);
    let mut up = [0.0, 0.0, 1.0];
    let end_s = a.days * 86_400.0;
    let mut changes = 0;
    let started = Instant::now();
    println!("day  poses  state_bytes  rss_kib  core_us_per_pose(mean of the day)");
    while t < end_s {
        // A move to a random direction, then a hold.
        let to = {
            let v: [f64; 3] = std::array::from_fn(|_| rng.random::<f64>() * 2.0 - 1.0);
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-9);
            v.map(|c| c / n)
        };
        bytes.clear();
        let steps_move = (a.move_s * a.rate_hz) as usize;
        for k in 0..steps_move {
            let f = (k as f64 + 1.0) / steps_move as f64;
            let mut d: [f64; 3] = std::array::from_fn(|i| up[i] * (1.0 - f) + to[i] * f);
            let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-9);
            d = d.map(|c| c / n);
            // Hand acceleration while moving.
            let a_ms2: [f64; 3] =
                std::array::from_fn(|i| d[i] * g + 2.0 * (f * 9.0 + i as f64).sin());
            push_line(&mut bytes, &mut line, t, &truth, a_ms2, &noise, &mut rng);
            t += dt;
        }
        up = to;
        for _ in 0..(a.hold_s * a.rate_hz) as usize {
            push_line(
                &mut bytes,
                &mut line,
                t,
                &truth,
                up.map(|c| c * g),
                &noise,
                &mut rng,
            );
            t += dt;
        }
        holds += 1;
        ev.clear();
        let t0 = Instant::now();
        core.feed_into(&bytes, &mut ev);
        let us = t0.elapsed().as_secs_f64() * 1e6;
        let final_poses = ev
            .iter()
            .filter(|e| {
                matches!(e, Event::Pose(p) if matches!(p.action,
                    PoseAction::Added | PoseAction::Merged | PoseAction::Held | PoseAction::Discarded))
            })
            .count();
        changes += ev
            .iter()
            .filter(|e| matches!(e, Event::DeviceChanged { .. }))
            .count();
        if final_poses > 0 {
            poses_in += final_poses as u64;
            day_us += us;
            day_n += final_poses as u64;
            if first_n < 1000 {
                first_us += us;
                first_n += final_poses as u64;
            }
        }
        if t >= (day + 1) as f64 * 86_400.0 {
            day += 1;
            let state = StateFile::new(
                "port:/dev/ttyACM0".into(),
                format.clone(),
                core.poses().to_vec(),
            );
            let size = state.to_json().len();
            let mean = day_us / day_n.max(1) as f64;
            let rss = rss_kib();
            println!(
                "{day:>3}  {:>5}  {size:>11}  {rss:>7}  {mean:>8.0}",
                core.poses().len()
            );
            day_rows.push((day_n, core.poses().len(), size, rss, mean));
            (day_us, day_n) = (0.0, 0);
        }
    }
    let wall = started.elapsed().as_secs_f64();
    let pick = |f: &dyn Fn(&Day) -> f64| {
        let v: Vec<f64> = day_rows.iter().map(f).collect();
        (
            v.first().copied().unwrap_or(0.0),
            v.last().copied().unwrap_or(0.0),
            v.iter().copied().fold(0.0, f64::max),
        )
    };
    let (p0, p1, pm) = pick(&|r| r.1 as f64);
    let (s0, s1, sm) = pick(&|r| r.2 as f64);
    let (r0, r1, rm) = pick(&|r| r.3 as f64);
    let (u0, u1, um) = pick(&|r| r.4);
    let first_k = first_us / first_n.max(1) as f64;
    println!();
    println!(
        "{:.0} simulated days, {holds} holds, {poses_in} final poses offered, {changes} device changes, wall {wall:.0} s",
        a.days
    );
    println!("poses in the set (day 1 / last / peak): {p0:.0} / {p1:.0} / {pm:.0}");
    println!("state file bytes: {s0:.0} / {s1:.0} / {sm:.0}");
    println!("RSS KiB: {r0:.0} / {r1:.0} / {rm:.0}");
    println!(
        "core µs per pose, daily mean: {u0:.0} / {u1:.0} / {um:.0} (first 1000 poses: {:.0})",
        first_k
    );
}

fn push_line(
    out: &mut Vec<u8>,
    line: &mut String,
    t: f64,
    truth: &Params,
    a_ms2: [f64; 3],
    noise: &Normal<f64>,
    rng: &mut ChaCha8Rng,
) {
    use std::fmt::Write;
    let raw = truth.invert(a_ms2).unwrap_or([0.0; 3]);
    line.clear();
    let _ = writeln!(
        line,
        "{t:.3},{:.4},{:.4},{:.4}",
        raw[0] + noise.sample(rng),
        raw[1] + noise.sample(rng),
        raw[2] + noise.sample(rng)
    );
    out.extend_from_slice(line.as_bytes());
}
