//! Levenberg–Marquardt on the nine seed parameters, with fixed-size normal equations.
//!
//! Why not the `levenberg-marquardt` crate (MINPACK port) on the hot path: for this problem
//! (N ≈ 10–60 residuals, 9 parameters) its dynamically sized QR allocates on every iteration
//! and took several times longer than accumulating the 9×9 normal matrix in registers (see the
//! README's figures, measured side by side in `benches/fit.rs`). The columns are scaled
//! (Marquardt's `diag(JᵀJ)` damping) so the mix of counts and radians does not hurt the
//! Cholesky. The crate stays in the test suite as the reference: both must land on the same
//! minimum (`tests::agrees_with_minpack_port`).

use super::residual::Linearisation;
use crate::model::Params;
use crate::pose::Pose;
use nalgebra::{SMatrix, SVector};

pub(crate) type M9 = SMatrix<f64, 9, 9>;
pub(crate) type V9 = SVector<f64, 9>;

/// A weighted problem: poses, their weights (1/σ of the residual) and which parameters move.
pub(crate) struct Problem<'a> {
    pub poses: &'a [&'a Pose],
    pub weights: &'a [f64],
    pub g: f64,
    /// `false` pins a parameter (the six-parameter model pins the three angles).
    pub free: [bool; 9],
}

pub(crate) struct Solution {
    pub params: Params,
    /// Weighted sum of squared residuals.
    pub chi2: f64,
    /// Weighted `JᵀJ` at the solution (pinned rows/columns are zero).
    pub jtj: M9,
    pub iterations: u32,
    pub converged: bool,
}

impl Problem<'_> {
    fn chi2(&self, p: &Params) -> f64 {
        let Some(lin) = Linearisation::new(p) else {
            return f64::INFINITY;
        };
        let mut s = 0.0;
        for (pose, w) in self.poses.iter().zip(self.weights) {
            let r = (lin.magnitude(&pose.mean) - self.g) * w;
            s += r * r;
        }
        if s.is_finite() {
            s
        } else {
            f64::INFINITY
        }
    }

    /// `(χ², JᵀJ, Jᵀr)` for the weighted residuals.
    fn normal_equations(&self, p: &Params) -> Option<(f64, M9, V9)> {
        let lin = Linearisation::new(p)?;
        let mut jtj = M9::zeros();
        let mut jtr = V9::zeros();
        let mut chi2 = 0.0;
        for (pose, w) in self.poses.iter().zip(self.weights) {
            let (n, grad) = lin.magnitude_and_grad(&pose.mean);
            let r = (n - self.g) * w;
            let mut j = V9::from(grad) * *w;
            for k in 0..9 {
                if !self.free[k] {
                    j[k] = 0.0;
                }
            }
            jtj.syger(1.0, &j, &j, 1.0);
            jtr += j * r;
            chi2 += r * r;
        }
        jtj.fill_upper_triangle_with_lower_triangle();
        if chi2.is_finite() {
            Some((chi2, jtj, jtr))
        } else {
            None
        }
    }

    pub(crate) fn solve(&self, start: Params, max_iter: u32) -> Option<Solution> {
        let mut x = V9::from(start.to_array());
        let mut params = start;
        let (mut chi2, mut jtj, mut jtr) = self.normal_equations(&params)?;
        let mut lambda = 1e-4;
        let mut iterations = 0;
        let mut converged = false;
        'outer: while iterations < max_iter {
            iterations += 1;
            let diag = V9::from_fn(|k, _| {
                if self.free[k] {
                    jtj[(k, k)].max(1e-300)
                } else {
                    1.0
                }
            });
            loop {
                let mut a = jtj;
                for k in 0..9 {
                    if self.free[k] {
                        a[(k, k)] += lambda * diag[k];
                    } else {
                        a[(k, k)] = 1.0;
                    }
                }
                // Solve in Jacobi-scaled variables so counts and radians share one footing.
                let s = diag.map(|d| 1.0 / d.sqrt());
                let a_s = M9::from_fn(|i, j| a[(i, j)] * s[i] * s[j]);
                let rhs = -jtr.component_mul(&s);
                let Some(ch) = a_s.cholesky() else {
                    lambda *= 10.0;
                    if lambda > 1e12 {
                        break 'outer;
                    }
                    continue;
                };
                let step = ch.solve(&rhs).component_mul(&s);
                let cand = x + step;
                let cand_params = Params::from_array(&cand.into());
                let cand_chi2 = self.chi2(&cand_params);
                // Scaled step length: relative to each parameter's own curvature scale.
                let scaled: f64 = step.component_div(&s).norm();
                if cand_chi2 <= chi2 {
                    let improvement = chi2 - cand_chi2;
                    x = cand;
                    params = cand_params;
                    let Some((c, jj, jr)) = self.normal_equations(&params) else {
                        break 'outer;
                    };
                    chi2 = c;
                    jtj = jj;
                    jtr = jr;
                    lambda = (lambda * 0.1).max(1e-12);
                    if scaled < 1e-9 || improvement <= 1e-15 * chi2.max(1e-300) || chi2 < 1e-28 {
                        converged = true;
                        break 'outer;
                    }
                    break;
                }
                lambda *= 10.0;
                if lambda > 1e12 || scaled < 1e-12 {
                    // No downhill step exists at any damping: we are at the minimum to
                    // machine precision.
                    converged = true;
                    break 'outer;
                }
            }
        }
        Some(Solution {
            params,
            chi2,
            jtj,
            iterations,
            converged,
        })
    }
}
