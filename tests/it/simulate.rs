//! The simulator: determinism, where the holds are, what the wire carries, the pty shell, and
//! `compare`. All seeded; the pty tests wait on the simulator's events and on EOF, not on sleeps.

use accelcal::compare::{compare, worst_abs_a_error};
use accelcal::model::Params;
use accelcal::params_doc::{ParamsDoc, Sigma};
use accelcal::params_file::ParamsDocFile;
use accelcal::simulate::device::Units;
use accelcal::simulate::encode::{witmotion_checksum, witmotion_value_g, Format};
use accelcal::simulate::faults::FaultConfig;
use accelcal::simulate::script::{parse_direction_name, HoldSpec, ScriptSpec};
use accelcal::simulate::sink::{spawn_pty, DeviceEvent, Pacing, PtyOptions};
use accelcal::simulate::{Chunk, SimConfig, SimEvent, Simulator};
use std::io::Read;
use std::path::Path;
use std::time::Duration;

fn listed(names: &[&str], hold_s: f64) -> ScriptSpec {
    ScriptSpec::Listed(
        names
            .iter()
            .map(|n| HoldSpec {
                up: parse_direction_name(n).unwrap(),
                hold_s,
            })
            .collect(),
    )
}

fn all(cfg: SimConfig) -> (Simulator, Vec<Chunk>) {
    let mut sim = Simulator::new(cfg).unwrap();
    let chunks: Vec<Chunk> = sim.by_ref().collect();
    (sim, chunks)
}

fn bytes(chunks: &[Chunk]) -> Vec<u8> {
    chunks
        .iter()
        .flat_map(|c| c.bytes.iter().copied())
        .collect()
}

#[test]
fn same_seed_same_bytes_other_seed_other_bytes() {
    let cfg = SimConfig {
        seed: 42,
        faults: FaultConfig {
            garbage_rate: 0.01,
            drop_rate: 0.01,
            corrupt_rate: 0.01,
            knocks: 2,
            ..FaultConfig::default()
        },
        script: ScriptSpec::Spread {
            poses: 6,
            hold_s: 1.5,
        },
        ..SimConfig::default()
    };
    let (_, a) = all(cfg.clone());
    let (_, b) = all(cfg.clone());
    assert_eq!(a, b);
    let (_, c) = all(SimConfig { seed: 43, ..cfg });
    assert_ne!(bytes(&a), bytes(&c));
}

#[test]
fn faults_do_not_change_the_sensor_or_the_session() {
    let base = SimConfig {
        seed: 5,
        script: ScriptSpec::Spread {
            poses: 4,
            hold_s: 1.0,
        },
        ..SimConfig::default()
    };
    let (s1, a) = all(base.clone());
    let (s2, b) = all(SimConfig {
        faults: FaultConfig {
            garbage_rate: 0.05,
            corrupt_rate: 0.05,
            ..FaultConfig::default()
        },
        ..base
    });
    assert_eq!(s1.truth(), s2.truth());
    let raws = |c: &[Chunk]| c.iter().filter_map(|c| c.sample).collect::<Vec<_>>();
    assert_eq!(raws(&a), raws(&b));
}

