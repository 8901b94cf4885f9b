//! What the session says, as pure functions of the core's events and status: the loop in
//! [`super`] only decides *when* to print, so every message can be tested without a terminal,
//! a device or a clock.

use super::drawing::{axis_label, drawing, nearest_reference, up_faces};
use crate::magnitude::{self, ErrorStats};
use crate::model::Params;
use crate::pipeline::{CalState, Event, FitEvent, PoseAction, PoseEvent, Status, Suggestion};
use crate::pose::Pose;
use crate::poses::{angle_deg, reference_directions, Coverage};
use crate::still::StillState;

/// Screen width everything is laid out for (a default terminal, and most SSH clients).
pub const WIDTH: usize = 80;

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
    serde_json::to_string(&crate::publish::envelope::ShellEvent::next(s)).unwrap_or_default()
}

/// What must point up for a request, as the end of "turn the device so that …": "+X points
/// up", "+Y and +Z point up equally (an edge up)", "+X, −Y and +Z point up equally (a
/// corner up)". A repeated direction says so.
pub fn up_clause(s: &Suggestion) -> String {
    let faces = up_faces(nearest_reference(s.dir));
    let clause = match faces.as_slice() {
        [a] => format!("{a} points up"),
        [a, b] => format!("{a} and {b} point up equally (an edge up)"),
        [a, b, c] => format!("{a}, {b} and {c} point up equally (a corner up)"),
        _ => "any side points up".to_string(),
    };
    if s.name.ends_with("(again)") {
        format!("{clause}, again")
    } else {
        clause
    }
}

/// The instruction block: what to do, in words and as a picture.
pub fn instruction_lines(s: &Suggestion) -> Vec<String> {
    let mut out = vec![format!("NEXT ▶ turn the device so that {}", up_clause(s))];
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

/// The 26 reference directions as a map: `✓` covered, `·` missing, `▶` asked for next.
/// Faces on one line, edges and corners on two each, within [`WIDTH`]. `cov` is the core's
/// coverage including a pose captured and still held ([`crate::pipeline::Core::coverage_with`]),
/// and `poses` counts that pose too, so the map and the count change at the moment of capture.
pub fn coverage_lines(
    cov: &Coverage,
    poses: usize,
    held: bool,
    next: Option<&Suggestion>,
) -> Vec<String> {
    let next_ref = next.map(|s| nearest_reference(s.dir));
    let refs = reference_directions();
    let covered: Vec<usize> = cov.covered.iter().map(|c| c.index).collect();
    let cell = |i: usize| {
        let r = refs[i];
        let mark = if next_ref == Some(r) {
            '▶'
        } else if covered.contains(&i) {
            '✓'
        } else {
            '·'
        };
        format!("{mark}{:<7}", compact_label(r))
    };
    let row = |title: &str, from: usize, to: usize| {
        format!("  {title:<8}{}", (from..to).map(&cell).collect::<String>())
            .trim_end()
            .to_string()
    };
    let count = match (poses, held) {
        (1, true) => "1 pose, held now".to_string(),
        (n, true) => format!("{n} poses, the last held now"),
        (1, false) => "1 pose".to_string(),
        (n, false) => format!("{n} poses"),
    };
    vec![
        format!(
            "coverage {}/26 directions ({count}; ✓ done · missing ▶ next)",
            cov.covered.len()
        ),
        row("faces", 0, 6),
        row("edges", 6, 12),
        row("", 12, 18),
        row("corners", 18, 22),
        row("", 22, 26),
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
/// `request` is what will be asked for next, for "try …". `after_motion`: the hold an event
/// ends began after the device had been seen moving; a short still before that (the device
/// lying where it was when the session started) is not the person's doing and is not
/// reported as "you moved".
pub fn event_line(ev: &Event, request: Option<&Suggestion>, after_motion: bool) -> Option<String> {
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
        }) => Some(match poses {
            1 => "  kept: 1 pose in the set".to_string(),
            n => format!("  kept: {n} poses in the set"),
        }),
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
        }) => {
            let why = reason
                .as_deref()
                .unwrap_or("the hold did not become a pose");
            if why.starts_with("hold too short") {
                after_motion.then(|| format!("you moved too soon ({why}) — hold still again"))
            } else {
                Some(format!("that hold was not used ({why}) — hold still again"))
            }
        }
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

