//! `|a| − g` per pose, before and after calibration: the figure that shows what the
//! calibration bought. Computed here once so that the report, the session and `fit` agree on
//! what "before" means.
//!
//! "Before" is the sensor as one would use it from its datasheet: the nominal zero
//! ([`nominal_offset`]: 0, or mid-scale for unsigned counts, the rule the pose set uses before
//! the first fit) and one common scale factor that makes the mean `|raw|` over the poses equal
//! `g`, so that the raw unit does not matter. What remains is what a per-axis calibration is
//! meant to remove: offsets, scale mismatch between the axes, skew.

use crate::model::Params;
use crate::pose::Pose;
use crate::poses::nominal_offset;
use serde::Serialize;

/// RMS and largest `| |a| − g |` over a set of poses (m/s², the unit of `g`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorStats {
    /// Root mean square.
    pub rms: f64,
    /// Largest absolute value.
    pub max: f64,
}

impl ErrorStats {
    /// Over the finite values of `errors`; `None` when there is none.
    pub fn of(errors: &[f64]) -> Option<ErrorStats> {
        let fin: Vec<f64> = errors.iter().copied().filter(|e| e.is_finite()).collect();
        if fin.is_empty() {
            return None;
        }
        let rms = (fin.iter().map(|e| e * e).sum::<f64>() / fin.len() as f64).sqrt();
        let max = fin.iter().fold(0.0f64, |m, e| m.max(e.abs()));
        Some(ErrorStats { rms, max })
    }
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// `|a| − g` per pose before calibration (see the module documentation), in the order of
/// `poses`. Empty for no poses; NaN for every pose when the readings give no usable scale.
pub fn before(poses: &[Pose], g: f64) -> Vec<f64> {
    let centred: Vec<f64> = poses
        .iter()
        .map(|p| {
            let o = nominal_offset(p.mean);
            norm(p.mean.map(|c| c - o))
        })
        .collect();
    let fin: Vec<f64> = centred.iter().copied().filter(|v| v.is_finite()).collect();
    let mean = fin.iter().sum::<f64>() / fin.len().max(1) as f64;
    if !(mean > 0.0 && mean.is_finite()) {
        return vec![f64::NAN; poses.len()];
    }
    let k = g / mean;
    centred.iter().map(|n| k * n - g).collect()
}

/// `|a| − g` per pose under the calibration `p`, every pose offered (outliers the fit left
/// out included), in the order of `poses`. NaN for every pose when `p` is not a valid
/// geometry.
pub fn after(p: &Params, poses: &[Pose], g: f64) -> Vec<f64> {
    match p.calibration() {
        Ok(c) => poses.iter().map(|q| c.pose_magnitude(q) - g).collect(),
        Err(_) => vec![f64::NAN; poses.len()],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::STANDARD_GRAVITY;

    #[test]
    fn magnitude_before_is_worse_than_after_and_unit_free() {
        let truth = Params {
            offset: [0.2, -0.1, 0.3],
            scale: [1.02, 0.98, 1.01],
            phi_rad: 90.4f64.to_radians(),
            psi_rad: 89.7f64.to_radians(),
            theta_rad: 90.2f64.to_radians(),
        };
        let g = STANDARD_GRAVITY;
        let poses: Vec<Pose> = crate::poses::reference_directions()
            .iter()
            .map(|u| {
                let raw = truth.invert(u.map(|c| c * g)).unwrap();
                Pose::from_mean(raw, [1.0; 3], 100)
            })
            .collect();
        let b = ErrorStats::of(&before(&poses, g)).unwrap();
        let a = ErrorStats::of(&after(&truth, &poses, g)).unwrap();
        assert!(b.rms > 1e-2 && a.rms < 1e-9, "{b:?} {a:?}");
        // The same poses in another unit (km/s²) give the same "before".
        let big: Vec<Pose> = poses
            .iter()
            .map(|p| Pose::from_mean(p.mean.map(|c| c * 1e-3), [1.0; 3], 100))
            .collect();
        let b2 = ErrorStats::of(&before(&big, g)).unwrap();
        assert!((b2.rms - b.rms).abs() < 1e-9 * b.rms.max(1.0), "{b2:?}");
        assert!(before(&[], g).is_empty());
        assert!(ErrorStats::of(&[f64::NAN]).is_none());
        let zero = [Pose::from_mean([0.0; 3], [1.0; 3], 10)];
        assert!(before(&zero, g)[0].is_nan());
    }
}
