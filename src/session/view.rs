//! What the session says, as pure functions of the core's events and status: the loop in
//! [`super`] only decides *when* to print, so every message can be tested without a terminal,
//! a device or a clock.

use super::drawing::{axis_label, drawing, nearest_reference};
use crate::model::Params;
use crate::pipeline::{CalState, Event, FitEvent, PoseAction, PoseEvent, Status, Suggestion};
use crate::pose::Pose;
use crate::poses::{describe_direction, nominal_offset, reference_directions};
use crate::still::StillState;

/// Screen width everything is laid out for (a default terminal, and most SSH clients).
pub const WIDTH: usize = 80;

fn angle_deg(a: [f64; 3], b: [f64; 3]) -> f64 {
    let na = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    let nb = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
    let c = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) / (na * nb);
    c.clamp(-1.0, 1.0).acos().to_degrees()
}

/// The orientation to ask for. The core's best suggestion, except while a pose is captured
/// but not yet final: the core only re-plans once the hold ends, and the person (or rig)
/// holding a captured pose needs to know where to go *now*, so the suggestions near the pose
/// being held are skipped.
pub fn choose_request(
    next: &[Suggestion],
    holding: Option<[f64; 3]>,
    cover_deg: f64,
) -> Option<Suggestion> {
    match holding {
        Some(h) => next
            .iter()
            .find(|s| angle_deg(s.dir, h) > cover_deg)
            .or(next.first())
            .cloned(),
        None => next.first().cloned(),
    }
}

/// Two requests are the same when they name the same reference direction (gains shift with
/// every refit; the person should not be told the same thing again).
pub fn same_request(a: Option<&Suggestion>, b: Option<&Suggestion>) -> bool {
    match (a, b) {
        (Some(a), Some(b)) => angle_deg(a.dir, b.dir) < 1e-6,
        (None, None) => true,
        _ => false,
    }
}

/// `{"event":"next","dir":[..],"name":"..","gain":..}`: the protocol line a person's screen, a
/// rig or `simulate --follow` acts on.
pub fn next_json(s: &Suggestion) -> String {
    serde_json::json!({"event": "next", "dir": s.dir, "name": s.name, "gain": s.gain}).to_string()
}

/// The instruction block: what to do, in words and as a picture.
pub fn instruction_lines(s: &Suggestion) -> Vec<String> {
    let mut out = vec![format!("NEXT ▶ turn the device so that {}", s.name)];
    out.extend(drawing(s.dir));
    out
}

/// `+X+Y-Z`: a compact ASCII name of a reference direction for the coverage map.
pub fn compact_label(r: [f64; 3]) -> String {
    (0..3)
        .filter(|i| r[*i] != 0.0)
        .map(|i| axis_label(i, r[i] > 0.0))
        .collect()
}

/// The 26 reference directions as a map: `✓` captured, `·` missing, `▶` asked for next.
/// Faces on one line, edges and corners on two each, within [`WIDTH`].
pub fn coverage_lines(status: &Status, next: Option<&Suggestion>) -> Vec<String> {
    let next_ref = next.map(|s| nearest_reference(s.dir));
    let cell = |r: [f64; 3]| {
        let mark = if next_ref == Some(r) {
            '▶'
        } else if status.covered.contains(&describe_direction(r)) {
            '✓'
        } else {
            '·'
        };
        format!("{mark}{:<7}", compact_label(r))
    };
    let refs = reference_directions();
    let row = |title: &str, rs: &[[f64; 3]]| {
        format!(
            "  {title:<8}{}",
            rs.iter().map(|r| cell(*r)).collect::<String>()
        )
        .trim_end()
        .to_string()
    };
    vec![
        format!(
            "coverage {}/26 directions ({} poses; ✓ done · missing ▶ next)",
            status.covered.len(),
            status.poses
        ),
        row("faces", &refs[0..6]),
        row("edges", &refs[6..12]),
        row("", &refs[12..18]),
        row("corners", &refs[18..22]),
        row("", &refs[22..26]),
    ]
}

