//! The seed's nine-parameter accelerometer model and its geometry.
//!
//! A raw reading on axis `i` is `â_i = b_i · (e_i · a) + s_i`: the specific force `a` (in an
//! orthonormal frame) projected on the skewed sensing axis `e_i`, scaled by `b_i` and offset by
//! `s_i` (ERRATA.md, "The model"). The frame is pinned to the sensor: `e_x = (1,0,0)` and `e_y`
//! in the x–y plane, so `E = [e_x e_y e_z]` is upper triangular and a global rotation — which
//! `|a| = g` cannot see — is not a free parameter.
//!
//! The slides' printed `T̄^orth` has a misprint in row 1 column 3 (ERRATA 1); the code below is
//! derived from the geometry, and the tests check the geometry (unit axes, angles, round trips),
//! not the printed formulas.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// Standard gravity (m/s²), the default `g`.
pub const STANDARD_GRAVITY: f64 = 9.80665;

/// The nine parameters, named as in the seed. Offsets and scales are in raw units (counts, g,
/// m/s² — whatever the sensor emits, per m/s² of specific force); angles in radians.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Params {
    /// `s`: the raw reading at zero specific force.
    pub offset: [f64; 3],
    /// `b`: raw units per m/s² along each sensing axis. Reported positive: `|a|` does not change
    /// when all signs flip, so the sign is not identifiable (ERRATA 5).
    pub scale: [f64; 3],
    /// `φ`: angle between the x and y sensing axes.
    pub phi_rad: f64,
    /// `ψ`: angle between the x and z sensing axes.
    pub psi_rad: f64,
    /// `θ`: angle between the y and z sensing axes.
    pub theta_rad: f64,
}

/// Why a set of numbers is not a valid sensor geometry.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// φ, ψ, θ do not span three dimensions.
    #[allow(missing_docs)] // the three angles (rad), named in the variant's doc
    #[error("the axis angles do not describe three independent directions (φ={phi:.4}, ψ={psi:.4}, θ={theta:.4} rad)")]
    DegenerateAngles { phi: f64, psi: f64, theta: f64 },
    /// A scale is zero or not finite.
    #[error("a scale is zero or not finite")]
    BadScale,
    /// The quadric's matrix has a non-positive eigenvalue.
    #[error("the ellipsoid matrix is not symmetric positive definite")]
    NotPositiveDefinite,
}

impl Params {
    /// An ideal orthogonal sensor with the given offsets and scales.
    pub fn orthogonal(offset: [f64; 3], scale: [f64; 3]) -> Self {
        let r = std::f64::consts::FRAC_PI_2;
        Params {
            offset,
            scale,
            phi_rad: r,
            psi_rad: r,
            theta_rad: r,
        }
    }

    /// The identity calibration for data already in m/s².
    pub fn identity() -> Self {
        Self::orthogonal([0.0; 3], [1.0; 3])
    }

    /// The parameter vector in the seed's order `s1 s2 s3 b1 b2 b3 φ ψ θ`.
    pub fn to_array(&self) -> [f64; 9] {
        let [s1, s2, s3] = self.offset;
        let [b1, b2, b3] = self.scale;
        [
            s1,
            s2,
            s3,
            b1,
            b2,
            b3,
            self.phi_rad,
            self.psi_rad,
            self.theta_rad,
        ]
    }

    /// From the nine parameters in seed order (offsets, scales, φ, ψ, θ).
    pub fn from_array(p: &[f64; 9]) -> Self {
        Params {
            offset: [p[0], p[1], p[2]],
            scale: [p[3], p[4], p[5]],
            phi_rad: p[6],
            psi_rad: p[7],
            theta_rad: p[8],
        }
    }

