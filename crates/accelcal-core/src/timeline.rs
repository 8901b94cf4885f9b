//! The stream as a time line: what became of every still hold (kept as a new pose, merged into
//! one, discarded and why), read from the core's own events, and a bounded-memory trace of
//! `|raw|` to draw them on. The report draws both; nothing here decides anything the
//! pipeline has not already decided.

use crate::frame::Frame;
use crate::pipeline::{Event, PoseAction};
use serde::Serialize;

/// What became of a hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum HoldOutcome {
    /// A new orientation in the pose set.
    Added,
    /// Within `merge_deg` of a pose in the set: averaged with it, or the better one kept.
    Merged,
    /// Did not become a pose (too short, noisy, creeping, not finite, …).
    Discarded,
    /// Disagreed with the calibration so far: kept out of the set until the next poses tell a
    /// knock from another sensor.
    Held,
}

impl HoldOutcome {
    /// In words, for legends.
    pub fn as_str(&self) -> &'static str {
        match self {
            HoldOutcome::Added => "kept",
            HoldOutcome::Merged => "merged",
            HoldOutcome::Discarded => "discarded",
            HoldOutcome::Held => "held",
        }
    }
}

/// One still hold of the stream.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Hold {
    /// Stream time (s) the hold began: the pose's first sample, or for a discarded hold the
    /// moment the signal went quiet.
    pub start_s: f64,
    /// Stream time (s) it ended.
    pub end_s: f64,
    /// What became of it.
    pub outcome: HoldOutcome,
    /// Index in the pose set (added, merged).
    pub index: Option<usize>,
    /// Samples in the pose (added, merged).
    pub samples: Option<u64>,
    /// Why (merged: how; discarded: why), in the pipeline's words.
    pub reason: Option<String>,
}

/// Collects [`Hold`]s from the pipeline's events, in stream order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Timeline {
    holds: Vec<Hold>,
    quiet_since_s: Option<f64>,
}

impl Timeline {
    /// An empty time line.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes one event of the pipeline (others than still and pose events are ignored).
    pub fn push(&mut self, e: &Event) {
        match e {
            Event::Still { t_s } => self.quiet_since_s = Some(*t_s),
            Event::Pose(p) => {
                let outcome = match p.action {
                    PoseAction::Captured => return,
                    PoseAction::Added => HoldOutcome::Added,
                    PoseAction::Merged => HoldOutcome::Merged,
                    PoseAction::Discarded => HoldOutcome::Discarded,
                    PoseAction::Held => HoldOutcome::Held,
                };
                let (start_s, end_s) = match &p.pose {
                    Some(q) => (q.t_start_s, q.t_end_s),
                    None => (
                        self.quiet_since_s.filter(|s| *s <= p.t_s).unwrap_or(p.t_s),
                        p.t_s,
                    ),
                };
                self.holds.push(Hold {
                    start_s,
                    end_s,
                    outcome,
                    index: p.index,
                    samples: p.pose.map(|q| q.n),
                    reason: p.reason.clone(),
                });
                self.quiet_since_s = None;
            }
            _ => {}
        }
    }

    /// The holds so far.
    pub fn holds(&self) -> &[Hold] {
        &self.holds
    }
}

/// One bucket of the trace: the time of its first frame and the range of `|raw|` in it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TracePoint {
    /// Stream time (s) of the bucket's first frame.
    pub t_s: f64,
    /// Smallest `|raw|` in the bucket.
    pub min: f64,
    /// Largest `|raw|` in the bucket.
    pub max: f64,
}

/// `|raw|` over time in at most `2 × capacity` buckets, whatever the stream's length: when it
/// fills up, neighbouring buckets are merged pairwise and each new bucket takes twice as many
/// frames. Min and max per bucket keep every knock and every hold visible at any length.
#[derive(Debug, Clone, PartialEq)]
pub struct MagnitudeTrace {
    points: Vec<TracePoint>,
    capacity: usize,
    per_bucket: u64,
    in_bucket: u64,
}

impl MagnitudeTrace {
    /// A trace of at most `2 × capacity` buckets (`capacity` at least 2).
    pub fn new(capacity: usize) -> Self {
        MagnitudeTrace {
            points: Vec::new(),
            capacity: capacity.max(2),
            per_bucket: 1,
            in_bucket: 0,
        }
    }

