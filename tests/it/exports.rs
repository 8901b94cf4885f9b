//! The exports checked against their consumers: the Kalibr IMU file through a loader that
//! mirrors Kalibr's `ImuParameters` (PyYAML, as Kalibr reads it), the C header compiled with gcc
//! and applied, the imu_tk file read as `CalibratedTriad::load` reads it, ArduPilot's units and
//! ranges. All from `accelcal fit` on a simulated log, over the real binary.

use accelcal::model::Params;
use accelcal::params_doc::ParamsDoc;
use nalgebra::{Matrix3, Vector3};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_accelcal");

fn run(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().expect("run accelcal")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// A simulated log: unsigned 16-bit counts, 20 spread 3 s holds at 100 Hz, white noise σ
/// 0.01 m/s² per sample (the simulator's default).
fn simulated_log(dir: &Path, units: &str) -> PathBuf {
    let log = dir.join(format!("{units}.txt"));
    let o = Command::new(BIN)
        .args(["simulate", "--seed", "7", "--units", units, "--poses", "20"])
        .args([
            "--hold-s",
            "3",
            "--fast",
            "--rate",
            "100",
            "--noise-ms2",
            "0.01",
        ])
        .arg("--output")
        .arg(&log)
        .output()
        .expect("simulate");
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    log
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn fitted_params(path: &Path) -> Params {
    let doc = ParamsDoc::from_json(&std::fs::read_to_string(path).expect("params"), "params")
        .expect("params doc");
    doc.params()
}

fn raws() -> [[f64; 3]; 4] {
    [
        [49000.0, 33000.0, 34000.0],
        [16500.0, 41000.0, 30000.0],
        [33000.0, 32000.0, 16000.0],
        [40000.0, 25000.0, 45000.0],
    ]
}

#[test]
fn kalibr_imu_yaml_loads_as_kalibr_loads_it() {
    let Some(python) = accelcal::testdata::tool("python3", &["python3"]) else {
        return;
    };
    // Kalibr reads its files with PyYAML; without it the check would prove nothing.
    let has_yaml = Command::new(&python)
        .args(["-c", "import yaml"])
        .status()
        .is_ok_and(|s| s.success());
    if !has_yaml {
        assert!(
            !accelcal::testdata::in_ci(),
            "CI is set and the test needs PyYAML (python3-yaml); install it"
        );
        use std::io::Write;
        let _ = writeln!(
            std::io::stderr().lock(),
            "SKIP(accelcal-test): kalibr_imu_yaml_loads_as_kalibr_loads_it needs PyYAML (python3-yaml); skipped (under CI=true this fails)"
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let log = simulated_log(dir.path(), "counts");
    let imu = dir.path().join("imu.yaml");
    let params = dir.path().join("params.json");
    let o = run(&[
        "fit",
        s(&log),
        "--export",
        &format!("kalibr={}", s(&imu)),
        "--output",
        s(&params),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let intrinsics = dir.path().join("imu-intrinsics.yaml");
    assert!(intrinsics.exists(), "{}", text(&o));
    let checker = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/exports/kalibr_check.py");
    let check = |files: &[&Path]| {
        let mut c = Command::new(&python);
        c.arg(&checker).arg(files[0]);
        if let Some(i) = files.get(1) {
            c.arg("--intrinsics").arg(i);
        }
        c.output().expect("python3")
    };
    let o = check(&[&imu, &intrinsics]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    let f = |p: &str| v.pointer(p).and_then(|x| x.as_f64()).unwrap_or(f64::NAN);
    assert_eq!(v["imu"]["rostopic"], "/imu0");
    assert!((f("/imu/update_rate") - 100.0).abs() < 0.01, "{v}");
    // Estimated from the holds: the simulator's 0.01 m/s² per sample at 100 Hz is a
    // discrete σ of 0.01 m/s² (worst axis of three, so a little above), density 1e-3.
    let sd = f("/imu/accelerometer_sigma_discrete");
    assert!((0.0095..0.0115).contains(&sd), "{sd}");
    assert!((f("/imu/accelerometer_noise_density") - sd / 10.0).abs() < 1e-12);
    let rw = f("/imu/accelerometer_random_walk");
    assert!(rw > 0.0 && rw < 0.05, "{rw}");
    // The intrinsics' M, as PyYAML read it, maps the driver's m/s² back to accelcal's vector.
    let m: Vec<f64> = v["intrinsics"]["M"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()))
        .collect();
    let off: Vec<f64> = v["intrinsics"]["offset_m_s2"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let mk = Matrix3::from_row_slice(&m)
        .try_inverse()
        .expect("M invertible");
    let cal = fitted_params(&params).calibration().unwrap();
    // The file names the driver scale it assumed: k m/s² per raw unit.
    let itext = std::fs::read_to_string(&intrinsics).unwrap();
    let k: f64 = itext
        .lines()
        .find_map(|l| l.trim_start_matches("#").trim().strip_prefix("k = "))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|x| x.parse().ok())
        .expect("k in the intrinsics comment");
    for raw in raws() {
        let a = mk * (Vector3::from(raw) * k - Vector3::new(off[0], off[1], off[2]));
        let ours = Vector3::from(cal.apply(raw));
        assert!((a - ours).norm() < 1e-9 * ours.norm(), "{a} {ours}");
    }

    // The checker can fail: a placeholder `.nan`, a missing field, a string.
    let yaml = std::fs::read_to_string(&imu).unwrap();
    let with_rate = |v: &str| {
        yaml.lines()
            .map(|l| {
                if l.starts_with("update_rate:") {
                    format!("update_rate: {v}")
                } else {
                    l.to_string()
                }
            })
            .collect::<Vec<_>>()
            .join("\n")
    };
    for (what, bad) in [
        ("not finite", with_rate(".nan")),
        (
            "rostopic field is missing",
            yaml.lines()
                .filter(|l| !l.starts_with("rostopic"))
                .collect::<Vec<_>>()
                .join("\n"),
        ),
        ("not a number", with_rate("1e2")),
        ("invalid update_rate", with_rate("0.0")),
    ] {
        assert_ne!(bad, yaml, "{what}: the edit applies");
        let p = dir.path().join("bad.yaml");
        std::fs::write(&p, bad).unwrap();
        let o = check(&[&p]);
        assert_eq!(o.status.code(), Some(1), "{what}: {}", text(&o));
        assert!(text(&o).contains(what), "{what}: {}", text(&o));
    }
}

#[test]
fn c_header_compiles_and_applies_the_calibration() {
    let Some(gcc) = accelcal::testdata::tool("gcc", &["gcc", "cc"]) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let log = simulated_log(dir.path(), "counts");
    let header = dir.path().join("accel_calibration.h");
    let imutk = dir.path().join("acc_calib.txt");
    let params = dir.path().join("params.json");
    let o = run(&[
        "fit",
        s(&log),
        "--export",
        &format!("c-header={}", s(&header)),
        "--export",
        &format!("imu-tk={}", s(&imutk)),
        "--output",
        s(&params),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let prog = dir.path().join("apply.c");
    std::fs::write(
        &prog,
        "#include <stdio.h>\n#include <stdlib.h>\n#include \"accel_calibration.h\"\n\
         int main(int argc, char **argv) {\n\
           for (int k = 1; k + 2 < argc; k += 3) {\n\
             double raw[3] = {strtod(argv[k], 0), strtod(argv[k + 1], 0), strtod(argv[k + 2], 0)}, a[3];\n\
             accel_calibrate(raw, a);\n\
             printf(\"%.17g %.17g %.17g\\n\", a[0], a[1], a[2]);\n\
           }\n\
           return 0;\n\
         }\n",
    )
    .unwrap();
    let exe = dir.path().join("apply");
    let o = Command::new(&gcc)
        .args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-o"])
        .arg(&exe)
        .arg(&prog)
        .output()
        .expect("gcc");
    assert!(o.status.success(), "{}", text(&o));
    let args: Vec<String> = raws().iter().flatten().map(|v| v.to_string()).collect();
    let o = Command::new(&exe).args(&args).output().expect("apply");
    assert!(o.status.success());
    let cal = fitted_params(&params).calibration().unwrap();
    let out = String::from_utf8(o.stdout).unwrap();
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), raws().len());
    for (line, raw) in lines.iter().zip(raws()) {
        let c: Vec<f64> = line.split(' ').map(|x| x.parse().unwrap()).collect();
        let ours = cal.apply(raw);
        for i in 0..3 {
            assert!((c[i] - ours[i]).abs() < 1e-12 * 10.0, "{c:?} {ours:?}");
        }
    }

    // imu_tk: the 21 numbers `CalibratedTriad::load` reads with `>>`, applied as
    // `unbiasNormalize`: the same |a|, and the same vector once rotated into accelcal's frame.
    let t = std::fs::read_to_string(&imutk).unwrap();
    let v: Vec<f64> = t
        .split_whitespace()
        .take(21)
        .map(|x| x.parse().expect("21 numbers first"))
        .collect();
    let (tm, km) = (
        Matrix3::from_row_slice(&v[0..9]),
        Matrix3::from_row_slice(&v[9..18]),
    );
    let b = Vector3::new(v[18], v[19], v[20]);
    assert_eq!(
        (tm[(1, 0)], tm[(2, 0)], tm[(2, 1)]),
        (0.0, 0.0, 0.0),
        "upper triangular"
    );
    for raw in raws() {
        let theirs = tm * km * (Vector3::from(raw) - b);
        let ours = Vector3::from(cal.apply(raw));
        assert!((theirs.norm() - ours.norm()).abs() < 1e-12 * ours.norm());
    }
}

#[test]
fn ardupilot_needs_the_driver_scale_for_counts_and_flags_its_ranges() {
    let dir = tempfile::tempdir().unwrap();
    let log = simulated_log(dir.path(), "counts");
    let param = dir.path().join("accel.param");
    let export = format!("ardupilot={}", s(&param));
    // Raw counts: refused, saying what to pass; nothing written for ArduPilot, while the
    // other exports, the report and the parameters are.
    let header = dir.path().join("accel.h");
    let rep = dir.path().join("rep");
    let o = run(&[
        "fit",
        s(&log),
        "--export",
        &export,
        "--export",
        &format!("c-header={}", s(&header)),
        "--report",
        s(&rep),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("--nominal-scale"), "{}", text(&o));
    assert!(!param.exists());
    assert!(header.exists() && rep.join("index.html").exists());
    assert!(!o.stdout.is_empty(), "the parameters are printed");
    // A wrong driver scale: written, but every value outside ArduPilot's ranges is flagged.
    let o = run(&[
        "fit",
        s(&log),
        "--export",
        &export,
        "--nominal-scale",
        "100",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let t = std::fs::read_to_string(&param).unwrap();
    assert!(t.contains("# OUT OF RANGE: INS_ACCSCAL_X"), "{t}");
    assert!(text(&o).contains("warning") && text(&o).contains("outside ArduPilot's"));
    // m/s² (a phone): no scale needed, values within ArduPilot's ranges.
    let log = simulated_log(dir.path(), "ms2");
    let o = run(&["fit", s(&log), "--export", &export]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let t = std::fs::read_to_string(&param).unwrap();
    assert!(!t.contains("OUT OF RANGE"), "{t}");
    for line in t.lines().filter(|l| l.starts_with("INS_ACC")) {
        let (name, v) = line.split_once(',').unwrap();
        let v: f64 = v.parse().unwrap();
        if name.starts_with("INS_ACCOFFS") {
            assert!(v.abs() <= 3.5, "{line}");
        } else {
            assert!((0.8..=1.2).contains(&v), "{line}");
        }
    }
}
