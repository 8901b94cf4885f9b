//! Equivalent degrees of freedom of an overlapping Allan variance, and its confidence interval.
//!
//! The EDF is the simple closed form for each power-law noise of NIST SP 1065 (W. J. Riley,
//! *Handbook of Frequency Stability Analysis*, 2008), §5.3, Table 5 — Howe, Allan & Barnes
//! (1981) as summarised by Stein (1985) — the same formulas as allantools' `edf_simple`, which
//! `tests/it/noise.rs` compares with. `N` there is the number of phase points (samples + 1) and
//! `m` the averaging factor. The noise type of each point comes from the curve's local slope
//! ([`NoiseType::from_adev_slope`]): a 1/√τ fall is white noise, a flat part flicker (bias
//! instability), a √τ rise a random walk — the rate of an inertial sensor plays the part of the
//! frequency of a clock. A fall steeper than 1/√τ (quantisation, a filtered output) is taken as
//! white phase noise.
//!
//! The interval (SP 1065 eq. 45): `σ²·edf / χ²(1 − p/2) ≤ σ²_true ≤ σ²·edf / χ²(p/2)` with
//! `p = 1 − confidence` and χ² of `edf` degrees of freedom.

use serde::Serialize;
use statrs::distribution::{ChiSquared, ContinuousCDF};

/// The one-σ confidence level, `erf(1/√2)`, allantools' default `ci`.
pub const ONE_SIGMA: f64 = 0.682_689_492_137_085_9;

/// Power-law noise, named for an inertial sensor's rate (SP 1065's α of the frequency PSD).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum NoiseType {
    /// α = 2: an ADEV falling as 1/τ (quantisation, white phase noise).
    WhitePhase,
    /// α = 0: falling as 1/√τ, the sensor's white noise (angle / velocity random walk).
    White,
    /// α = −1: flat, bias instability.
    Flicker,
    /// α = −2: rising as √τ, rate random walk.
    RandomWalk,
}

impl NoiseType {
    /// SP 1065's α (the exponent of f in the rate's power spectral density).
    pub fn alpha(self) -> i32 {
        match self {
            NoiseType::WhitePhase => 2,
            NoiseType::White => 0,
            NoiseType::Flicker => -1,
            NoiseType::RandomWalk => -2,
        }
    }

    /// The type whose ADEV slope (d ln σ / d ln τ: −1, −½, 0, +½) is nearest `slope`.
    pub fn from_adev_slope(slope: f64) -> NoiseType {
        if !slope.is_finite() {
            return NoiseType::White;
        }
        if slope <= -0.75 {
            NoiseType::WhitePhase
        } else if slope <= -0.25 {
            NoiseType::White
        } else if slope <= 0.25 {
            NoiseType::Flicker
        } else {
            NoiseType::RandomWalk
        }
    }
}

/// SP 1065 Table 5: the EDF of the overlapping Allan variance at factor `m` from `n_phase`
/// phase points, for `noise`.
pub fn edf_simple(n_phase: usize, m: usize, noise: NoiseType) -> f64 {
    let n = n_phase as f64;
    let m = m as f64;
    let edf = match noise {
        NoiseType::WhitePhase => (n + 1.0) * (n - 2.0 * m) / (2.0 * (n - m)),
        NoiseType::White => {
            (3.0 * (n - 1.0) / (2.0 * m) - 2.0 * (n - 2.0) / n) * (4.0 * m * m)
                / (4.0 * m * m + 5.0)
        }
        NoiseType::Flicker => {
            if m < 2.0 {
                2.0 * (n - 2.0) / (2.3 * n - 4.9)
            } else {
                5.0 * n * n / (4.0 * m * (n + 3.0 * m))
            }
        }
        NoiseType::RandomWalk => {
            (n - 2.0) / (m * (n - 3.0).powi(2))
                * ((n - 1.0).powi(2) - 3.0 * m * (n - 1.0) + 4.0 * m * m)
        }
    };
    // A handful of points at the end of a short record can give less than one; a χ² of fewer
    // degrees of freedom than one is not a meaningful interval.
    if edf.is_finite() {
        edf.max(1.0)
    } else {
        1.0
    }
}

/// The confidence interval `(low, high)` of a deviation `dev` with `edf` degrees of freedom, at
/// `confidence` (e.g. [`ONE_SIGMA`]). `None` when `edf` or `confidence` make no χ² law.
pub fn interval(dev: f64, edf: f64, confidence: f64) -> Option<(f64, f64)> {
    if !(edf > 0.0 && edf.is_finite() && confidence > 0.0 && confidence < 1.0) {
        return None;
    }
    let tail = (1.0 - confidence) / 2.0;
    let (lo_q, hi_q) = if edf > 1e5 {
        // Wilson–Hilferty: the cube root of χ²/ν is normal with mean 1 − 2/(9ν) and variance
        // 2/(9ν); within 1e-6 at this size, where the exact inversion is slow.
        let z = normal_quantile(1.0 - tail);
        let c = 2.0 / (9.0 * edf);
        let q = |z: f64| edf * (1.0 - c + z * c.sqrt()).powi(3);
        (q(-z), q(z))
    } else {
        let chi = ChiSquared::new(edf).ok()?;
        (chi.inverse_cdf(tail), chi.inverse_cdf(1.0 - tail))
    };
    let var = dev * dev;
    let low = (edf * var / hi_q).sqrt();
    let high = (edf * var / lo_q).sqrt();
    (low.is_finite() && high.is_finite()).then_some((low, high))
}

/// The standard normal quantile (statrs).
fn normal_quantile(p: f64) -> f64 {
    use statrs::distribution::Normal;
    match Normal::new(0.0, 1.0) {
        Ok(n) => n.inverse_cdf(p),
        Err(_) => f64::NAN,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn white_noise_edf_is_about_two_thirds_of_n_over_m() {
        // SP 1065's white FM formula at large N: 3N/(2m) · 4m²/(4m²+5).
        let e = edf_simple(100_001, 10, NoiseType::White);
        let want = (3.0 * 100_000.0 / 20.0 - 2.0) * 400.0 / 405.0;
        assert!((e - want).abs() < 1e-3 * want, "{e} vs {want}");
        assert!(edf_simple(11, 10, NoiseType::RandomWalk) >= 1.0);
    }

    #[test]
    fn interval_brackets_the_value_and_narrows_with_edf() {
        let (l, h) = interval(1.0, 10.0, ONE_SIGMA).unwrap();
        assert!(l < 1.0 && h > 1.0, "{l} {h}");
        let (l2, h2) = interval(1.0, 1000.0, ONE_SIGMA).unwrap();
        assert!(l2 > l && h2 < h);
        // One σ of ln σ̂ is about 1/√(2·edf).
        assert!(
            (h2.ln() - 1.0 / (2.0f64 * 1000.0).sqrt()).abs() < 2e-3,
            "{h2}"
        );
        // The Wilson–Hilferty branch joins the exact one.
        let (a, b) = interval(1.0, 99_999.0, ONE_SIGMA).unwrap();
        let (c, d) = interval(1.0, 100_001.0, ONE_SIGMA).unwrap();
        assert!(
            (a - c).abs() < 1e-6 && (b - d).abs() < 1e-6,
            "{a} {c} {b} {d}"
        );
        assert!(interval(1.0, 0.0, ONE_SIGMA).is_none());
    }
}
