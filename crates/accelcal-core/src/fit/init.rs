//! The closed-form starting point: a linear least-squares quadric through the pose means.
//!
//! imu_tk and imu-calib start from a user-supplied guess (identity, or 32768 for raw counts);
//! both fail silently when that guess is far off. A general quadric `xᵀAx + 2bᵀx = 1` is linear
//! in its nine coefficients, so it can be fitted exactly from nothing, and its centre and shape
//! convert to the nine seed parameters (`Params::from_ellipsoid`). The data are centred and
//! scaled first: raw counts near 32768 square to 1e9, which would wreck the normal equations.

use crate::model::Params;
use crate::pose::Pose;
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

/// Why the closed-form starting point does not exist for a pose set.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InitError {
    /// The poses leave the quadric's coefficients undetermined.
    #[error("the poses do not determine an ellipsoid (they lie on a plane, a cone or a cylinder)")]
    Singular,
    #[error(
        "the quadric through the poses is not an ellipsoid (the poses do not surround a centre)"
    )]
    /// The quadric is not an ellipsoid.
    NotEllipsoid,
}

/// Fit the quadric and return the nine parameters for `|a| = g`.
pub fn ellipsoid(poses: &[&Pose], g: f64) -> Result<Params, InitError> {
    let n = poses.len() as f64;
    if poses.len() < 9 {
        return Err(InitError::Singular);
    }
    let mut c0 = Vector3::zeros();
    for p in poses {
        c0 += Vector3::from(p.mean);
    }
    c0 /= n;
    let mut sc2 = 0.0;
    for p in poses {
        sc2 += (Vector3::from(p.mean) - c0).norm_squared();
    }
    let sc = (sc2 / n).sqrt();
    if !(sc.is_finite() && sc > 0.0) {
        return Err(InitError::Singular);
    }
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    let mut atb = SVector::<f64, 9>::zeros();
    for p in poses {
        let q = (Vector3::from(p.mean) - c0) / sc;
        let (x, y, z) = (q[0], q[1], q[2]);
        let row = SVector::<f64, 9>::from([
            x * x,
            y * y,
            z * z,
            2.0 * x * y,
            2.0 * x * z,
            2.0 * y * z,
            2.0 * x,
            2.0 * y,
            2.0 * z,
        ]);
        ata += row * row.transpose();
        atb += row;
    }
    let theta = ata
        .cholesky()
        .map(|c| c.solve(&atb))
        .or_else(|| ata.try_inverse().map(|inv| inv * atb))
        .ok_or(InitError::Singular)?;
    if theta.iter().any(|v| !v.is_finite()) {
        return Err(InitError::Singular);
    }
    #[rustfmt::skip]
    let a = Matrix3::new(
        theta[0], theta[3], theta[4],
        theta[3], theta[1], theta[5],
        theta[4], theta[5], theta[2],
    );
    let b = Vector3::new(theta[6], theta[7], theta[8]);
    let a_inv = a.try_inverse().ok_or(InitError::Singular)?;
    let centre = -(a_inv * b);
    let k = 1.0 + b.dot(&(a_inv * b));
    if !(k > 0.0) {
        return Err(InitError::NotEllipsoid);
    }
    let shape = a * (g * g / (k * sc * sc));
    let c = c0 + centre * sc;
    Params::from_ellipsoid([c[0], c[1], c[2]], &shape)
        .map(|p| p.with_positive_scales())
        .map_err(|_| InitError::NotEllipsoid)
}
