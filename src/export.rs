//! The calibration in other tools' formats, so a user can drop it into the stack they already
//! run (imu_tk, Kalibr, ArduPilot, firmware) instead of re-implementing our model.
//!
//! Every export is written from the same `a = M·(raw − s)` (M lower triangular,
//! `M = E⁻ᵀ·diag(1/b)`, see [`crate::model`]); where a target cannot hold all of it, the file
//! says in a comment what was dropped, because a silently partial calibration is worse than an
//! obviously partial one.

use std::fmt::Write as _;
use std::str::FromStr;

use nalgebra::{Matrix3, Vector3};

use crate::fit::FitResult;
use crate::model::{Params, STANDARD_GRAVITY};

/// Target formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExportFormat {
    /// imu_tk `CalibratedTriad::load` text: misalignment, scale, bias.
    ImuTk,
    /// Kalibr IMU YAML (scale-misalignment model).
    Kalibr,
    /// ArduPilot parameter file (`INS_ACCOFFS_*`, `INS_ACCSCAL_*`).
    ArduPilot,
    /// C header with `ACCEL_M[3][3]` and `ACCEL_OFFSET[3]`.
    CHeader,
}

impl ExportFormat {
    pub const NAMES: [&'static str; 4] = ["imu-tk", "kalibr", "ardupilot", "c-header"];

    /// A conventional file name for `--export FMT` without an explicit path.
    pub fn default_file_name(self) -> &'static str {
        match self {
            ExportFormat::ImuTk => "acc_calib.txt",
            ExportFormat::Kalibr => "imu.yaml",
            ExportFormat::ArduPilot => "accel.param",
            ExportFormat::CHeader => "accel_calibration.h",
        }
    }
}

/// An unknown `--export` name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown export format `{0}`; expected imu-tk, kalibr, ardupilot or c-header")]
pub struct UnknownExport(pub String);

impl FromStr for ExportFormat {
    type Err = UnknownExport;
    fn from_str(s: &str) -> Result<Self, UnknownExport> {
        match s.trim().to_ascii_lowercase().replace('_', "-").as_str() {
            "imu-tk" | "imutk" => Ok(ExportFormat::ImuTk),
            "kalibr" => Ok(ExportFormat::Kalibr),
            "ardupilot" | "apm" | "param" => Ok(ExportFormat::ArduPilot),
            "c-header" | "c" | "h" | "header" => Ok(ExportFormat::CHeader),
            _ => Err(UnknownExport(s.to_string())),
        }
    }
}

/// Renders `fit` in `fmt`. `g_source` says where `fit.g` came from, for the file's comment.
pub fn export(fmt: ExportFormat, fit: &FitResult, g_source: &str) -> String {
    match fmt {
        ExportFormat::ImuTk => imu_tk(fit, g_source),
        ExportFormat::Kalibr => kalibr(fit, g_source),
        ExportFormat::ArduPilot => ardupilot(fit, g_source),
        ExportFormat::CHeader => c_header(fit, g_source),
    }
}

/// `M`, or NaNs for a geometry that cannot be inverted (a fit never returns one, but the
/// export must not panic on a hand-built result).
fn matrix(p: &Params) -> Matrix3<f64> {
    p.matrix()
        .unwrap_or_else(|_| Matrix3::from_element(f64::NAN))
}

