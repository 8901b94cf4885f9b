//! A one-page HTML report of a calibration — or of a log that could not be calibrated: the
//! verdict first, then the parameters in raw and physical units, every pose, the stream with
//! its holds, where the poses were, how much the calibration helped and how well it predicts
//! poses it did not see.
//!
//! Every figure on the page is computed by the core (`magnitude`, `poses` coverage and
//! direction names, `timeline`, the fit and its event); this module only lays them out. The
//! page is self-contained (inline SVG, inline CSS, no scripts, no external assets) so it can be
//! mailed or opened on a lab machine without network. The plots are SVG from `plotters`
//! without a font backend: text is emitted as `<text>` and the browser lays it out.

use std::fmt::Write as _;
use std::io;
use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::decode::{DecodeStats, FormatSpec};
use crate::fit::FitResult;
use crate::magnitude::{self, ErrorStats};
use crate::model::{Params, STANDARD_GRAVITY};
use crate::pipeline::{CalState, FitEvent, TimeWindow};
use crate::pose::Pose;
use crate::poses::{describe_direction, Coverage, PoseSet, PoseSetConfig};
use crate::timeline::{Hold, HoldOutcome, MagnitudeTrace, TracePoint};

/// Context the core does not know.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReportInfo {
    /// Page heading; "accelcal calibration report" when empty.
    pub title: String,
    /// The log file or device the poses came from.
    pub source: String,
    /// The detected/declared format in words (`Detected::description`).
    pub format: String,
    /// Where `g` came from.
    pub g_source: String,
    /// The decoder's counters.
    pub stats: Option<DecodeStats>,
    /// Program and version, e.g. "accelcal 0.1.0".
    pub generated_by: String,
}

/// How the run ended.
#[derive(Debug, Clone, Copy)]
pub enum FitOutcome<'a> {
    /// A calibration was published.
    Fitted {
        /// The fit.
        fit: &'a FitResult,
        /// The event that published it (state, unmet targets, acceptance verdict).
        event: &'a FitEvent,
    },
    /// No calibration: why, in the core's words.
    Refused {
        /// The refusal.
        reason: &'a str,
    },
}

/// Everything the page shows, as the core computed it.
#[derive(Debug, Clone, Copy)]
pub struct ReportData<'a> {
    /// Fitted or refused.
    pub outcome: FitOutcome<'a>,
    /// The pose set (`fit.used` and `fit.rejected` index into it).
    pub poses: &'a [Pose],
    /// The pose set's angles (coverage).
    pub pose_cfg: &'a PoseSetConfig,
    /// Every hold of the stream and what became of it.
    pub holds: &'a [Hold],
    /// `|raw|` over the stream.
    pub trace: &'a [TracePoint],
}

/// Writes `dir/index.html` (creating `dir`) and returns its path.
pub fn write_report(dir: &Path, data: &ReportData, info: &ReportInfo) -> io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let html = render_report(data, info)?;
    let path = dir.join("index.html");
    std::fs::write(&path, html)?;
    Ok(path)
}

/// `|raw|` of the files as the core's decoder reads them (a second pass, so `fit` keeps its
/// constant memory without `--report`), within the time window.
pub fn trace_files(
    files: &[PathBuf],
    spec: &FormatSpec,
    window: TimeWindow,
) -> io::Result<MagnitudeTrace> {
    let mut trace = MagnitudeTrace::new(600);
    for path in files {
        crate::log_format::for_each_frame(path, spec, window, |fr| trace.push(fr))?;
    }
    Ok(trace)
}

fn plot_err<E: std::fmt::Display>(e: E) -> io::Error {
    io::Error::other(format!("plot: {e}"))
}

/// Percent of g, the CLI's style: `0.0124 %`.
fn pct(rel: f64) -> String {
    if rel.is_finite() {
        format!("{:.4} %", 100.0 * rel)
    } else {
        "not computed".into()
    }
}

fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            _ => o.push(c),
        }
    }
    o
}

/// Equal-area projection of one hemisphere (centred on +z or −z), radius √2 at the rim.
fn lambert(d: [f64; 3], upper: bool) -> (f64, f64) {
    let z = if upper { d[2] } else { -d[2] };
    let k = (2.0 / (1.0 + z).max(1e-12)).sqrt();
    (d[0] * k, d[1] * k)
}

