//! Figures of a fit that need more fits: the k-fold held-out error and the reduced
//! six-parameter (orthogonal axes) model.

use super::residual::Linearisation;
use super::weighted::{solve, ALL_FREE, SIX_FREE};
use crate::model::Params;
use crate::params_doc::Holdout;
use crate::pose::Pose;

/// k-fold held-out `| |a| − g | / g`: folds by index (deterministic), each fitted from `p`
/// with the model-error variance `model_var` of the full fit and checked on the poses it left
/// out. NaN when no fold had nine poses to train on.
pub(super) fn k_fold(
    ps: &[&Pose],
    g: f64,
    p: &Params,
    folds: usize,
    max_iterations: u32,
    model_var: f64,
) -> Holdout {
    let n = ps.len();
    let k = folds.clamp(2, n.max(2));
    let mut held: Vec<f64> = Vec::with_capacity(n);
    for fold in 0..k {
        let mut test: Vec<&Pose> = Vec::new();
        let mut train: Vec<&Pose> = Vec::new();
        for (i, q) in ps.iter().enumerate() {
            if i % k == fold {
                test.push(q);
            } else {
                train.push(q);
            }
        }
        // Nine poses determine the nine parameters exactly: enough to predict the held-out one
        // (the MPU-6050 recording has only ten).
        if train.len() < 9 {
            continue;
        }
        if let Some(c) = solve(&train, g, *p, ALL_FREE, max_iterations, model_var) {
            if let Some(l) = Linearisation::new(&c.params()) {
                held.extend(test.iter().map(|q| (l.pose_magnitude(q) - g).abs() / g));
            }
        }
    }
    if held.is_empty() {
        return Holdout {
            rms: f64::NAN,
            max: f64::NAN,
        };
    }
    Holdout {
        rms: (held.iter().map(|e| e * e).sum::<f64>() / held.len() as f64).sqrt(),
        max: held.iter().fold(0.0f64, |m, e| m.max(*e)),
    }
}

/// The six-parameter calibration of the same poses (the angles pinned at 90°, started from
/// `p` orthogonalised) and the RMS of its `|a| − g` (NaN when it did not solve): are the skew
/// angles worth their three parameters?
pub(super) fn six_param(
    ps: &[&Pose],
    g: f64,
    p: &Params,
    max_iterations: u32,
    model_var: f64,
) -> (Params, f64) {
    let start = p.orthogonalised();
    let six = solve(ps, g, start, SIX_FREE, max_iterations, model_var);
    match six
        .as_ref()
        .and_then(|c| Linearisation::new(&c.params()).map(|l| (c.params(), l)))
    {
        Some((sp, l)) => {
            let ss = ps
                .iter()
                .map(|q| (l.pose_magnitude(q) - g).powi(2))
                .sum::<f64>();
            (sp, (ss / ps.len() as f64).sqrt())
        }
        None => (start, f64::NAN),
    }
}