/// The mean of each hold's still part, mapped back with the truth, has |a| ≈ g and the scripted
/// direction — for every unit preset and format.
#[test]
fn holds_are_where_the_script_says() {
    let names = ["+z", "-z", "+x", "-x", "+y", "-y", "+x+y", "-x+y-z"];
    for (units, format) in [
        (Units::Ms2, Format::Text),
        (Units::Counts, Format::TextNotime),
        (Units::G, Format::Witmotion),
    ] {
        let (sim, chunks) = all(SimConfig {
            seed: 11,
            units,
            format,
            script: listed(&names, 2.0),
            ..SimConfig::default()
        });
        let truth = *sim.truth();
        let mut still_from = vec![f64::NAN; names.len()];
        for ev in chunks.iter().flat_map(|c| &c.events) {
            if let SimEvent::HoldStart {
                index,
                still_from_s,
                ..
            } = ev
            {
                still_from[*index] = *still_from_s;
            }
        }
        for (i, name) in names.iter().enumerate() {
            let s: Vec<[f64; 3]> = chunks
                .iter()
                .filter_map(|c| c.sample)
                .filter(|s| s.hold == Some(i) && s.t_s >= still_from[i])
                .map(|s| s.raw)
                .collect();
            assert!(s.len() > 100, "{units:?} hold {i}: {} samples", s.len());
            let n = s.len() as f64;
            let mean = [0, 1, 2].map(|k| s.iter().map(|r| r[k]).sum::<f64>() / n);
            let a = truth.params.apply(mean).unwrap();
            let norm = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
            // σ of the mean ≈ 0.01/√150 ≈ 1e-3 m/s², plus quantisation (counts: 1/414).
            assert!(
                (norm - truth.g).abs() < 5e-3,
                "{units:?} {name}: |a| = {norm}"
            );
            let up = parse_direction_name(name).unwrap();
            let cos = (a[0] * up[0] + a[1] * up[1] + a[2] * up[2]) / norm;
            assert!(
                cos.acos() < 1e-3,
                "{units:?} {name}: off by {} rad",
                cos.acos()
            );
        }
    }
}

