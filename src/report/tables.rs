//! The report's tables: the parameters in raw and physical units with the fit's quality
//! figures, every pose of the set, and the holds that did not become a pose.

use std::fmt::Write as _;
use std::io;

use super::plots::timeline_svg;
use super::{esc, pct, FitOutcome, ReportData};
use crate::fit::FitResult;
use crate::magnitude;
use crate::model::{Params, STANDARD_GRAVITY};
use crate::pose::Pose;
use crate::poses::{describe_direction, MergeHow};
use crate::timeline::{Hold, HoldOutcome};

/// A figure in m/s² with mg beside it.
fn ms2_mg(v: f64, prec: usize) -> String {
    format!("{v:.prec$e} m/s² ({:.3} mg)", v / STANDARD_GRAVITY * 1000.0)
}

/// The parameters section: the nine parameters, the matrix they make, and how well the fit
/// explains the poses.
pub(super) fn parameters_html(h: &mut String, fit: &FitResult) {
    let _ = writeln!(h, "<h2 id=\"parameters\">Parameters</h2>");
    let _ = writeln!(
        h,
        "<p>a = M·(raw − s), M = E<sup>−T</sup>·diag(1/b). Raw values in the sensor's own units \
         (offsets in raw units, scales in raw units per m/s²); the physical column gives the same \
         figure in m/s², mg (1 mg = 9.80665e-3 m/s²) or degrees.</p>"
    );
    parameter_table(h, fit);
    matrix_table(h, fit);
    fit_quality_table(h, fit);
}

/// One row per parameter: raw value and σ, and the same in physical units.
fn parameter_table(h: &mut String, fit: &FitResult) {
    let _ = writeln!(
        h,
        "<table>\n<tr><th class=\"l\">parameter</th><th>raw value</th><th>raw 1σ</th>\
         <th>physical</th><th>physical 1σ</th></tr>"
    );
    for (k, name) in Params::NAMES.iter().enumerate() {
        let [v, s, pv, ps] = parameter_cells(fit, k);
        let _ = writeln!(
            h,
            "<tr><td class=\"l\">{name}</td><td>{v}</td><td>{s}</td><td>{pv}</td><td>{ps}</td></tr>"
        );
    }
    let _ = writeln!(h, "</table>");
}

/// The cells of parameter `k`: raw value, raw σ, physical value, physical σ. Offsets (0–2)
/// become m/s² through their axis' scale, scales (3–5) raw units per g, angles (6–8) their
/// distance from 90° (in degrees and in σ).
fn parameter_cells(fit: &FitResult, k: usize) -> [String; 4] {
    let p = fit.params.to_array();
    match k {
        0..=2 => {
            let b = fit.params.scale[k];
            [
                format!("{:.6e}", p[k]),
                format!("{:.2e}", fit.sigma[k]),
                ms2_mg(p[k] / b, 4),
                ms2_mg(fit.sigma[k] / b.abs(), 2),
            ]
        }
        3..=5 => [
            format!("{:.6e}", p[k]),
            format!("{:.2e}", fit.sigma[k]),
            format!("{:.6e} raw per g", p[k] * STANDARD_GRAVITY),
            format!("{:.1} ppm", 1e6 * fit.sigma[k] / p[k].abs()),
        ],
        _ => [
            format!("{:.4}°", p[k].to_degrees()),
            format!("{:.4}°", fit.sigma[k].to_degrees()),
            format!("{:+.4}° from 90°", p[k].to_degrees() - 90.0),
            format!("{:.1} σ from 90°", fit.skew_z[k - 6]),
        ],
    }
}

/// M, the matrix the parameters make, when they make one.
fn matrix_table(h: &mut String, fit: &FitResult) {
    let Ok(m) = fit.params.matrix() else {
        return;
    };
    let _ = writeln!(
        h,
        "<table><tr><th class=\"l\" colspan=\"3\">M (m/s² per raw unit)</th></tr>"
    );
    for i in 0..3 {
        let _ = writeln!(
            h,
            "<tr><td>{:.6e}</td><td>{:.6e}</td><td>{:.6e}</td></tr>",
            m[(i, 0)],
            m[(i, 1)],
            m[(i, 2)]
        );
    }
    let _ = writeln!(h, "</table>");
}

/// The fit's residuals, in and out of sample, χ² and whether the skew angles matter.
fn fit_quality_table(h: &mut String, fit: &FitResult) {
    let g = fit.g;
    let _ = writeln!(h, "<table>");
    let q = |h: &mut String, k: &str, v: String| {
        let _ = writeln!(h, "<tr><th class=\"l\">{}</th><td>{}</td></tr>", esc(k), v);
    };
    q(
        h,
        "RMS |a| − g (nine parameters)",
        format!(
            "{:.3e} m/s² ({} of g)",
            fit.rms_residual,
            pct(fit.rms_residual / g)
        ),
    );
    q(
        h,
        "RMS |a| − g (six parameters, axes at 90°)",
        format!(
            "{:.3e} m/s² ({} of g)",
            fit.six_param_rms_residual,
            pct(fit.six_param_rms_residual / g)
        ),
    );
    q(
        h,
        "largest |a| − g in sample",
        format!("{} of g", pct(fit.max_relative_error)),
    );
    q(
        h,
        "held-out error, RMS / max",
        format!("{} / {} of g", pct(fit.holdout.rms), pct(fit.holdout.max)),
    );
    q(h, "reduced χ²", format!("{:.3}", fit.reduced_chi2));
    q(
        h,
        "skew significant (some |angle − 90°| > 3σ)",
        if fit.skew_significant {
            "yes: the nine-parameter model is needed".into()
        } else {
            "no: six parameters would do".into()
        },
    );
    let _ = writeln!(h, "</table>");
}