/// `| |a| − g |` over the poses before and after calibration (m/s²), as the core defines them
/// ([`crate::magnitude`]): "before" is the sensor with its nominal zero and one common scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeforeAfter {
    pub before: ErrorStats,
    pub after: ErrorStats,
}

pub fn before_after(poses: &[Pose], params: &Params, g: f64) -> Option<BeforeAfter> {
    Some(BeforeAfter {
        before: ErrorStats::of(&magnitude::before(poses, g))?,
        after: ErrorStats::of(&magnitude::after(params, poses, g))?,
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
            "|a|-g over the {} poses, RMS and largest, in m/s²:",
            status.poses
        ));
        for (name, e) in [("before", b.before), ("after ", b.after)] {
            out.push(format!(
                "  {name} {:.2e} ({:.3} % of g), max {:.2e}",
                e.rms,
                100.0 * e.rms / g,
                e.max
            ));
        }
        out.push(
            "  (before: nominal zero and one common scale factor, no per-axis calibration)".into(),
        );
    }
    out.push(quality_line(Some(fit), status));
    let o = fit.params.offset;
    let s = fit.params.scale;
    out.push(format!(
        "offset {:>12.5} {:>12.5} {:>12.5}  raw units (reading at zero force)",
        o[0], o[1], o[2]
    ));
    out.push(format!(
        "scale  {:>12.5} {:>12.5} {:>12.5}  raw units per m/s²",
        s[0], s[1], s[2]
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

/// One frame of the terminal screen: everything the person acts on, redrawn whole on every
/// change so that no part of it can lag behind another.
pub struct Frame<'a> {
    /// What the session runs on and how to stop it.
    pub header: &'a [String],
    /// [`coverage_lines`].
    pub coverage: Vec<String>,
    /// The state block: the quality line, the live line and the instruction while running;
    /// the outcome at the end.
    pub state: Vec<String>,
    /// Recent event lines, oldest first.
    pub log: &'a [String],
}

/// The frame's lines, top to bottom, at most `rows`: recent events fill what the rest leaves
/// (newest kept), and on a screen too small for everything the bottom is cut.
pub fn frame_lines(f: &Frame, rows: usize) -> Vec<String> {
    let mut out: Vec<String> = f.header.to_vec();
    out.push(String::new());
    out.extend(f.coverage.iter().cloned());
    out.push(String::new());
    out.extend(f.state.iter().cloned());
    let room = rows.saturating_sub(out.len() + 1);
    if room > 0 && !f.log.is_empty() {
        out.push(String::new());
        let skip = f.log.len().saturating_sub(room);
        out.extend(f.log[skip..].iter().cloned());
    }
    out.truncate(rows);
    out
}

/// The progress bar line: `hold still   [#########>--------------------]  30%`.
pub fn live_bar(message: &str, fraction: f64) -> String {
    let f = fraction.clamp(0.0, 1.0);
    let filled = (30.0 * f).round() as usize;
    let bar: String = (0..30)
        .map(|i| match i.cmp(&filled) {
            std::cmp::Ordering::Less => '#',
            std::cmp::Ordering::Equal => '>',
            std::cmp::Ordering::Greater => '-',
        })
        .collect();
    let msg: String = message.chars().take(40).collect();
    format!("{msg:<40} [{bar}] {:>3}%", (100.0 * f).round() as u32)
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
    use crate::poses::describe_direction;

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
            unmet_targets: Vec::new(),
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

    fn coverage_of(dirs: &[[f64; 3]]) -> Coverage {
        let set = crate::poses::PoseSet::from_poses(
            dirs.iter()
                .map(|d| Pose::from_mean(d.map(|c| c * 9.8), [1e-6; 3], 100))
                .collect(),
        );
        set.coverage(&|raw| raw)
    }

    #[test]
    fn coverage_marks_done_missing_and_next_within_80_columns() {
        let cov = coverage_of(&[[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]);
        let lines = coverage_lines(&cov, 2, false, Some(&sugg([1.0, 0.0, 0.0])));
        assert_eq!(lines.len(), 6);
        assert!(
            lines[0].starts_with("coverage 2/26 directions (2 poses;"),
            "{}",
            lines[0]
        );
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
        // A pose being held counts, in the map and in the count.
        let held = coverage_lines(&coverage_of(&[[0.0, 0.0, 1.0]]), 1, true, None);
        assert!(held[0].starts_with("coverage 1/26 directions (1 pose, held now;"));
        assert_eq!(
            held.iter().map(|l| l.matches('✓').count()).sum::<usize>(),
            1 + 1
        );
    }

    #[test]
    fn instructions_are_sentences() {
        let l = instruction_lines(&sugg([1.0, 0.0, 0.0]));
        assert_eq!(l[0], "NEXT ▶ turn the device so that +X points up");
        let r = std::f64::consts::FRAC_1_SQRT_2;
        let l = instruction_lines(&sugg([0.0, r, -r]));
        assert_eq!(
            l[0],
            "NEXT ▶ turn the device so that +Y and -Z point up equally (an edge up)"
        );
        let mut again = sugg([0.0, 0.0, -1.0]);
        again.name.push_str(" (again)");
        assert_eq!(up_clause(&again), "-Z points up, again");
        let c = 1.0 / 3f64.sqrt();
        assert_eq!(
            up_clause(&sugg([c, -c, c])),
            "+X, -Y and +Z point up equally (a corner up)"
        );
    }

    #[test]
    fn frames_keep_the_state_and_cut_the_log_first() {
        let header = vec!["h1".to_string(), "h2".to_string()];
        let log: Vec<String> = (0..20).map(|i| format!("event {i}")).collect();
        let f = Frame {
            header: &header,
            coverage: vec!["coverage 0/26".into(); 6],
            state: vec!["fit: …".into(), "NEXT ▶ …".into()],
            log: &log,
        };
        let l = frame_lines(&f, 16);
        assert_eq!(l.len(), 16);
        assert_eq!(l[0], "h1");
        assert!(l.contains(&"NEXT ▶ …".to_string()));
        assert_eq!(l.last().unwrap(), "event 19");
        assert!(!l.contains(&"event 15".to_string()));
        assert_eq!(frame_lines(&f, 5).len(), 5);
        let b = live_bar("hold still", 0.4);
        assert!(
            b.starts_with("hold still") && b.ends_with(" 40%") && b.contains("[############>"),
            "{b}"
        );
        assert!(b.chars().count() <= WIDTH);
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
                before: ErrorStats { rms: 0.1, max: 0.2 },
                after: ErrorStats {
                    rms: 0.001,
                    max: 0.002,
                },
            }),
            42.0,
        );
        assert!(done[0].starts_with("DONE ✓"));
        assert!(done[1].contains("/tmp/cal.json"));
        assert!(
            done.iter().any(|l| l.contains("before 1.00e-1 (")),
            "{done:?}"
        );
        for l in &done {
            assert!(l.chars().count() <= WIDTH, "{l}");
        }
        assert!(done.iter().any(|l| l.contains("targets met")));
        assert!(done
            .iter()
            .any(|l| l.starts_with("offset") && l.ends_with("raw units (reading at zero force)")));
        assert!(done
            .iter()
            .any(|l| l.starts_with("scale") && l.ends_with("raw units per m/s²")));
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
            event_line(&pe(PoseAction::Captured, None), Some(&r), true).unwrap(),
            "✓ pose captured: +Z up (pose 4 of this session)"
        );
        let m = event_line(
            &pe(PoseAction::Merged, Some("same position: averaged")),
            Some(&r),
            true,
        );
        assert_eq!(
            m.unwrap(),
            "that pose is already covered (same position: averaged) — try +X up"
        );
        let short = "hold too short: 0.400 s of 1.000 s of stillness";
        let d = event_line(&pe(PoseAction::Discarded, Some(short)), None, true).unwrap();
        assert!(d.starts_with("you moved too soon (hold too short"), "{d}");
        // Before any motion the device was just lying there: nothing to blame the person for.
        assert!(event_line(&pe(PoseAction::Discarded, Some(short)), None, false).is_none());
        let n = event_line(
            &pe(PoseAction::Discarded, Some("noise floor not known")),
            None,
            false,
        );
        assert_eq!(
            n.unwrap(),
            "that hold was not used (noise floor not known) — hold still again"
        );
        assert!(event_line(&Event::Moving { t_s: 0.0 }, None, true).is_none());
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
                    tilt_cov: [0.0; 6],
                    gyro_mean_rad_s: None,
                    gyro_var: None,
                }
            })
            .collect();
        let ba = before_after(&poses, &p, g).unwrap();
        assert!(ba.after.rms < 1e-9 && ba.after.max < 1e-9);
        assert!(ba.before.rms > 0.05, "{ba:?}");
        assert!(before_after(&[], &p, g).is_none());
        for l in wrap(&"word ".repeat(40)) {
            assert!(l.chars().count() <= WIDTH);
        }
    }
}
