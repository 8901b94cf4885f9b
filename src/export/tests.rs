//! The exports against each target's own reading of its file: numbers parsed back, the
//! calibration applied the way the target applies it.

use super::*;
use crate::fit::{fit, FitOptions};
use crate::model::STANDARD_GRAVITY;
use nalgebra::Vector3;

/// A fit of an MPU-6050-like sensor (counts, 16384 LSB/g nominal, a few % off, skewed) from
/// 26 cube directions with a little deterministic noise; 4 s holds at 100 Hz, 5 s apart.
pub(crate) fn synthetic() -> (FitResult, Vec<Pose>, Params) {
    let truth = Params {
        offset: [310.0, -205.0, 1850.0],
        scale: [1710.0, 1655.0, 1698.0],
        phi_rad: 90.4f64.to_radians(),
        psi_rad: 89.7f64.to_radians(),
        theta_rad: 90.2f64.to_radians(),
    };
    let g = STANDARD_GRAVITY;
    let mut poses = Vec::new();
    let mut k = 0u32;
    for x in -1i32..=1 {
        for y in -1i32..=1 {
            for z in -1i32..=1 {
                if x == 0 && y == 0 && z == 0 {
                    continue;
                }
                let d = Vector3::new(x as f64, y as f64, z as f64).normalize() * g;
                let mut raw = truth.invert([d[0], d[1], d[2]]).expect("valid truth");
                for r in raw.iter_mut() {
                    k = k.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                    *r += ((k >> 16) % 100) as f64 / 100.0 - 0.5;
                }
                let mut p = Pose::from_mean(raw, [9.0; 3], 400);
                p.t_start_s = 5.0 * poses.len() as f64;
                p.t_end_s = p.t_start_s + 3.99;
                poses.push(p);
            }
        }
    }
    let f = fit(&poses, &FitOptions::default(), None).expect("fit");
    (f, poses, truth)
}

fn input<'a>(f: &'a FitResult, poses: &'a [Pose], nominal: Option<f64>) -> ExportInput<'a> {
    ExportInput {
        fit: f,
        poses,
        g_source: "standard gravity",
        nominal_raw_per_g: nominal,
        noise_record: None,
        thermal: None,
    }
}

fn main_text(fmt: ExportFormat, i: &ExportInput) -> String {
    export(fmt, i).expect("export").files[0].text.clone()
}

fn numbers(s: &str) -> Vec<f64> {
    s.lines()
        .take_while(|l| !l.starts_with('#'))
        .flat_map(|l| l.split_whitespace())
        .filter_map(|t| t.parse().ok())
        .collect()
}

fn raws() -> [[f64; 3]; 3] {
    [
        [16700.0, 300.0, 2000.0],
        [-15000.0, 9000.0, -3000.0],
        [100.0, -200.0, -14000.0],
    ]
}

