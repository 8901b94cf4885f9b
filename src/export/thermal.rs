//! The thermal model for the autopilots: PX4's `TC_A*` and ArduPilot's `INS_TCAL1_*`, each in
//! the convention its own source applies.
//!
//! **PX4** (`src/modules/temperature_compensation/TemperatureCompensation.cpp`,
//! `calc_thermal_offsets_3D`, PX4/PX4-Autopilot@09f282b28201d5817080f4840211aaebb63b13b8):
//! `offset_i = X0_i + X1_i·Δ + X2_i·Δ² + X3_i·Δ³`, `Δ = clamp(T, TMIN, TMAX) − TREF`, in the
//! driver's m/s²; `src/lib/sensor_calibration/Accelerometer.hpp` (`Correct`, @033e9cee3625392e07633088a3ebeb245a9f1dd4)
//! applies `(r − thermal_offset − CAL_ACC_OFF)·CAL_ACC_SCALE` in the sensor frame. PX4's own
//! procedure (`temperature_calibration/accel.cpp`, @014866564299bf6818138f8591403a208571f100)
//! sets `X0 = 0` ("normalise the correction to be zero at the reference temperature") and
//! `TREF` inside the soak. So `TREF = T_ref`, `X0 = 0`, `Xk = k_ms2·c_k`, and the
//! nine-parameter offsets at `T_ref` belong in `CAL_ACC*`.
//!
//! **ArduPilot** (`libraries/AP_InertialSensor/AP_InertialSensor_tempcal.cpp`,
//! ArduPilot/ardupilot@095c606d3c2f7130056738addf952db11446762a, `polynomial_eval` and
//! `correct_sensor`): `P(d) = (A1·d + A2·d² + A3·d³)·1e-6` (the parameters are stored ×1e6,
//! `SCALE_FACTOR`), `v −= P(clamp(T) − tmid)`, `v += P(clamp(CALTEMP) − tmid)`,
//! `tmid = (TMIN + TMAX)/2`, and nothing at all when `tmid ≤ 0`; applied before
//! `INS_ACCOFFS`/`INS_ACCSCAL` (`AP_InertialSensor_Backend.cpp`, `_rotate_and_correct_accel`),
//! and `INS_ACC1_CALTEMP` is the temperature of the accelerometer calibration
//! (`AP_InertialSensor.cpp` stores `get_temperature()` there after a calibration). With
//! `CALTEMP = T_ref` the correction is `q(T − T_ref)` exactly when `P(u) = q(u − δ) − q(−δ)`,
//! `δ = T_ref − tmid`: the cubic re-expanded about `tmid`,
//! `A1 = c1 − 2c2δ + 3c3δ²`, `A2 = c2 − 3c3δ`, `A3 = c3` (×1e6, in m/s²).
//!
//! Neither models a scale over temperature: a fitted scale slope is named in the file's
//! comment with the error it leaves, and not exported.

use super::{nominal_unit, ExportError, ExportFile, Exported, NominalUnit};
use crate::model::Params;
use crate::thermal::ThermalModel;
use std::fmt::Write as _;

/// ArduPilot's `SCALE_FACTOR`: the stored coefficients are the m/s² ones ×1e6.
pub const ARDUPILOT_SCALE_FACTOR: f64 = 1.0e6;

/// PX4's thermal parameters for one accelerometer (m/s², °C).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Px4Tc {
    /// `TC_A0_TREF`.
    pub tref_c: f64,
    /// `TC_A0_TMIN`.
    pub tmin_c: f64,
    /// `TC_A0_TMAX`.
    pub tmax_c: f64,
    /// `TC_A0_X{k}_{axis}` as `[axis][k]`, k = 0…3 (m/s² per °C^k).
    pub x: [[f64; 4]; 3],
}

/// ArduPilot's thermal parameters for the first IMU (°C; coefficients ×1e6 m/s² per °C^k).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ApTcal {
    /// `INS_TCAL1_TMIN`.
    pub tmin_c: f64,
    /// `INS_TCAL1_TMAX`.
    pub tmax_c: f64,
    /// `INS_ACC1_CALTEMP`.
    pub caltemp_c: f64,
    /// `INS_TCAL1_ACC{k}_{axis}` as `[k − 1][axis]`.
    pub acc: [[f64; 3]; 3],
}

