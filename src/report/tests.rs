use super::*;
use crate::export::tests::synthetic;
use crate::model::Params;
use crate::pipeline::CalState;
use crate::poses::MergeHow;
use crate::timeline::HoldOutcome;

fn event_for(f: &FitResult, state: CalState, unmet: Vec<String>) -> FitEvent {
    FitEvent {
        t_s: 0.0,
        state,
        params: f.to_doc("standard gravity"),
        reduced_chi2: f.reduced_chi2,
        unmet,
        unmet_targets: Vec::new(),
        worst_sigma_ratio: 0.5,
        iterations: f.iterations,
    }
}

fn holds(poses: &[Pose]) -> Vec<Hold> {
    let mut v: Vec<Hold> = poses
        .iter()
        .enumerate()
        .map(|(i, p)| Hold {
            start_s: p.t_start_s,
            end_s: p.t_end_s,
            outcome: HoldOutcome::Added,
            index: Some(i),
            samples: Some(p.n),
            reason: None,
        })
        .collect();
    v.push(Hold {
        start_s: 200.0,
        end_s: 200.4,
        outcome: HoldOutcome::Discarded,
        index: None,
        samples: None,
        reason: Some("hold too short: 0.40 s of 1.0 s".into()),
    });
    v
}

#[test]
fn report_page_is_self_contained_with_every_section() {
    let (f, poses, _) = synthetic();
    let ev = event_for(&f, CalState::Converged, vec![]);
    let hs = holds(&poses);
    let cfg = PoseSetConfig::default();
    let data = ReportData {
        outcome: FitOutcome::Fitted {
            fit: &f,
            event: &ev,
        },
        poses: &poses,
        pose_cfg: &cfg,
        holds: &hs,
        trace: &[],
    };
    let info = ReportInfo {
        source: "<session>.csv".into(),
        format: "text x,y,z,_,_,_".into(),
        g_source: "standard gravity".into(),
        generated_by: "accelcal test".into(),
        ..ReportInfo::default()
    };
    let html = render_report(&data, &info).expect("render");
    assert!(html.starts_with("<!DOCTYPE html>"));
    assert!(html.trim_end().ends_with("</html>"));
    assert_eq!(html.matches("<svg").count(), 4);
    for id in [
        "verdict",
        "parameters",
        "poses",
        "timeline",
        "coverage",
        "before-after",
        "held-out",
    ] {
        assert!(html.contains(&format!("id=\"{id}\"")), "{id}");
    }
    assert!(html.contains("Converged"), "verdict");
    for name in Params::NAMES {
        assert!(html.contains(&format!(">{name}<")), "{name}");
    }
    // Physical units and the CLI's percent style.
    assert!(html.contains(" mg)") && html.contains("m/s²"));
    assert!(html.contains(&format!("{:.4} %", 100.0 * f.holdout.rms)));
    assert!(html.contains("&lt;session&gt;.csv"), "escaped");
    assert!(html.contains("26 of 26 covered"));
    // Direction names are the core's.
    assert!(html.contains("halfway between +X up and +Y up"));
    assert!(html.contains("hold too short"));
    let lower = html.to_ascii_lowercase();
    for bad in ["src=", "href=", "<script", "<link", "@import", "url("] {
        assert!(!lower.contains(bad), "external reference {bad}");
    }
}

#[test]
fn report_missing_directions_read_as_not_needed_once_converged() {
    let (f, poses, _) = synthetic();
    let cfg = PoseSetConfig::default();
    // Only the first 20 poses in the set: some directions uncovered.
    let some = &poses[..20];
    let mut f = f.clone();
    f.used.retain(|&i| i < 20);
    for (state, unmet, expect) in [
        (CalState::Converged, vec![], "not needed"),
        (
            CalState::Calibrating,
            vec!["σ(theta) 1.20× target".to_string()],
            "A pose would help at",
        ),
    ] {
        let ev = event_for(&f, state, unmet);
        let data = ReportData {
            outcome: FitOutcome::Fitted {
                fit: &f,
                event: &ev,
            },
            poses: some,
            pose_cfg: &cfg,
            holds: &[],
            trace: &[],
        };
        let html = render_report(&data, &ReportInfo::default()).unwrap();
        assert!(html.contains(expect), "{expect}");
        assert!(!html.contains("barely enough"), "20 poses are enough");
        if state == CalState::Calibrating {
            assert!(html.contains("Not converged: 1 target(s) not met"));
        }
    }
}