/// imu_tk's triad factors: `M = T·K` with `K = diag(M_ii)` and `T = M·K⁻¹`.
///
/// imu_tk applies `a = T·K·(raw − b)` (`CalibratedTriad::unbiasNormalize`). Its accelerometer
/// fit frees only `mis_xz`, `mis_xy`, `mis_yx` — the below-diagonal entries of `T` — which is
/// the same choice of frame as ours (x axis fixed, y in the x–y plane): our `M` is lower
/// triangular, so the factorisation is exact, with unit diagonal `T` and
/// `mis_xz = T₂₁`, `mis_xy = −T₃₁`, `mis_yx = T₃₂` in imu_tk's sign convention. The bias is our
/// offset `s` unchanged (raw units).
pub fn imu_tk_factors(p: &Params) -> (Matrix3<f64>, Matrix3<f64>, Vector3<f64>) {
    let m = matrix(p);
    let k = Matrix3::from_diagonal(&m.diagonal());
    let kinv = Matrix3::from_diagonal(&m.diagonal().map(|d| 1.0 / d));
    let mut t = m * kinv;
    // m_ii · (1/m_ii) can round to 1 − ε; imu_tk's T has an exact unit diagonal.
    for i in 0..3 {
        t[(i, i)] = 1.0;
    }
    (t, k, Vector3::from(p.offset))
}

/// Shortest text that reads back to the same `f64` (C, C++ `>>` and Rust all accept it).
fn num(v: f64) -> String {
    format!("{v:e}")
}

/// A float YAML 1.1 (PyYAML, which Kalibr uses) reads as a float: it needs a `.` in the
/// mantissa and a signed exponent, else `1e0` is a string. Still the shortest round trip.
fn yaml_num(v: f64) -> String {
    if v.is_nan() {
        return ".nan".into();
    }
    if v.is_infinite() {
        return if v > 0.0 { ".inf" } else { "-.inf" }.into();
    }
    let e = format!("{v:e}");
    let (mant, exp) = e.split_once('e').unwrap_or((e.as_str(), "0"));
    let mant = if mant.contains('.') {
        mant.to_string()
    } else {
        format!("{mant}.0")
    };
    let exp = if exp.starts_with('-') {
        exp.to_string()
    } else {
        format!("+{exp}")
    };
    format!("{mant}e{exp}")
}

fn imu_tk(fit: &FitResult, g_source: &str) -> String {
    let (t, k, b) = imu_tk_factors(&fit.params);
    let mut s = String::new();
    // Layout of `CalibratedTriad::save`: the 3×3 misalignment, the 3×3 scale, the 3×1 bias,
    // blank-line separated; `load` reads exactly 21 numbers, so the trailing comment is
    // ignored by it.
    for m in [&t, &k] {
        for i in 0..3 {
            let _ = writeln!(
                s,
                "{} {} {}",
                num(m[(i, 0)]),
                num(m[(i, 1)]),
                num(m[(i, 2)])
            );
        }
        s.push('\n');
    }
    for i in 0..3 {
        let _ = writeln!(s, "{}", num(b[i]));
    }
    s.push('\n');
    let _ = writeln!(
        s,
        "# accelcal (seed9 model) for imu_tk: a = T*K*(raw - b), a in the unit of g = {} ({}).",
        fit.g,
        one_line(g_source)
    );
    let _ = writeln!(
        s,
        "# T (unit lower triangular) and K (diagonal) factor accelcal's M exactly; b = offset in raw units."
    );
    s
}

/// How the raw unit relates to m/s², for targets that expect m/s² on input (ArduPilot's
/// driver and Kalibr's ROS messages have already applied a datasheet scale).
#[derive(Debug, Clone, PartialEq)]
pub struct NominalUnit {
    /// Raw units per 1 g that the target's driver is assumed to divide by.
    pub raw_per_g: f64,
    /// In words, for the file's comment.
    pub what: String,
}

impl NominalUnit {
    /// m/s² per raw unit.
    pub fn m_s2_per_raw(&self) -> f64 {
        STANDARD_GRAVITY / self.raw_per_g
    }
}

