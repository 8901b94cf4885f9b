//! ArduPilot's accelerometer parameters (`INS_ACCOFFS_*`, `INS_ACCSCAL_*`): per-axis offsets and
//! scales only, so the skew is dropped and the file says so.

use std::fmt::Write as _;

use super::nominal::driver_unit;
use super::{one_line, ExportError, ExportFile, ExportInput, Exported, NominalUnit};
use crate::fit::FitResult;

/// ArduPilot's limits on an accelerometer calibration: offsets within ±3.5 m/s²
/// (`AP_InertialSensor::_accel_max_abs_offsets`, the default), scales within 0.8–1.2.
pub const ARDUPILOT_MAX_ABS_OFFSET_MS2: f64 = 3.5;
/// See [`ARDUPILOT_MAX_ABS_OFFSET_MS2`].
pub const ARDUPILOT_SCALE_RANGE: (f64, f64) = (0.8, 1.2);

/// ArduPilot's `INS_ACCOFFS_*` (m/s²) and `INS_ACCSCAL_*` (multipliers).
///
/// ArduPilot corrects a driver's m/s² reading `r` as `(r − OFFS)·SCAL` per axis
/// (`AP_InertialSensor_Backend::_rotate_and_correct_accel`, in the sensor frame). With the
/// driver's `r = k·raw` (k = [`NominalUnit::m_s2_per_raw`]) and the axis-wise model
/// `a = (raw − s)/b`: `OFFS = k·s`, `SCAL = 1/(k·b)`. The skew cannot be expressed, so the
/// offsets and scales are those of the six-parameter fit (angles held at 90°), the best
/// diagonal calibration, not the nine-parameter ones with the angles cut off.
pub fn ardupilot_params(fit: &FitResult, nom: &NominalUnit) -> ([f64; 3], [f64; 3]) {
    let p = &fit.six_param;
    let k = nom.m_s2_per_raw();
    (p.offset.map(|s| k * s), p.scale.map(|b| 1.0 / (k * b)))
}

/// `accel.param`: offsets and scales of the six-parameter fit, refused for raw counts without a
/// driver scale, values outside ArduPilot's ranges flagged.
pub(super) fn ardupilot(input: &ExportInput) -> Result<Exported, ExportError> {
    let fit = input.fit;
    let nom = driver_unit(&fit.six_param, input.nominal_raw_per_g)?;
    if input.nominal_raw_per_g.is_none() && !nom.is_ms2() {
        return Err(ExportError::NeedsNominalScale {
            target: "ardupilot",
            what: nom.what,
        });
    }
    let (offs, scal) = ardupilot_params(fit, &nom);
    let mut warnings = Vec::new();
    for (i, ax) in ["X", "Y", "Z"].iter().enumerate() {
        if !(offs[i].abs() <= ARDUPILOT_MAX_ABS_OFFSET_MS2) {
            warnings.push(format!(
                "INS_ACCOFFS_{ax} = {:.6} m/s² is outside ArduPilot's ±{ARDUPILOT_MAX_ABS_OFFSET_MS2} m/s²: ArduPilot will reject it; check --nominal-scale",
                offs[i]
            ));
        }
        let (lo, hi) = ARDUPILOT_SCALE_RANGE;
        if !(lo <= scal[i] && scal[i] <= hi) {
            warnings.push(format!(
                "INS_ACCSCAL_{ax} = {:.6} is outside ArduPilot's {lo}–{hi}: ArduPilot will reject it; check --nominal-scale",
                scal[i]
            ));
        }
    }
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# ArduPilot accelerometer parameters written by accelcal.\n\
         # Apply: load this file in the ground station (Mission Planner: Config > Full Parameter List >\n\
         #   Load from file; MAVProxy: `param load FILE`), then reboot. ArduPilot applies\n\
         #   a = (r - INS_ACCOFFS)*INS_ACCSCAL per axis, r the driver's m/s^2 reading:\n\
         #   INS_ACCOFFS in m/s^2 (the reading at zero specific force), INS_ACCSCAL a multiplier (~1).\n\
         # Keeps only offsets and scales: the axis skew (non-orthogonality) is DROPPED;\n\
         #   they come from accelcal's six-parameter fit (angles held at 90 deg)."
    );
    let _ = writeln!(
        s,
        "# six-parameter RMS |a|-g = {:.4e} m/s^2, nine-parameter {:.4e} m/s^2; skew significant: {}.",
        fit.six_param_rms_residual, fit.rms_residual, fit.skew_significant
    );
    let _ = writeln!(
        s,
        "# Driver scale: {} (r = raw * {:.9e} m/s^2).",
        nom.what,
        nom.m_s2_per_raw()
    );
    s.push_str(
        "# Assumes accelcal's x,y,z are the driver's sensor axes (same order and signs, before\n\
         # AHRS_ORIENTATION). If the driver negates an axis, negate that offset; its scale is unchanged.\n",
    );
    let _ = writeln!(s, "# g = {} m/s^2 ({}).", fit.g, one_line(input.g_source));
    for w in &warnings {
        let _ = writeln!(s, "# OUT OF RANGE: {w}");
    }
    for (i, ax) in ["X", "Y", "Z"].iter().enumerate() {
        let _ = writeln!(s, "INS_ACCOFFS_{ax},{:.6}", offs[i]);
    }
    for (i, ax) in ["X", "Y", "Z"].iter().enumerate() {
        let _ = writeln!(s, "INS_ACCSCAL_{ax},{:.6}", scal[i]);
    }
    Ok(Exported {
        files: vec![ExportFile { tag: "", text: s }],
        warnings,
    })
}