const FONT: &str = "sans-serif";

fn sphere_svg(dirs: &[[f64; 3]], cov: &Coverage) -> io::Result<String> {
    let refs: Vec<([f64; 3], &str, bool)> = cov
        .covered
        .iter()
        .map(|r| (r.dir, r.name.as_str(), true))
        .chain(cov.missing.iter().map(|r| (r.dir, r.name.as_str(), false)))
        .collect();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 470)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let (left, right) = root.split_horizontally(450);
        for (area, upper) in [(left, true), (right, false)] {
            let title = if upper {
                "upper half (z ≥ 0), seen from +Z"
            } else {
                "lower half (z < 0), seen through the sphere"
            };
            let mut chart = ChartBuilder::on(&area)
                .caption(title, (FONT, 18))
                .margin(14)
                .build_cartesian_2d(-1.6f64..1.6f64, -1.6f64..1.6f64)
                .map_err(plot_err)?;
            let rim = (0..=120).map(|i| {
                let a = i as f64 / 120.0 * std::f64::consts::TAU;
                (
                    std::f64::consts::SQRT_2 * a.cos(),
                    std::f64::consts::SQRT_2 * a.sin(),
                )
            });
            chart
                .draw_series(LineSeries::new(rim, BLACK.stroke_width(1)))
                .map_err(plot_err)?;
            let on_side = |d: &[f64; 3]| if upper { d[2] >= -1e-9 } else { d[2] < -1e-9 };
            chart
                .draw_series(refs.iter().filter(|r| on_side(&r.0)).map(|(d, _, hit)| {
                    let style = if *hit {
                        RGBColor(40, 160, 60).mix(0.85).filled()
                    } else {
                        RED.stroke_width(3)
                    };
                    Circle::new(lambert(*d, upper), 9, style)
                }))
                .map_err(plot_err)?;
            // Faces carry their names ("+X up"); edges and corners are the circles between.
            chart
                .draw_series(
                    refs.iter()
                        .filter(|r| on_side(&r.0) && r.0.iter().filter(|c| **c != 0.0).count() == 1)
                        .map(|(d, name, _)| {
                            let (x, y) = lambert(*d, upper);
                            Text::new(name.to_string(), (x + 0.09, y + 0.12), (FONT, 17))
                        }),
                )
                .map_err(plot_err)?;
            chart
                .draw_series(
                    dirs.iter()
                        .filter(|d| on_side(d))
                        .map(|d| Cross::new(lambert(*d, upper), 6, BLUE.stroke_width(2))),
                )
                .map_err(plot_err)?;
        }
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

/// A y range that holds every finite value with a margin (and something sane when none is).
fn y_range(vals: &[f64]) -> (f64, f64) {
    let fin: Vec<f64> = vals.iter().copied().filter(|v| v.is_finite()).collect();
    let lo = fin.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = fin.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !(lo.is_finite() && hi.is_finite()) {
        return (-1.0, 1.0);
    }
    let span = (hi - lo).max(hi.abs().max(lo.abs()) * 0.1).max(1e-12);
    (lo - 0.1 * span, hi + 0.1 * span)
}

fn hold_colour(o: HoldOutcome) -> RGBColor {
    match o {
        HoldOutcome::Added => RGBColor(40, 160, 60),
        HoldOutcome::Merged => RGBColor(40, 110, 220),
        HoldOutcome::Discarded => RGBColor(220, 40, 40),
        HoldOutcome::Held => RGBColor(230, 150, 20),
    }
}