#[test]
fn export_imu_tk_is_upper_triangular_and_gives_the_same_vectors() {
    let (f, poses, _) = synthetic();
    let text = main_text(ExportFormat::ImuTk, &input(&f, &poses, None));
    // What `CalibratedTriad::load` reads: the first 21 whitespace-separated numbers.
    let v = numbers(&text);
    assert_eq!(v.len(), 21, "{text}");
    let t = Matrix3::from_row_slice(&v[0..9]);
    let k = Matrix3::from_row_slice(&v[9..18]);
    let b = Vector3::new(v[18], v[19], v[20]);
    // imu_tk's accelerometer structure: mis_xz = mis_xy = mis_yx = 0, unit diagonal.
    for i in 0..3 {
        assert_eq!(t[(i, i)], 1.0);
        for j in 0..i {
            assert_eq!(t[(i, j)], 0.0, "T[{i},{j}]");
        }
        for j in 0..3 {
            if i != j {
                assert_eq!(k[(i, j)], 0.0);
            }
        }
        assert!(k[(i, i)] > 0.0);
    }
    // The skew is kept: T is not the identity.
    assert!(t[(0, 1)].abs() > 1e-4 || t[(1, 2)].abs() > 1e-4, "{t}");
    // The rotation from the comment takes imu_tk's vector into accelcal's frame.
    let rline = text
        .lines()
        .find(|l| l.contains("R (rows) = ["))
        .expect("R");
    let inner = rline.split_once("= [").unwrap().1.trim_end_matches("].");
    let r: Vec<f64> = inner
        .split([' ', ';'])
        .filter_map(|x| x.parse().ok())
        .collect();
    assert_eq!(r.len(), 9, "{rline}");
    let r = Matrix3::from_row_slice(&r);
    assert!((r * r.transpose() - Matrix3::identity()).abs().max() < 1e-12);
    assert!((r.determinant() - 1.0).abs() < 1e-12);
    let cal = f.params.calibration().expect("cal");
    for raw in raws() {
        let ours = Vector3::from(cal.apply(raw));
        let theirs = t * k * (Vector3::from(raw) - b);
        assert!((theirs.norm() - ours.norm()).abs() < 1e-12 * ours.norm());
        let back = r.transpose() * theirs;
        assert!((back - ours).norm() < 1e-12 * ours.norm(), "{back} {ours}");
    }
    assert!(text.contains("in m/s^2") && !text.contains("unit of g"));
}

#[test]
fn export_c_header_reads_back() {
    let (f, poses, _) = synthetic();
    let i = ExportInput {
        g_source: "standard gravity */ evil",
        ..input(&f, &poses, None)
    };
    let text = main_text(ExportFormat::CHeader, &i);
    assert!(text.contains("static const double ACCEL_M[3][3]"));
    assert!(text.contains("accel_calibrate(const double raw[3], double a[3])"));
    assert!(!text.contains("*/ evil"));
    let grab = |key: &str| -> Vec<f64> {
        let start = text.find(key).expect("key");
        let body = &text[start..];
        let end = body.find(';').expect("end");
        body[..end]
            .split(['{', '}', ',', '=', ' ', '\n'])
            .filter_map(|t| t.parse().ok())
            .collect()
    };
    // "ACCEL_M[3][3]" stays one token (brackets are not split), so it adds no numbers.
    let m = grab("ACCEL_M[3][3] =");
    assert_eq!(m.len(), 9);
    let o = grab("ACCEL_OFFSET[3] =");
    assert_eq!(o.len(), 3);
    let mm = matrix(&f.params);
    for i in 0..3 {
        assert_eq!(o[i], f.params.offset[i]);
        for j in 0..3 {
            assert_eq!(m[3 * i + j], mm[(i, j)]);
        }
    }
}

fn ap_value(text: &str, name: &str) -> f64 {
    text.lines()
        .find_map(|l| l.strip_prefix(&format!("{name},")))
        .and_then(|v| v.parse().ok())
        .expect(name)
}

#[test]
fn export_ardupilot_refuses_counts_without_a_driver_scale() {
    let (f, poses, _) = synthetic();
    let e = export(ExportFormat::ArduPilot, &input(&f, &poses, None)).unwrap_err();
    assert!(matches!(e, ExportError::NeedsNominalScale { .. }), "{e}");
    assert!(e.to_string().contains("--nominal-scale"), "{e}");
    assert!(e.to_string().contains("16384 LSB/g"), "{e}");
    assert!(export(ExportFormat::ArduPilot, &input(&f, &poses, Some(-1.0))).is_err());
}

