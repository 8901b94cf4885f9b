//! imu_tk's `CalibratedTriad` text (misalignment, scale, bias) and the rotation between its
//! frame and accelcal's.

use std::fmt::Write as _;

use nalgebra::{Matrix3, Vector3};

use super::{matrix, num, one_line};
use crate::fit::FitResult;
use crate::model::Params;

/// imu_tk's accelerometer triad for accelcal's calibration: `(T, K, b, R)` with
/// `T·K·(raw − b) = R·M·(raw − s)`.
///
/// imu_tk applies `a = T·K·(raw − b)` (`CalibratedTriad::unbiasNormalize`, `T` its
/// misalignment matrix, `K` diagonal scale) with
/// `T = [[1, −mis_yz, mis_zy], [mis_xz, 1, −mis_zx], [−mis_xy, mis_yx, 1]]`, and its
/// accelerometer fit frees only `mis_yz`, `mis_zy`, `mis_zx`: `T` is unit *upper* triangular,
/// the frame whose z axis is the sensor's z axis and whose y axis lies in the sensor's y–z
/// plane. accelcal's `M` is lower triangular (x axis fixed, y in the x–y plane), so the two
/// frames differ by a rotation `R`: the QR factorisation `M = Rᵀ·U` (signs chosen so `U` has a
/// positive diagonal) gives `U = T·K` upper triangular, `K = diag(U)`, `T = U·K⁻¹`. `|a|` is
/// the same in both frames; a vector of imu_tk's frame is `R` times accelcal's. The bias is
/// accelcal's offset `s` unchanged (raw units).
pub fn imu_tk_factors(p: &Params) -> (Matrix3<f64>, Matrix3<f64>, Vector3<f64>, Matrix3<f64>) {
    let m = matrix(p);
    let qr = m.qr();
    let (mut q, mut u) = (qr.q(), qr.r());
    for i in 0..3 {
        if u[(i, i)] < 0.0 {
            q.column_mut(i).neg_mut();
            u.row_mut(i).neg_mut();
        }
    }
    let k = Matrix3::from_diagonal(&u.diagonal());
    let mut t = Matrix3::identity();
    for i in 0..3 {
        for j in i + 1..3 {
            t[(i, j)] = u[(i, j)] / u[(j, j)];
        }
    }
    (t, k, Vector3::from(p.offset), q.transpose())
}

/// The file `CalibratedTriad::load` reads, with how to apply it in the comment after the numbers.
pub(super) fn imu_tk(fit: &FitResult, g_source: &str) -> String {
    let (t, k, b, r) = imu_tk_factors(&fit.params);
    let mut s = String::new();
    // Layout of `CalibratedTriad::save`: the 3×3 misalignment, the 3×3 scale, the 3×1 bias,
    // blank-line separated; `load` reads exactly 21 numbers with `>>`, so the comment after
    // them is never read.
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
        "# accelcal (seed9 model) for imu_tk: CalibratedTriad acc_calib; acc_calib.load(\"this file\");\n\
         # then a = acc_calib.unbiasNormalize(raw) = T*K*(raw - b), in m/s^2 (|a| = g = {} m/s^2 at rest, {}).",
        fit.g,
        one_line(g_source)
    );
    let _ = writeln!(
        s,
        "# T is unit upper triangular as imu_tk's accelerometer model has it (mis_xz = mis_xy = mis_yx = 0):\n\
         # as an initial guess, CalibratedTriad(mis_yz, mis_zy, mis_zx, 0, 0, 0, s_x, s_y, s_z, b_x, b_y, b_z) with\n\
         # mis_yz = {}, mis_zy = {}, mis_zx = {}, s = diag(K), b = the bias above (raw units).",
        num(-t[(0, 1)]),
        num(t[(0, 2)]),
        num(-t[(1, 2)])
    );
    let _ = writeln!(
        s,
        "# imu_tk's frame has z along the sensor's z axis; accelcal's has x along the sensor's x axis. The same\n\
         # vector in accelcal's frame is R^T * a, R (rows) = [{} {} {}; {} {} {}; {} {} {}].",
        num(r[(0, 0)]),
        num(r[(0, 1)]),
        num(r[(0, 2)]),
        num(r[(1, 0)]),
        num(r[(1, 1)]),
        num(r[(1, 2)]),
        num(r[(2, 0)]),
        num(r[(2, 1)]),
        num(r[(2, 2)])
    );
    s
}