/// Guesses the nominal unit from the fitted scale: g (1 per g), m/s² (9.80665 per g), or
/// counts at a power-of-two sensitivity (2^6…2^16 LSB/g, the ranges of MEMS parts), whichever
/// is within 15 %. Otherwise the measured mean scale is used and the comment says so.
pub fn nominal_unit(p: &Params) -> NominalUnit {
    let mean_b = p.scale.iter().map(|b| b.abs()).sum::<f64>() / 3.0;
    let per_g = mean_b * STANDARD_GRAVITY;
    let mut cands: Vec<(f64, String)> = vec![
        (1.0, "raw readings in g".into()),
        (STANDARD_GRAVITY, "raw readings in m/s²".into()),
    ];
    for k in 6..=16 {
        let c = f64::from(1u32 << k);
        cands.push((c, format!("raw counts at a nominal {c} LSB/g")));
    }
    let best = cands
        .into_iter()
        .map(|(c, w)| ((per_g / c).ln().abs(), c, w))
        .filter(|(d, _, _)| d.is_finite())
        .min_by(|a, b| a.0.total_cmp(&b.0));
    match best {
        Some((d, c, what)) if d < 1.15f64.ln() => NominalUnit { raw_per_g: c, what },
        _ if per_g.is_finite() && per_g > 0.0 => NominalUnit {
            raw_per_g: per_g,
            what: format!(
                "no nominal unit recognised: the measured mean scale {per_g:.6} raw/g is used"
            ),
        },
        _ => NominalUnit {
            raw_per_g: 1.0,
            what: "scale unusable: raw readings assumed in g".into(),
        },
    }
}

/// ArduPilot's `INS_ACCOFFS_*` (m/s²) and `INS_ACCSCAL_*` (multipliers).
///
/// ArduPilot corrects a driver's m/s² reading `r` as `(r − OFFS)·SCAL` per axis
/// (`AP_InertialSensor_Backend::_rotate_and_correct_accel`, in the sensor frame). With the
/// driver's `r = k·raw` (k = [`NominalUnit::m_s2_per_raw`]) and the axis-wise model
/// `a = (raw − s)/b`: `OFFS = k·s`, `SCAL = 1/(k·b)`. The skew cannot be expressed, so the
/// offsets and scales are those of the six-parameter fit (angles held at 90°), the best
/// diagonal calibration, not the nine-parameter ones with the angles cut off.
pub fn ardupilot_params(fit: &FitResult) -> ([f64; 3], [f64; 3], NominalUnit) {
    let p = &fit.six_param;
    let nom = nominal_unit(p);
    let k = nom.m_s2_per_raw();
    let offs = p.offset.map(|s| k * s);
    let scal = p.scale.map(|b| 1.0 / (k * b));
    (offs, scal, nom)
}

fn ardupilot(fit: &FitResult, g_source: &str) -> String {
    let (offs, scal, nom) = ardupilot_params(fit);
    let mut s = String::new();
    let c = |s: &mut String, l: &str| {
        let _ = writeln!(s, "# {l}");
    };
    c(
        &mut s,
        "ArduPilot accelerometer parameters written by accelcal.",
    );
    c(
        &mut s,
        "Keeps only offsets and scales: the axis skew (non-orthogonality) is DROPPED;",
    );
    c(
        &mut s,
        "they come from accelcal's six-parameter fit (angles held at 90 deg).",
    );
    let _ = writeln!(
        s,
        "# six-parameter RMS |a|-g = {:.4e} m/s^2, nine-parameter {:.4e} m/s^2; skew significant: {}.",
        fit.six_param_rms_residual, fit.rms_residual, fit.skew_significant
    );
    c(
        &mut s,
        "ArduPilot applies a = (r - INS_ACCOFFS)*INS_ACCSCAL per axis, r the driver's m/s^2:",
    );
    c(
        &mut s,
        "INS_ACCOFFS in m/s^2 (the reading at zero specific force), INS_ACCSCAL a multiplier (~1).",
    );
    let _ = writeln!(
        s,
        "# Assumed driver scale: {} (r = raw * {:.9e} m/s^2).",
        nom.what,
        nom.m_s2_per_raw()
    );
    c(
        &mut s,
        "Assumes accelcal's x,y,z are the driver's sensor axes (same order and signs, before",
    );
    c(&mut s, "AHRS_ORIENTATION). If the driver negates an axis, negate that offset; its scale is unchanged.");
    let _ = writeln!(s, "# g = {} m/s^2 ({}).", fit.g, one_line(g_source));
    for (i, ax) in ["X", "Y", "Z"].iter().enumerate() {
        let _ = writeln!(s, "INS_ACCOFFS_{ax},{:.6}", offs[i]);
    }
    for (i, ax) in ["X", "Y", "Z"].iter().enumerate() {
        let _ = writeln!(s, "INS_ACCSCAL_{ax},{:.6}", scal[i]);
    }
    s
}