#[test]
fn export_ardupilot_offsets_and_scales() {
    let (f, poses, truth) = synthetic();
    let out = export(ExportFormat::ArduPilot, &input(&f, &poses, Some(16384.0))).unwrap();
    assert!(out.warnings.is_empty(), "{:?}", out.warnings);
    let text = &out.files[0].text;
    assert!(text.contains("skew") && text.contains("DROPPED"));
    assert!(text.contains("Apply:"), "{text}");
    let k = STANDARD_GRAVITY / 16384.0;
    let get = |n: &str| ap_value(text, n);
    let offs = [
        get("INS_ACCOFFS_X"),
        get("INS_ACCOFFS_Y"),
        get("INS_ACCOFFS_Z"),
    ];
    let scal = [
        get("INS_ACCSCAL_X"),
        get("INS_ACCSCAL_Y"),
        get("INS_ACCSCAL_Z"),
    ];
    // Offsets in m/s², scales near 1 — ArduPilot's conventions and ranges.
    for i in 0..3 {
        assert!((offs[i] - truth.offset[i] * k).abs() < 0.01, "{offs:?}");
        assert!(offs[i].abs() <= ARDUPILOT_MAX_ABS_OFFSET_MS2);
        assert!((scal[i] - 1.0).abs() < 0.1, "{scal:?}");
    }
    // ArduPilot's correction of the driver reading equals the six-parameter calibration.
    let six = f.six_param.calibration().expect("six");
    for raw in raws() {
        let ours = six.apply(raw);
        for i in 0..3 {
            let ap = (raw[i] * k - offs[i]) * scal[i];
            assert!(
                (ap - ours[i]).abs() < 1e-4 * ours[i].abs().max(1.0),
                "{ap} {}",
                ours[i]
            );
        }
    }
}

#[test]
fn export_ardupilot_flags_values_outside_its_ranges() {
    let (f, poses, _) = synthetic();
    // The wrong driver scale (half the sensitivity): scales near 0.5, offsets doubled.
    let out = export(ExportFormat::ArduPilot, &input(&f, &poses, Some(8192.0))).unwrap();
    let text = &out.files[0].text;
    assert!(
        out.warnings.iter().any(|w| w.starts_with("INS_ACCSCAL_X")),
        "{:?}",
        out.warnings
    );
    assert_eq!(text.matches("# OUT OF RANGE:").count(), out.warnings.len());
    // An offset of 3.5 m/s² and more is flagged: the +Z offset of 1850 counts at 4096 LSB/g.
    let out = export(ExportFormat::ArduPilot, &input(&f, &poses, Some(4096.0))).unwrap();
    assert!(
        out.warnings.iter().any(|w| w.starts_with("INS_ACCOFFS_Z")),
        "{:?}",
        out.warnings
    );
    // In m/s² (a phone): no flag needed, no driver scale asked.
    let ms2 = Params::orthogonal([0.1, -0.2, 0.3], [1.01, 0.99, 1.0]);
    let mut g = f.clone();
    g.six_param = ms2;
    g.params = ms2;
    let out = export(ExportFormat::ArduPilot, &input(&g, &poses, None)).unwrap();
    assert!(out.warnings.is_empty(), "{:?}", out.warnings);
    assert!((ap_value(&out.files[0].text, "INS_ACCOFFS_X") - 0.1).abs() < 1e-6);
}