/// `|raw|` over time, the holds shaded by what became of them.
fn timeline_svg(trace: &[TracePoint], holds: &[Hold]) -> io::Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 330)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let ts = trace
            .iter()
            .map(|p| p.t_s)
            .chain(holds.iter().flat_map(|h| [h.start_s, h.end_s]));
        let (t0, t1) = ts.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| {
            (a.min(t), b.max(t))
        });
        let (t0, t1) = if t0.is_finite() && t1 > t0 {
            (t0, t1)
        } else {
            (0.0, 1.0)
        };
        let vals: Vec<f64> = trace.iter().flat_map(|p| [p.min, p.max]).collect();
        let (lo, hi) = y_range(&vals);
        // Decimals enough to tell the axis labels apart, and no more.
        let decimals = (2.0 - (hi - lo).log10().floor()).clamp(0.0, 6.0) as usize;
        // A hold shorter than a pixel or two (a discarded flicker) still shows as a bar.
        let min_w = (t1 - t0) / 400.0;
        let mut chart = ChartBuilder::on(&root)
            .caption("|raw| over the stream, holds shaded", (FONT, 18))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(95)
            .build_cartesian_2d(t0..t1, lo..hi)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc("stream time (s)")
            .y_desc("|raw| (raw units)")
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 16))
            .y_label_formatter(&|v| format!("{v:.decimals$}"))
            .draw()
            .map_err(plot_err)?;
        for o in [
            HoldOutcome::Added,
            HoldOutcome::Merged,
            HoldOutcome::Discarded,
            HoldOutcome::Held,
        ] {
            let c = hold_colour(o);
            chart
                .draw_series(holds.iter().filter(|h| h.outcome == o).map(|h| {
                    let alpha = if o == HoldOutcome::Discarded {
                        0.6
                    } else {
                        0.25
                    };
                    let end = h.end_s.max(h.start_s + min_w);
                    Rectangle::new([(h.start_s, lo), (end, hi)], c.mix(alpha).filled())
                }))
                .map_err(plot_err)?
                .label(o.as_str())
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 6), (x + 16, y + 6)], c.mix(0.5).filled())
                });
        }
        chart
            .draw_series(LineSeries::new(
                trace.iter().map(|p| (p.t_s, p.max)),
                BLACK.stroke_width(1),
            ))
            .map_err(plot_err)?;
        chart
            .draw_series(LineSeries::new(
                trace.iter().map(|p| (p.t_s, p.min)),
                BLACK.stroke_width(1),
            ))
            .map_err(plot_err)?;
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FONT, 15))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

