//! The residual `|M(x − s)| − g` of one pose and its analytic gradient in the seed's nine
//! parameters.
//!
//! With `d = x − s`, `a = E⁻ᵀ·T·d` (`T = diag(1/b)`) and `u = a/|a|`:
//! - `∂r/∂s = −Mᵀu`;
//! - `Eᵀa = T·d`, so `∂a = E⁻ᵀ(∂(T·d) − ∂Eᵀ·a)`, which gives `∂r/∂b_i = −(d_i/b_i²)·(E⁻¹u)_i`
//!   and, for an angle `α`, `∂r/∂α = −aᵀ·(∂E/∂α)·E⁻¹u`.
//!
//! `e_z = (z1, z2, z3)` with `z1 = cos ψ`, `z2 = (cos θ − cos φ cos ψ)/sin φ`,
//! `z3 = √(1 − z1² − z2²)`, so `∂z3 = −(z1 ∂z1 + z2 ∂z2)/z3`.

use crate::model::Params;
use crate::pose::Pose;
use nalgebra::{Matrix3, Vector3};

/// Everything about the current parameters that every pose's residual needs, computed once.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Linearisation {
    offset: Vector3<f64>,
    inv_b: [f64; 3],
    m: Matrix3<f64>,
    e_inv: Matrix3<f64>,
    /// ∂E/∂φ, ∂E/∂ψ, ∂E/∂θ.
    de: [Matrix3<f64>; 3],
}

impl Linearisation {
    /// `None` outside the model's domain (angles that do not give three independent axes, a
    /// zero scale): the solver treats that as an infinitely bad step.
    pub(crate) fn new(p: &Params) -> Option<Self> {
        let e = p.axes().ok()?;
        if p.scale.iter().any(|b| !b.is_finite() || *b == 0.0) {
            return None;
        }
        let e_inv = e.try_inverse()?;
        // M = E⁻ᵀ·diag(1/b), from the one inverse.
        let mut m = e_inv.transpose();
        for j in 0..3 {
            let ib = 1.0 / p.scale[j];
            for i in 0..3 {
                m[(i, j)] *= ib;
            }
        }
        let (sf, cf) = p.phi_rad.sin_cos();
        let (sp, cp) = p.psi_rad.sin_cos();
        let (st, _ct) = p.theta_rad.sin_cos();
        let (z1, z2, z3) = (e[(0, 2)], e[(1, 2)], e[(2, 2)]);
        let dz3 = |dz1: f64, dz2: f64| -(z1 * dz1 + z2 * dz2) / z3;

        let dz2_dphi = (cp - cf * _ct) / (sf * sf);
        let mut d_phi = Matrix3::zeros();
        d_phi[(0, 1)] = -sf;
        d_phi[(1, 1)] = cf;
        d_phi[(1, 2)] = dz2_dphi;
        d_phi[(2, 2)] = dz3(0.0, dz2_dphi);

        let (dz1_dpsi, dz2_dpsi) = (-sp, cf * sp / sf);
        let mut d_psi = Matrix3::zeros();
        d_psi[(0, 2)] = dz1_dpsi;
        d_psi[(1, 2)] = dz2_dpsi;
        d_psi[(2, 2)] = dz3(dz1_dpsi, dz2_dpsi);

        let dz2_dtheta = -st / sf;
        let mut d_theta = Matrix3::zeros();
        d_theta[(1, 2)] = dz2_dtheta;
        d_theta[(2, 2)] = dz3(0.0, dz2_dtheta);

        Some(Linearisation {
            offset: Vector3::from(p.offset),
            inv_b: p.scale.map(|b| 1.0 / b),
            m,
            e_inv,
            de: [d_phi, d_psi, d_theta],
        })
    }

    pub(crate) fn magnitude(&self, x: &[f64; 3]) -> f64 {
        (self.m * (Vector3::from(*x) - self.offset)).norm()
    }

    /// `|a|` of a pose: its mean's magnitude with the turn inside the hold put back,
    /// `√(|M(x̄ − s)|² + tr(M C Mᵀ))`; the mean's magnitude for a pose that did not turn.
    pub(crate) fn pose_magnitude(&self, p: &Pose) -> f64 {
        let m = self.magnitude(&p.mean);
        if p.turned() {
            (m * m + p.turn_term(&self.m)).sqrt()
        } else {
            m
        }
    }

