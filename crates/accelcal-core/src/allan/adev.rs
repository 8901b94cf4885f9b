//! The overlapping Allan deviation, exactly, in O(N) per averaging time.
//!
//! For samples `y_k` of a rate (acceleration, angular rate) at interval `τ0`, the phase is the
//! running sum `x_0 = 0, x_{k+1} = x_k + (y_k − ȳ)` (the mean removed first, so the sum stays
//! near zero and a reading of 9.8 m/s² loses no digits to its own offset), and at `τ = m·τ0`
//!
//! ```text
//! σ²(τ) = Σ_{i=0}^{n−1} (x_{i+2m} − 2x_{i+m} + x_i)² / (2 m² n),   n = N + 1 − 2m
//! ```
//!
//! — NIST SP 1065 (W. J. Riley, *Handbook of Frequency Stability Analysis*, 2008) eq. 11, with
//! the phase in units of `τ0` so that `τ0` cancels. It is the same computation as allantools'
//! `oadev` (frequency data: mean removed, cumulative sum, a zero prepended), which
//! `tests/it/noise.rs` checks point by point.
//!
//! Averaging factors stop at `N / 4` ([`MAX_FACTOR_DIVISOR`], Stable32's "stop ratio" for the
//! overlapping ADEV): beyond it a point rests on fewer than `N/2` overlapping differences and a
//! couple of degrees of freedom.

use serde::Serialize;

/// The largest averaging factor is `N / MAX_FACTOR_DIVISOR` samples.
pub const MAX_FACTOR_DIVISOR: usize = 4;

/// One point of the curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AdevPoint {
    /// Averaging factor (samples).
    pub m: usize,
    /// Averaging time `m·τ0` (s).
    pub tau_s: f64,
    /// The overlapping Allan deviation, in the record's unit (m/s², rad/s).
    pub adev: f64,
    /// Second differences summed: `N + 1 − 2m` when `stride` is 1, one in `stride` of them
    /// above ([`super::stream`]).
    pub terms: usize,
    /// The differences summed start at every `stride`-th sample: 1 is the fully overlapping
    /// estimate, more a strided one ([`super::stream`]).
    pub stride: usize,
    /// Noise type assumed for the degrees of freedom (from the curve's local slope).
    pub noise: crate::allan::NoiseType,
    /// Equivalent degrees of freedom.
    pub edf: f64,
    /// Lower and upper end of the confidence interval of `adev`.
    pub low: f64,
    /// See `low`.
    pub high: f64,
}

/// Averaging factors `round(2^(k/per_octave))`, `k = 0, 1, …`, distinct, up to
/// `n_samples / MAX_FACTOR_DIVISOR`. `per_octave` 1 is the octave spacing (1, 2, 4, …).
pub fn octave_factors(n_samples: usize, per_octave: u32) -> Vec<usize> {
    let per = per_octave.max(1) as f64;
    let top = n_samples / MAX_FACTOR_DIVISOR;
    let mut out: Vec<usize> = Vec::new();
    for k in 0.. {
        let m = (2f64.powf(k as f64 / per)).round() as usize;
        if m > top {
            break;
        }
        if out.last() != Some(&m) {
            out.push(m);
        }
    }
    out
}

/// The phase `x` (length `N + 1`) of the samples, in units of `τ0`.
fn phase(y: &[f64]) -> Vec<f64> {
    let mean = y.iter().sum::<f64>() / y.len().max(1) as f64;
    let mut x = Vec::with_capacity(y.len() + 1);
    let mut acc = 0.0;
    x.push(acc);
    for v in y {
        acc += v - mean;
        x.push(acc);
    }
    x
}

/// The overlapping Allan deviation at each averaging factor in `factors` (those that do not fit
/// the record are left out): `(m, σ(m·τ0), terms)`.
pub fn overlapping_adev(y: &[f64], factors: &[usize]) -> Vec<(usize, f64, usize)> {
    let x = phase(y);
    let mut out = Vec::with_capacity(factors.len());
    for &m in factors {
        if m == 0 || x.len() <= 2 * m {
            continue;
        }
        let n = x.len() - 2 * m;
        let mut s = 0.0;
        for i in 0..n {
            let d = x[i + 2 * m] - 2.0 * x[i + m] + x[i];
            s += d * d;
        }
        let adev = (s / (2.0 * n as f64)).sqrt() / m as f64;
        out.push((m, adev, n));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    /// The direct definition: averages of `m` samples, differences of successive (overlapping)
    /// averages — what the θ form must equal.
    fn direct(y: &[f64], m: usize) -> f64 {
        let avg = |i: usize| y[i..i + m].iter().sum::<f64>() / m as f64;
        let n = y.len() + 1 - 2 * m;
        let s: f64 = (0..n).map(|i| (avg(i + m) - avg(i)).powi(2)).sum();
        (s / (2.0 * n as f64)).sqrt()
    }

    #[test]
    fn theta_form_equals_the_definition() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let y: Vec<f64> = (0..1000)
            .map(|_| {
                let n: f64 = StandardNormal.sample(&mut rng);
                9.8 + 0.01 * n
            })
            .collect();
        for (m, a, n) in overlapping_adev(&y, &octave_factors(y.len(), 2)) {
            let d = direct(&y, m);
            assert!((a - d).abs() <= 1e-10 * d, "m {m}: {a} vs {d}");
            assert_eq!(n, y.len() + 1 - 2 * m);
        }
    }

    #[test]
    fn white_noise_falls_as_one_over_root_tau() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
        let y: Vec<f64> = (0..200_000)
            .map(|_| StandardNormal.sample(&mut rng))
            .collect();
        for (m, a, _) in overlapping_adev(&y, &[1, 4, 16, 64]) {
            let want = 1.0 / (m as f64).sqrt();
            assert!((a / want - 1.0).abs() < 0.05, "m {m}: {a} vs {want}");
        }
    }

    #[test]
    fn factors_are_octaves_up_to_a_quarter_of_the_record() {
        assert_eq!(octave_factors(100, 1), vec![1, 2, 4, 8, 16]);
        assert_eq!(octave_factors(64, 2), vec![1, 2, 3, 4, 6, 8, 11, 16]);
        assert!(octave_factors(3, 1).is_empty());
        assert!(overlapping_adev(&[1.0, 2.0], &[1, 2]).len() == 1);
    }
}
