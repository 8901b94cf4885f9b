//! The daemon binary against the simulator over a real pty: convergence for several seeds in
//! text and WitMotion, and the fault cases (garbage bytes, knocks, a clustered session).

use crate::common;

use accelcal::compare;
use accelcal::params_doc::ParamsDoc;
use accelcal::params_file::ParamsDocFile;
use accelcal::simulate::device::Units;
use accelcal::simulate::encode::Format;
use accelcal::simulate::script::{HoldSpec, ScriptSpec};
use accelcal::simulate::sink::{spawn_pty, Pacing, PtyOptions};
use accelcal::simulate::SimConfig;
use common::{connection, is_event, Client, Daemon};
use serde_json::Value;
use std::path::Path;
use std::time::Duration;

fn config(dir: &Path, link: &Path, format: Format, g: f64) -> std::path::PathBuf {
    let input = match format {
        Format::Witmotion => "format = \"witmotion\"\nrate_hz = 100.0",
        Format::Mavlink => "format = \"mavlink\"\nmessage = \"raw_imu\"",
        Format::Xsens => "format = \"xsens\"",
        Format::Vectornav => "format = \"vectornav\"",
        Format::Mip => "format = \"mip\"",
        Format::Text | Format::TextNotime => "format = \"text\"\ncolumns = \"t,x,y,z\"",
    };
    let text = format!(
        "[input]\nport = \"{}\"\nexclusive = false\n{input}\n\n[fit]\ng = {g}\nmin_poses = 12\n\n[output]\nfile = \"params.json\"\nsocket = \"events.sock\"\n\n[state]\npath = \"state.json\"\n",
        link.display()
    );
    let p = dir.join("accelcal.toml");
    std::fs::write(&p, text).expect("config");
    p
}

/// Runs one simulated session through the daemon binary; returns the truth, the published
/// parameters and every event the socket client saw.
fn session(sim: SimConfig) -> (ParamsDoc, ParamsDoc, Vec<Value>) {
    let dir = common::tempdir();
    let link = dir.path().join("ttyUSB0");
    let g = sim.g;
    let cfg = config(dir.path(), &link, sim.format, g);
    let daemon = Daemon::start(&cfg, &["--fresh"]);
    let mut client = Client::connect(&dir.path().join("events.sock"));
    let device = spawn_pty(
        sim,
        PtyOptions {
            link: Some(link),
            pacing: Pacing::Fast,
            ..PtyOptions::default()
        },
    )
    .expect("pty");
    let truth = *device.truth();
    let end_s = device.duration_s();
    let report = device.wait().expect("simulator");
    assert!(report.drained, "the daemon read every byte");
    // The daemon may report "disconnected" before the device first appears: wait for the
    // disconnect that follows the last byte (stream time near the end of the script).
    let connected = std::cell::Cell::new(false);
    let last = client.wait("the disconnect at the end", Duration::from_secs(60), |v| {
        if is_event(v, "status") && connection(v).starts_with("connected") {
            connected.set(true);
        }
        connected.get() && is_event(v, "status") && connection(v).starts_with("disconnected")
    });
    let _ = end_s;
    let poses = last["poses"].as_u64().unwrap_or(0) as usize;
    // The fit of every pose in the set, not an earlier one still on disk: comparing two runs
    // (the garbage test) on fits of different pose counts compares timing, not the data.
    let est = common::eventually("the final parameters file", Duration::from_secs(20), || {
        ParamsDoc::load(&dir.path().join("params.json"))
            .ok()
            .filter(|d| d.poses + d.rejected.len() == poses)
    });
    drop(daemon);
    (
        ParamsDoc::from_params(&truth.params, truth.g, "simulated"),
        est,
        client.seen,
    )
}

#[test]
fn the_daemon_calibrates_each_imu_protocol_from_a_pty() {
    for (seed, format, units) in [
        (111, Format::Mavlink, Units::Counts),
        (112, Format::Xsens, Units::Ms2),
        (113, Format::Vectornav, Units::Ms2),
        (114, Format::Mip, Units::G),
    ] {
        let (est, seen) = within_4_sigma(seed, format, units);
        assert!(est.poses >= 18, "{format:?}: {} poses", est.poses);
        let gyro = est.gyro_bias_rad_s.is_some();
        assert_eq!(gyro, format != Format::Mavlink, "{format:?}: gyro bias");
        assert!(
            seen.iter().any(|v| is_event(v, "fit")),
            "{format:?}: fits on the socket"
        );
    }
}

#[test]
fn converges_for_three_seeds_in_text_and_witmotion() {
    for (seed, format, units) in [
        (101, Format::Text, Units::Counts),
        (102, Format::Text, Units::Ms2),
        (103, Format::Text, Units::Counts),
        (104, Format::Witmotion, Units::G),
        (105, Format::Witmotion, Units::G),
        (106, Format::Witmotion, Units::G),
    ] {
        eprintln!("seed {seed} {format:?} {units:?}");
        within_4_sigma(seed, format, units);
    }
}

/// A 20-pose spread session of `format` through the daemon: every parameter within 4σ of the
/// truth. Returns the published parameters and the socket's events.
fn within_4_sigma(seed: u64, format: Format, units: Units) -> (ParamsDoc, Vec<Value>) {
    let sim = SimConfig {
        seed,
        format,
        units,
        script: ScriptSpec::Spread {
            poses: 20,
            hold_s: 4.0,
        },
        ..SimConfig::default()
    };
    let (truth, est, seen) = session(sim);
    let c = compare::compare(&truth, &est, 4.0).unwrap();
    assert!(c.within, "seed {seed} {format:?}:\n{}", c.to_text());
    (est, seen)
}