    /// Names in the seed's order, for reports.
    pub const NAMES: [&'static str; 9] =
        ["s1", "s2", "s3", "b1", "b2", "b3", "phi", "psi", "theta"];

    /// The Gram matrix `G = EᵀE` of the sensing axes: ones on the diagonal, the cosines off it.
    pub fn gram(&self) -> Matrix3<f64> {
        let (cf, cp, ct) = (self.phi_rad.cos(), self.psi_rad.cos(), self.theta_rad.cos());
        Matrix3::new(1.0, cf, cp, cf, 1.0, ct, cp, ct, 1.0)
    }

    /// `E = [e_x e_y e_z]`, upper triangular (ERRATA: the frame pinned to the sensor).
    pub fn axes(&self) -> Result<Matrix3<f64>, ModelError> {
        let (sf, cf) = self.phi_rad.sin_cos();
        let (cp, ct) = (self.psi_rad.cos(), self.theta_rad.cos());
        let bad = || ModelError::DegenerateAngles {
            phi: self.phi_rad,
            psi: self.psi_rad,
            theta: self.theta_rad,
        };
        if !(sf > 1e-9) || !sf.is_finite() {
            return Err(bad());
        }
        let z1 = cp;
        let z2 = (ct - cf * cp) / sf;
        let z3sq = 1.0 - z1 * z1 - z2 * z2;
        if !(z3sq > 1e-18) {
            return Err(bad());
        }
        #[rustfmt::skip]
        let e = Matrix3::new(
            1.0, cf,  z1,
            0.0, sf,  z2,
            0.0, 0.0, z3sq.sqrt(),
        );
        Ok(e)
    }

    /// `M = E⁻ᵀ·diag(1/b)`, lower triangular, so that `a = M·(raw − s)`.
    pub fn matrix(&self) -> Result<Matrix3<f64>, ModelError> {
        if self.scale.iter().any(|b| !b.is_finite() || *b == 0.0) {
            return Err(ModelError::BadScale);
        }
        let e = self.axes()?;
        let e_inv_t = e
            .transpose()
            .try_inverse()
            .ok_or(ModelError::DegenerateAngles {
                phi: self.phi_rad,
                psi: self.psi_rad,
                theta: self.theta_rad,
            })?;
        let t = Matrix3::from_diagonal(&Vector3::new(
            1.0 / self.scale[0],
            1.0 / self.scale[1],
            1.0 / self.scale[2],
        ));
        Ok(e_inv_t * t)
    }

    /// A precomputed form for applying the calibration to many samples.
    pub fn calibration(&self) -> Result<Calibration, ModelError> {
        Ok(Calibration {
            offset: Vector3::from(self.offset),
            matrix: self.matrix()?,
        })
    }

    /// Calibrated specific force for one raw reading.
    pub fn apply(&self, raw: [f64; 3]) -> Result<[f64; 3], ModelError> {
        Ok(self.calibration()?.apply(raw))
    }

    /// The inverse map, true specific force → raw reading (what the simulator emits):
    /// `raw = diag(b)·Eᵀ·a + s`.
    pub fn invert(&self, a: [f64; 3]) -> Result<[f64; 3], ModelError> {
        let e = self.axes()?;
        let w = e.transpose() * Vector3::from(a);
        Ok([
            self.scale[0] * w[0] + self.offset[0],
            self.scale[1] * w[1] + self.offset[1],
            self.scale[2] * w[2] + self.offset[2],
        ])
    }

    /// The nine parameters of an ellipsoid `(x − c)ᵀ·A·(x − c) = g²` (A symmetric positive
    /// definite), the form a linear quadric fit produces.
    ///
    /// `A = MᵀM` and `M⁻¹ = diag(b)·Eᵀ`, so `A⁻¹ = diag(b)·G·diag(b)`: the scales are the square
    /// roots of the diagonal of `A⁻¹` and the cosines of the angles its normalised off-diagonal.
    pub fn from_ellipsoid(center: [f64; 3], a: &Matrix3<f64>) -> Result<Self, ModelError> {
        let sym = (a + a.transpose()) * 0.5;
        if sym.iter().any(|v| !v.is_finite()) {
            return Err(ModelError::NotPositiveDefinite);
        }
        if sym.cholesky().is_none() {
            return Err(ModelError::NotPositiveDefinite);
        }
        let inv = sym.try_inverse().ok_or(ModelError::NotPositiveDefinite)?;
        let b = [inv[(0, 0)].sqrt(), inv[(1, 1)].sqrt(), inv[(2, 2)].sqrt()];
        if b.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(ModelError::NotPositiveDefinite);
        }
        let cosine = |i: usize, j: usize| (inv[(i, j)] / (b[i] * b[j])).clamp(-1.0, 1.0);
        let p = Params {
            offset: center,
            scale: b,
            phi_rad: cosine(0, 1).acos(),
            psi_rad: cosine(0, 2).acos(),
            theta_rad: cosine(1, 2).acos(),
        };
        p.axes()?;
        Ok(p)
    }

