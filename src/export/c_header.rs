//! A C header for firmware: the full nine-parameter calibration as constants and the function
//! that applies it.

use std::fmt::Write as _;

use super::{matrix, num, one_line};
use crate::fit::FitResult;

/// `accel_calibration.h`: `ACCEL_M`, `ACCEL_OFFSET`, `ACCEL_G` and an inline `accel_calibrate`.
pub(super) fn c_header(fit: &FitResult, g_source: &str) -> String {
    let m = matrix(&fit.params);
    let p = &fit.params;
    let sg = &fit.sigma;
    let mut s = String::new();
    s.push_str("/* Accelerometer calibration written by accelcal (seed9 model).\n");
    s.push_str(
        " *\n *   a = ACCEL_M * (raw - ACCEL_OFFSET)   (a in m/s^2, raw in the sensor's units)\n *\n\
         * Apply: #include this header and call accel_calibrate(raw, a) on each reading (raw as the\n\
         * log or stream accelcal calibrated gave it, same axis order); |a| = ACCEL_G at rest.\n *\n",
    );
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
        " * RMS |a|-g = {:.3e} m/s^2, held-out error RMS {:.4} % / max {:.4} % of g, {} poses.\n */",
        fit.rms_residual,
        100.0 * fit.holdout.rms,
        100.0 * fit.holdout.max,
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
    s.push_str(
        "\n/* a = ACCEL_M * (raw - ACCEL_OFFSET), m/s^2. */\n\
         static inline void accel_calibrate(const double raw[3], double a[3])\n{\n\
         \x20   double d[3];\n\
         \x20   for (int i = 0; i < 3; i++) d[i] = raw[i] - ACCEL_OFFSET[i];\n\
         \x20   for (int i = 0; i < 3; i++)\n\
         \x20       a[i] = ACCEL_M[i][0] * d[0] + ACCEL_M[i][1] * d[1] + ACCEL_M[i][2] * d[2];\n\
         }\n",
    );
    s.push_str("\n#endif /* ACCELCAL_CALIBRATION_H */\n");
    s
}