/// Kalibr's accelerometer `M` (true → measured, `alpha = M·(C_i_b·a) + b` in Kalibr's
/// `IccScaledMisalignedImu`, measured in m/s² through the nominal driver scale) and the constant offset in the same unit: `M_kalibr = k·M⁻¹ = k·diag(b)·Eᵀ`, lower
/// triangular like Kalibr's, `offset = k·s`.
pub fn kalibr_matrix(fit: &FitResult) -> (Matrix3<f64>, Vector3<f64>, NominalUnit) {
    let nom = nominal_unit(&fit.params);
    let k = nom.m_s2_per_raw();
    let m = matrix(&fit.params)
        .try_inverse()
        .unwrap_or_else(|| Matrix3::from_element(f64::NAN));
    (m * k, Vector3::from(fit.params.offset) * k, nom)
}

fn kalibr(fit: &FitResult, g_source: &str) -> String {
    let (mk, off, nom) = kalibr_matrix(fit);
    let mut s = String::new();
    let row = |m: &Matrix3<f64>, i: usize| {
        format!(
            "[{}, {}, {}]",
            yaml_num(m[(i, 0)]),
            yaml_num(m[(i, 1)]),
            yaml_num(m[(i, 2)])
        )
    };
    let _ = writeln!(
        s,
        "# Kalibr IMU parameters written by accelcal (imu0 block of an IMU results YAML)."
    );
    s.push_str(
        "# Maps: accelerometers.M of Kalibr's scale-misalignment model,\n\
         #   alpha = M * (C_i_b * a) + bias (IccScaledMisalignedImu), alpha in m/s^2 as the driver\n\
         #   publishes it. M = k * diag(b) * E^T, the inverse of accelcal's M, lower triangular like\n\
         #   Kalibr's; accelcal pins the frame to the sensor axes, so C_i_b is the identity here.\n",
    );
    let _ = writeln!(
        s,
        "#   k = {:.9e} m/s^2 per raw unit: {}.",
        nom.m_s2_per_raw(),
        nom.what
    );
    s.push_str(
        "# Does NOT map: Kalibr's bias is a random-walk state it estimates itself, so the constant\n\
         #   offset is given under `accelcal` (not a Kalibr key) for use as an initial bias or to\n\
         #   subtract upstream. The noise densities and random walks are not estimated by accelcal:\n\
         #   they are .nan so Kalibr fails loudly until they are filled in (e.g. from an Allan\n\
         #   deviation). rostopic and update_rate are placeholders. Gyroscope terms are not covered.\n",
    );
    let _ = writeln!(s, "imu0:");
    let _ = writeln!(s, "  model: scale-misalignment");
    let _ = writeln!(s, "  rostopic: /imu0");
    let _ = writeln!(s, "  update_rate: .nan");
    for k in [
        "accelerometer_noise_density",
        "accelerometer_random_walk",
        "gyroscope_noise_density",
        "gyroscope_random_walk",
    ] {
        let _ = writeln!(s, "  {k}: .nan");
    }
    let _ = writeln!(s, "  accelerometers:");
    let _ = writeln!(s, "    M:");
    for i in 0..3 {
        let _ = writeln!(s, "    - {}", row(&mk, i));
    }
    let _ = writeln!(s, "  accelcal:");
    let _ = writeln!(
        s,
        "    offset_m_s2: [{}, {}, {}]",
        yaml_num(off[0]),
        yaml_num(off[1]),
        yaml_num(off[2])
    );
    let _ = writeln!(s, "    g: {}", yaml_num(fit.g));
    let _ = writeln!(s, "    g_source: {:?}", one_line(g_source));
    s
}

