// Throwaway probe (not committed).
use accelcal::cmd::fit::run_files;
use accelcal::fit::fit;
use accelcal::pipeline::CoreConfig;
use accelcal::pose::Pose;
use std::path::PathBuf;

fn pose(x: &[[f64; 3]], a: usize, b: usize) -> Pose {
    let n = (b - a) as f64;
    let mut m = [0.0; 3];
    let mut v = [0.0; 3];
    for s in &x[a..b] {
        for i in 0..3 {
            m[i] += s[i] / n;
        }
    }
    for s in &x[a..b] {
        for i in 0..3 {
            v[i] += (s[i] - m[i]).powi(2) / (n - 1.0);
        }
    }
    let mut p = Pose::from_mean(m, v, (b - a) as u64);
    p.t_start_s = a as f64 / 100.0;
    p.t_end_s = (b - 1) as f64 / 100.0;
    p
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let path = PathBuf::from(&args[1]);
    let mode = args.get(2).cloned().unwrap_or("blocks".into());
    let text = std::fs::read_to_string(&path)?;
    let x: Vec<[f64; 3]> = text
        .lines()
        .skip(5)
        .filter_map(|l| {
            let v: Vec<f64> = l.split(',').filter_map(|s| s.trim().parse().ok()).collect();
            (v.len() >= 3).then(|| [v[0], v[1], v[2]])
        })
        .collect();
    let head = accelcal::detect::read_head(&path)?;
    let d = accelcal::detect::resolve(&path, &head, accelcal::detect::FormatArg::Auto)?;
    let cfg = CoreConfig {
        format: d.spec,
        ..CoreConfig::default()
    };
    let opts = cfg.fit.clone();
    let run = run_files(std::slice::from_ref(&path), cfg, |e| {
        if mode == "ev" {
            println!("{e:?}");
        }
    })?;
    let poses: Vec<Pose> = run.core.poses().to_vec();
    let f = fit(&poses, &opts, None)?;
    eprintln!(
        "detector: {} poses held-out {:.4} %",
        poses.len(),
        100.0 * f.holdout.rms
    );
    for p in &poses {
        eprintln!(
            "  pose {:.2}..{:.2} n={} mean {:?} sd {:?}",
            p.t_start_s,
            p.t_end_s,
            p.n,
            p.mean.map(|v| v.round()),
            p.var.map(|v| v.sqrt()).map(|v| (v * 10.0).round() / 10.0)
        );
    }
    if mode == "blocks" {
        let bs = 50;
        for k in 0..x.len() / bs {
            let p = pose(&x, k * bs, (k + 1) * bs);
            let inpose = poses
                .iter()
                .position(|q| q.t_start_s <= p.t_start_s && q.t_end_s >= p.t_end_s);
            println!(
                "{:6.1} {:8.1} {:8.1} {:8.1}  sd {:6.1} {:6.1} {:6.1} {}",
                p.t_start_s,
                p.mean[0],
                p.mean[1],
                p.mean[2],
                p.var[0].sqrt(),
                p.var[1].sqrt(),
                p.var[2].sqrt(),
                inpose.map(|i| format!("P{i}")).unwrap_or_default()
            );
        }
    }
    if mode == "seg" {
        // segments from argv: a-b,a-b,... in seconds
        let segs: Vec<(usize, usize)> = args[3]
            .split(',')
            .map(|s| {
                let (a, b) = s.split_once('-').unwrap();
                (
                    (a.parse::<f64>().unwrap() * 100.0) as usize,
                    (b.parse::<f64>().unwrap() * 100.0) as usize,
                )
            })
            .collect();
        let ps: Vec<Pose> = segs.iter().map(|&(a, b)| pose(&x, a, b)).collect();
        match fit(&ps, &opts, None) {
            Ok(g) => println!(
                "held-out {:.4} % rms {:.2e} model_err {:.2e} used {} phi {:.3}±{:.3} deg",
                100.0 * g.holdout.rms,
                g.rms_residual,
                g.model_error,
                g.used.len(),
                g.params.phi_rad.to_degrees(),
                g.sigma[6].to_degrees()
            ),
            Err(e) => println!("fit error {e}"),
        }
    }
    if mode == "jitter" {
        let segs: Vec<(usize, usize)> = args[3]
            .split(',')
            .map(|s| {
                let (a, b) = s.split_once('-').unwrap();
                (
                    (a.parse::<f64>().unwrap() * 100.0) as usize,
                    (b.parse::<f64>().unwrap() * 100.0) as usize,
                )
            })
            .collect();
        let min_len: usize = args
            .get(4)
            .map(|v| (v.parse::<f64>().unwrap() * 100.0) as usize)
            .unwrap_or(100);
        let mut rng: u64 = 12345;
        let mut next = |m: usize| {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng % m as u64) as usize
        };
        let mut held = Vec::new();
        let mut fails = 0;
        let mut ratio = Vec::new();
        for _ in 0..400 {
            let ps: Vec<Pose> = segs
                .iter()
                .map(|&(a, b)| {
                    let len = min_len + next(b - a - min_len + 1);
                    let st = a + next(b - a - len + 1);
                    pose(&x, st, st + len)
                })
                .collect();
            match fit(&ps, &opts, None) {
                Ok(g) if g.holdout.rms.is_finite() => {
                    held.push(100.0 * g.holdout.rms);
                    ratio.push(100.0 * g.holdout.rms / g.rms_residual);
                }
                _ => fails += 1,
            }
        }
        held.sort_by(f64::total_cmp);
        ratio.sort_by(f64::total_cmp);
        println!(
            "held-out/rms ratio (% per m/s2): min {:.3} 10% {:.3} 50% {:.3} 90% {:.3} max {:.3}",
            ratio[0],
            ratio[ratio.len() / 10],
            ratio[ratio.len() / 2],
            ratio[9 * ratio.len() / 10],
            ratio[ratio.len() - 1]
        );
        let q = |f: f64| held[((held.len() - 1) as f64 * f) as usize];
        println!(
            "jitter: {} fits ({} refused) held-out 10% {:.4} 50% {:.4} 90% {:.4}; ≤0.02: {:.0} %",
            held.len(),
            fails,
            q(0.1),
            q(0.5),
            q(0.9),
            100.0 * held.iter().filter(|h| **h <= 0.02).count() as f64 / held.len() as f64
        );
    }
    if mode == "last" {
        // last N seconds of each detector pose
        for n_s in [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0] {
            let ps: Vec<Pose> = poses
                .iter()
                .map(|q| {
                    let b = (q.t_end_s * 100.0).round() as usize + 1;
                    let a = ((q.t_end_s - n_s) * 100.0).round().max(q.t_start_s * 100.0) as usize;
                    pose(&x, a, b)
                })
                .collect();
            let g = fit(&ps, &opts, None)?;
            println!("last {n_s} s: held-out {:.4} %", 100.0 * g.holdout.rms);
        }
    }
    Ok(())
}