/// Points per pose index, one panel per series (before and after differ by orders of
/// magnitude, so a shared axis would flatten "after" to a line).
fn residual_panels_svg(
    panels: &[(&str, &[f64], RGBColor)],
    rejected: &[usize],
    hlines: &[(f64, &str, RGBColor)],
    y_label: &str,
) -> io::Result<String> {
    let mut svg = String::new();
    {
        let h = 260 * panels.len() as u32;
        let root = SVGBackend::with_string(&mut svg, (900, h.max(260))).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let areas = root.split_evenly((panels.len().max(1), 1));
        for (area, (title, vals, colour)) in areas.iter().zip(panels) {
            let n = vals.len().max(1) as f64;
            let mut all: Vec<f64> = vals.to_vec();
            all.extend(hlines.iter().map(|h| h.0));
            all.push(0.0);
            let (lo, hi) = y_range(&all);
            let mut chart = ChartBuilder::on(area)
                .caption(*title, (FONT, 18))
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(90)
                .build_cartesian_2d(-0.5f64..n - 0.5, lo..hi)
                .map_err(plot_err)?;
            chart
                .configure_mesh()
                .x_desc("pose")
                .y_desc(y_label)
                .label_style((FONT, 15))
                .axis_desc_style((FONT, 16))
                .y_label_formatter(&|v| format!("{v:.2e}"))
                .x_label_formatter(&|v| format!("{v:.0}"))
                .draw()
                .map_err(plot_err)?;
            chart
                .draw_series(LineSeries::new(
                    [(-0.5, 0.0), (n - 0.5, 0.0)],
                    BLACK.stroke_width(1),
                ))
                .map_err(plot_err)?;
            for (y, label, c) in hlines {
                chart
                    .draw_series(LineSeries::new(
                        [(-0.5, *y), (n - 0.5, *y)],
                        c.stroke_width(2),
                    ))
                    .map_err(plot_err)?
                    .label(*label)
                    .legend(move |(x, yy)| PathElement::new([(x, yy), (x + 16, yy)], *c));
            }
            let finite = vals
                .iter()
                .enumerate()
                .filter(|(_, v)| v.is_finite())
                .map(|(i, v)| (i as f64, *v));
            let c = *colour;
            chart
                .draw_series(
                    finite
                        .clone()
                        .filter(|(i, _)| !rejected.contains(&(*i as usize)))
                        .map(move |p| Circle::new(p, 5, c.filled())),
                )
                .map_err(plot_err)?;
            chart
                .draw_series(
                    finite
                        .filter(|(i, _)| rejected.contains(&(*i as usize)))
                        .map(|p| Cross::new(p, 7, RED.stroke_width(2))),
                )
                .map_err(plot_err)?;
            if !hlines.is_empty() {
                chart
                    .configure_series_labels()
                    .position(SeriesLabelPosition::UpperLeft)
                    .label_font((FONT, 15))
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .draw()
                    .map_err(plot_err)?;
            }
        }
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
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

/// A figure in m/s² with mg beside it.
fn ms2_mg(v: f64, prec: usize) -> String {
    format!("{v:.prec$e} m/s² ({:.3} mg)", v / STANDARD_GRAVITY * 1000.0)
}

fn parameters_html(h: &mut String, fit: &FitResult) {
    let _ = writeln!(h, "<h2 id=\"parameters\">Parameters</h2>");
    let _ = writeln!(
        h,
        "<p>a = M·(raw − s), M = E<sup>−T</sup>·diag(1/b). Raw values in the sensor's own units \
         (offsets in raw units, scales in raw units per m/s²); the physical column gives the same \
         figure in m/s², mg (1 mg = 9.80665e-3 m/s²) or degrees.</p>"
    );
    let _ = writeln!(
        h,
        "<table>\n<tr><th class=\"l\">parameter</th><th>raw value</th><th>raw 1σ</th>\
         <th>physical</th><th>physical 1σ</th></tr>"
    );
    let p = fit.params.to_array();
    for (k, name) in Params::NAMES.iter().enumerate() {
        let (v, s, pv, ps) = match k {
            0..=2 => {
                let b = fit.params.scale[k];
                (
                    format!("{:.6e}", p[k]),
                    format!("{:.2e}", fit.sigma[k]),
                    ms2_mg(p[k] / b, 4),
                    ms2_mg(fit.sigma[k] / b.abs(), 2),
                )
            }
            3..=5 => (
                format!("{:.6e}", p[k]),
                format!("{:.2e}", fit.sigma[k]),
                format!("{:.6e} raw per g", p[k] * STANDARD_GRAVITY),
                format!("{:.1} ppm", 1e6 * fit.sigma[k] / p[k].abs()),
            ),
            _ => (
                format!("{:.4}°", p[k].to_degrees()),
                format!("{:.4}°", fit.sigma[k].to_degrees()),
                format!("{:+.4}° from 90°", p[k].to_degrees() - 90.0),
                format!("{:.1} σ from 90°", fit.skew_z[k - 6]),
            ),
        };
        let _ = writeln!(
            h,
            "<tr><td class=\"l\">{name}</td><td>{v}</td><td>{s}</td><td>{pv}</td><td>{ps}</td></tr>"
        );
    }
    let _ = writeln!(h, "</table>");
    if let Ok(m) = fit.params.matrix() {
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

fn poses_html(h: &mut String, data: &ReportData, dirs: &[[f64; 3]]) {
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
            "<tr><td>{i}</td><td>{:.2}–{:.2}</td><td>{}</td><td class=\"l\">{}</td><td>{:+.3e}</td>\
             <td>{a}</td><td>{ap}</td><td class=\"l\">{used}</td></tr>",
            p.t_start_s,
            p.t_end_s,
            p.n,
            esc(&describe_direction(dirs[i])),
            before[i]
        );
    }
    let _ = writeln!(h, "</table>");
}

fn holds_html(h: &mut String, data: &ReportData) -> io::Result<()> {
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

/// The page as a string (what [`write_report`] writes).
pub fn render_report(data: &ReportData, info: &ReportInfo) -> io::Result<String> {
    let (fit, event) = match data.outcome {
        FitOutcome::Fitted { fit, event } => (Some(fit), Some(event)),
        FitOutcome::Refused { .. } => (None, None),
    };
    let g = fit.map_or(STANDARD_GRAVITY, |f| f.g);
    let dir_of = crate::fit::direction_with(fit.map(|f| &f.params));
    let dirs: Vec<[f64; 3]> = data.poses.iter().map(|p| dir_of(p.mean)).collect();
    let cov =
        PoseSet::from_poses_with(data.pose_cfg.clone(), data.poses.to_vec()).coverage(&dir_of);

    let title = if info.title.is_empty() {
        "accelcal calibration report".to_string()
    } else {
        info.title.clone()
    };
    let mut h = String::new();
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n\
         <style>body{{font-family:sans-serif;font-size:16px;max-width:920px;margin:2em auto;color:#222}}\
         table{{border-collapse:collapse;margin:1em 0}}td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}\
         th{{background:#eee}}td.l,th.l{{text-align:left}}.bad{{color:#b00}}.ok{{color:#070}}\
         .verdict{{font-size:1.25em;font-weight:bold;padding:.6em 1em;border-radius:6px;margin:1em 0}}\
         .verdict.ok{{background:#e3f6e3;color:#075e07}}.verdict.warn{{background:#fff4d6;color:#7a5200}}\
         .verdict.bad{{background:#fde2e2;color:#9b0000}}.note{{color:#7a5200}}</style>\n</head>\n<body>\n",
        esc(&title)
    );
    let _ = writeln!(h, "<h1>{}</h1>", esc(&title));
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

    let _ = writeln!(h, "<table id=\"summary\">");
    let row = |h: &mut String, k: &str, v: &str| {
        let _ = writeln!(
            h,
            "<tr><th class=\"l\">{}</th><td class=\"l\">{}</td></tr>",
            esc(k),
            esc(v)
        );
    };
    if !info.source.is_empty() {
        row(&mut h, "source", &info.source);
    }
    if !info.format.is_empty() {
        row(&mut h, "format", &info.format);
    }
    row(&mut h, "g", &format!("{g} m/s² ({})", info.g_source));
    let poses = match fit {
        Some(f) => format!(
            "{} used, {} rejected, {} in the set",
            f.used.len(),
            f.rejected.len(),
            data.poses.len()
        ),
        None => format!("{} in the set", data.poses.len()),
    };
    row(&mut h, "poses", &poses);
    if let Some(s) = &info.stats {
        row(
            &mut h,
            "decoding",
            &format!(
                "{} frames, {} skipped lines, {} problems (field count {}, number {}, non-finite {}, overlong {}, checksum {}, garbage bytes {})",
                s.frames, s.skipped_lines, s.errors(), s.bad_field_count, s.bad_number,
                s.non_finite, s.overlong_line, s.bad_checksum, s.garbage_bytes
            ),
        );
    }
    if !info.generated_by.is_empty() {
        row(&mut h, "generated by", &info.generated_by);
    }
    let _ = writeln!(h, "</table>");

    if let Some(f) = fit {
        parameters_html(&mut h, f);
    }
    poses_html(&mut h, data, &dirs);
    holds_html(&mut h, data)?;

    // Coverage.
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
        if event.is_some_and(|e| e.state == CalState::Converged) {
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
    let sphere = sphere_svg(&dirs, &cov)?;
    let _ = writeln!(h, "<div class=\"plot\" id=\"sphere\">{sphere}</div>");

    if let Some(f) = fit {
        let rejected: Vec<usize> = f.rejected.iter().map(|r| r.pose).collect();
        let before = magnitude::before(data.poses, g);
        let after = magnitude::after(&f.params, data.poses, g);
        let (b, a) = (ErrorStats::of(&before), ErrorStats::of(&after));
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
                    &before,
                    RGBColor(230, 120, 20),
                ),
                ("after: the nine-parameter calibration", &after, BLUE),
            ],
            &rejected,
            &[],
            "|a| − g (m/s²)",
        )?;
        let _ = writeln!(h, "<div class=\"plot\" id=\"residuals\">{resid}</div>");

        let in_sample_pct: Vec<f64> = after.iter().map(|r| 100.0 * r.abs() / g).collect();
        let held = residual_panels_svg(
            &[(
                "in sample, per pose, with the k-fold held-out error",
                &in_sample_pct,
                BLUE,
            )],
            &rejected,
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
        if !f.rejected.is_empty() {
            let _ = writeln!(h, "<h3>Rejected poses</h3><ul>");
            for r in &f.rejected {
                let _ = writeln!(h, "<li>pose {}: {}</li>", r.pose, esc(&r.reason));
            }
            let _ = writeln!(h, "</ul>");
        }
    }
    let _ = writeln!(h, "</body>\n</html>");
    Ok(h)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::tests::synthetic;
    use crate::pipeline::FitEvent;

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
        assert!(
            html.contains("only 12 poses for 9 parameters (3 degree(s) of freedom): barely enough")
        );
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
}