    /// The same calibration with every scale made positive (ERRATA 5). Flipping the sign of
    /// `b_i` flips `e_i`, which changes the cosines of the angles that involve axis `i`.
    pub fn with_positive_scales(&self) -> Self {
        let sg = self.scale.map(|b| if b < 0.0 { -1.0 } else { 1.0 });
        let fix = |angle: f64, i: usize, j: usize| {
            if sg[i] * sg[j] < 0.0 {
                std::f64::consts::PI - angle
            } else {
                angle
            }
        };
        Params {
            offset: self.offset,
            scale: self.scale.map(f64::abs),
            phi_rad: fix(self.phi_rad, 0, 1),
            psi_rad: fix(self.psi_rad, 0, 2),
            theta_rad: fix(self.theta_rad, 1, 2),
        }
    }

    /// The reduced six-parameter model: same offsets and scales, angles at π/2.
    pub fn orthogonalised(&self) -> Self {
        Self::orthogonal(self.offset, self.scale)
    }
}

/// `a = M·(raw − s)` with `M` precomputed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    /// The offset `s` (sensor units).
    pub offset: Vector3<f64>,
    /// The lower-triangular `M` mapping `raw − s` to m/s².
    pub matrix: Matrix3<f64>,
}

impl Calibration {
    /// The specific force (m/s²) of one reading.
    pub fn apply(&self, raw: [f64; 3]) -> [f64; 3] {
        let a = self.matrix * (Vector3::from(raw) - self.offset);
        [a[0], a[1], a[2]]
    }

    /// `|a|` (m/s²) of one reading, the quantity the fit makes equal to `g`.
    pub fn magnitude(&self, raw: [f64; 3]) -> f64 {
        (self.matrix * (Vector3::from(raw) - self.offset)).norm()
    }

    /// `|a|` (m/s²) of a pose: its mean's magnitude with the turn inside the hold put back
    /// (`√(|M(x̄ − s)|² + tr(M C Mᵀ))`, see [`crate::pose::Pose::tilt_cov`]), as the fit
    /// measures it.
    pub fn pose_magnitude(&self, p: &crate::pose::Pose) -> f64 {
        let m = self.magnitude(p.mean);
        if !p.turned() {
            return m;
        }
        (m * m + p.turn_term(&self.matrix)).sqrt()
    }
}

/// Which `g` a fit used and where it came from: local gravity differs from the standard value by
/// up to 0.3 %, more than the seed's whole error budget, so every report names it.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "source", rename_all = "snake_case")]
pub enum Gravity {
    /// The standard value, 9.80665 m/s².
    #[default]
    Standard,
    /// A value the user gave.
    Given {
        /// Gravity (m/s²).
        g: f64,
    },
    /// WGS-84 normal gravity at a place.
    Location {
        /// Geodetic latitude (degrees).
        latitude_deg: f64,
        /// Height above the ellipsoid (m).
        height_m: f64,
    },
}

impl Gravity {
    /// Gravity in m/s².
    pub fn value(&self) -> f64 {
        match *self {
            Gravity::Standard => STANDARD_GRAVITY,
            Gravity::Given { g } => g,
            Gravity::Location {
                latitude_deg,
                height_m,
            } => normal_gravity(latitude_deg, height_m),
        }
    }

    /// In words, for reports: the value and where it came from.
    pub fn describe(&self) -> String {
        match *self {
            Gravity::Standard => format!("standard gravity {STANDARD_GRAVITY} m/s²"),
            Gravity::Given { g } => format!("given g = {g} m/s²"),
            Gravity::Location {
                latitude_deg,
                height_m,
            } => format!(
                "WGS-84 normal gravity {:.6} m/s² at latitude {latitude_deg}°, height {height_m} m",
                self.value()
            ),
        }
    }
}