    /// Takes one frame; non-finite readings are skipped.
    pub fn push(&mut self, f: &Frame) {
        let m = (f.raw[0] * f.raw[0] + f.raw[1] * f.raw[1] + f.raw[2] * f.raw[2]).sqrt();
        if !(m.is_finite() && f.t_s.is_finite()) {
            return;
        }
        match self.points.last_mut() {
            Some(p) if self.in_bucket < self.per_bucket => {
                p.min = p.min.min(m);
                p.max = p.max.max(m);
                self.in_bucket += 1;
            }
            _ => {
                if self.points.len() >= 2 * self.capacity {
                    self.halve();
                }
                self.points.push(TracePoint {
                    t_s: f.t_s,
                    min: m,
                    max: m,
                });
                self.in_bucket = 1;
            }
        }
    }

    fn halve(&mut self) {
        let merged: Vec<TracePoint> = self
            .points
            .chunks(2)
            .map(|c| TracePoint {
                t_s: c[0].t_s,
                min: c.iter().map(|p| p.min).fold(f64::INFINITY, f64::min),
                max: c.iter().map(|p| p.max).fold(f64::NEG_INFINITY, f64::max),
            })
            .collect();
        self.points = merged;
        self.per_bucket *= 2;
    }

    /// The buckets, in stream order.
    pub fn points(&self) -> &[TracePoint] {
        &self.points
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::PoseEvent;
    use crate::pose::Pose;

    fn frame(t_s: f64, m: f64) -> Frame {
        Frame {
            t_s,
            raw: [0.0, 0.0, m],
            temp_c: None,
            gyro_rad_s: None,
        }
    }

    #[test]
    fn timeline_trace_stays_bounded_and_keeps_extremes() {
        let mut tr = MagnitudeTrace::new(50);
        for k in 0..100_000u32 {
            let m = if k == 61_234 { 50.0 } else { 9.8 };
            tr.push(&frame(k as f64 * 0.01, m));
        }
        let p = tr.points();
        assert!(p.len() <= 100 && p.len() > 40, "{}", p.len());
        assert!(p.windows(2).all(|w| w[0].t_s < w[1].t_s));
        assert_eq!(p.iter().map(|q| q.max).fold(0.0, f64::max), 50.0);
        assert_eq!(p[0].t_s, 0.0);
        tr.push(&frame(2000.0, f64::NAN));
        assert!(tr.points().len() <= 100);
    }

    #[test]
    fn timeline_holds_from_events() {
        let mut tl = Timeline::new();
        let pose = Pose {
            t_start_s: 1.5,
            t_end_s: 4.0,
            ..Pose::from_mean([0.0, 0.0, 9.8], [1e-4; 3], 250)
        };
        let ev = |action, pose: Option<Pose>, t_s, index, reason: Option<&str>| {
            Event::Pose(PoseEvent {
                action,
                t_s,
                index,
                pose,
                dir: None,
                dir_name: None,
                angle_deg: None,
                reason: reason.map(String::from),
                poses: 1,
            })
        };
        tl.push(&Event::Still { t_s: 1.0 });
        tl.push(&ev(PoseAction::Captured, Some(pose), 2.5, None, None));
        tl.push(&ev(PoseAction::Added, Some(pose), 4.0, Some(0), None));
        tl.push(&Event::Still { t_s: 6.0 });
        tl.push(&Event::Moving { t_s: 6.4 });
        tl.push(&ev(
            PoseAction::Discarded,
            None,
            6.4,
            None,
            Some("hold too short"),
        ));
        let h = tl.holds();
        assert_eq!(h.len(), 2);
        assert_eq!(
            (h[0].start_s, h[0].end_s, h[0].outcome),
            (1.5, 4.0, HoldOutcome::Added)
        );
        assert_eq!(h[0].samples, Some(250));
        assert_eq!(
            (h[1].start_s, h[1].end_s, h[1].outcome),
            (6.0, 6.4, HoldOutcome::Discarded)
        );
        assert_eq!(h[1].reason.as_deref(), Some("hold too short"));
    }
}
