//! The thermal model end to end over the real binary: a simulated warm-up soak (known linear
//! drift) → `accelcal thermal` → the document's `thermal` section → the PX4 and ArduPilot
//! files, whose numbers each autopilot's formula (re-implemented from its source, cited in
//! src/export/thermal.rs) turns back into the model's drift; and a rig's pose set at changing
//! temperature through `fit --thermal`.

use accelcal::params_doc::ParamsDoc;
use accelcal::params_file::ParamsDocFile;
use std::path::Path;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_accelcal");
const MG: f64 = 9.80665e-3;
/// The simulated drift (mg/°C per axis), zero at 25 °C.
const DRIFT_MG_PER_C: [f64; 3] = [1.5, -1.0, 2.0];

fn run(args: &[&str], dir: &Path) -> std::process::Output {
    let out = Command::new(BIN)
        .args(args)
        .current_dir(dir)
        .output()
        .expect("run accelcal");
    assert!(
        out.status.success(),
        "accelcal {args:?}: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn value(text: &str, name: &str) -> f64 {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .find_map(|l| {
            let f: Vec<&str> = l.split(['\t', ',']).collect();
            let at = f.iter().position(|x| *x == name)?;
            f.get(at + 1)?.parse().ok()
        })
        .unwrap_or(f64::NAN)
}

#[test]
fn soak_to_document_to_px4_and_ardupilot_files() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = dir.path();
    let drift = DRIFT_MG_PER_C.map(|v| v.to_string()).join(",");
    // The calibration: a pose set at 25 °C; then a soak of the same unit (seed) warming.
    run(
        &[
            "simulate",
            "--format",
            "text",
            "--fast",
            "--output",
            "poses.txt",
            "--seed",
            "3",
            "--poses",
            "20",
            "--temp-column",
            "--temp-c",
            "25",
        ],
        d,
    );
    run(
        &[
            "fit",
            "poses.txt",
            "--columns",
            "t,x,y,z,temp",
            "--output",
            "doc.json",
        ],
        d,
    );
    let sim_soak = [
        "simulate",
        "--format",
        "text",
        "--fast",
        "--output",
        "soak.txt",
        "--truth",
        "truth.json",
        "--seed",
        "3",
        "--soak",
        "2400",
        "--rate",
        "20",
        "--temp-c",
        "15",
        "--warmup-to-c",
        "45",
        "--warmup-tau-s",
        "600",
        "--thermal-offset-mg-per-c",
        &drift,
        "--thermal-ref-c",
        "25",
    ];
    run(&sim_soak, d);
    let truth = ParamsDoc::load(&d.join("truth.json")).expect("truth");
    assert!(
        truth.thermal.is_some(),
        "the truth file carries the thermal truth"
    );
    run(
        &[
            "thermal",
            "soak.txt",
            "--columns",
            "t,x,y,z,temp",
            "--params",
            "doc.json",
            "--t-ref-c",
            "25",
            "--output",
            "thermal.json",
            "--export",
            "px4=tc.params",
            "--export",
            "ardupilot-tcal=tcal.param",
            "--px4-device-id",
            "2293768",
        ],
        d,
    );
    let doc = ParamsDoc::load(&d.join("thermal.json")).expect("document");
    let m = doc.thermal.clone().expect("thermal section");
    assert_eq!(m.t_ref_c, 25.0);
    assert!(m.t_min_c < 16.0 && m.t_max_c > 43.0, "{m:?}");
    assert_eq!(m.order, [1, 1, 1], "{:?}", m.notes);
    for (i, drift_mg_per_c) in DRIFT_MG_PER_C.iter().enumerate() {
        let want = drift_mg_per_c * MG * doc.scale[i];
        let (c, s) = (m.offset_raw_per_c_k[i][0], m.offset_sigma_raw_per_c_k[i][0]);
        assert!((c - want).abs() < 4.0 * s, "axis {i}: {c} ± {s} vs {want}");
    }
    let px4 = std::fs::read_to_string(d.join("tc.params")).expect("px4 file");
    let ap = std::fs::read_to_string(d.join("tcal.param")).expect("ardupilot file");
    assert_eq!(value(&px4, "TC_A0_ID"), 2293768.0);
    let (tref, tmin, tmax) = (
        value(&px4, "TC_A0_TREF"),
        value(&px4, "TC_A0_TMIN"),
        value(&px4, "TC_A0_TMAX"),
    );
    let (amin, amax, cal) = (
        value(&ap, "INS_TCAL1_TMIN"),
        value(&ap, "INS_TCAL1_TMAX"),
        value(&ap, "INS_ACC1_CALTEMP"),
    );
    let tmid = (amax + amin) * 0.5;
    for t in [12.0, 20.0, 25.0, 33.3, 44.0, 50.0] {
        let model = m.offset_drift(t);
        for (i, ax) in ["X", "Y", "Z"].iter().enumerate() {
            // PX4: calc_thermal_offsets_3D.
            let dd = t.clamp(tmin, tmax) - tref;
            let x = |k: usize| value(&px4, &format!("TC_A0_X{k}_{i}"));
            let px4_off = x(0) + x(1) * dd + x(2) * dd * dd + x(3) * dd * dd * dd;
            // ArduPilot: correct_sensor (v −= P(T − tmid); v += P(CALTEMP − tmid)).
            let c = |k: usize| value(&ap, &format!("INS_TCAL1_ACC{k}_{ax}"));
            let p = |d: f64| (c(1) + (c(2) + c(3) * d) * d) * d * 1e-6;
            let ap_off = p(t.clamp(amin, amax) - tmid) - p(cal.clamp(amin, amax) - tmid);
            // The simulator's m/s² are the driver's: the model's raw drift is the same number.
            assert!(
                (px4_off - model[i]).abs() < 1e-6,
                "px4 at {t} °C axis {i}: {px4_off} vs {}",
                model[i]
            );
            assert!(
                (ap_off - model[i]).abs() < 1e-5,
                "ardupilot at {t} °C axis {i}: {ap_off} vs {}",
                model[i]
            );
            // And the truth, within the fit's reach (0.2 mg).
            let truth_off = DRIFT_MG_PER_C[i] * MG * doc.scale[i] * (t.clamp(tmin, tmax) - 25.0);
            assert!(
                (px4_off - truth_off).abs() < 0.2 * MG,
                "truth at {t} °C axis {i}: {px4_off} vs {truth_off}"
            );
        }
    }
}

