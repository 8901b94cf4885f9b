//! The one line every terminal ends with: is this calibration good, what fails and by how
//! much, and what to do next. `fit`, `session` and `demo` print it; it is computed here so that
//! they all say the same thing about the same poses.
//!
//! The "about N more poses" estimate uses σ ∝ 1/√poses, the scaling of a fit whose new poses
//! are spread like the old ones: to bring a σ at `r`× its target down to 1× takes `n·(r² − 1)`
//! more. It is an estimate, said as one; the suggested directions (the core's `next`, ordered
//! by the information each adds) shrink σ faster than the average pose.

use super::{CalState, Core, FitEvent, UnmetKind, UnmetTarget};
use serde::{Deserialize, Serialize};

/// What the verdict says, for an exit code or a colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VerdictKind {
    /// Every target met and acceptance (when configured) passed.
    Good,
    /// A calibration, but some σ or held-out target is not met yet.
    NotConverged,
    /// Calibrated, and the unit is outside its acceptance limits.
    AcceptanceFailed,
    /// No calibration (too few poses, a refused fit, no data).
    NoCalibration,
}

/// The verdict: its kind, the line, and the next directions it names.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    /// Good, not converged, failed, or no calibration.
    pub kind: VerdictKind,
    /// One line: `good: …`, `not converged: … ; next: …`, `FAIL: …`, `no calibration: …`.
    pub line: String,
    /// The directions to hold next, most useful first (at most three).
    pub next: Vec<String>,
    /// Estimated further poses to meet every σ target (not converged only).
    pub more_poses: Option<usize>,
}

/// Suggested directions named in a verdict.
const NEXT_SHOWN: usize = 3;
/// Unmet targets named in a verdict (the rest are counted).
const UNMET_SHOWN: usize = 3;
/// More poses than this many times the present ones is not a plan: the holds' noise (or
/// the sensor's misfit) is what to change.
const MORE_POSES_PLAN_UP_TO: usize = 3;

/// Further poses to bring the worst σ at `ratio`× its target down to 1× with `n` poses now.
pub fn more_poses_needed(n: usize, ratio: f64) -> usize {
    if !(ratio > 1.0) || !ratio.is_finite() {
        return 0;
    }
    ((n as f64) * (ratio * ratio - 1.0)).ceil().max(1.0) as usize
}

impl Core {
    /// The verdict on the poses so far (see the module doc).
    pub fn verdict(&self) -> Verdict {
        let status = self.status();
        let next: Vec<String> = status
            .next
            .iter()
            .take(NEXT_SHOWN)
            .map(|s| s.name.clone())
            .collect();
        let ev = match self.fit_event() {
            Some(ev) if self.refused.is_none() => ev,
            _ => return self.no_calibration(next),
        };
        let n = self.poses().len();
        if let Some(v) = ev.params.verdict.as_ref().filter(|v| !v.passed()) {
            return acceptance_failed(v);
        }
        let acceptance = if ev.params.verdict.is_some() {
            "; acceptance: pass"
        } else {
            ""
        };
        if ev.state == CalState::Converged {
            return Verdict {
                kind: VerdictKind::Good,
                line: format!(
                    "good: every target met on {n} poses (worst σ {:.2}× its target){acceptance}",
                    ev.worst_sigma_ratio
                ),
                next: Vec::new(),
                more_poses: None,
            };
        }
        not_converged(ev, n, next, acceptance)
    }

    /// No fit, or a refused one: why, and what to hold.
    fn no_calibration(&self, next: Vec<String>) -> Verdict {
        let why = self
            .refused
            .clone()
            .unwrap_or_else(|| "no still hold was found in the data".to_string());
        let line = if self.poses().is_empty() {
            format!(
                "no calibration: {why}; hold the device still for a few seconds in each \
                 of at least {} orientations",
                self.min_poses()
            )
        } else {
            format!("no calibration: {why}")
        };
        Verdict {
            kind: VerdictKind::NoCalibration,
            line,
            next,
            more_poses: None,
        }
    }
}