#[test]
fn events_follow_the_script() {
    let (sim, chunks) = all(SimConfig {
        script: listed(&["+z", "-x", "+y"], 2.0),
        faults: FaultConfig {
            knocks: 2,
            ..FaultConfig::default()
        },
        ..SimConfig::default()
    });
    let ev: Vec<SimEvent> = chunks.iter().flat_map(|c| c.events.clone()).collect();
    let starts: Vec<usize> = ev
        .iter()
        .filter_map(|e| match e {
            SimEvent::HoldStart { index, .. } => Some(*index),
            _ => None,
        })
        .collect();
    assert_eq!(starts, [0, 1, 2]);
    let ends = ev
        .iter()
        .filter(|e| matches!(e, SimEvent::HoldEnd { .. }))
        .count();
    assert_eq!(ends, 3);
    assert!(matches!(ev.last(), Some(SimEvent::End { .. })));
    let knocks: Vec<(usize, f64)> = ev
        .iter()
        .filter_map(|e| match e {
            SimEvent::Knock { hold, t_s, .. } => Some((*hold, *t_s)),
            _ => None,
        })
        .collect();
    assert_eq!(knocks.len(), 2);
    assert_eq!(sim.stats().knocks, 2);
    // A knock is inside its hold's still part, and the force there really spikes.
    for (hold, t) in knocks {
        let mut still = f64::NAN;
        let mut end = f64::NAN;
        let mut up = [f64::NAN; 3];
        for e in &ev {
            match e {
                SimEvent::HoldStart {
                    index,
                    still_from_s,
                    up: u,
                    ..
                } if *index == hold => {
                    still = *still_from_s;
                    up = *u;
                }
                SimEvent::HoldEnd { index, t_s } if *index == hold => end = *t_s,
                _ => {}
            }
        }
        assert!(t > still && t < end, "knock {t} outside {still}..{end}");
        let peak = chunks
            .iter()
            .filter_map(|c| c.sample)
            .filter(|s| (s.t_s - t).abs() < 0.06)
            .map(|s| {
                let d = [0, 1, 2].map(|i| s.force_ms2[i] - 9.80665 * up[i]);
                (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
            })
            .fold(0.0, f64::max);
        assert!(peak > 0.45 * 9.80665, "knock peak only {peak} m/s²");
    }
}

fn frames(stream: &[u8]) -> Vec<&[u8]> {
    // Frames are back to back when there is no garbage and no drop.
    assert_eq!(stream.len() % 11, 0);
    stream.chunks(11).collect()
}

#[test]
fn witmotion_frames_have_valid_checksums_and_decode_to_the_samples() {
    let (_, chunks) = all(SimConfig {
        units: Units::G,
        format: Format::Witmotion,
        script: ScriptSpec::Spread {
            poses: 3,
            hold_s: 1.0,
        },
        ..SimConfig::default()
    });
    let mut other_types = 0;
    for c in &chunks {
        let fs = frames(&c.bytes);
        for f in &fs {
            assert_eq!(f[0], 0x55);
            assert_eq!(witmotion_checksum(&f[..10]), f[10]);
            other_types += usize::from(f[1] != 0x51);
        }
        if let Some(s) = c.sample {
            let f = fs[0];
            assert_eq!(f[1], 0x51);
            let w = |i: usize| i16::from_le_bytes([f[2 + 2 * i], f[3 + 2 * i]]);
            assert_eq!(
                [
                    witmotion_value_g(w(0)),
                    witmotion_value_g(w(1)),
                    witmotion_value_g(w(2))
                ],
                s.raw
            );
            assert_eq!(w(3), 2500);
        }
    }
    assert!(other_types > 10);
}

#[test]
fn text_lines_decode_to_the_samples() {
    let (_, chunks) = all(SimConfig {
        units: Units::Counts,
        script: ScriptSpec::Spread {
            poses: 3,
            hold_s: 1.0,
        },
        ..SimConfig::default()
    });
    for c in &chunks {
        let Some(s) = c.sample else { continue };
        let line = std::str::from_utf8(&c.bytes).unwrap();
        assert!(line.ends_with("\r\n"));
        let v: Vec<f64> = line
            .trim_end()
            .split(',')
            .map(|x| x.parse().unwrap())
            .collect();
        assert!((v[0] - s.t_s).abs() < 5e-5);
        assert_eq!([v[1], v[2], v[3]], s.raw);
        assert!(s.raw.iter().all(|x| x.fract() == 0.0));
    }
}

#[test]
fn corruption_and_garbage_counts_are_as_configured() {
    let cfg = SimConfig {
        units: Units::G,
        format: Format::Witmotion,
        script: ScriptSpec::Spread {
            poses: 10,
            hold_s: 3.0,
        },
        faults: FaultConfig {
            corrupt_rate: 0.05,
            ..FaultConfig::default()
        },
        ..SimConfig::default()
    };
    let (sim, chunks) = all(cfg.clone());
    let stream = bytes(&chunks);
    let bad = frames(&stream)
        .iter()
        .filter(|f| witmotion_checksum(&f[..10]) != f[10])
        .count() as u64;
    let st = sim.stats();
    assert_eq!(bad, st.corrupted_records);
    // Binomial: within 4 σ of the configured rate.
    let n = st.records as f64;
    let sd = (n * 0.05 * 0.95).sqrt();
    assert!((bad as f64 - 0.05 * n).abs() < 4.0 * sd, "{bad} of {n}");

    let (sim, chunks) = all(SimConfig {
        faults: FaultConfig {
            garbage_rate: 0.02,
            drop_rate: 0.01,
            ..FaultConfig::default()
        },
        ..cfg
    });
    let st = sim.stats();
    assert_eq!(st.bytes_out, bytes(&chunks).len() as u64);
    let total = st.bytes_out as f64;
    let frac = st.garbage_bytes as f64 / total;
    assert!(
        (frac - 0.02).abs() < 4.0 * (0.02 * 0.98 / total).sqrt(),
        "{frac}"
    );
    let genuine = (st.bytes_out - st.garbage_bytes + st.dropped_bytes) as f64;
    let drop = st.dropped_bytes as f64 / genuine;
    assert!(
        (drop - 0.01).abs() < 4.0 * (0.01 * 0.99 / genuine).sqrt(),
        "{drop}"
    );
}

#[test]
fn clustered_poses_stay_near_up() {
    let (sim, _) = all(SimConfig {
        script: ScriptSpec::Clustered {
            poses: 8,
            hold_s: 1.0,
        },
        ..SimConfig::default()
    });
    let h = sim.holds();
    assert_eq!(h.len(), 8);
    assert!(h[..7]
        .iter()
        .all(|p| p.up[2] > 20f64.to_radians().cos() - 1e-12));
}

fn open_reader(path: &Path) -> serialport::TTYPort {
    serialport::new(path.to_string_lossy(), 115_200)
        .timeout(Duration::from_secs(10))
        .open_native()
        .unwrap()
}

/// Read until the device goes away (EOF, BrokenPipe or EIO: all mean "unplugged").
fn read_to_hangup(port: &mut serialport::TTYPort) -> Vec<u8> {
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        match port.read(&mut buf) {
            Ok(0) => return got,
            Ok(n) => got.extend_from_slice(&buf[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {
                panic!("timed out after {} bytes", got.len())
            }
            Err(_) => return got,
        }
    }
}

#[test]
fn pty_delivers_every_byte_through_the_link() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("ttyACM0");
    let cfg = SimConfig {
        seed: 9,
        units: Units::G,
        format: Format::Witmotion,
        script: ScriptSpec::Spread {
            poses: 6,
            hold_s: 2.0,
        },
        ..SimConfig::default()
    };
    let (_, expected) = all(cfg.clone());
    let expected = bytes(&expected);
    // More than a pty buffer, so back-pressure is exercised too.
    assert!(expected.len() > 20_000);
    let dev = spawn_pty(
        cfg,
        PtyOptions {
            link: Some(link.clone()),
            pacing: Pacing::Fast,
            drain_timeout_s: 10.0,
            follow: None,
        },
    )
    .unwrap();
    let target = std::fs::read_link(&link).unwrap();
    assert_eq!(Some(target), dev.device_path());
    let mut port = open_reader(&link);
    let got = read_to_hangup(&mut port);
    assert_eq!(got.len(), expected.len());
    assert!(got == expected);
    let report = dev.wait().unwrap();
    assert!(report.drained && !report.stopped);
    assert_eq!(report.ptys_opened, 1);
    // The link goes away with the device, as udev removes /dev/ttyACM0.
    assert!(std::fs::symlink_metadata(&link).is_err());
}

#[test]
fn unplug_gives_a_new_pty_behind_the_same_link() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("ttyUSB0");
    let cfg = SimConfig {
        script: listed(&["+z", "-z", "+x"], 2.0),
        faults: FaultConfig {
            unplug_every_s: Some(6.0),
            unplug_s: 1.0,
            ..FaultConfig::default()
        },
        ..SimConfig::default()
    };
    let dev = spawn_pty(
        cfg,
        PtyOptions {
            link: Some(link.clone()),
            pacing: Pacing::Speed(20.0),
            drain_timeout_s: 10.0,
            follow: None,
        },
    )
    .unwrap();
    let mut port = open_reader(&link);
    let before = read_to_hangup(&mut port);
    assert!(!before.is_empty());
    drop(port);
    // The kernel may hand out the same /dev/pts/N again, so count openings, not names.
    let mut opened = 0;
    let second = match dev.wait_for(Duration::from_secs(20), |e| {
        opened += usize::from(matches!(e, DeviceEvent::Opened { .. }));
        opened == 2
    }) {
        Some(DeviceEvent::Opened { path, .. }) => path,
        other => panic!("no replug: {other:?}"),
    };
    assert_eq!(std::fs::read_link(&link).unwrap(), second);
    let mut port = open_reader(&link);
    let after = read_to_hangup(&mut port);
    assert!(!after.is_empty());
    let report = dev.wait().unwrap();
    assert_eq!(report.stats.unplugs, 1);
    assert_eq!(report.ptys_opened, 2);
    // Text lines: everything read parses, the gap is the unplugged second.
    let text = String::from_utf8(after).unwrap();
    let t0: f64 = text.split(',').next().unwrap().parse().unwrap();
    assert!(
        (7.0..7.02).contains(&t0),
        "first sample after replug at {t0}"
    );
}

