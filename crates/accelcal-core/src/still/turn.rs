//! The turn within a hold: the covariance of the slow part of a hold's readings, which
//! goes with its pose for the fit to correct.

use super::hold::Block;
use crate::pose::Pose;

/// A hold turned when its block means scatter this many normal-equivalent standard deviations
/// beyond its noise on some axis (see [`Tilt`]).
pub const TURN_Z: f64 = 3.0;

/// How a hold moved inside it: the covariance of its slow part (the scatter of the block
/// means beyond what the noise inside the blocks explains).
#[derive(Debug, Clone, Copy)]
pub(super) struct Tilt {
    /// xx, yy, zz, xy, xz, yz (raw units², per sample), as [`Pose::tilt_cov`].
    pub(super) cov: [f64; 6],
}

impl Tilt {
    pub(super) fn of(blocks: &[Block], pose: &Pose) -> Tilt {
        let n: f64 = blocks.iter().map(|b| b.n as f64).sum();
        let within_dof: f64 = blocks.iter().map(|b| b.n as f64 - 1.0).sum();
        if blocks.len() < 2 || !(n > 0.0) {
            return Tilt { cov: [0.0; 6] };
        }
        let mean: [f64; 3] =
            std::array::from_fn(|i| blocks.iter().map(|b| b.s1[i]).sum::<f64>() / n);
        let dev = |b: &Block, i: usize| b.s1[i] / (b.n as f64).max(1.0) - mean[i];
        let between = |i: usize, j: usize| {
            blocks
                .iter()
                .map(|b| b.n as f64 * dev(b, i) * dev(b, j))
                .sum::<f64>()
                / n
        };
        // Σ n_b (m_b − m)² has expectation (blocks − 1) × the noise variance; the axes' noises
        // are independent, so the cross terms need no such correction.
        let within: [f64; 3] = std::array::from_fn(|i| {
            if within_dof > 0.0 {
                blocks
                    .iter()
                    .map(|b| (b.s2[i] - b.s1[i] * b.s1[i] / (b.n as f64).max(1.0)).max(0.0))
                    .sum::<f64>()
                    / within_dof
            } else {
                pose.var[i]
            }
        });
        let dof = blocks.len() as f64 - 1.0;
        // A hold turned only if its block means scatter beyond the noise on some axis (their
        // χ² by Wilson–Hilferty): otherwise the positive part of the noise would make every
        // hold a turning one, with a correction of a few 1e-8 of g.
        let wh = 2.0 / (9.0 * dof);
        let turned = (0..3).any(|i| {
            let chi2 = between(i, i) * n / within[i].max(1e-300);
            ((chi2 / dof).cbrt() - (1.0 - wh)) / wh.sqrt() > TURN_Z
        });
        if !turned {
            return Tilt { cov: [0.0; 6] };
        }
        let diag: [f64; 3] =
            std::array::from_fn(|i| (between(i, i) - dof * within[i] / n).max(0.0));
        let off = |i: usize, j: usize| {
            let bound = (diag[i] * diag[j]).sqrt();
            between(i, j).clamp(-bound, bound)
        };
        let cov = [diag[0], diag[1], diag[2], off(0, 1), off(0, 2), off(1, 2)];
        if cov.iter().all(|v| v.is_finite()) {
            Tilt { cov }
        } else {
            Tilt { cov: [0.0; 6] }
        }
    }

    /// `pose` carrying the turn, with the slow part taken out of its variance (what is left
    /// is the noise its weight should reflect).
    pub(super) fn applied(&self, mut pose: Pose) -> Pose {
        pose.tilt_cov = self.cov;
        for i in 0..3 {
            pose.var[i] = (pose.var[i] - self.cov[i]).max(0.0);
        }
        pose
    }
}