#[test]
fn export_kalibr_input_and_intrinsics() {
    let (f, poses, _) = synthetic();
    let out = export(ExportFormat::Kalibr, &input(&f, &poses, None)).unwrap();
    assert_eq!(out.files.len(), 2);
    assert_eq!(out.files[1].tag, "intrinsics");
    let main = &out.files[0].text;
    assert!(!main.contains(".nan"), "{main}");
    let value = |text: &str, key: &str| -> f64 {
        text.lines()
            .find_map(|l| l.trim().strip_prefix(&format!("{key}:")))
            .and_then(|v| v.split('#').next())
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or_else(|| panic!("{key} in {text}"))
    };
    for key in [
        "accelerometer_noise_density",
        "accelerometer_random_walk",
        "gyroscope_noise_density",
        "gyroscope_random_walk",
        "update_rate",
    ] {
        let v = value(main, key);
        assert!(v.is_finite() && v > 0.0, "{key} {v}");
    }
    assert!((value(main, "update_rate") - 100.0).abs() < 1e-9);
    // 3 counts of σ per sample through M (≈ 1/1700 m/s² per count), at 100 Hz.
    let d = value(main, "accelerometer_noise_density");
    assert!((d - 3.0 / 1655.0 / 10.0).abs() < 0.05 * d, "{d}");
    assert!(main
        .lines()
        .filter(|l| l.starts_with("gyroscope_"))
        .all(|l| l.contains("NOT CALIBRATED")));

    let text = &out.files[1].text;
    assert!(text.contains("model: scale-misalignment"));
    assert!(!text.contains(".nan"));
    let rows: Vec<Vec<f64>> = text
        .lines()
        .filter_map(|l| l.trim().strip_prefix("- ["))
        .map(|l| {
            l.trim_end_matches(']')
                .split(',')
                .filter_map(|t| t.trim().parse().ok())
                .collect()
        })
        .collect();
    assert_eq!(rows.len(), 3);
    // Every float in both files in PyYAML's float form.
    for tok in [main.as_str(), text.as_str()]
        .iter()
        .flat_map(|t| t.lines())
        .filter_map(|l| l.split('#').next())
        .flat_map(|l| l.split([' ', '[', ']', ',']))
        .filter(|t| t.parse::<f64>().is_ok())
    {
        assert!(tok.contains('.'), "{tok}");
        if let Some((_, e)) = tok.split_once('e') {
            assert!(e.starts_with(['+', '-']), "{tok}");
        }
    }
    for n in [0.0, 1.0, -2.5e-7, 9.80665, 1.0235199966885027, 3e20] {
        let y = yaml_num(n);
        // PyYAML's float pattern: a dot, and a signed exponent if any.
        assert!(
            y.contains('.') && !y.contains("e0") && !y.contains("e2"),
            "{y}"
        );
        assert_eq!(y.parse::<f64>().ok(), Some(n), "{y}");
    }
    let mk = Matrix3::from_fn(|i, j| rows[i][j]);
    let off: Vec<f64> = text
        .lines()
        .find_map(|l| l.trim().strip_prefix("offset_m_s2: ["))
        .expect("offset")
        .trim_end_matches(']')
        .split(',')
        .filter_map(|t| t.trim().parse().ok())
        .collect();
    let k = STANDARD_GRAVITY / 16384.0;
    let cal = f.params.calibration().expect("cal");
    let inv = mk.try_inverse().expect("invertible");
    for raw in raws() {
        // Kalibr's true acceleration from the driver's m/s² reading.
        let r = Vector3::from(raw) * k;
        let a = inv * (r - Vector3::new(off[0], off[1], off[2]));
        let ours = cal.apply(raw);
        for i in 0..3 {
            assert!((a[i] - ours[i]).abs() < 1e-9, "{a:?} {ours:?}");
        }
    }
    // Poses without timing: refused, not a placeholder.
    let untimed: Vec<Pose> = poses
        .iter()
        .map(|p| Pose::from_mean(p.mean, p.var, p.n))
        .collect();
    assert_eq!(
        export(ExportFormat::Kalibr, &input(&f, &untimed, None)),
        Err(ExportError::NoTiming)
    );
}

#[test]
fn export_nominal_unit_guess_and_companion_path() {
    let p = |b: f64| Params::orthogonal([0.0; 3], [b; 3]);
    assert_eq!(nominal_unit(&p(1.0)).raw_per_g, STANDARD_GRAVITY);
    assert!(nominal_unit(&p(1.0)).is_ms2());
    assert_eq!(nominal_unit(&p(1.02 / STANDARD_GRAVITY)).raw_per_g, 1.0);
    assert_eq!(nominal_unit(&p(415.0)).raw_per_g, 4096.0);
    let odd = nominal_unit(&p(40.0));
    assert!(odd.what.contains("no nominal unit"), "{}", odd.what);
    assert_eq!(
        "C-Header".parse::<ExportFormat>(),
        Ok(ExportFormat::CHeader)
    );
    assert!("pdf".parse::<ExportFormat>().is_err());
    assert_eq!(
        companion_path(Path::new("out/imu.yaml"), "intrinsics"),
        PathBuf::from("out/imu-intrinsics.yaml")
    );
    assert_eq!(companion_path(Path::new("imu"), ""), PathBuf::from("imu"));
}
