//! The page in reading order: the head and verdict, the summary table, the tables of
//! [`super::tables`], the pose directions, and — for a calibration — how much it helped and how
//! well it predicts poses it did not see.

use std::fmt::Write as _;
use std::io;

use plotters::style::{RGBColor, BLUE};

use super::plots::{residual_panels_svg, sphere_svg};
use super::tables::{holds_html, parameters_html, poses_html};
use super::{esc, pct, FitOutcome, ReportData, ReportInfo};
use crate::decode::DecodeStats;
use crate::fit::FitResult;
use crate::magnitude::{self, ErrorStats};
use crate::model::STANDARD_GRAVITY;
use crate::pipeline::{CalState, FitEvent};
use crate::poses::{Coverage, PoseSet};

/// What several sections share, computed once from the data: the fit if there is one, the g
/// it used, each pose's up direction (under the calibration, else nominal) and the coverage
/// of the reference directions.
struct Layout<'a> {
    fit: Option<&'a FitResult>,
    event: Option<&'a FitEvent>,
    g: f64,
    dirs: Vec<[f64; 3]>,
    cov: Coverage,
}

impl<'a> Layout<'a> {
    fn of(data: &ReportData<'a>) -> Self {
        let (fit, event) = match data.outcome {
            FitOutcome::Fitted { fit, event } => (Some(fit), Some(event)),
            FitOutcome::Refused { .. } => (None, None),
        };
        let g = fit.map_or(STANDARD_GRAVITY, |f| f.g);
        let dir_of = crate::fit::direction_with(fit.map(|f| &f.params));
        let dirs: Vec<[f64; 3]> = data.poses.iter().map(|p| dir_of(p.mean)).collect();
        let cov =
            PoseSet::from_poses_with(data.pose_cfg.clone(), data.poses.to_vec()).coverage(&dir_of);
        Layout {
            fit,
            event,
            g,
            dirs,
            cov,
        }
    }
}

/// The page as a string (what [`super::write_report`] writes).
pub fn render_report(data: &ReportData, info: &ReportInfo) -> io::Result<String> {
    let layout = Layout::of(data);
    let title = if info.title.is_empty() {
        "accelcal calibration report".to_string()
    } else {
        info.title.clone()
    };
    let mut h = String::new();
    head_html(&mut h, &title);
    verdict_html(&mut h, data, layout.fit);
    summary_html(&mut h, data, info, &layout);
    if let Some(f) = layout.fit {
        parameters_html(&mut h, f);
    }
    poses_html(&mut h, data, &layout.dirs);
    holds_html(&mut h, data)?;
    coverage_html(&mut h, data, &layout)?;
    if let Some(f) = layout.fit {
        let residuals = Residuals::of(data, f, layout.g);
        before_after_html(&mut h, &residuals, layout.g)?;
        held_out_html(&mut h, f, &residuals, layout.g)?;
        rejected_html(&mut h, f);
    }
    let _ = writeln!(h, "</body>\n</html>");
    Ok(h)
}