/// One line of fit quality: what a person needs to judge whether to go on.
pub fn quality_line(fit: Option<&FitEvent>, status: &Status) -> String {
    match fit {
        Some(f) if status.state != CalState::Waiting => {
            let rms = f.params.rms_residual.unwrap_or(f64::NAN);
            let held = f
                .params
                .holdout_relative_error
                .map_or(f64::NAN, |h| 100.0 * h.rms);
            let verdict = match f.state {
                CalState::Converged => "targets met".to_string(),
                _ => format!("{} target(s) unmet", f.unmet.len()),
            };
            format!(
                "fit: RMS {rms:.2e} m/s² · held-out {held:.3} % · σ/target {:.2} · {verdict}",
                f.worst_sigma_ratio
            )
        }
        _ => match &status.refused {
            Some(r) if status.poses >= status.min_poses => format!("fit: refused: {r}"),
            _ => format!(
                "fit: waiting for poses: {} of {} needed for a first fit",
                status.poses, status.min_poses
            ),
        },
    }
}

/// What the person is doing right now, for the progress bar's message.
pub fn live_message(state: StillState, progress: Option<f64>, captured: bool) -> String {
    match state {
        StillState::Moving => "moving — turn to the next orientation".into(),
        StillState::Settling { .. } => "settling… hold still".into(),
        StillState::Holding { .. } if captured || progress.is_some_and(|p| p >= 1.0) => {
            "✓ captured — keep still or move on".into()
        }
        StillState::Holding { .. } => "hold still".into(),
    }
}

/// The coarse live state, for printing changes as lines when there is no progress bar.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Live {
    Moving,
    Settling,
    Holding,
}

pub fn live_of(state: StillState) -> Live {
    match state {
        StillState::Moving => Live::Moving,
        StillState::Settling { .. } => Live::Settling,
        StillState::Holding { .. } => Live::Holding,
    }
}

pub fn live_line(l: Live) -> &'static str {
    match l {
        Live::Moving => "moving",
        Live::Settling => "settling — hold still",
        Live::Holding => "holding still…",
    }
}

/// The line an event deserves, if any (hold progress and status have their own displays).
/// `request` is what will be asked for next, for "try …".
pub fn event_line(ev: &Event, request: Option<&Suggestion>) -> Option<String> {
    let try_next = || request.map_or(String::new(), |r| format!(" — try {}", r.name));
    match ev {
        Event::Pose(PoseEvent {
            action: PoseAction::Captured,
            dir_name,
            poses,
            ..
        }) => Some(format!(
            "✓ pose captured: {} (pose {} of this session)",
            dir_name.as_deref().unwrap_or("?"),
            poses + 1
        )),
        Event::Pose(PoseEvent {
            action: PoseAction::Added,
            poses,
            ..
        }) => Some(format!("  kept: {poses} poses in the set")),
        Event::Pose(PoseEvent {
            action: PoseAction::Merged,
            reason,
            ..
        }) => Some(format!(
            "that pose is already covered ({}){}",
            reason.as_deref().unwrap_or("near an existing pose"),
            try_next()
        )),
        Event::Pose(PoseEvent {
            action: PoseAction::Discarded,
            reason,
            ..
        }) => Some(format!(
            "you moved — hold still again ({})",
            reason
                .as_deref()
                .unwrap_or("the hold did not become a pose")
        )),
        Event::Pose(PoseEvent {
            action: PoseAction::Held,
            reason,
            ..
        }) => Some(format!(
            "that pose does not fit the calibration so far — held ({})",
            reason.as_deref().unwrap_or("")
        )),
        Event::DeviceChanged { reason, .. } => Some(format!(
            "another sensor? a new calibration starts ({reason})"
        )),
        Event::Refused { reason, .. } => Some(format!("cannot fit yet: {reason}")),
        _ => None,
    }
}

/// `|a|` error before and after calibration over the poses: (RMS, max) of `| |a| − g |`, m/s².
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeforeAfter {
    pub before_rms: f64,
    pub before_max: f64,
    pub after_rms: f64,
    pub after_max: f64,
}