/// The model's offset drift in the driver's m/s² (`k_ms2` m/s² per raw unit), `[axis][k−1]`.
fn coef_ms2(m: &ThermalModel, k_ms2: f64) -> [[f64; 3]; 3] {
    m.offset_raw_per_c_k.map(|c| c.map(|v| v * k_ms2))
}

/// PX4's `TC_A0_*` for the model ([`self`] for the convention).
pub fn px4_params(m: &ThermalModel, k_ms2: f64) -> Px4Tc {
    let c = coef_ms2(m, k_ms2);
    Px4Tc {
        tref_c: m.t_ref_c,
        tmin_c: m.t_min_c,
        tmax_c: m.t_max_c,
        x: std::array::from_fn(|i| [0.0, c[i][0], c[i][1], c[i][2]]),
    }
}

/// ArduPilot's `INS_TCAL1_*` and `INS_ACC1_CALTEMP` for the model ([`self`] for the
/// re-expansion about `tmid`).
pub fn ardupilot_tcal_params(m: &ThermalModel, k_ms2: f64) -> ApTcal {
    let c = coef_ms2(m, k_ms2);
    let d = m.t_ref_c - 0.5 * (m.t_min_c + m.t_max_c);
    let mut acc = [[0.0; 3]; 3];
    for i in 0..3 {
        let [c1, c2, c3] = c[i];
        acc[0][i] = (c1 - 2.0 * c2 * d + 3.0 * c3 * d * d) * ARDUPILOT_SCALE_FACTOR;
        acc[1][i] = (c2 - 3.0 * c3 * d) * ARDUPILOT_SCALE_FACTOR;
        acc[2][i] = c3 * ARDUPILOT_SCALE_FACTOR;
    }
    ApTcal {
        tmin_c: m.t_min_c,
        tmax_c: m.t_max_c,
        caltemp_c: m.t_ref_c,
        acc,
    }
}

/// The driver's unit, refused where it cannot be known (as the ArduPilot export refuses).
fn unit(target: &'static str, p: &Params, given: Option<f64>) -> Result<NominalUnit, ExportError> {
    let nom = match given {
        Some(n) if n.is_finite() && n > 0.0 => NominalUnit {
            raw_per_g: n,
            what: format!("--nominal-scale {n} raw units per g"),
        },
        Some(n) => return Err(ExportError::BadNominalScale(n)),
        None => nominal_unit(p),
    };
    if given.is_none() && !nom.is_ms2() {
        return Err(ExportError::NeedsNominalScale {
            target,
            what: nom.what,
        });
    }
    Ok(nom)
}

/// The comment lines both files share: the range, the scale slope left out, the axes.
fn common_notes(m: &ThermalModel, nom: &NominalUnit, g: f64) -> (String, Vec<String>) {
    let mut s = String::new();
    let mut warnings = Vec::new();
    let _ = writeln!(
        s,
        "# Valid {:.2}..{:.2} degC (held at the ends beyond), reference {:.2} degC; offset orders {:?} ({}).",
        m.t_min_c, m.t_max_c, m.t_ref_c, m.order, m.criterion
    );
    let _ = writeln!(
        s,
        "# Driver scale: {} (r = raw * {:.9e} m/s^2).",
        nom.what,
        nom.m_s2_per_raw()
    );
    s.push_str("# Assumes accelcal's x,y,z are the driver's sensor axes (same order and signs).\n");
    if let Some(k) = m.scale_slope_per_c {
        let span = (m.t_max_c - m.t_ref_c)
            .abs()
            .max((m.t_ref_c - m.t_min_c).abs());
        let worst_mg = k.iter().fold(0.0f64, |a, v| a.max(v.abs())) * span * g
            / crate::model::STANDARD_GRAVITY
            * 1e3;
        let w = format!(
            "scale slope {:.1}, {:.1}, {:.1} ppm/degC NOT EXPORTED (the autopilot has no scale over temperature): up to {worst_mg:.2} mg at 1 g at the range's ends",
            k[0] * 1e6, k[1] * 1e6, k[2] * 1e6
        );
        let _ = writeln!(s, "# {w}");
        warnings.push(w);
    }
    (s, warnings)
}