/// The holds whose samples make pose `i`, in stream order: the hold that added it and those
/// averaged into it since (a hold that replaced it starts the list again; one it outlived adds
/// nothing).
pub(super) fn holds_of_pose(holds: &[Hold], i: usize) -> Vec<&Hold> {
    let mut made = Vec::new();
    for h in holds.iter().filter(|h| h.index == Some(i)) {
        let how = h.reason.as_deref();
        match h.outcome {
            HoldOutcome::Added => made = vec![h],
            HoldOutcome::Merged if how == Some(MergeHow::ReplacedByNew.reason()) => made = vec![h],
            HoldOutcome::Merged if how == Some(MergeHow::Averaged.reason()) => made.push(h),
            _ => {}
        }
    }
    made
}

/// A pose's stream time: its span, or, when holds apart in time were averaged into it, those
/// holds (a span of 1.32–413.62 s would read as one hold of seven minutes).
pub(super) fn pose_time_cell(p: &Pose, made: &[&Hold]) -> String {
    if made.len() <= 1 {
        return format!("{:.2}–{:.2}", p.t_start_s, p.t_end_s);
    }
    let spans: Vec<String> = made
        .iter()
        .map(|h| format!("{:.2}–{:.2}", h.start_s, h.end_s))
        .collect();
    let shown = match spans.as_slice() {
        [first, .., last] if spans.len() > 3 => format!("{first}, …, {last}"),
        _ => spans.join(", "),
    };
    format!("{shown}<br><small>{} holds averaged</small>", made.len())
}

/// Every pose of the set: its time, samples, up direction, `|a| − g` before and after, and
/// whether the fit used it.
pub(super) fn poses_html(h: &mut String, data: &ReportData, dirs: &[[f64; 3]]) {
    let fitted = match data.outcome {
        FitOutcome::Fitted { fit, .. } => Some(fit),
        FitOutcome::Refused { .. } => None,
    };
    let g = fitted.map_or(STANDARD_GRAVITY, |f| f.g);
    let before = magnitude::before(data.poses, g);
    let after = fitted.map(|f| magnitude::after(&f.params, data.poses, g));
    let _ = writeln!(h, "<h2 id=\"poses\">Poses</h2>");
    let _ = writeln!(
        h,
        "<p>Every pose of the set: its span of stream time, samples, the direction that pointed \
         up ({}), and |a| − g before and after calibration.</p>",
        if fitted.is_some() {
            "under the calibration"
        } else {
            "nominal: no calibration"
        }
    );
    let _ = writeln!(
        h,
        "<table id=\"pose-table\">\n<tr><th>#</th><th>time (s)</th><th>samples</th>\
         <th class=\"l\">up</th><th>before (m/s²)</th><th>after (m/s²)</th><th>after (% of g)</th>\
         <th class=\"l\">used</th></tr>"
    );
    for (i, p) in data.poses.iter().enumerate() {
        let used = match fitted {
            None => "—".to_string(),
            Some(f) => match f.rejected.iter().find(|r| r.pose == i) {
                Some(r) => format!("<span class=\"bad\">rejected: {}</span>", esc(&r.reason)),
                None => "yes".into(),
            },
        };
        let (a, ap) = match &after {
            Some(v) => (format!("{:+.3e}", v[i]), pct(v[i] / g)),
            None => ("—".into(), "—".into()),
        };
        let _ = writeln!(
            h,
            "<tr><td>{i}</td><td>{}</td><td>{}</td><td class=\"l\">{}</td><td>{:+.3e}</td>\
             <td>{a}</td><td>{ap}</td><td class=\"l\">{used}</td></tr>",
            pose_time_cell(p, &holds_of_pose(data.holds, i)),
            p.n,
            esc(&describe_direction(dirs[i])),
            before[i]
        );
    }
    let _ = writeln!(h, "</table>");
}

/// The stream section: the holds counted by outcome, the timeline plot, and a table of the
/// holds that did not become a new pose, with why.
pub(super) fn holds_html(h: &mut String, data: &ReportData) -> io::Result<()> {
    let count = |o| data.holds.iter().filter(|x| x.outcome == o).count();
    let _ = writeln!(h, "<h2 id=\"timeline\">The stream and its holds</h2>");
    let _ = writeln!(
        h,
        "<p>{} holds: {} kept as new poses (green), {} merged into a pose (blue), {} discarded \
         (red), {} held as not fitting the calibration so far (orange). The line is the range \
         of |raw| over the stream.</p>",
        data.holds.len(),
        count(HoldOutcome::Added),
        count(HoldOutcome::Merged),
        count(HoldOutcome::Discarded),
        count(HoldOutcome::Held)
    );
    let svg = timeline_svg(data.trace, data.holds)?;
    let _ = writeln!(h, "<div class=\"plot\" id=\"timeline-plot\">{svg}</div>");
    let notable: Vec<&Hold> = data
        .holds
        .iter()
        .filter(|x| x.outcome != HoldOutcome::Added)
        .collect();
    if !notable.is_empty() {
        let _ = writeln!(
            h,
            "<table id=\"hold-table\"><tr><th>time (s)</th><th class=\"l\">outcome</th>\
             <th class=\"l\">why</th></tr>"
        );
        for x in notable {
            let _ = writeln!(
                h,
                "<tr><td>{:.2}–{:.2}</td><td class=\"l\">{}</td><td class=\"l\">{}</td></tr>",
                x.start_s,
                x.end_s,
                x.outcome.as_str(),
                esc(x.reason.as_deref().unwrap_or(""))
            );
        }
        let _ = writeln!(h, "</table>");
    }
    Ok(())
}