fn c_header(fit: &FitResult, g_source: &str) -> String {
    let m = matrix(&fit.params);
    let p = &fit.params;
    let sg = &fit.sigma;
    let mut s = String::new();
    s.push_str("/* Accelerometer calibration written by accelcal (seed9 model).\n");
    s.push_str(" *\n *   a = ACCEL_M * (raw - ACCEL_OFFSET)   (a in m/s^2, raw in the sensor's units)\n *\n");
    let _ = writeln!(
        s,
        " * g = {} m/s^2 ({}).",
        fit.g,
        one_line(g_source).replace("*/", "* /")
    );
    let _ = writeln!(
        s,
        " * offsets s = {:.6e} {:.6e} {:.6e} (1-sigma {:.2e} {:.2e} {:.2e}) raw",
        p.offset[0], p.offset[1], p.offset[2], sg[0], sg[1], sg[2]
    );
    let _ = writeln!(
        s,
        " * scales  b = {:.6e} {:.6e} {:.6e} (1-sigma {:.2e} {:.2e} {:.2e}) raw per m/s^2",
        p.scale[0], p.scale[1], p.scale[2], sg[3], sg[4], sg[5]
    );
    let _ = writeln!(
        s,
        " * angles phi psi theta = {:.4} {:.4} {:.4} deg (1-sigma {:.3} {:.3} {:.3})",
        p.phi_rad.to_degrees(),
        p.psi_rad.to_degrees(),
        p.theta_rad.to_degrees(),
        sg[6].to_degrees(),
        sg[7].to_degrees(),
        sg[8].to_degrees()
    );
    let _ = writeln!(
        s,
        " * RMS |a|-g = {:.3e} m/s^2, held-out relative error RMS {:.3e}, max {:.3e}, {} poses.\n */",
        fit.rms_residual,
        fit.holdout.rms,
        fit.holdout.max,
        fit.used.len()
    );
    s.push_str("#ifndef ACCELCAL_CALIBRATION_H\n#define ACCELCAL_CALIBRATION_H\n\n");
    s.push_str("static const double ACCEL_M[3][3] = {\n");
    for i in 0..3 {
        let _ = writeln!(
            s,
            "    {{{}, {}, {}}},",
            num(m[(i, 0)]),
            num(m[(i, 1)]),
            num(m[(i, 2)])
        );
    }
    s.push_str("};\n");
    let _ = writeln!(
        s,
        "static const double ACCEL_OFFSET[3] = {{{}, {}, {}}};",
        num(p.offset[0]),
        num(p.offset[1]),
        num(p.offset[2])
    );
    let _ = writeln!(s, "static const double ACCEL_G = {};", num(fit.g));
    s.push_str("\n#endif /* ACCELCAL_CALIBRATION_H */\n");
    s
}