/// The PX4 parameter file (QGroundControl's `.params`: vehicle, component, name, value, type).
pub fn px4(
    m: &ThermalModel,
    p: &Params,
    g: f64,
    nominal_raw_per_g: Option<f64>,
    device_id: u32,
) -> Result<Exported, ExportError> {
    let nom = unit("px4", p, nominal_raw_per_g)?;
    let tc = px4_params(m, nom.m_s2_per_raw());
    let (notes, mut warnings) = common_notes(m, &nom, g);
    let mut s = String::from(
        "# PX4 accelerometer temperature compensation written by accelcal.\n\
         # Apply: QGroundControl > Parameters > Tools > Load from file, then reboot. PX4 applies\n\
         #   offset = X0 + X1*d + X2*d^2 + X3*d^3, d = clamp(T, TMIN, TMAX) - TREF (m/s^2, per axis),\n\
         #   a = (r - offset - CAL_ACC0_*OFF) * CAL_ACC0_*SCALE (TemperatureCompensation.cpp,\n\
         #   sensor_calibration/Accelerometer.hpp). X0 = 0: the CAL_ACC0 offsets hold at TREF.\n",
    );
    s.push_str(&notes);
    if device_id == 0 {
        let w = "TC_A0_ID = 0: set it to the accelerometer's device_id (`listener sensor_accel`), or PX4 applies none of it".to_string();
        let _ = writeln!(s, "# {w}");
        warnings.push(w);
    }
    s.push_str("# Vehicle-Id\tComponent-Id\tName\tValue\tType\n");
    let _ = writeln!(s, "1\t1\tTC_A_ENABLE\t1\t6");
    let _ = writeln!(s, "1\t1\tTC_A0_ID\t{device_id}\t6");
    for (name, v) in [
        ("TREF", tc.tref_c),
        ("TMIN", tc.tmin_c),
        ("TMAX", tc.tmax_c),
    ] {
        let _ = writeln!(s, "1\t1\tTC_A0_{name}\t{v:.6}\t9");
    }
    for k in 0..4 {
        for i in 0..3 {
            let _ = writeln!(s, "1\t1\tTC_A0_X{k}_{i}\t{:.9e}\t9", tc.x[i][k]);
        }
    }
    Ok(Exported {
        files: vec![ExportFile { tag: "", text: s }],
        warnings,
    })
}