#[test]
fn one_percent_garbage_keeps_every_parameter_within_4_sigma_delta_of_the_clean_run() {
    let clean = SimConfig {
        seed: 111,
        units: Units::Counts,
        script: ScriptSpec::Spread {
            poses: 20,
            hold_s: 4.0,
        },
        ..SimConfig::default()
    };
    let mut dirty = clean.clone();
    dirty.faults.garbage_rate = 0.01;
    let (truth, a, _) = session(clean);
    let (_, b, ev) = session(dirty);
    let errors: u64 = ev
        .iter()
        .filter(|v| is_event(v, "status"))
        .filter_map(|v| {
            v["decode"]["bad_number"]
                .as_u64()
                .zip(v["decode"]["bad_field_count"].as_u64())
                .map(|(x, y)| x + y)
        })
        .max()
        .unwrap_or(0);
    assert!(errors > 0, "the garbage was seen and counted");
    // The dirty run keeps a subset of the clean run's samples (lines hit by garbage are
    // rejected, single-sample spikes dropped), so the two estimates differ by noise with
    // σ_Δ = √(σ_dirty² − σ_clean²) (floored at 0.1 σ_clean: two runs that share most samples
    // can have nearly equal σ). Asserted: every |Δ| ≤ 4 σ_Δ, the RMS of Δ/σ_Δ below 2, and the
    // README's two figures (RMS Δ/σ_Δ, largest Δ in σ of the clean run) from tests/README.md.
    let (pa, pb) = (a.params().to_array(), b.params().to_array());
    let (sa, sb) = (a.sigma.unwrap().to_array(), b.sigma.unwrap().to_array());
    let mut z2 = 0.0;
    let mut worst_clean_sigma: f64 = 0.0;
    for k in 0..9 {
        let sd = (sb[k] * sb[k] - sa[k] * sa[k])
            .abs()
            .sqrt()
            .max(0.1 * sa[k]);
        let d = pb[k] - pa[k];
        z2 += (d / sd).powi(2) / 9.0;
        worst_clean_sigma = worst_clean_sigma.max(d.abs() / sa[k]);
        assert!(
            d.abs() <= 4.0 * sd,
            "{}: clean {} vs 1 % garbage {} (σ_Δ {sd})",
            accelcal::model::Params::NAMES[k],
            pa[k],
            pb[k]
        );
    }
    eprintln!(
        "1 % garbage vs clean: RMS Δ/σ_Δ {:.2}, largest Δ {:.2} σ_clean",
        z2.sqrt(),
        worst_clean_sigma
    );
    assert!(z2.sqrt() < 2.0, "RMS Δ/σ_Δ = {}", z2.sqrt());
    common::figures::check("garbage.rms_delta_z", z2.sqrt());
    common::figures::check("garbage.largest_delta_clean_sigmas", worst_clean_sigma);
    assert!(compare::compare(&truth, &b, 4.0).unwrap().within);
}

#[test]
fn knocks_still_give_the_truth_within_4_sigma() {
    let mut sim = SimConfig {
        seed: 121,
        units: Units::Counts,
        script: ScriptSpec::Spread {
            poses: 24,
            hold_s: 4.0,
        },
        ..SimConfig::default()
    };
    sim.faults.knocks = 5;
    let (truth, est, _) = session(sim);
    let c = compare::compare(&truth, &est, 4.0).unwrap();
    assert!(c.within, "{}", c.to_text());
}

#[test]
fn clustered_session_is_refused_then_completed() {
    // 12 holds within ~20° of +Z up (a bad session), then the faces and edges it lacks.
    let mut holds: Vec<HoldSpec> = (0..12)
        .map(|i| {
            let a = i as f64 * 2.4;
            let t = (8.0 + (i % 3) as f64 * 6.0f64).to_radians();
            HoldSpec {
                up: [t.sin() * a.cos(), t.sin() * a.sin(), t.cos()],
                hold_s: 4.0,
            }
        })
        .collect();
    let s = std::f64::consts::FRAC_1_SQRT_2;
    for up in [
        [1.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, -1.0],
        [s, 0.0, -s],
        [0.0, s, -s],
        [-s, -s, 0.0],
        [s, -s, 0.0],
        [-s, 0.0, -s],
    ] {
        holds.push(HoldSpec { up, hold_s: 4.0 });
    }
    let sim = SimConfig {
        seed: 131,
        script: ScriptSpec::Listed(holds),
        ..SimConfig::default()
    };
    let (truth, est, ev) = session(sim);
    let refused = ev
        .iter()
        .find(|v| is_event(v, "refused"))
        .expect("the clustered poses are refused");
    let missing: Vec<String> = refused["missing"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|m| m.as_str().map(String::from))
        .collect();
    assert!(
        missing.iter().any(|m| m.contains("−Z")),
        "names the missing orientations: {missing:?}"
    );
    let first_fit = ev
        .iter()
        .position(|v| is_event(v, "fit"))
        .expect("completed once the missing poses arrived");
    let first_refused = ev.iter().position(|v| is_event(v, "refused")).unwrap();
    assert!(first_refused < first_fit);
    assert!(compare::compare(&truth, &est, 4.0).unwrap().within);
}