/// "Before" is the uncalibrated sensor as one would use it from the datasheet: the nominal
/// zero (0, or mid-scale for unsigned counts — the core's pre-fit rule) and one common scale
/// factor that makes the mean `|raw|` equal `g` (so the units do not matter). "After" applies
/// the fitted parameters. Both over the same poses.
pub fn before_after(poses: &[Pose], params: &Params, g: f64) -> Option<BeforeAfter> {
    if poses.is_empty() {
        return None;
    }
    let cal = params.calibration().ok()?;
    let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let centred: Vec<f64> = poses
        .iter()
        .map(|p| {
            let o = nominal_offset(p.mean);
            norm(p.mean.map(|c| c - o))
        })
        .collect();
    let mean = centred.iter().sum::<f64>() / centred.len() as f64;
    if !(mean > 0.0 && mean.is_finite()) {
        return None;
    }
    let k = g / mean;
    let stats = |errs: Vec<f64>| {
        let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
        let max = errs.iter().fold(0.0f64, |m, e| m.max(e.abs()));
        (rms, max)
    };
    let (before_rms, before_max) = stats(centred.iter().map(|n| k * n - g).collect());
    let (after_rms, after_max) = stats(poses.iter().map(|p| cal.magnitude(p.mean) - g).collect());
    Some(BeforeAfter {
        before_rms,
        before_max,
        after_rms,
        after_max,
    })
}

/// The closing lines of a session that met its targets and saved the result.
pub fn done_lines(
    fit: &FitEvent,
    status: &Status,
    saved: &str,
    ba: Option<BeforeAfter>,
    elapsed_s: f64,
) -> Vec<String> {
    let g = fit.params.g;
    let mut out = vec![
        format!(
            "DONE ✓ calibration converged with {} poses in {:.0} s",
            status.poses, elapsed_s
        ),
        format!("saved: {saved} (written, re-read and checked)"),
    ];
    if let Some(b) = ba {
        out.push(format!(
            "|a|-g over the {} poses: before {:.2e} m/s² RMS ({:.3} % of g), max {:.2e}",
            status.poses,
            b.before_rms,
            100.0 * b.before_rms / g,
            b.before_max
        ));
        out.push(format!(
            "                        after  {:.2e} m/s² RMS ({:.3} % of g), max {:.2e}",
            b.after_rms,
            100.0 * b.after_rms / g,
            b.after_max
        ));
        out.push(
            "  (before: nominal zero and one common scale factor, no per-axis calibration)".into(),
        );
    }
    out.push(quality_line(Some(fit), status));
    let o = fit.params.offset;
    let s = fit.params.scale;
    out.push(format!(
        "offset {:.5} {:.5} {:.5}   scale {:.5} {:.5} {:.5}",
        o[0], o[1], o[2], s[0], s[1], s[2]
    ));
    out
}

/// Why a session ended early and what it still lacks.
pub fn early_lines(reason: &str, fit: Option<&FitEvent>, status: &Status) -> Vec<String> {
    let mut out = vec![format!("ENDED EARLY: {reason} — nothing saved")];
    match fit {
        Some(f) if status.state != CalState::Waiting && !f.unmet.is_empty() => {
            out.push(format!("still missing: {}", f.unmet.join("; ")));
        }
        Some(_) if status.state == CalState::Converged => {}
        _ => out.push(format!(
            "still missing: {} more pose(s) before a first fit ({} of {})",
            status.min_poses.saturating_sub(status.poses),
            status.poses,
            status.min_poses
        )),
    }
    if let Some(r) = &status.refused {
        out.push(format!("last refusal: {r}"));
    }
    if !status.next.is_empty() {
        out.push(format!(
            "most useful next: {}",
            status
                .next
                .iter()
                .map(|s| s.name.as_str())
                .collect::<Vec<_>>()
                .join("; ")
        ));
    }
    out
}