/// Free text (a g source given by the user) kept on one comment line.
fn one_line(s: &str) -> String {
    s.replace(['\n', '\r'], " ")
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::fit::{fit, FitOptions};
    use crate::pose::Pose;

    /// A fit of an MPU-6050-like sensor (counts, 16384 LSB/g nominal, a few % off, skewed) from
    /// 26 cube directions with a little deterministic noise.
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
                    poses.push(Pose::from_mean(raw, [9.0; 3], 400));
                }
            }
        }
        let f = fit(&poses, &FitOptions::default(), None).expect("fit");
        (f, poses, truth)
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
    fn export_imu_tk_reads_back_and_applies_identically() {
        let (f, _, _) = synthetic();
        let text = export(ExportFormat::ImuTk, &f, "standard gravity");
        let v = numbers(&text);
        assert_eq!(v.len(), 21, "{text}");
        let t = Matrix3::from_row_slice(&v[0..9]);
        let k = Matrix3::from_row_slice(&v[9..18]);
        let b = Vector3::new(v[18], v[19], v[20]);
        // imu_tk's structure: unit-diagonal lower-triangular T, diagonal K.
        for i in 0..3 {
            assert_eq!(t[(i, i)], 1.0);
            for j in i + 1..3 {
                assert!(t[(i, j)].abs() < 1e-15);
            }
            for j in 0..3 {
                if i != j {
                    assert_eq!(k[(i, j)], 0.0);
                }
            }
        }
        let cal = f.params.calibration().expect("cal");
        for raw in raws() {
            let ours = cal.apply(raw);
            let theirs = t * k * (Vector3::from(raw) - b);
            for i in 0..3 {
                assert!(
                    (ours[i] - theirs[i]).abs() < 1e-12 * 10.0,
                    "{ours:?} {theirs:?}"
                );
            }
        }
    }

    #[test]
    fn export_c_header_reads_back() {
        let (f, _, _) = synthetic();
        let text = export(ExportFormat::CHeader, &f, "standard gravity */ evil");
        assert!(text.contains("static const double ACCEL_M[3][3]"));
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
        let m = grab("ACCEL_M[3][3]");
        assert_eq!(m.len(), 9);
        let o = grab("ACCEL_OFFSET[3]");
        assert_eq!(o.len(), 3);
        let mm = matrix(&f.params);
        for i in 0..3 {
            assert_eq!(o[i], f.params.offset[i]);
            for j in 0..3 {
                assert_eq!(m[3 * i + j], mm[(i, j)]);
            }
        }
    }

    #[test]
    fn export_ardupilot_offsets_and_scales() {
        let (f, _, truth) = synthetic();
        let text = export(ExportFormat::ArduPilot, &f, "standard gravity");
        assert!(text.contains("skew") && text.contains("DROPPED"));
        assert!(text.contains("16384 LSB/g"), "{text}");
        let get = |name: &str| -> f64 {
            text.lines()
                .find_map(|l| l.strip_prefix(&format!("{name},")))
                .and_then(|v| v.parse().ok())
                .expect(name)
        };
        let k = STANDARD_GRAVITY / 16384.0;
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
        // Offsets in m/s², scales near 1 — ArduPilot's conventions.
        for i in 0..3 {
            assert!((offs[i] - truth.offset[i] * k).abs() < 0.01, "{offs:?}");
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
    fn export_kalibr_matrix_inverts_ours() {
        let (f, _, _) = synthetic();
        let text = export(ExportFormat::Kalibr, &f, "standard gravity");
        assert!(text.contains("model: scale-misalignment"));
        assert!(text.contains("accelerometer_noise_density: .nan"));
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
        // Every float in the file in PyYAML's float form.
        for tok in text
            .lines()
            .filter(|l| !l.trim_start().starts_with('#'))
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
    }

    #[test]
    fn export_nominal_unit_guess() {
        let p = |b: f64| Params::orthogonal([0.0; 3], [b; 3]);
        assert_eq!(nominal_unit(&p(1.0)).raw_per_g, STANDARD_GRAVITY);
        assert_eq!(nominal_unit(&p(1.02 / STANDARD_GRAVITY)).raw_per_g, 1.0);
        assert_eq!(nominal_unit(&p(415.0)).raw_per_g, 4096.0);
        let odd = nominal_unit(&p(40.0));
        assert!(odd.what.contains("no nominal unit"), "{}", odd.what);
        assert_eq!(
            "C-Header".parse::<ExportFormat>(),
            Ok(ExportFormat::CHeader)
        );
        assert!("pdf".parse::<ExportFormat>().is_err());
    }
}
