//! Raw Allan deviations `(m, σ, terms, stride)` made into the points of a curve: each point's
//! noise type (from the curve's local slope), equivalent degrees of freedom and interval. The
//! same for the streaming estimate ([`super::stream`]) and the two-pass one ([`curve`]).

use super::adev::{octave_factors, overlapping_adev, AdevPoint};
use super::edf::{edf_simple, interval, NoiseType};
use super::stream::RawPoint;

/// The curve of a record held in memory (two passes: [`overlapping_adev`] at
/// [`octave_factors`]), with each point's noise type, degrees of freedom and interval.
pub fn curve(y: &[f64], rate_hz: f64, per_octave: u32, confidence: f64) -> Vec<AdevPoint> {
    let raw: Vec<RawPoint> = overlapping_adev(y, &octave_factors(y.len(), per_octave))
        .into_iter()
        .map(|(m, adev, terms)| (m, adev, terms, 1))
        .collect();
    annotate(&raw, y.len(), rate_hz, confidence)
}

/// The points of raw deviations from a record of `samples` samples at `rate_hz`.
pub fn annotate(raw: &[RawPoint], samples: usize, rate_hz: f64, confidence: f64) -> Vec<AdevPoint> {
    let ln = |k: usize| ((raw[k].0 as f64).ln(), raw[k].1.ln());
    let n_phase = samples + 1;
    (0..raw.len())
        .map(|k| {
            let (m, adev, terms, stride) = raw[k];
            // The local slope from the neighbours (one-sided at the ends).
            let (a, b) = (k.saturating_sub(1), (k + 1).min(raw.len() - 1));
            let slope = if a == b {
                -0.5
            } else {
                (ln(b).1 - ln(a).1) / (ln(b).0 - ln(a).0)
            };
            let mut noise = NoiseType::from_adev_slope(slope);
            // White phase noise rests on nearly every sample whatever the τ; a steep fall between
            // two scattered points at long τ is not that, so it never gets more degrees of
            // freedom than white noise would.
            if noise == NoiseType::WhitePhase
                && edf_simple(n_phase, m, noise) > edf_simple(n_phase, m, NoiseType::White)
            {
                noise = NoiseType::White;
            }
            // SP 1065's EDF is that of the fully overlapping estimate; a strided point (stride
            // ≤ m/K) leaves out differences that share all but a K-th of their samples with one
            // it keeps, and is given the same EDF (its difference from the fully overlapping
            // estimate is measured in docs/noise.md, "Streaming").
            let edf = edf_simple(n_phase, m, noise);
            let (low, high) = interval(adev, edf, confidence).unwrap_or((adev, adev));
            AdevPoint {
                m,
                tau_s: m as f64 / rate_hz,
                adev,
                terms,
                stride,
                noise,
                edf,
                low,
                high,
            }
        })
        .collect()
}