/// WGS-84 normal gravity (m/s²) at a geodetic latitude and ellipsoidal height: Somigliana's
/// closed formula on the ellipsoid, then the second-order free-air correction (NIMA TR8350.2,
/// eq. 4-1 and 4-3).
pub fn normal_gravity(latitude_deg: f64, height_m: f64) -> f64 {
    const GAMMA_E: f64 = 9.780_325_335_9;
    const K: f64 = 0.001_931_852_652_41;
    const E2: f64 = 0.006_694_379_990_14;
    const A: f64 = 6_378_137.0;
    const F: f64 = 1.0 / 298.257_223_563;
    const M: f64 = 0.003_449_786_506_84;
    let s2 = latitude_deg.to_radians().sin().powi(2);
    let gamma0 = GAMMA_E * (1.0 + K * s2) / (1.0 - E2 * s2).sqrt();
    let h = height_m;
    gamma0 * (1.0 - 2.0 / A * (1.0 + F + M - 2.0 * F * s2) * h + 3.0 * h * h / (A * A))
}

/// The worst-case error of `|a|` (same units as `g`) when axes that are within `max_skew_rad` of
/// a right angle are treated as orthogonal — the seed's error estimate.
///
/// Ignoring the skew reads the projections `w = Eᵀa` as if they were the components, so for a
/// true `|a| = g` the naive magnitude is `|w| = g·√(uᵀGu)`, which ranges over
/// `g·√λ_min(G) … g·√λ_max(G)`. `G` is affine in the three cosines; `λ_min` is concave and
/// `λ_max` convex in `G`, so both extremes over the box of cosines sit at its 8 vertices, and
/// evaluating those is exact — no sampling.
pub fn skew_error_bound(max_skew_rad: f64, g: f64) -> SkewBound {
    let d = max_skew_rad.abs().sin();
    let mut worst = SkewBound {
        error: 0.0,
        cosines: [0.0; 3],
    };
    for mask in 0..8u8 {
        let c = [0, 1, 2].map(|i| if mask & (1 << i) != 0 { d } else { -d });
        let gram = Matrix3::new(1.0, c[0], c[1], c[0], 1.0, c[2], c[1], c[2], 1.0);
        let eig = gram.symmetric_eigenvalues();
        let (lo, hi) = (eig.min(), eig.max());
        let err = (g * (1.0 - lo.max(0.0).sqrt())).max(g * (hi.sqrt() - 1.0));
        if err > worst.error {
            worst = SkewBound {
                error: err,
                cosines: c,
            };
        }
    }
    worst
}

/// The result of [`skew_error_bound`]: the error and the cosines (of φ, ψ, θ) that reach it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SkewBound {
    /// Worst-case `| |a| − g |` (m/s²) from taking the axes as orthogonal.
    pub error: f64,
    /// The cosines of φ, ψ, θ at which it is reached.
    pub cosines: [f64; 3],
}

#[cfg(test)]
mod tests {
    use super::*;

    fn skewed() -> Params {
        Params {
            offset: [0.3, -0.2, 1.1],
            scale: [1.004, 0.99, 1.012],
            phi_rad: 1.5693,
            psi_rad: 1.5709,
            theta_rad: 1.5830,
        }
    }

    #[test]
    fn axes_are_unit_vectors_with_the_named_angles() {
        let p = skewed();
        let e = p.axes().unwrap();
        for i in 0..3 {
            assert!((e.column(i).norm() - 1.0).abs() < 1e-14);
        }
        let ang = |i: usize, j: usize| e.column(i).dot(&e.column(j)).acos();
        assert!((ang(0, 1) - p.phi_rad).abs() < 1e-12);
        assert!((ang(0, 2) - p.psi_rad).abs() < 1e-12);
        assert!((ang(1, 2) - p.theta_rad).abs() < 1e-12);
        // Upper triangular: the frame is pinned to the sensor.
        assert_eq!(e[(1, 0)], 0.0);
        assert_eq!(e[(2, 0)], 0.0);
        assert_eq!(e[(2, 1)], 0.0);
    }

    #[test]
    fn matrix_is_lower_triangular_and_inverts_the_raw_map() {
        let p = skewed();
        let m = p.matrix().unwrap();
        assert_eq!(m[(0, 1)], 0.0);
        assert_eq!(m[(0, 2)], 0.0);
        assert!(m[(1, 2)].abs() < 1e-15);
        let a = [3.0, -7.5, 5.25];
        let raw = p.invert(a).unwrap();
        let back = p.apply(raw).unwrap();
        for i in 0..3 {
            assert!((back[i] - a[i]).abs() < 1e-12, "{back:?} vs {a:?}");
        }
        // Each raw reading is the projection of `a` on its axis, scaled and offset.
        let e = p.axes().unwrap();
        for i in 0..3 {
            let proj = e.column(i).dot(&Vector3::from(a));
            assert!((raw[i] - (p.scale[i] * proj + p.offset[i])).abs() < 1e-12);
        }
    }