fn doc_with_sigma(p: &Params, sigma: f64) -> ParamsDoc {
    let mut d = ParamsDoc::from_params(p, 9.80665, "test");
    d.sigma = Some(Sigma::from_array(&[sigma; 9]));
    d
}

#[test]
fn compare_identical_and_shifted() {
    let t = Params::orthogonal([0.0; 3], [1.0; 3]);
    let truth = ParamsDoc::from_params(&t, 9.80665, "test");
    let c = compare(&truth, &truth, 4.0).unwrap();
    assert!(c.within);
    assert!(c.params.iter().all(|p| p.error == 0.0));
    assert!(c.worst.max_abs_error < 1e-12);

    let mut e = t;
    e.offset[1] += 0.01;
    let c = compare(&truth, &doc_with_sigma(&e, 0.004), 4.0).unwrap();
    assert!((c.params[1].error - 0.01).abs() < 1e-15);
    assert!((c.params[1].error_sigma.unwrap() - 2.5).abs() < 1e-9);
    assert!(c.within);
    // An offset error δ on a unit orthogonal sensor moves |a| by at most δ (along that axis).
    assert!((c.worst.max_abs_error - 0.01).abs() < 1e-9, "{:?}", c.worst);
    assert!(c.worst.direction[1].abs() > 0.999);
    let c = compare(&truth, &doc_with_sigma(&e, 0.004), 2.0).unwrap();
    assert!(!c.within);
    // Without σ a non-zero error cannot be judged within any σ.
    let c = compare(&truth, &ParamsDoc::from_params(&e, 9.80665, "x"), 4.0).unwrap();
    assert!(!c.within);
}