/// Wrap to [`WIDTH`] at spaces (long unmet-target lists, refusal reasons).
pub fn wrap(line: &str) -> Vec<String> {
    if line.chars().count() <= WIDTH {
        return vec![line.to_string()];
    }
    let mut out = Vec::new();
    let mut cur = String::new();
    for word in line.split(' ') {
        if !cur.is_empty() && cur.chars().count() + 1 + word.chars().count() > WIDTH {
            out.push(std::mem::take(&mut cur));
            cur.push_str("    ");
        } else if !cur.is_empty() {
            cur.push(' ');
        }
        cur.push_str(word);
    }
    out.push(cur);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decode::DecodeStats;
    use crate::params_doc::{Holdout, ParamsDoc};

    fn sugg(dir: [f64; 3]) -> Suggestion {
        Suggestion {
            dir,
            name: describe_direction(dir),
            gain: 1.0,
        }
    }

    fn status(covered: &[[f64; 3]], poses: usize) -> Status {
        let all = reference_directions();
        Status {
            t_s: 0.0,
            state: CalState::Waiting,
            poses,
            min_poses: 12,
            covered: covered.iter().map(|d| describe_direction(*d)).collect(),
            missing: all
                .iter()
                .filter(|r| !covered.contains(r))
                .map(|d| describe_direction(*d))
                .collect(),
            spread: 0.0,
            next: vec![sugg([1.0, 0.0, 0.0]), sugg([0.0, 1.0, 0.0])],
            decode: DecodeStats::default(),
            spikes: 0,
            rejected_frames: Default::default(),
            discarded_holds: Default::default(),
            refused: None,
            held_poses: 0,
            hints: Vec::new(),
            connection: None,
        }
    }

    fn fit_event(state: CalState, unmet: Vec<String>) -> FitEvent {
        let params = ParamsDoc {
            rms_residual: Some(1.5e-3),
            holdout_relative_error: Some(Holdout {
                rms: 4.5e-4,
                max: 1e-3,
            }),
            ..ParamsDoc::default()
        };
        FitEvent {
            t_s: 0.0,
            state,
            params,
            reduced_chi2: 1.0,
            unmet,
            worst_sigma_ratio: 0.42,
            iterations: 3,
        }
    }

    #[test]
    fn request_skips_the_pose_being_held() {
        let next = [sugg([1.0, 0.0, 0.0]), sugg([0.0, 1.0, 0.0])];
        assert_eq!(
            choose_request(&next, None, 25.0).unwrap().dir,
            [1.0, 0.0, 0.0]
        );
        let r = choose_request(&next, Some([0.99, 0.1, 0.0]), 25.0).unwrap();
        assert_eq!(r.dir, [0.0, 1.0, 0.0]);
        // Nothing else to suggest: keep the best rather than nothing.
        assert_eq!(
            choose_request(&next[..1], Some([1.0, 0.0, 0.0]), 25.0)
                .unwrap()
                .dir,
            [1.0, 0.0, 0.0]
        );
        assert!(choose_request(&[], None, 25.0).is_none());
        let mut moved = next[0].clone();
        moved.gain = 0.1;
        assert!(same_request(Some(&next[0]), Some(&moved)));
        assert!(!same_request(Some(&next[0]), Some(&next[1])));
    }

    #[test]
    fn next_line_is_the_protocol() {
        let v: serde_json::Value =
            serde_json::from_str(&next_json(&sugg([0.0, 0.0, -1.0]))).unwrap();
        assert_eq!(v["event"], "next");
        assert_eq!(v["dir"][2], -1.0);
        assert_eq!(v["name"], "−Z up");
        assert_eq!(
            crate::simulate::sink::parse_next_line(&next_json(&sugg([0.0, 0.0, -1.0]))),
            Some([0.0, 0.0, -1.0])
        );
    }

    #[test]
    fn coverage_marks_done_missing_and_next_within_80_columns() {
        let st = status(&[[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]], 2);
        let lines = coverage_lines(&st, Some(&sugg([1.0, 0.0, 0.0])));
        assert_eq!(lines.len(), 6);
        assert!(lines[0].starts_with("coverage 2/26"));
        assert!(lines[1].contains("✓+Z") && lines[1].contains("✓-Z"));
        assert!(lines[1].contains("▶+X") && lines[1].contains("·-X"));
        assert_eq!(
            lines.iter().map(|l| l.matches('·').count()).sum::<usize>(),
            26 - 3 + 1
        );
        for l in &lines {
            assert!(l.chars().count() <= WIDTH, "{l}");
        }
        assert!(lines[4].contains("+X+Y+Z") || lines[5].contains("+X+Y+Z"));
    }

    #[test]
    fn quality_and_endings_say_what_matters() {
        let mut st = status(&[], 5);
        assert_eq!(
            quality_line(None, &st),
            "fit: waiting for poses: 5 of 12 needed for a first fit"
        );
        st.state = CalState::Calibrating;
        let f = fit_event(CalState::Calibrating, vec!["σ(s_x) 1.30× target".into()]);
        let q = quality_line(Some(&f), &st);
        assert!(
            q.contains("1.50e-3") && q.contains("0.045 %") && q.contains("0.42"),
            "{q}"
        );
        assert!(q.contains("1 target(s) unmet"));
        assert!(q.chars().count() <= WIDTH);
        let e = early_lines("you pressed q", Some(&f), &st);
        assert!(e[0].contains("nothing saved"));
        assert!(e[1].contains("σ(s_x)"));
        let e = early_lines("the input ended", None, &status(&[], 3));
        assert!(e[1].contains("9 more pose(s)"), "{e:?}");
        let done = done_lines(
            &fit_event(CalState::Converged, vec![]),
            &st,
            "/tmp/cal.json",
            Some(BeforeAfter {
                before_rms: 0.1,
                before_max: 0.2,
                after_rms: 0.001,
                after_max: 0.002,
            }),
            42.0,
        );
        assert!(done[0].starts_with("DONE ✓"));
        assert!(done[1].contains("/tmp/cal.json"));
        assert!(
            done.iter().any(|l| l.contains("before 1.00e-1")),
            "{done:?}"
        );
        for l in &done {
            assert!(l.chars().count() <= WIDTH, "{l}");
        }
        assert!(done.iter().any(|l| l.contains("targets met")));
    }

    #[test]
    fn event_lines() {
        let pe = |action, reason: Option<&str>| {
            Event::Pose(PoseEvent {
                action,
                t_s: 1.0,
                index: None,
                pose: None,
                dir: Some([0.0, 0.0, 1.0]),
                dir_name: Some("+Z up".into()),
                angle_deg: None,
                reason: reason.map(String::from),
                poses: 3,
            })
        };
        let r = sugg([1.0, 0.0, 0.0]);
        assert_eq!(
            event_line(&pe(PoseAction::Captured, None), Some(&r)).unwrap(),
            "✓ pose captured: +Z up (pose 4 of this session)"
        );
        let m = event_line(
            &pe(PoseAction::Merged, Some("same position: averaged")),
            Some(&r),
        );
        assert_eq!(
            m.unwrap(),
            "that pose is already covered (same position: averaged) — try +X up"
        );
        let d = event_line(&pe(PoseAction::Discarded, Some("too short")), None).unwrap();
        assert!(d.starts_with("you moved — hold still again"));
        assert!(event_line(&Event::Moving { t_s: 0.0 }, None).is_none());
        assert_eq!(
            live_message(
                StillState::Holding {
                    since_s: 0.0,
                    held_s: 0.5
                },
                Some(0.5),
                false
            ),
            "hold still"
        );
    }

    #[test]
    fn before_after_uses_nominal_zero_and_one_scale() {
        let p = Params::orthogonal([0.1, -0.2, 0.05], [1.02, 0.98, 1.0]);
        let g = 9.80665;
        let poses: Vec<Pose> = reference_directions()
            .iter()
            .map(|d| {
                let raw = p.invert(d.map(|c| c * g)).unwrap();
                Pose {
                    mean: raw,
                    var: [1e-6; 3],
                    n: 100,
                    t_start_s: 0.0,
                    t_end_s: 1.0,
                    temp_c: None,
                }
            })
            .collect();
        let ba = before_after(&poses, &p, g).unwrap();
        assert!(ba.after_rms < 1e-9 && ba.after_max < 1e-9);
        assert!(ba.before_rms > 0.05, "{ba:?}");
        assert!(before_after(&[], &p, g).is_none());
        for l in wrap(&"word ".repeat(40)) {
            assert!(l.chars().count() <= WIDTH);
        }
    }
}