    #[test]
    fn magnitude_matches_the_gram_form() {
        // |a|² = (â − s)ᵀ T G⁻¹ T (â − s), ERRATA "Calibrated acceleration".
        let p = skewed();
        let raw = [4.0, 9.0, -2.0];
        let d = Vector3::from(raw) - Vector3::from(p.offset);
        let t = Matrix3::from_diagonal(&Vector3::from(p.scale.map(|b| 1.0 / b)));
        let q = (d.transpose() * t * p.gram().try_inverse().unwrap() * t * d)[0];
        let a = p.apply(raw).unwrap();
        let n2 = a[0] * a[0] + a[1] * a[1] + a[2] * a[2];
        assert!((q - n2).abs() < 1e-10 * n2);
    }

    #[test]
    fn ellipsoid_round_trip() {
        let p = skewed();
        let m = p.matrix().unwrap();
        let a = m.transpose() * m;
        let q = Params::from_ellipsoid(p.offset, &a).unwrap();
        for (x, y) in p.to_array().iter().zip(q.to_array()) {
            assert!((x - y).abs() < 1e-9, "{p:?} vs {q:?}");
        }
    }

    #[test]
    fn sign_flip_keeps_the_magnitude() {
        let mut p = skewed();
        p.scale[1] = -p.scale[1];
        let q = p.with_positive_scales();
        assert!(q.scale.iter().all(|b| *b > 0.0));
        let (cp, cq) = (p.calibration().unwrap(), q.calibration().unwrap());
        for raw in [[1.0, 2.0, 3.0], [-4.0, 0.5, 9.0]] {
            assert!((cp.magnitude(raw) - cq.magnitude(raw)).abs() < 1e-12);
        }
    }

    #[test]
    fn seed_bound_is_reproduced_exactly() {
        // ERRATA 4: g(1 − √(1 − 2 cos(0.98·π/2))) with g = 9.8.
        let d = (0.02 * std::f64::consts::FRAC_PI_2).abs();
        let b = skew_error_bound(d, 9.8);
        let expect = 9.8 * (1.0 - (1.0 - 2.0 * (0.98 * std::f64::consts::FRAC_PI_2).cos()).sqrt());
        assert!((b.error - expect).abs() < 1e-12, "{} vs {expect}", b.error);
        assert!((b.error - 0.312817).abs() < 5e-6);
        // Reached with all three angles at 1.02·π/2, i.e. all cosines negative.
        assert!(b.cosines.iter().all(|c| *c < 0.0));
    }

    #[test]
    fn bound_is_not_exceeded_by_random_geometries() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let d = 1.8f64.to_radians();
        let bound = skew_error_bound(d, 9.8).error;
        for _ in 0..2000 {
            let ang = || std::f64::consts::FRAC_PI_2;
            let p = Params {
                offset: [0.0; 3],
                scale: [1.0; 3],
                phi_rad: ang() + rng.random_range(-d..d),
                psi_rad: ang() + rng.random_range(-d..d),
                theta_rad: ang() + rng.random_range(-d..d),
            };
            let u = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
            .normalize()
                * 9.8;
            let raw = p.invert([u[0], u[1], u[2]]).unwrap();
            let naive = Vector3::from(raw).norm();
            assert!((naive - 9.8).abs() <= bound + 1e-12);
        }
    }

    #[test]
    fn normal_gravity_reference_values() {
        // WGS-84: 9.7803253359 at the equator, 9.8321849378 at the poles (TR8350.2 table 3.4).
        assert!((normal_gravity(0.0, 0.0) - 9.780_325_335_9).abs() < 1e-9);
        assert!((normal_gravity(90.0, 0.0) - 9.832_184_937_8).abs() < 1e-8);
        // Free-air gradient ≈ −3.086 µm/s² per metre.
        let grad = normal_gravity(45.0, 1000.0) - normal_gravity(45.0, 0.0);
        assert!((grad / 1000.0 + 3.086e-6).abs() < 0.01e-6, "{grad}");
    }
}