#[test]
fn fit_thermal_on_a_warming_rig_and_its_refusal_at_one_temperature() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = dir.path();
    let sim = |name: &str, drift: &str| {
        run(
            &[
                "simulate",
                "--format",
                "text",
                "--fast",
                "--output",
                name,
                "--seed",
                "11",
                "--poses",
                "40",
                "--hold-s",
                "4",
                "--temp-column",
                "--temp-c",
                "18",
                "--temp-drift-c-per-min",
                drift,
                "--thermal-offset-mg-per-c",
                "1.5,-1,2",
                "--thermal-scale-ppm-per-c",
                "200,-150,250",
                "--thermal-ref-c",
                "30",
                "--truth",
                "truth.json",
            ],
            d,
        );
    };
    sim("rig.txt", "4");
    let out = run(
        &[
            "fit",
            "rig.txt",
            "--columns",
            "t,x,y,z,temp",
            "--thermal",
            "--json",
            "--export",
            "px4=tc.params",
        ],
        d,
    );
    let doc =
        ParamsDoc::from_json(&String::from_utf8_lossy(&out.stdout), "stdout").expect("document");
    let m = doc.thermal.expect("thermal section");
    assert!(m.t_max_c - m.t_min_c > 10.0, "{m:?}");
    assert!(m.order[0] >= 1, "{m:?}");
    let truth = ParamsDoc::load(&d.join("truth.json")).expect("truth");
    let t = truth.thermal.expect("truth thermal");
    let px4 = std::fs::read_to_string(d.join("tc.params")).expect("px4 file");
    match (m.scale_slope_per_c, m.scale_slope_sigma_per_c) {
        (Some(k), Some(ks)) => {
            let kt = t.scale_slope_per_c.unwrap_or_default();
            for i in 0..3 {
                assert!(
                    (k[i] - kt[i]).abs() < 4.0 * ks[i],
                    "slope axis {i}: {} vs {}",
                    k[i],
                    kt[i]
                );
            }
            assert!(
                px4.contains("NOT EXPORTED"),
                "the scale slope is named: {px4}"
            );
        }
        // The poses did not allow it: the note says which faces are missing where.
        _ => assert!(
            m.notes.iter().any(|n| n.contains("near up")),
            "{:?}",
            m.notes
        ),
    }
    // One temperature: refused, with the span and what to record.
    sim("flat.txt", "0");
    let out = Command::new(BIN)
        .args(["fit", "flat.txt", "--columns", "t,x,y,z,temp", "--thermal"])
        .current_dir(d)
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no thermal model: the poses cover 0.0 °C") && err.contains("≥ 5.0 °C away"),
        "{err}"
    );
}

