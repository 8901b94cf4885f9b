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
use std::borrow::Borrow;

pub(crate) type M9 = SMatrix<f64, 9, 9>;
pub(crate) type V9 = SVector<f64, 9>;

/// A weighted problem: poses, their weights (1/σ of the residual) and which parameters move.
/// `P` is `Pose` or `&Pose` (a fit over a subset — folds, outlier screening — borrows).
pub(crate) struct Problem<'a, P: Borrow<Pose>> {
    pub poses: &'a [P],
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

impl<P: Borrow<Pose>> Problem<'_, P> {
    /// `(χ², JᵀJ, Jᵀr)` for the weighted residuals.
    pub(crate) fn normal_equations(&self, p: &Params) -> Option<(f64, M9, V9)> {
        let lin = Linearisation::new(p)?;
        // Column-major `[J | r]`: ten columns of n, each padded with zeros to a multiple of 4.
        // The 55 products of the normal equations are then dot products over contiguous
        // columns, which vectorise; accumulating the triangle pose by pose did not and was two
        // thirds of a pass (measured).
        let n = self.poses.len().div_ceil(4) * 4;
        let mut cols = vec![0.0; 10 * n];
        let mask: [f64; 9] = std::array::from_fn(|k| if self.free[k] { 1.0 } else { 0.0 });
        for (i, (pose, w)) in self.poses.iter().zip(self.weights).enumerate() {
            let (m, grad) = lin.pose_magnitude_and_grad(pose.borrow());
            for k in 0..9 {
                cols[k * n + i] = grad[k] * w * mask[k];
            }
            cols[9 * n + i] = (m - self.g) * w;
        }
        let (chi2, jtj, jtr) = gram(&cols, n);
        chi2.is_finite().then_some((chi2, jtj, jtr))
    }

    pub(crate) fn solve(&self, start: Params, max_iter: u32) -> Option<Solution> {
        let mut x = V9::from(start.to_array());
        let mut params = start;
        let (mut chi2, mut jtj, mut jtr) = self.normal_equations(&params)?;
        let mut lambda = 1e-4;
        let mut iterations = 0;
        let mut converged = false;
        'outer: while iterations < max_iter {
            if stationary(chi2, &jtj, &jtr, self.free) {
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
        })
    }
}

/// `(rᵀr, JᵀJ, Jᵀr)` from the column-major `[J | r]`.
///
/// On x86-64 the same code is also compiled for AVX and picked at run time: twice the lanes
/// for the 55 dot products. AVX without FMA keeps every product and sum rounded exactly as
/// the baseline build rounds them, so a replay on another machine gives the same bits.
fn gram(cols: &[f64], n: usize) -> (f64, M9, V9) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU supports AVX (checked on the line above).
        return unsafe { gram_avx(cols, n) };
    }
    gram_any(cols, n)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
fn gram_avx(cols: &[f64], n: usize) -> (f64, M9, V9) {
    gram_any(cols, n)
}

#[inline(always)]
fn gram_any(cols: &[f64], n: usize) -> (f64, M9, V9) {
    let col = |k: usize| &cols[k * n..(k + 1) * n];
    // G = [J | r]ᵀ[J | r], lower triangle, four products of one column at a time: each load
    // of column `a` serves four dot products (loads, not multiplies, bound this loop).
    let mut gm = [[0.0f64; 10]; 10];
    for a in 0..10 {
        let ca = col(a);
        let mut b = 0;
        while b <= a {
            let m = (a + 1 - b).min(4);
            let mut acc = [[0.0f64; 4]; 4];
            let cbs: [&[f64]; 4] = std::array::from_fn(|q| col(if b + q <= a { b + q } else { a }));
            for c in 0..n / 4 {
                let x = &ca[4 * c..4 * c + 4];
                for q in 0..4 {
                    let y = &cbs[q][4 * c..4 * c + 4];
                    for l in 0..4 {
                        acc[q][l] += x[l] * y[l];
                    }
                }
            }
            for q in 0..m {
                gm[a][b + q] = (acc[q][0] + acc[q][2]) + (acc[q][1] + acc[q][3]);
            }
            b += m;
        }
    }
    let jtj = M9::from_fn(|i, j| if j <= i { gm[i][j] } else { gm[j][i] });
    let jtr = V9::from_fn(|k, _| gm[9][k]);
    (gm[9][9], jtj, jtr)
}

/// MINPACK's gtol: every Jacobian column (nearly) orthogonal to the residual vector means we
/// are at a stationary point. 1e-4 leaves a step of about 1e-4·|r|, i.e. a few
/// ten-thousandths of each parameter's σ: far below anything the data can tell.
pub(crate) fn stationary(chi2: f64, jtj: &M9, jtr: &V9, free: [bool; 9]) -> bool {
    let cos_max = (0..9)
        .filter(|&k| free[k])
        .map(|k| jtr[k].abs() / (jtj[(k, k)].max(1e-300).sqrt() * chi2.max(1e-300).sqrt()))
        .fold(0.0f64, f64::max);
    cos_max < 1e-4 || chi2 < 1e-28
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX build of the normal equations must give the baseline build's bits (no FMA, the
    /// same lanes): a replay on a machine without AVX gives the same parameters.
    #[test]
    fn avx_and_baseline_normal_equations_agree_bit_for_bit() {
        let n = 36;
        let cols: Vec<f64> = (0..10 * n)
            .map(|i| ((i as f64) * 0.7311).sin() * 10f64.powi((i % 7) as i32 - 3))
            .collect();
        let (c0, j0, r0) = gram_any(&cols, n);
        let (c1, j1, r1) = gram(&cols, n);
        assert_eq!(c0.to_bits(), c1.to_bits());
        for k in 0..81 {
            assert_eq!(j0[k].to_bits(), j1[k].to_bits(), "JᵀJ entry {k}");
        }
        for k in 0..9 {
            assert_eq!(r0[k].to_bits(), r1[k].to_bits(), "Jᵀr entry {k}");
        }
    }
}
