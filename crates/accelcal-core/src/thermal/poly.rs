//! Weighted least squares of a polynomial in `ΔT` (orders 0–3) and the choice of its order.
//!
//! The criterion is the Bayesian information criterion in its form for Gaussian residuals of
//! unknown common scale, `BIC = n·ln(χ²_w/n) + p·ln n` (`p` coefficients, `χ²_w` the weighted
//! residual sum): it does not trust the absolute level of the bins' variances (correlated
//! noise or a slow wander makes a bin's variance of the mean too small), only their ratios,
//! and its `ln n` penalty keeps a linear drift linear where an F-test at 5 % would add a term
//! one time in twenty. The smallest BIC wins; at equal BIC the lower order.

use nalgebra::{DMatrix, DVector};

/// One weighted polynomial fit `y = c0 + c1·x + c2·x² + c3·x³` (up to `order`).
#[derive(Debug, Clone, PartialEq)]
pub struct PolyFit {
    /// The polynomial's order.
    pub order: usize,
    /// `c0..c3` (zero above the order).
    pub coef: [f64; 4],
    /// Covariance of `coef`, scaled by the reduced χ² when it exceeds one.
    pub cov: [[f64; 4]; 4],
    /// Weighted residual sum `Σ r²/var`.
    pub chi2: f64,
    /// Points fitted.
    pub n: usize,
    /// The criterion's value ([`bic`]).
    pub bic: f64,
}

impl PolyFit {
    /// 1-σ of `c_k` (zero above the order).
    pub fn sigma(&self, k: usize) -> f64 {
        self.cov[k][k].max(0.0).sqrt()
    }

    /// Reduced χ² `χ²_w / (n − p)` (NaN without degrees of freedom).
    pub fn reduced_chi2(&self) -> f64 {
        let dof = self.n as f64 - (self.order + 1) as f64;
        if dof > 0.0 {
            self.chi2 / dof
        } else {
            f64::NAN
        }
    }
}

/// `c1·d + c2·d² + c3·d³`: a drift relative to its value at `d = 0`.
pub fn eval_no_constant(c: &[f64; 3], d: f64) -> f64 {
    ((c[2] * d + c[1]) * d + c[0]) * d
}

/// The criterion for a fit of `p` coefficients to `n` points with weighted residual sum
/// `chi2` (see the module's doc for why this form).
pub fn bic(chi2: f64, n: usize, p: usize) -> f64 {
    let n = n as f64;
    n * (chi2.max(1e-300) / n).ln() + p as f64 * n.ln()
}

/// The weighted fit of one order, `None` when the points cannot determine it (fewer than
/// `order + 2`, a variance that is not positive, or a singular system). The abscissae are
/// scaled to ±1 for the solve, so that `ΔT³` of a 30 °C span does not swamp the normal
/// equations.
pub fn wls(x: &[f64], y: &[f64], var: &[f64], order: usize) -> Option<PolyFit> {
    let n = x.len();
    let p = order + 1;
    if order > 3 || n < p + 1 || y.len() != n || var.len() != n {
        return None;
    }
    if var.iter().any(|v| !(*v > 0.0 && v.is_finite())) {
        return None;
    }
    let h = x.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-9);
    let a = DMatrix::from_fn(n, p, |r, k| (x[r] / h).powi(k as i32) / var[r].sqrt());
    let b = DVector::from_fn(n, |r, _| y[r] / var[r].sqrt());
    let ata = a.transpose() * &a;
    let inv = ata.clone().cholesky()?.inverse();
    let u = &inv * (a.transpose() * &b);
    let res = &a * &u - &b;
    let chi2 = res.norm_squared();
    let dof = (n - p) as f64;
    let scale = (chi2 / dof).max(1.0);
    let mut coef = [0.0; 4];
    let mut cov = [[0.0; 4]; 4];
    for j in 0..p {
        coef[j] = u[j] / h.powi(j as i32);
        for k in 0..p {
            cov[j][k] = inv[(j, k)] * scale / (h.powi(j as i32) * h.powi(k as i32));
        }
    }
    if !coef.iter().all(|c| c.is_finite()) {
        return None;
    }
    Some(PolyFit {
        order,
        coef,
        cov,
        chi2,
        n,
        bic: bic(chi2, n, p),
    })
}

/// The fit of the order (0..=`max_order`) with the smallest [`bic`], and the criterion's value
/// per order (NaN where that order could not be fitted). `None` when no order could.
pub fn select_order(
    x: &[f64],
    y: &[f64],
    var: &[f64],
    max_order: usize,
) -> Option<(PolyFit, [f64; 4])> {
    let mut bics = [f64::NAN; 4];
    let mut best: Option<PolyFit> = None;
    for order in 0..=max_order.min(3) {
        let Some(f) = wls(x, y, var, order) else {
            continue;
        };
        bics[order] = f.bic;
        if best.as_ref().is_none_or(|b| f.bic < b.bic) {
            best = Some(f);
        }
    }
    best.map(|b| (b, bics))
}