/// The daemon on a recorded log, as a rig runs it: `[input] file`, exits at the end of the
/// file with the document in `[output] file`.
fn daemon_on(log: &str, fit_keys: &str, out: &str, d: &Path) -> ParamsDoc {
    let cfg = d.join(format!("{out}.toml"));
    std::fs::write(
        &cfg,
        format!(
            "[input]\nfile = \"{log}\"\nformat = \"text\"\ncolumns = \"t,x,y,z,temp\"\n\n\
             [fit]\nmin_poses = 10\n{fit_keys}\n\n[output]\nfile = \"{out}.json\"\n\n\
             [state]\npath = \"{out}-state.json\"\n"
        ),
    )
    .expect("config");
    let mut child = Command::new(BIN)
        .args(["run", "--config"])
        .arg(&cfg)
        .current_dir(d)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("run accelcal");
    let end = std::time::Instant::now() + std::time::Duration::from_secs(120);
    let status = loop {
        if let Some(st) = child.try_wait().expect("wait") {
            break st;
        }
        assert!(
            std::time::Instant::now() < end,
            "the daemon did not end with the file"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    let mut err = String::new();
    if let Some(mut e) = child.stderr.take() {
        std::io::Read::read_to_string(&mut e, &mut err).expect("stderr");
    }
    assert!(status.success(), "{status}: {err}");
    ParamsDoc::load(&d.join(format!("{out}.json"))).expect("the daemon's document")
}

/// The offsets of two documents, each with its σ: `|a − b| < k σ` on every axis.
fn offsets_within(a: &ParamsDoc, b: &ParamsDoc, k: f64) -> Result<(), String> {
    let s = a.sigma.as_ref().ok_or("no σ")?.to_array();
    for (i, (x, y)) in a.offset.iter().zip(&b.offset).enumerate() {
        if (x - y).abs() >= k * s[i] {
            return Err(format!("offset {i}: {x} vs {y} (σ {})", s[i]));
        }
    }
    Ok(())
}

#[test]
fn a_soak_model_applied_by_fit_and_the_daemon_brings_a_warming_rig_back_to_t_ref() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = dir.path();
    let drift = DRIFT_MG_PER_C.map(|v| v.to_string()).join(",");
    // One unit (seed 4): a soak measures its drift; later a rig calibrates it while it warms.
    let unit = [
        "--seed",
        "4",
        "--thermal-offset-mg-per-c",
        &drift,
        "--thermal-ref-c",
        "25",
    ];
    let soak = [
        "simulate",
        "--format",
        "text",
        "--fast",
        "--output",
        "soak.txt",
        "--soak",
        "2400",
        "--rate",
        "20",
        "--temp-c",
        "15",
        "--warmup-to-c",
        "45",
        "--warmup-tau-s",
        "600",
    ];
    run(&[&soak[..], &unit[..]].concat(), d);
    let model = run(
        &[
            "thermal",
            "soak.txt",
            "--columns",
            "t,x,y,z,temp",
            "--t-ref-c",
            "25",
            "--json",
        ],
        d,
    );
    std::fs::write(d.join("model.json"), &model.stdout).expect("model");
    let rig = [
        "simulate",
        "--format",
        "text",
        "--fast",
        "--output",
        "rig.txt",
        "--poses",
        "24",
        "--hold-s",
        "4",
        "--temp-column",
        "--temp-c",
        "18",
        "--temp-drift-c-per-min",
        "6",
        "--truth",
        "truth.json",
    ];
    run(&[&rig[..], &unit[..]].concat(), d);
    let fit = |extra: &[&str], out: &str| {
        let args = [
            &[
                "fit",
                "rig.txt",
                "--columns",
                "t,x,y,z,temp",
                "--output",
                out,
            ],
            extra,
        ];
        run(&args.concat(), d);
        ParamsDoc::load(&d.join(out)).expect("document")
    };
    let applied = fit(&["--thermal-model", "model.json"], "applied.json");
    let blind = fit(&[], "blind.json");
    let m = applied
        .thermal
        .clone()
        .expect("the document carries the applied model");
    assert_eq!(m.t_ref_c, 25.0);
    let t = applied.temperature_c.expect("pose temperatures");
    assert!(t.max - t.min > 8.0, "the rig warmed: {t:?}");
    // The truth's nine parameters hold at 25 °C: with the model, the fit's offsets are those
    // (within 4σ); without it they carry the drift of the poses' mean temperature.
    let truth = ParamsDoc::load(&d.join("truth.json")).expect("truth");
    let truth_at_ref = ParamsDoc {
        offset: truth.offset,
        ..applied.clone()
    };
    offsets_within(&applied, &truth_at_ref, 4.0).expect("applied model: offsets at T_ref");
    let blind_truth = ParamsDoc {
        sigma: blind.sigma,
        ..truth_at_ref.clone()
    };
    assert!(
        offsets_within(&blind, &blind_truth, 4.0).is_err(),
        "without the model the offsets should show the drift: {:?} vs {:?}",
        blind.offset,
        truth.offset
    );
    // The daemon, told the same model in its configuration, publishes the same calibration.
    let live = daemon_on("rig.txt", "thermal_model = \"model.json\"", "live", d);
    assert_eq!(live.thermal, applied.thermal);
    offsets_within(&applied, &live, 0.05).expect("daemon and fit agree");
    assert_eq!(live.poses, applied.poses);
}

#[test]
fn the_daemon_fits_the_thermal_model_live_as_fit_does() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = dir.path();
    run(
        &[
            "simulate",
            "--format",
            "text",
            "--fast",
            "--output",
            "rig.txt",
            "--seed",
            "11",
            "--poses",
            "40",
            "--hold-s",
            "4",
            "--temp-column",
            "--temp-c",
            "18",
            "--temp-drift-c-per-min",
            "4",
            "--thermal-offset-mg-per-c",
            "1.5,-1,2",
            "--thermal-ref-c",
            "30",
        ],
        d,
    );
    run(
        &[
            "fit",
            "rig.txt",
            "--columns",
            "t,x,y,z,temp",
            "--thermal",
            "--output",
            "fit.json",
        ],
        d,
    );
    let offline = ParamsDoc::load(&d.join("fit.json")).expect("fit's document");
    let live = daemon_on("rig.txt", "thermal = true", "live", d);
    let (a, b) = (
        offline.thermal.as_ref().expect("fit's model"),
        live.thermal.as_ref().expect("the daemon's model"),
    );
    assert_eq!(a.order, b.order);
    for i in 0..3 {
        let (ca, cb, s) = (
            a.offset_raw_per_c_k[i][0],
            b.offset_raw_per_c_k[i][0],
            a.offset_sigma_raw_per_c_k[i][0],
        );
        assert!(
            (ca - cb).abs() < 0.05 * s,
            "c1 axis {i}: {ca} vs {cb} (σ {s})"
        );
    }
    offsets_within(&offline, &live, 0.05).expect("same nine parameters");
    // A daemon told both to fit and to apply a model is refused at start, naming the key.
    std::fs::write(d.join("m.json"), serde_json::to_string(a).expect("json")).expect("m");
    let cfg = d.join("both.toml");
    std::fs::write(
        &cfg,
        "[input]\nfile = \"rig.txt\"\nformat = \"text\"\ncolumns = \"t,x,y,z,temp\"\n[fit]\nthermal = true\nthermal_model = \"m.json\"\n\
         [state]\npath = \"s.json\"\n",
    )
    .expect("config");
    let out = Command::new(BIN)
        .args(["check-config"])
        .arg(&cfg)
        .current_dir(d)
        .output()
        .expect("check-config");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("fit.thermal") && err.contains("not both"),
        "{err}"
    );
}