/// The unit is outside its acceptance limits `v`.
fn acceptance_failed(v: &crate::accept::Verdict) -> Verdict {
    Verdict {
        kind: VerdictKind::AcceptanceFailed,
        line: format!(
            "FAIL: the unit is outside its acceptance limits: {}; its parameters are \
             written, the unit should not ship",
            v.describe()
        ),
        next: Vec::new(),
        more_poses: None,
    }
}

/// A fit `ev` on `n` poses that misses some target: the worst of them, and what would meet
/// them (more poses, and where; stiller holds; other targets).
fn not_converged(ev: &FitEvent, n: usize, next: Vec<String>, acceptance: &str) -> Verdict {
    let ratio = ev.worst_sigma_ratio;
    let more = (ratio > 1.0).then(|| more_poses_needed(n, ratio));
    let where_ = if next.is_empty() {
        String::new()
    } else {
        format!(" ({})", next.join(", "))
    };
    let mut todo = Vec::new();
    let mut far = false;
    match more {
        Some(m) if m <= MORE_POSES_PLAN_UP_TO * n.max(1) => todo.push(format!(
            "about {m} more {}{where_}",
            if m == 1 { "pose" } else { "poses" }
        )),
        Some(m) => {
            far = true;
            todo.push(format!(
                "far from the targets (about {m} more poses at this noise): take longer, \
                 stiller holds"
            ));
        }
        None => {}
    }
    if ev
        .unmet_targets
        .iter()
        .any(|u| u.kind == UnmetKind::Holdout)
    {
        todo.push("check that every hold was still (`--report DIR` shades each hold)".to_string());
    }
    todo.push(if far {
        "or relax `[targets]`".to_string()
    } else {
        "or relax `[targets]`, or take longer holds".to_string()
    });
    Verdict {
        kind: VerdictKind::NotConverged,
        line: format!(
            "not converged on {n} poses: {}{acceptance}; next: {}",
            shown_unmet(&ev.unmet_targets),
            todo.join(", ")
        ),
        next,
        more_poses: more,
    }
}

/// The worst few unmet targets (the held-out error first, then σ by how far off), and how
/// many more.
fn shown_unmet(unmet: &[UnmetTarget]) -> String {
    let order = |u: &UnmetTarget| match u.kind {
        UnmetKind::Holdout => f64::INFINITY,
        UnmetKind::Sigma => u.ratio,
    };
    let mut sorted: Vec<&UnmetTarget> = unmet.iter().collect();
    sorted.sort_by(|a, b| order(b).total_cmp(&order(a)));
    let mut s = sorted
        .into_iter()
        .take(UNMET_SHOWN)
        .map(UnmetTarget::describe)
        .collect::<Vec<_>>()
        .join(", ");
    if unmet.len() > UNMET_SHOWN {
        s.push_str(&format!(" and {} more", unmet.len() - UNMET_SHOWN));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn more_poses_follow_one_over_root_n() {
        assert_eq!(more_poses_needed(31, 1.07), 5);
        assert_eq!(more_poses_needed(12, 2.0), 36);
        assert_eq!(more_poses_needed(12, 1.0), 0);
        assert_eq!(more_poses_needed(12, 1.0001), 1);
        assert_eq!(more_poses_needed(12, f64::NAN), 0);
    }

    #[test]
    fn the_worst_unmet_targets_come_first() {
        let unmet = [
            UnmetTarget::sigma("s1", 1.2e-3, 1e-3),
            UnmetTarget::sigma("phi", 144.56, 1.0),
            UnmetTarget::holdout(2.5e-3, 2e-3),
            UnmetTarget::sigma("b2", 3.0, 1.0),
            UnmetTarget::sigma("b3", 1.01, 1.0),
        ];
        assert_eq!(
            shown_unmet(&unmet),
            "held-out error 0.250 % > 0.200 %, σ(phi) 144.56× target, σ(b2) 3.00× target \
             and 2 more"
        );
        assert_eq!(
            shown_unmet(&unmet[..2]),
            "σ(phi) 144.56× target, σ(s1) 1.20× target"
        );
    }
}