/// The document's head with its inline style sheet (no external assets), and the heading.
fn head_html(h: &mut String, title: &str) {
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n\
         <style>body{{font-family:sans-serif;font-size:16px;max-width:920px;margin:2em auto;color:#222}}\
         table{{border-collapse:collapse;margin:1em 0}}td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}\
         th{{background:#eee}}td.l,th.l{{text-align:left}}.bad{{color:#b00}}.ok{{color:#070}}\
         .verdict{{font-size:1.25em;font-weight:bold;padding:.6em 1em;border-radius:6px;margin:1em 0}}\
         .verdict.ok{{background:#e3f6e3;color:#075e07}}.verdict.warn{{background:#fff4d6;color:#7a5200}}\
         .verdict.bad{{background:#fde2e2;color:#9b0000}}.note{{color:#7a5200}}</style>\n</head>\n<body>\n",
        esc(title)
    );
    let _ = writeln!(h, "<h1>{}</h1>", esc(title));
}

/// The verdict line, and a note when the poses barely outnumber the parameters.
fn verdict_html(h: &mut String, data: &ReportData, fit: Option<&FitResult>) {
    let (class, text) = verdict(data);
    let _ = writeln!(
        h,
        "<p class=\"verdict {class}\" id=\"verdict\">{}</p>",
        esc(&text)
    );
    if let Some(f) = fit {
        if f.used.len() < 15 {
            let _ = writeln!(
                h,
                "<p class=\"note\" id=\"barely\">only {} poses for 9 parameters ({} degree(s) of freedom): \
                 barely enough; the skew angles are weakly constrained</p>",
                f.used.len(),
                f.used.len().saturating_sub(9)
            );
        }
    }
}

/// The verdict line: its CSS class and text.
fn verdict(data: &ReportData) -> (&'static str, String) {
    match data.outcome {
        FitOutcome::Refused { reason } => ("bad", format!("Refused: no calibration. {reason}")),
        FitOutcome::Fitted { fit, event } => {
            let mut parts = Vec::new();
            let mut class = match event.state {
                CalState::Converged => {
                    parts.push(
                        "Converged: every σ and the held-out error are within their targets"
                            .to_string(),
                    );
                    "ok"
                }
                _ => {
                    parts.push(format!(
                        "Not converged: {} target(s) not met ({})",
                        event.unmet.len(),
                        event.unmet.join("; ")
                    ));
                    "warn"
                }
            };
            match &event.params.verdict {
                Some(v) if v.passed() => parts.push("acceptance: pass".into()),
                Some(v) => {
                    parts.push(format!("acceptance: FAIL ({})", v.describe()));
                    class = "bad";
                }
                None => parts.push("acceptance: no limits given".into()),
            }
            if !fit.converged {
                parts.push("the solver stopped at its iteration cap".into());
            }
            (class, parts.join(" · "))
        }
    }
}

/// One row of the summary table.
fn summary_row(h: &mut String, k: &str, v: &str) {
    let _ = writeln!(
        h,
        "<tr><th class=\"l\">{}</th><td class=\"l\">{}</td></tr>",
        esc(k),
        esc(v)
    );
}

/// Where the data came from and how it was read: source, format, g, poses, the decoder's
/// counters and the program; a row only for what is known.
fn summary_html(h: &mut String, data: &ReportData, info: &ReportInfo, layout: &Layout) {
    let _ = writeln!(h, "<table id=\"summary\">");
    if !info.source.is_empty() {
        summary_row(h, "source", &info.source);
    }
    if !info.format.is_empty() {
        summary_row(h, "format", &info.format);
    }
    summary_row(h, "g", &format!("{} m/s² ({})", layout.g, info.g_source));
    let poses = match layout.fit {
        Some(f) => format!(
            "{} used, {} rejected, {} in the set",
            f.used.len(),
            f.rejected.len(),
            data.poses.len()
        ),
        None => format!("{} in the set", data.poses.len()),
    };
    summary_row(h, "poses", &poses);
    if let Some(s) = &info.stats {
        summary_row(h, "decoding", &decoding_summary(s));
    }
    if !info.generated_by.is_empty() {
        summary_row(h, "generated by", &info.generated_by);
    }
    let _ = writeln!(h, "</table>");
}

/// The decoder's counters on one line, every kind of problem named.
fn decoding_summary(s: &DecodeStats) -> String {
    format!(
        "{} frames, {} skipped lines, {} problems (field count {}, number {}, non-finite {}, overlong {}, checksum {}, garbage bytes {})",
        s.frames, s.skipped_lines, s.errors(), s.bad_field_count, s.bad_number,
        s.non_finite, s.overlong_line, s.bad_checksum, s.garbage_bytes
    )
}

/// The pose directions: how many reference directions are covered, where a pose would help
/// (or that none is needed once converged), and the sphere plot.
fn coverage_html(h: &mut String, data: &ReportData, layout: &Layout) -> io::Result<()> {
    let cov = &layout.cov;
    let covered = cov.covered.len();
    let total = covered + cov.missing.len();
    let _ = writeln!(h, "<h2 id=\"coverage\">Pose directions</h2>");
    let _ = writeln!(
        h,
        "<p>Lambert equal-area projection of the up-direction of each pose (blue ×). Circles: the \
         {total} reference directions (faces, labelled; edges and corners between them); filled \
         green = a pose within {}°, red ring = none. {covered} of {total} covered.</p>",
        data.pose_cfg.cover_deg
    );
    if !cov.missing.is_empty() {
        let names: Vec<&str> = cov.missing.iter().map(|m| m.name.as_str()).collect();
        if layout.event.is_some_and(|e| e.state == CalState::Converged) {
            let _ = writeln!(
                h,
                "<p class=\"ok\" id=\"missing\">The other {} are not needed: every target is met.</p>",
                names.len()
            );
        } else {
            let _ = writeln!(
                h,
                "<p class=\"bad\" id=\"missing\">A pose would help at: {}.</p>",
                esc(&names.join("; "))
            );
        }
    }
    let sphere = sphere_svg(&layout.dirs, cov)?;
    let _ = writeln!(h, "<div class=\"plot\" id=\"sphere\">{sphere}</div>");
    Ok(())
}

/// `|a| − g` of every pose before and after the calibration, and which poses the fit rejected.
struct Residuals {
    before: Vec<f64>,
    after: Vec<f64>,
    rejected: Vec<usize>,
}

impl Residuals {
    fn of(data: &ReportData, f: &FitResult, g: f64) -> Self {
        Residuals {
            rejected: f.rejected.iter().map(|r| r.pose).collect(),
            before: magnitude::before(data.poses, g),
            after: magnitude::after(&f.params, data.poses, g),
        }
    }
}

/// Before and after, their RMS and one panel each.
fn before_after_html(h: &mut String, r: &Residuals, g: f64) -> io::Result<()> {
    let (b, a) = (ErrorStats::of(&r.before), ErrorStats::of(&r.after));
    let _ = writeln!(
        h,
        "<h2 id=\"before-after\">|a| − g per pose, before and after</h2>"
    );
    if let (Some(b), Some(a)) = (b, a) {
        let _ = writeln!(
            h,
            "<p>RMS before {:.3e} m/s² ({} of g), after {:.3e} m/s² ({} of g). “Before” \
             removes only the nominal zero (mid-scale for unsigned counts, else zero) and \
             scales all poses by one factor so that their mean reads g: the datasheet view. \
             Red × = rejected pose.</p>",
            b.rms,
            pct(b.rms / g),
            a.rms,
            pct(a.rms / g)
        );
    }
    let resid = residual_panels_svg(
        &[
            (
                "before: nominal zero, one common scale",
                &r.before,
                RGBColor(230, 120, 20),
            ),
            ("after: the nine-parameter calibration", &r.after, BLUE),
        ],
        &r.rejected,
        &[],
        "|a| − g (m/s²)",
    )?;
    let _ = writeln!(h, "<div class=\"plot\" id=\"residuals\">{resid}</div>");
    Ok(())
}

/// The in-sample error per pose beside the k-fold held-out RMS and max.
fn held_out_html(h: &mut String, f: &FitResult, r: &Residuals, g: f64) -> io::Result<()> {
    let in_sample_pct: Vec<f64> = r.after.iter().map(|v| 100.0 * v.abs() / g).collect();
    let held = residual_panels_svg(
        &[(
            "in sample, per pose, with the k-fold held-out error",
            &in_sample_pct,
            BLUE,
        )],
        &r.rejected,
        &[
            (100.0 * f.holdout.rms, "held-out RMS", RGBColor(0, 150, 0)),
            (100.0 * f.holdout.max, "held-out max", RGBColor(200, 0, 160)),
        ],
        "| |a| − g | (% of g)",
    )?;
    let _ = writeln!(h, "<h2 id=\"held-out\">Held-out error</h2>");
    let _ = writeln!(
        h,
        "<p>Each fold is fitted without some poses and checked on them: RMS {} and max {} of \
         g. Held-out far above in-sample means the fit is following noise.</p>",
        pct(f.holdout.rms),
        pct(f.holdout.max)
    );
    let _ = writeln!(h, "<div class=\"plot\" id=\"holdout\">{held}</div>");
    Ok(())
}

/// The rejected poses and why, when there are any.
fn rejected_html(h: &mut String, f: &FitResult) {
    if f.rejected.is_empty() {
        return;
    }
    let _ = writeln!(h, "<h3>Rejected poses</h3><ul>");
    for r in &f.rejected {
        let _ = writeln!(h, "<li>pose {}: {}</li>", r.pose, esc(&r.reason));
    }
    let _ = writeln!(h, "</ul>");
}