/// The ArduPilot parameter file (`NAME,VALUE` lines, as the `ardupilot` export).
pub fn ardupilot(
    m: &ThermalModel,
    p: &Params,
    g: f64,
    nominal_raw_per_g: Option<f64>,
) -> Result<Exported, ExportError> {
    let nom = unit("ardupilot-tcal", p, nominal_raw_per_g)?;
    let ap = ardupilot_tcal_params(m, nom.m_s2_per_raw());
    let (notes, mut warnings) = common_notes(m, &nom, g);
    let mut s = String::from(
        "# ArduPilot IMU temperature calibration written by accelcal.\n\
         # Apply: load in the ground station (MAVProxy: `param load FILE`), then reboot. ArduPilot applies\n\
         #   P(d) = (ACC1*d + ACC2*d^2 + ACC3*d^3)*1e-6, tmid = (TMIN+TMAX)/2, T and CALTEMP clamped to TMIN..TMAX,\n\
         #   v = r - P(T - tmid) + P(CALTEMP - tmid), then INS_ACCOFFS/INS_ACCSCAL (AP_InertialSensor_tempcal.cpp).\n\
         # INS_ACC1_CALTEMP is the reference temperature: use with the `ardupilot` export of the same\n\
         #   calibration; an accelerometer calibration on the vehicle overwrites CALTEMP with its own.\n",
    );
    s.push_str(&notes);
    let tmid = 0.5 * (ap.tmin_c + ap.tmax_c);
    if !(tmid > 0.0) {
        let w = format!("(TMIN+TMAX)/2 = {tmid:.2} degC is not above 0: ArduPilot applies no temperature correction then");
        let _ = writeln!(s, "# OUT OF RANGE: {w}");
        warnings.push(w);
    }
    let _ = writeln!(s, "INS_TCAL1_ENABLE,1");
    let _ = writeln!(s, "INS_TCAL1_TMIN,{:.6}", ap.tmin_c);
    let _ = writeln!(s, "INS_TCAL1_TMAX,{:.6}", ap.tmax_c);
    for k in 0..3 {
        for (i, ax) in ["X", "Y", "Z"].iter().enumerate() {
            let _ = writeln!(s, "INS_TCAL1_ACC{}_{ax},{:.6}", k + 1, ap.acc[k][i]);
        }
    }
    let _ = writeln!(s, "INS_ACC1_CALTEMP,{:.6}", ap.caltemp_c);
    Ok(Exported {
        files: vec![ExportFile { tag: "", text: s }],
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::thermal::{ThermalSource, CRITERION};

    /// A cubic whose reference is off the range's centre, so that ArduPilot's re-expansion
    /// about `tmid` matters.
    fn model() -> ThermalModel {
        ThermalModel {
            t_ref_c: 24.0,
            t_min_c: 18.0,
            t_max_c: 46.0,
            source: ThermalSource::Soak,
            order: [3, 2, 1],
            criterion: CRITERION.into(),
            offset_raw_per_c_k: [[0.012, -3e-4, 2e-5], [-0.015, 4e-4, 0.0], [0.009, 0.0, 0.0]],
            offset_sigma_raw_per_c_k: [[1e-4; 3]; 3],
            scale_slope_per_c: None,
            scale_slope_sigma_per_c: None,
            notes: vec![],
        }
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

    /// PX4's `calc_thermal_offsets_3D` on the file's numbers equals the model's drift.
    #[test]
    fn px4_formula_on_the_exported_numbers_is_the_models_drift() {
        let m = model();
        let p = Params::identity();
        let text = &px4(&m, &p, 9.80665, None, 1234).expect("px4").files[0].text;
        for t in [10.0, 18.0, 24.0, 31.7, 46.0, 55.0] {
            let (tmin, tmax, tref) = (
                value(text, "TC_A0_TMIN"),
                value(text, "TC_A0_TMAX"),
                value(text, "TC_A0_TREF"),
            );
            let d = if t > tmax {
                tmax - tref
            } else if t < tmin {
                tmin - tref
            } else {
                t - tref
            };
            let want = m.offset_drift(t);
            for i in 0..3 {
                let x = |k: usize| value(text, &format!("TC_A0_X{k}_{i}"));
                let off = x(0) + x(1) * d + x(2) * d * d + x(3) * d * d * d;
                assert!(
                    (off - want[i]).abs() < 1e-7,
                    "T {t} axis {i}: {off} vs {}",
                    want[i]
                );
            }
        }
        assert_eq!(value(text, "TC_A_ENABLE"), 1.0);
        assert_eq!(value(text, "TC_A0_ID"), 1234.0);
    }

    /// ArduPilot's `correct_sensor` on the file's numbers removes the model's drift: a
    /// reading at `T` comes back to the reading at `CALTEMP`.
    #[test]
    fn ardupilot_formula_on_the_exported_numbers_is_the_models_drift() {
        let m = model();
        let p = Params::identity();
        let text = &ardupilot(&m, &p, 9.80665, None).expect("ap").files[0].text;
        let (tmin, tmax, cal) = (
            value(text, "INS_TCAL1_TMIN"),
            value(text, "INS_TCAL1_TMAX"),
            value(text, "INS_ACC1_CALTEMP"),
        );
        let tmid = (tmax + tmin) * 0.5;
        for t in [10.0, 18.0, 24.0, 31.7, 46.0, 55.0] {
            let want = m.offset_drift(t);
            for (i, ax) in ["X", "Y", "Z"].iter().enumerate() {
                let c = |k: usize| value(text, &format!("INS_TCAL1_ACC{k}_{ax}"));
                let poly = |d: f64| (c(1) + (c(2) + c(3) * d) * d) * d * 1e-6;
                let correction =
                    poly(t.clamp(tmin, tmax) - tmid) - poly(cal.clamp(tmin, tmax) - tmid);
                assert!(
                    (correction - want[i]).abs() < 2e-6,
                    "T {t} axis {i}: {correction} vs {}",
                    want[i]
                );
            }
        }
    }

    #[test]
    fn counts_need_the_drivers_scale_and_a_slope_is_named() {
        let mut m = model();
        m.scale_slope_per_c = Some([2e-4, 0.0, -1e-4]);
        let counts = Params::orthogonal([0.0; 3], [1671.0; 3]);
        let e = px4(&m, &counts, 9.80665, None, 1).expect_err("counts");
        assert!(e.to_string().contains("--nominal-scale"), "{e}");
        let out = ardupilot(&m, &counts, 9.80665, Some(16384.0)).expect("with scale");
        assert!(out.warnings.iter().any(|w| w.contains("NOT EXPORTED")));
        let k = crate::model::STANDARD_GRAVITY / 16384.0;
        let text = &out.files[0].text;
        assert!((value(text, "INS_TCAL1_ACC3_X") - 2e-5 * k * 1e6).abs() < 1e-6);
    }
}