#[test]
fn worst_case_search_matches_dense_brute_force() {
    // A general case (offsets, scales and angles all off): the refined maximum is at least the
    // best of a much denser random sampling, and below the closed-form bound.
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for _ in 0..3 {
        let t = Params {
            offset: [0.2, -0.1, 0.3],
            scale: [1.01, 0.98, 1.02],
            phi_rad: 1.56,
            psi_rad: 1.585,
            theta_rad: 1.57,
        };
        let mut e = t;
        for i in 0..3 {
            e.offset[i] += rng.random_range(-0.05..0.05);
            e.scale[i] *= 1.0 + rng.random_range(-0.01..0.01);
        }
        e.phi_rad += rng.random_range(-0.01..0.01);
        let w = worst_abs_a_error(&t, &e, 9.8).unwrap();
        let ce = e.calibration().unwrap();
        let mut best: f64 = 0.0;
        for _ in 0..60_000 {
            let u: [f64; 3] = [
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            ];
            let n = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
            if !(0.1..=1.0).contains(&n) {
                continue;
            }
            let raw = t.invert(u.map(|x| x / n * 9.8)).unwrap();
            best = best.max((ce.magnitude(raw) - 9.8).abs());
        }
        assert!(
            w.max_abs_error >= best - 1e-12,
            "{} < {best}",
            w.max_abs_error
        );
        assert!(w.max_abs_error <= w.bound + 1e-12);
    }
}

