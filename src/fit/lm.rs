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
    /// Length of the path travelled, in Jacobi-scaled units (1 ≈ a change of one noise σ in
    /// a residual): a warm start that barely moved needs no second look at the weights.
    pub travel: f64,
}

impl Problem<'_> {
    /// `(χ², JᵀJ, Jᵀr)` for the weighted residuals. The rank-one updates are plain array
    /// loops over the lower triangle: nalgebra's generic `syger` was the single largest cost
    /// of a refit (measured), and a fixed 9×9 triangle is easy for the compiler to unroll.
    fn normal_equations(&self, p: &Params) -> Option<(f64, M9, V9)> {
        let lin = Linearisation::new(p)?;
        let mut tri = [0.0f64; 45];
        let mut jtr = [0.0f64; 9];
        let mut chi2 = 0.0;
        let mask: [f64; 9] = std::array::from_fn(|k| if self.free[k] { 1.0 } else { 0.0 });
        for (pose, w) in self.poses.iter().zip(self.weights) {
            let (n, grad) = lin.magnitude_and_grad(&pose.mean);
            let r = (n - self.g) * w;
            let j: [f64; 9] = std::array::from_fn(|k| grad[k] * w * mask[k]);
            let mut t = 0;
            for a in 0..9 {
                let ja = j[a];
                for b in 0..=a {
                    tri[t] += ja * j[b];
                    t += 1;
                }
                jtr[a] += ja * r;
            }
            chi2 += r * r;
        }
        let mut jtj = M9::zeros();
        let mut t = 0;
        for a in 0..9 {
            for b in 0..=a {
                jtj[(a, b)] = tri[t];
                jtj[(b, a)] = tri[t];
                t += 1;
            }
        }
        if chi2.is_finite() {
            Some((chi2, jtj, V9::from(jtr)))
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
        let mut travel = 0.0;
        'outer: while iterations < max_iter {
            // MINPACK's gtol: every Jacobian column (nearly) orthogonal to the residual vector
            // means we are at a stationary point. 1e-4 leaves a step of about 1e-4·|r|, i.e. a
            // few ten-thousandths of each parameter's σ: far below anything the data can tell.
            let cos_max = (0..9)
                .filter(|&k| self.free[k])
                .map(|k| jtr[k].abs() / (jtj[(k, k)].max(1e-300).sqrt() * chi2.max(1e-300).sqrt()))
                .fold(0.0f64, f64::max);
            if cos_max < 1e-4 || chi2 < 1e-28 {
                converged = true;
                break;
            }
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
                // One pass gives the candidate's χ² and, if it is accepted (the usual case
                // near the minimum), its normal equations too.
                let cand_eval = self.normal_equations(&cand_params);
                let cand_chi2 = cand_eval.as_ref().map_or(f64::INFINITY, |e| e.0);
                // Scaled step length: relative to each parameter's own curvature scale.
                let scaled: f64 = step.component_div(&s).norm();
                if let (true, Some((c, jj, jr))) = (cand_chi2 <= chi2, cand_eval) {
                    let improvement = chi2 - cand_chi2;
                    travel += scaled;
                    x = cand;
                    params = cand_params;
                    chi2 = c;
                    jtj = jj;
                    jtr = jr;
                    lambda = (lambda * 0.1).max(1e-12);
                    // A step below 1e-7 of each parameter's noise scale, or no measurable
                    // gain: nothing left to find.
                    if scaled < 1e-7 || improvement <= 1e-12 * chi2.max(1e-300) || chi2 < 1e-28 {
                        converged = true;
                        break 'outer;
                    }
                    break;
                }
                lambda *= 10.0;
                if lambda > 1e12 || scaled < 1e-7 {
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
            travel,
        })
    }
}
