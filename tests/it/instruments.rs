//! The instruments a rig holds, over the real binary: a simulated unit (offsets, scales and
//! skew drawn per seed, a gyro bias, a warming sensor) on each IMU protocol — MAVLink RAW_IMU,
//! Xsens MTData2, VectorNav binary, MicroStrain MIP — written by `accelcal simulate`, recognised
//! by `accelcal probe` and `accelcal fit` from the bytes alone, and calibrated: every parameter within 4σ of the
//! truth, the gyro bias within 4σ where the protocol carries a gyro, and the calibration's
//! temperatures those of the simulated sensor.

use accelcal::compare::compare;
use accelcal::params_doc::ParamsDoc;
use accelcal::params_file::ParamsDocFile;
use std::path::Path;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_accelcal");

/// `(protocol, carries a gyro, carries a temperature)`: MAVLink's RAW_IMU gyro has no
/// documented scale; MIP's IMU set has no current temperature.
const PROTOCOLS: [(&str, bool, bool); 4] = [
    ("mavlink", false, true),
    ("xsens", true, true),
    ("vectornav", true, true),
    ("mip", true, false),
];

fn simulate(dir: &Path, protocol: &str, seed: u64) -> (std::path::PathBuf, ParamsDoc) {
    let log = dir.join(format!("{protocol}-{seed}.bin"));
    let truth = dir.join(format!("{protocol}-{seed}.truth.json"));
    let st = Command::new(BIN)
        .args([
            "simulate",
            "--fast",
            "--seed",
            &seed.to_string(),
            "--poses",
            "24",
        ])
        .args([
            "--format",
            protocol,
            "--temp-c",
            "30",
            "--temp-drift-c-per-min",
            "0.5",
        ])
        .arg("--output")
        .arg(&log)
        .arg("--truth")
        .arg(&truth)
        .output()
        .expect("simulate");
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    (log, ParamsDoc::load(&truth).expect("truth"))
}

fn fit(log: &Path) -> ParamsDoc {
    let o = Command::new(BIN)
        .arg("fit")
        .arg(log)
        .arg("--json")
        .output()
        .expect("fit");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    ParamsDoc::from_json(&String::from_utf8_lossy(&o.stdout), "fit").expect("document")
}

#[test]
fn instruments_each_protocol_is_recognised_and_calibrated_within_4_sigma() {
    let d = tempfile::tempdir().expect("tempdir");
    for (protocol, gyro, temperature) in PROTOCOLS {
        for seed in 1..=3 {
            let (log, truth) = simulate(d.path(), protocol, seed);
            if seed == 1 {
                // `probe` names the protocol, the rate, and the table for the daemon.
                let o = Command::new(BIN)
                    .arg("probe")
                    .arg(&log)
                    .output()
                    .expect("probe");
                let text = String::from_utf8_lossy(&o.stdout);
                assert!(o.status.success(), "{protocol}: {text}");
                assert!(text.contains(&format!("format = \"{protocol}\"")), "{text}");
                assert!(text.contains("100.0 Hz"), "{protocol}: the rate: {text}");
            }
            let est = fit(&log);
            assert_eq!(est.poses, 24, "{protocol} seed {seed}");
            let c = compare(&truth, &est, 4.0).expect("comparable");
            for p in &c.params {
                assert!(
                    p.ok,
                    "{protocol} seed {seed}: {} {} vs {} ({:?} σ)",
                    p.name, p.estimate, p.truth, p.error_sigma
                );
            }
            if gyro {
                let (t, e) = (
                    truth.gyro_bias_rad_s.as_ref().expect("true bias"),
                    est.gyro_bias_rad_s.as_ref().expect("estimated bias"),
                );
                for i in 0..3 {
                    let z = (e.value[i] - t.value[i]) / e.sigma[i];
                    assert!(z.abs() <= 4.0, "{protocol} seed {seed} gyro {i}: {z:.2} σ");
                }
            } else {
                assert!(
                    est.gyro_bias_rad_s.is_none(),
                    "{protocol}: no gyro on the wire"
                );
            }
            // A warming sensor: 30 °C at the start, +0.5 °C a minute. The poses' mean
            // temperatures lie inside what the simulator sent over the log.
            if !temperature {
                assert!(
                    est.temperature_c.is_none(),
                    "{protocol}: no temperature on the wire"
                );
                continue;
            }
            let temp = est.temperature_c.as_ref().expect("temperatures");
            assert!(
                temp.min >= 30.0 - 0.01 && temp.max > temp.min && temp.max < 30.0 + 0.5 * 10.0,
                "{protocol} seed {seed}: {temp:?}"
            );
        }
    }
}

/// A WitMotion module with its angular-rate frames (`0x52`, ±2000 °/s in int16 steps)
/// switched on: `fit` reads the gyro from them, and its bias is within 4σ of the truth.
#[test]
fn instruments_witmotion_angular_rate_gives_the_gyro_bias_within_4_sigma() {
    let d = tempfile::tempdir().expect("tempdir");
    for seed in 1..=3u64 {
        let log = d.path().join(format!("wit-{seed}.bin"));
        let truth = d.path().join(format!("wit-{seed}.truth.json"));
        let st = Command::new(BIN)
            .args(["simulate", "--fast", "--seed", &seed.to_string()])
            .args(["--poses", "24", "--format", "witmotion", "--gyro"])
            .arg("--output")
            .arg(&log)
            .arg("--truth")
            .arg(&truth)
            .output()
            .expect("simulate");
        assert!(
            st.status.success(),
            "{}",
            String::from_utf8_lossy(&st.stderr)
        );
        let truth = ParamsDoc::load(&truth).expect("truth");
        let est = fit(&log);
        assert_eq!(est.poses, 24, "seed {seed}");
        let (t, e) = (
            truth.gyro_bias_rad_s.as_ref().expect("true bias"),
            est.gyro_bias_rad_s
                .as_ref()
                .expect("a gyro bias from the 0x52 frames"),
        );
        for i in 0..3 {
            let z = (e.value[i] - t.value[i]) / e.sigma[i];
            assert!(z.abs() <= 4.0, "witmotion seed {seed} gyro {i}: {z:.2} σ");
        }
    }
}