#[test]
fn compare_cli_exit_codes() {
    let dir = tempfile::tempdir().unwrap();
    let t = Params::orthogonal([0.1, 0.2, 0.3], [1.0; 3]);
    let mut e = t;
    e.scale[2] = 1.001;
    let tp = dir.path().join("truth.json");
    let ep = dir.path().join("est.json");
    std::fs::write(&tp, ParamsDoc::from_params(&t, 9.80665, "t").to_json()).unwrap();
    std::fs::write(&ep, doc_with_sigma(&e, 1e-3).to_json()).unwrap();
    let bin = env!("CARGO_BIN_EXE_accelcal");
    let run = |args: &[&Path], extra: &[&str]| {
        std::process::Command::new(bin)
            .arg("compare")
            .args(args)
            .args(extra)
            .output()
            .unwrap()
    };
    let o = run(&[&tp, &tp], &[]);
    assert_eq!(o.status.code(), Some(0));
    let o = run(&[&tp, &ep], &["--json"]);
    assert_eq!(o.status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["within"], true);
    let o = run(&[&tp, &ep], &["--max-sigma", "0.5"]);
    assert_eq!(o.status.code(), Some(1));
    let o = run(&[&tp, &dir.path().join("missing.json")], &[]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn simulate_cli_writes_truth_and_stream() {
    let dir = tempfile::tempdir().unwrap();
    let truth = dir.path().join("truth.json");
    let out = dir.path().join("out.txt");
    let bin = env!("CARGO_BIN_EXE_accelcal");
    let o = std::process::Command::new(bin)
        .args([
            "simulate", "--seed", "4", "--units", "counts", "--poses", "3",
        ])
        .args(["--hold-s", "1", "--fast", "--format", "text-notime"])
        .arg("--truth")
        .arg(&truth)
        .arg("--output")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let doc = ParamsDoc::load(&truth).unwrap();
    let (sim, chunks) = all(SimConfig {
        seed: 4,
        units: Units::Counts,
        format: Format::TextNotime,
        script: ScriptSpec::Spread {
            poses: 3,
            hold_s: 1.0,
        },
        ..SimConfig::default()
    });
    assert_eq!(doc.params(), sim.truth().params);
    assert!(std::fs::read(&out).unwrap() == bytes(&chunks));
}

/// The gotcha of rust-ecosystem.md §2: closing the master drops unread input. The simulator
/// finishes its script before the reader even opens; the bytes must still all arrive.
#[test]
fn pty_keeps_the_data_until_a_late_reader_has_drained_it() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("ttyS9");
    let cfg = SimConfig {
        seed: 2,
        script: listed(&["+z"], 1.0),
        ..SimConfig::default()
    };
    let (_, expected) = all(cfg.clone());
    let expected = bytes(&expected);
    let dev = spawn_pty(
        cfg,
        PtyOptions {
            link: Some(link.clone()),
            pacing: Pacing::Fast,
            drain_timeout_s: 20.0,
            follow: None,
        },
    )
    .unwrap();
    let end = dev.wait_for(Duration::from_secs(10), |e| {
        matches!(e, DeviceEvent::Sim(SimEvent::End { .. }))
    });
    assert!(end.is_some());
    let mut port = open_reader(&link);
    let got = read_to_hangup(&mut port);
    assert!(got == expected, "{} of {} bytes", got.len(), expected.len());
    assert!(dev.wait().unwrap().drained);
}

#[test]
fn stop_ends_a_real_time_run_promptly() {
    let dev = spawn_pty(
        SimConfig {
            script: listed(&["+z", "-z"], 30.0),
            ..SimConfig::default()
        },
        PtyOptions::default(),
    )
    .unwrap();
    assert!(dev
        .wait_for(Duration::from_secs(5), |e| matches!(
            e,
            DeviceEvent::Sim(SimEvent::HoldStart { index: 0, .. })
        ))
        .is_some());
    let t = std::time::Instant::now();
    dev.stop();
    let r = dev.wait().unwrap();
    assert!(r.stopped);
    assert!(t.elapsed() < Duration::from_secs(2));
}

#[test]
fn drain_gives_up_when_nobody_reads() {
    let dev = spawn_pty(
        SimConfig {
            script: listed(&["+z"], 0.5),
            ..SimConfig::default()
        },
        PtyOptions {
            link: None,
            pacing: Pacing::Fast,
            drain_timeout_s: 0.2,
            follow: None,
        },
    )
    .unwrap();
    let d = dev.wait_for(Duration::from_secs(10), |e| {
        matches!(e, DeviceEvent::Drained { .. })
    });
    assert_eq!(d, Some(DeviceEvent::Drained { complete: false }));
    assert!(!dev.wait().unwrap().drained);
}

/// End to end without the fit of another branch: hold means → a linear ellipsoid fit →
/// `Params::from_ellipsoid` → `compare`. Checks that the simulator's truth, the model's frame
/// convention and `compare` agree with each other, and how good 26 noisy holds can be.
#[test]
fn ellipsoid_fit_of_simulated_holds_recovers_the_truth() {
    use nalgebra::{DMatrix, Matrix3, Vector3};
    for units in [Units::Ms2, Units::Counts, Units::G] {
        let format = if units == Units::G {
            Format::Witmotion
        } else {
            Format::Text
        };
        let (sim, chunks) = all(SimConfig {
            seed: 21,
            units,
            format,
            script: ScriptSpec::Spread {
                poses: 26,
                hold_s: 3.0,
            },
            ..SimConfig::default()
        });
        let truth = *sim.truth();
        let mut still_from = vec![0.0; 26];
        for ev in chunks.iter().flat_map(|c| &c.events) {
            if let SimEvent::HoldStart {
                index,
                still_from_s,
                ..
            } = ev
            {
                still_from[*index] = *still_from_s;
            }
        }
        let means: Vec<Vector3<f64>> = (0..26)
            .map(|i| {
                let s: Vec<[f64; 3]> = chunks
                    .iter()
                    .filter_map(|c| c.sample)
                    .filter(|s| s.hold == Some(i) && s.t_s >= still_from[i])
                    .map(|s| s.raw)
                    .collect();
                let n = s.len() as f64;
                Vector3::from([0, 1, 2].map(|k| s.iter().map(|r| r[k]).sum::<f64>() / n))
            })
            .collect();
        // Centre and scale the data so the design matrix is well conditioned for counts.
        let c0 = means.iter().fold(Vector3::zeros(), |a, m| a + m) / 26.0;
        let sc = means.iter().map(|m| (m - c0).norm()).sum::<f64>() / 26.0;
        let rows: Vec<[f64; 10]> = means
            .iter()
            .map(|m| {
                let (x, y, z) = (
                    (m[0] - c0[0]) / sc,
                    (m[1] - c0[1]) / sc,
                    (m[2] - c0[2]) / sc,
                );
                [
                    x * x,
                    y * y,
                    z * z,
                    2.0 * x * y,
                    2.0 * x * z,
                    2.0 * y * z,
                    x,
                    y,
                    z,
                    1.0,
                ]
            })
            .collect();
        let d = DMatrix::from_fn(26, 10, |r, c| rows[r][c]);
        let svd = d.svd(false, true);
        let vt = svd.v_t.unwrap();
        let imin = (0..10)
            .min_by(|&a, &b| svd.singular_values[a].total_cmp(&svd.singular_values[b]))
            .unwrap();
        let v: Vec<f64> = vt.row(imin).iter().copied().collect();
        let q = Matrix3::new(v[0], v[3], v[4], v[3], v[1], v[5], v[4], v[5], v[2]);
        let l = Vector3::new(v[6], v[7], v[8]);
        let centre_n = -0.5 * q.try_inverse().unwrap() * l;
        let r = (centre_n.transpose() * q * centre_n)[0] - v[9];
        // Back to raw units: x_n = (x − c0)/sc.
        let a_mat = q * (truth.g * truth.g / r) / (sc * sc);
        let centre = c0 + centre_n * sc;
        let est = Params::from_ellipsoid([centre[0], centre[1], centre[2]], &a_mat).unwrap();
        let c = compare(
            &truth.doc(),
            &ParamsDoc::from_params(&est, truth.g, "ellipsoid"),
            4.0,
        )
        .unwrap();
        let rel = c.worst.max_abs_error / truth.g;
        eprintln!(
            "{units:?}: worst |a| error {:.2e} m/s² ({:.4} %), angles off by {:.4}°/{:.4}°/{:.4}°",
            c.worst.max_abs_error,
            100.0 * rel,
            c.params[6].error.to_degrees(),
            c.params[7].error.to_degrees(),
            c.params[8].error.to_degrees()
        );
        assert!(rel < 5e-4, "{units:?}: {}", c.to_text());
        for p in &c.params[6..] {
            assert!(
                p.error.abs().to_degrees() < 0.1,
                "{units:?}: {}",
                c.to_text()
            );
        }
    }
}

/// A followed script: the same requests at the same samples give the same bytes; a script
/// appended hold by hold is the script built at once; an idle device waits, then moves.
#[test]
fn followed_script_is_deterministic_and_idles_then_moves() {
    let cfg = SimConfig {
        seed: 9,
        script: ScriptSpec::Follow {
            hold_s: 2.0,
            idle_s: 1.0,
        },
        ..SimConfig::default()
    };
    let run = |requests: &[(u64, [f64; 3])], samples: u64| {
        let mut sim = Simulator::new(cfg.clone()).unwrap();
        let mut out = Vec::new();
        let mut k = 0;
        let mut starts = Vec::new();
        while k < samples {
            for (at, up) in requests {
                if *at == k {
                    sim.push_hold(HoldSpec {
                        up: *up,
                        hold_s: 2.0,
                    });
                }
            }
            let c = sim.next_chunk().unwrap();
            for e in &c.events {
                if let SimEvent::HoldStart { up, .. } = e {
                    starts.push(*up);
                }
            }
            out.extend_from_slice(&c.bytes);
            k += 1;
        }
        (out, starts)
    };
    // +X is pushed during the first hold, −Y while waiting after the +X hold (ends ≈ 5.5 s).
    let reqs = [(100, [1.0, 0.0, 0.0]), (600, [0.0, -1.0, 0.0])];
    let (a, sa) = run(&reqs, 1500);
    let (b, _) = run(&reqs, 1500);
    assert!(a == b);
    let (c, _) = run(&[(100, [1.0, 0.0, 0.0]), (601, [0.0, -1.0, 0.0])], 1500);
    assert!(a != c, "a request one sample later must change the stream");
    // +Z (start), +X (pushed while still scripted: after the first hold), −Y, then on its own.
    assert_eq!(sa[0], [0.0, 0.0, 1.0]);
    assert_eq!(sa[1], [1.0, 0.0, 0.0]);
    assert_eq!(sa[2], [0.0, -1.0, 0.0]);
    assert!(sa.len() >= 3);
    let mut idle = Simulator::new(cfg.clone()).unwrap();
    let mut holds = 0;
    for _ in 0..1200 {
        let c = idle.next_chunk().unwrap();
        holds += c
            .events
            .iter()
            .filter(|e| matches!(e, SimEvent::HoldStart { .. }))
            .count();
    }
    // 2 s hold + 1 s idle + move + 2 s hold… within 12 s: at least three holds, all by itself.
    assert!(holds >= 3, "{holds}");
    // Building at once and appending give the same stream.
    let listed = listed(&["+z", "+x", "-y"], 2.0);
    let (_, whole) = all(SimConfig {
        script: listed,
        ..cfg.clone()
    });
    let mut pushed = Simulator::new(SimConfig {
        script: listed_one(),
        ..cfg.clone()
    })
    .unwrap();
    pushed.push_hold(HoldSpec {
        up: [1.0, 0.0, 0.0],
        hold_s: 2.0,
    });
    pushed.push_hold(HoldSpec {
        up: [0.0, -1.0, 0.0],
        hold_s: 2.0,
    });
    let appended: Vec<Chunk> = pushed.by_ref().collect();
    assert!(bytes(&whole) == bytes(&appended));
}

fn listed_one() -> ScriptSpec {
    listed(&["+z"], 2.0)
}