#[test]
fn report_warns_when_the_poses_are_barely_enough() {
    let (mut f, poses, _) = synthetic();
    f.used.truncate(12);
    let ev = event_for(
        &f,
        CalState::Calibrating,
        vec!["σ(psi) 2.00× target".into()],
    );
    let cfg = PoseSetConfig::default();
    let data = ReportData {
        outcome: FitOutcome::Fitted {
            fit: &f,
            event: &ev,
        },
        poses: &poses,
        pose_cfg: &cfg,
        holds: &[],
        trace: &[],
    };
    let html = render_report(&data, &ReportInfo::default()).unwrap();
    assert!(html.contains("only 12 poses for 9 parameters (3 degree(s) of freedom): barely enough"));
}

#[test]
fn report_of_a_refused_log_has_the_coverage_plot() {
    let (_, poses, _) = synthetic();
    let cfg = PoseSetConfig::default();
    let data = ReportData {
        outcome: FitOutcome::Refused {
            reason: "3 usable poses, need at least 10 for 9 parameters",
        },
        poses: &poses[..3],
        pose_cfg: &cfg,
        holds: &[],
        trace: &[],
    };
    let html = render_report(&data, &ReportInfo::default()).unwrap();
    assert!(html.contains("Refused: no calibration. 3 usable poses"));
    assert!(html.contains("id=\"sphere\"") && html.contains("id=\"pose-table\""));
    assert!(!html.contains("id=\"parameters\""));
    assert!(html.contains("A pose would help at"));
}

/// A pose made of holds apart in time lists those holds, not one span from the first to the
/// last; a hold that replaced the pose starts the list again, one the pose outlived adds
/// nothing.
#[test]
fn a_pose_averaged_from_holds_apart_in_time_lists_them() {
    let (_, poses, _) = synthetic();
    let hold = |start_s: f64, outcome, reason: Option<MergeHow>| Hold {
        start_s,
        end_s: start_s + 10.0,
        outcome,
        index: Some(0),
        samples: Some(1000),
        reason: reason.map(|r| r.reason().to_string()),
    };
    let mut p = poses[0];
    p.t_start_s = 1.0;
    p.t_end_s = 411.0;
    let hs = vec![
        hold(1.0, HoldOutcome::Added, None),
        hold(200.0, HoldOutcome::Merged, Some(MergeHow::Averaged)),
        hold(300.0, HoldOutcome::Merged, Some(MergeHow::KeptBetter)),
        hold(401.0, HoldOutcome::Merged, Some(MergeHow::Averaged)),
    ];
    let cell = super::tables::pose_time_cell(&p, &super::tables::holds_of_pose(&hs, 0));
    assert_eq!(
        cell,
        "1.00–11.00, 200.00–210.00, 401.00–411.00<br><small>3 holds averaged</small>"
    );
    let mut replaced = hs.clone();
    replaced.push(hold(
        500.0,
        HoldOutcome::Merged,
        Some(MergeHow::ReplacedByNew),
    ));
    let mut q = p;
    q.t_start_s = 500.0;
    q.t_end_s = 510.0;
    let made = super::tables::holds_of_pose(&replaced, 0);
    assert_eq!(made.len(), 1);
    assert_eq!(super::tables::pose_time_cell(&q, &made), "500.00–510.00");
}

/// The time line's key stands right of the plotting area, so no hold is drawn under it.
#[test]
fn the_time_line_key_is_beside_the_plot() {
    let (_, poses, _) = synthetic();
    let svg = super::plots::timeline_svg(&[], &holds(&poses)).expect("svg");
    for word in ["kept", "merged", "discarded", "held"] {
        let at = svg
            .find(&format!(">\n{word}\n<"))
            .unwrap_or_else(|| panic!("{word} not in the key"));
        let tag = &svg[svg[..at].rfind("<text").expect("a text element")..at];
        let x: f64 = tag
            .split("x=\"")
            .nth(1)
            .and_then(|r| r.split('"').next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no x in {tag}"));
        assert!(x >= 790.0, "{word} drawn at x = {x}, inside the plot");
    }
}
