//! A 9×9 Cholesky factorisation of Jacobi-scaled normal equations and the diagonal of its
//! inverse: what [`super::design_order`] evaluates a few hundred times per `Core::new` (every
//! candidate set of directions less one) to rank the first requests.
//!
//! Why not nalgebra's `cholesky().inverse()`: that solves against the identity column by
//! column (9 forward and 9 back substitutions); inverting the triangle once and summing its
//! squares is less work, and on fixed arrays with reciprocal pivots the compiler keeps it in
//! registers (measured: 1.2 µs → 0.45 µs per matrix). The fit's covariance comes from
//! nalgebra.

use super::lm::M9;

/// `D·A·D = L·Lᵀ` with `D = diag(1/√A_kk)`: the scaling puts counts and radians on one
/// footing, so the factorisation fails only for a matrix that is truly singular.
pub(crate) struct Chol9 {
    /// Lower triangle, row-major.
    l: [[f64; 9]; 9],
    /// `1/L_kk`: multiplying by it keeps divisions (long latency, on the critical path of a
    /// factorisation that is sequential anyway) out of the loops.
    inv_diag: [f64; 9],
    d: [f64; 9],
}

impl Chol9 {
    pub(crate) fn new(a: &M9) -> Option<Self> {
        let mut d = [0.0f64; 9];
        for k in 0..9 {
            let akk = a[(k, k)];
            if !(akk > 0.0) || !akk.is_finite() {
                return None;
            }
            d[k] = 1.0 / akk.sqrt();
        }
        let mut l = [[0.0f64; 9]; 9];
        let mut inv_diag = [0.0f64; 9];
        for i in 0..9 {
            for j in 0..=i {
                let mut s = a[(i, j)] * d[i] * d[j];
                for k in 0..j {
                    s -= l[i][k] * l[j][k];
                }
                if i == j {
                    if !(s > 1e-14) {
                        return None;
                    }
                    l[i][i] = s.sqrt();
                    inv_diag[i] = 1.0 / l[i][i];
                } else {
                    l[i][j] = s * inv_diag[j];
                }
            }
        }
        Some(Chol9 { l, inv_diag, d })
    }

    /// `L⁻¹` (lower triangular), by forward substitution on the unit vectors.
    fn l_inverse(&self) -> [[f64; 9]; 9] {
        let l = &self.l;
        // Column j of L⁻¹ by forward substitution on e_j (zero above the diagonal).
        let mut inv = [[0.0f64; 9]; 9];
        for j in 0..9 {
            inv[j][j] = self.inv_diag[j];
            for i in j + 1..9 {
                let mut s = 0.0;
                for k in j..i {
                    s -= l[i][k] * inv[k][j];
                }
                inv[i][j] = s * self.inv_diag[i];
            }
        }
        inv
    }

    /// The diagonal of `A⁻¹`: `(A⁻¹)_kk = d_k²·Σ_i (L⁻¹)_ik²`.
    pub(crate) fn inverse_diagonal(&self) -> [f64; 9] {
        let inv = self.l_inverse();
        std::array::from_fn(|k| {
            let s: f64 = (k..9).map(|i| inv[i][k] * inv[i][k]).sum();
            s * self.d[k] * self.d[k]
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The inverse's diagonal against nalgebra on a badly scaled (counts and radians) positive-definite matrix.
    #[test]
    fn agrees_with_nalgebra() {
        let scales = [4e4, 3e4, 5e4, 400.0, 410.0, 420.0, 1.0, 1.0, 1.0];
        let b = M9::from_fn(|i, j| {
            ((i * 7 + j * 3) % 11) as f64 - 5.0 + if i == j { 12.0 } else { 0.0 }
        });
        let a0 = b * b.transpose();
        let a = M9::from_fn(|i, j| a0[(i, j)] * scales[i] * scales[j]);
        let c = Chol9::new(&a).unwrap();
        let inv = a.cholesky().unwrap().inverse();
        let diag = c.inverse_diagonal();
        for k in 0..9 {
            assert!(
                (diag[k] / inv[(k, k)] - 1.0).abs() < 1e-9,
                "{k}: {} vs {}",
                diag[k],
                inv[(k, k)]
            );
        }
        assert!(Chol9::new(&M9::zeros()).is_none());
        let mut singular = a;
        for j in 0..9 {
            singular[(8, j)] = a[(7, j)] * scales[8] / scales[7];
            singular[(j, 8)] = singular[(8, j)];
        }
        singular[(8, 8)] = a[(7, 7)] * (scales[8] / scales[7]).powi(2);
        assert!(Chol9::new(&singular).is_none());
    }
}