    /// [`Linearisation::pose_magnitude`] and its gradient. The turn's own term is some 1e-5
    /// of `|a|²` and its derivative is left out: the gradient of the mean's magnitude, scaled
    /// by `|M(x̄ − s)| / |a|`.
    pub(crate) fn pose_magnitude_and_grad(&self, p: &Pose) -> (f64, [f64; 9]) {
        let (m, g) = self.magnitude_and_grad(&p.mean);
        if !p.turned() {
            return (m, g);
        }
        let n = (m * m + p.turn_term(&self.m)).sqrt();
        let f = if n > 0.0 { m / n } else { 1.0 };
        (n, g.map(|v| v * f))
    }

    /// `|a|` and `∂|a|/∂p` for one pose (the residual's gradient; `g` is a constant).
    ///
    /// This is the inner loop of every fit, so it is spelled out on the triangles: `M` is
    /// lower and `E⁻¹` upper triangular, and `Mᵀu = diag(1/b)·E⁻¹u` reuses `v = E⁻¹u`
    /// instead of a second product (measured: a third of the cost of a pass).
    #[inline]
    pub(crate) fn magnitude_and_grad(&self, x: &[f64; 3]) -> (f64, [f64; 9]) {
        let (m, ei, ib) = (&self.m, &self.e_inv, &self.inv_b);
        let d = [
            x[0] - self.offset[0],
            x[1] - self.offset[1],
            x[2] - self.offset[2],
        ];
        let a = [
            m[(0, 0)] * d[0],
            m[(1, 0)] * d[0] + m[(1, 1)] * d[1],
            m[(2, 0)] * d[0] + m[(2, 1)] * d[1] + m[(2, 2)] * d[2],
        ];
        let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        let inv_n = if n > 0.0 { 1.0 / n } else { 0.0 };
        let u = [a[0] * inv_n, a[1] * inv_n, a[2] * inv_n];
        let v = [
            ei[(0, 0)] * u[0] + ei[(0, 1)] * u[1] + ei[(0, 2)] * u[2],
            ei[(1, 1)] * u[1] + ei[(1, 2)] * u[2],
            ei[(2, 2)] * u[2],
        ];
        let mut g = [0.0; 9];
        for i in 0..3 {
            // ∂r/∂s_i = −(Mᵀu)_i, ∂r/∂b_i = −(d_i/b_i²)·v_i = (∂r/∂s_i)·d_i/b_i.
            g[i] = -ib[i] * v[i];
            g[3 + i] = g[i] * d[i] * ib[i];
        }
        // ∂E/∂φ touches columns 1 and 2, ∂E/∂ψ and ∂E/∂θ only column 2.
        let (dp, ds, dt) = (&self.de[0], &self.de[1], &self.de[2]);
        g[6] = -(v[1] * (dp[(0, 1)] * a[0] + dp[(1, 1)] * a[1])
            + v[2] * (dp[(1, 2)] * a[1] + dp[(2, 2)] * a[2]));
        g[7] = -(v[2] * (ds[(0, 2)] * a[0] + ds[(1, 2)] * a[1] + ds[(2, 2)] * a[2]));
        g[8] = -(v[2] * (dt[(1, 2)] * a[1] + dt[(2, 2)] * a[2]));
        (n, g)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analytic_gradient_matches_central_differences() {
        let p = Params {
            offset: [31000.0, 29500.0, 33100.0],
            scale: [414.0, 409.5, 420.2],
            phi_rad: 1.55,
            psi_rad: 1.60,
            theta_rad: 1.585,
        };
        let x = [31000.0 + 2100.0, 29500.0 - 2900.0, 33100.0 + 1300.0];
        let lin = Linearisation::new(&p).unwrap();
        let (_, g) = lin.magnitude_and_grad(&x);
        let base = p.to_array();
        for k in 0..9 {
            let h = if k < 6 { 1e-3 } else { 1e-6 };
            let mut hi = base;
            let mut lo = base;
            hi[k] += h;
            lo[k] -= h;
            let f = |q: [f64; 9]| {
                Linearisation::new(&Params::from_array(&q))
                    .unwrap()
                    .magnitude(&x)
            };
            let num = (f(hi) - f(lo)) / (2.0 * h);
            assert!(
                (num - g[k]).abs() <= 1e-6 * num.abs().max(1e-3),
                "param {} analytic {} numeric {}",
                Params::NAMES[k],
                g[k],
                num
            );
        }
    }
}
