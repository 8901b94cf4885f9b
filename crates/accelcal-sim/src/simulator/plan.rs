//! What the faults do where: the unplugs at their period, and the knocks in random holds.

use crate::faults::{self, FaultConfig};
use crate::script::{self, Segment, Timeline};
use rand::Rng;

/// A knock: in which hold, when, and the direction of its force.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct KnockPlan {
    pub(super) hold: usize,
    pub(super) t_s: f64,
    pub(super) dir: [f64; 3],
}

/// Unplug times up to `end_s`, continuing the list (a followed script grows).
pub(super) fn plan_unplugs(unplugs: &mut Vec<(f64, f64)>, faults: &FaultConfig, end_s: f64) {
    if let Some(every) = faults.unplug_every_s {
        let mut t = unplugs.last().map_or(every, |&(at, _)| at + every);
        while t < end_s {
            unplugs.push((t, t + faults.unplug_s));
            t += every;
        }
    }
}

/// Knocks go in distinct random holds, inside the still part and clear of its end, so that a
/// pose detector that ignores them would visibly bias the mean.
pub(super) fn plan_knocks<R: Rng>(tl: &Timeline, n: usize, rng: &mut R) -> Vec<KnockPlan> {
    let mut candidates: Vec<(usize, f64, f64)> = tl
        .segments
        .iter()
        .filter_map(|s| match *s {
            Segment::Hold {
                index,
                start_s,
                end_s,
                wobble_axis,
                ..
            } => {
                let lo = start_s
                    + if wobble_axis.is_some() {
                        script::SETTLE_S
                    } else {
                        0.0
                    }
                    + 0.1;
                let hi = end_s - 0.2 - faults::KNOCK_S;
                (hi > lo).then_some((index, lo, hi))
            }
            _ => None,
        })
        .collect();
    let mut out = Vec::new();
    for _ in 0..n.min(candidates.len()) {
        let pick = rng.random_range(0..candidates.len());
        let (hold, lo, hi) = candidates.swap_remove(pick);
        let dir = {
            let z: f64 = rng.random_range(-1.0..=1.0);
            let a: f64 = rng.random_range(0.0..2.0 * std::f64::consts::PI);
            let r = (1.0 - z * z).max(0.0).sqrt();
            [r * a.cos(), r * a.sin(), z]
        };
        out.push(KnockPlan {
            hold,
            t_s: rng.random_range(lo..hi),
            dir,
        });
    }
    out.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    out
}
