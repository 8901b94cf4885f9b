//! The report's figures as inline SVG: the pose directions on two equal-area hemispheres, the
//! stream's `|raw|` with its holds shaded, and the per-pose residual panels.
//!
//! `plotters` runs without a font backend: text is emitted as `<text>` and the browser lays it
//! out, so the page needs no font files.

use std::io;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::poses::Coverage;
use crate::timeline::{Hold, HoldOutcome, TracePoint};

const FONT: &str = "sans-serif";

/// A chart with `f64` axes drawn into an SVG string: every plot of the page is one.
type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn plot_err<E: std::fmt::Display>(e: E) -> io::Error {
    io::Error::other(format!("plot: {e}"))
}

/// Equal-area projection of one hemisphere (centred on +z or −z), radius √2 at the rim.
fn lambert(d: [f64; 3], upper: bool) -> (f64, f64) {
    let z = if upper { d[2] } else { -d[2] };
    let k = (2.0 / (1.0 + z).max(1e-12)).sqrt();
    (d[0] * k, d[1] * k)
}

/// The series' legend box, in the same style on every plot; `position` keeps it off the data.
fn draw_legend<'a, 'b: 'a>(
    chart: &mut Chart<'a, 'b>,
    position: SeriesLabelPosition,
) -> io::Result<()> {
    chart
        .configure_series_labels()
        .position(position)
        .label_font((FONT, 15))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(plot_err)
}

/// The pose directions (blue ×) and the reference directions (filled green when covered,
/// red ring when not), the upper hemisphere beside the lower.
pub(super) fn sphere_svg(dirs: &[[f64; 3]], cov: &Coverage) -> io::Result<String> {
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
            draw_hemisphere(&mut chart, upper, &refs, dirs)?;
        }
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

/// One hemisphere of [`sphere_svg`]: its rim, the reference circles with the faces' names,
/// and the poses on that side.
fn draw_hemisphere(
    chart: &mut Chart<'_, '_>,
    upper: bool,
    refs: &[([f64; 3], &str, bool)],
    dirs: &[[f64; 3]],
) -> io::Result<()> {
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
    Ok(())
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

/// The stream time the timeline spans: every trace point and every hold, or 0–1 s when they
/// give no span (nothing to show still draws axes).
fn time_span(trace: &[TracePoint], holds: &[Hold]) -> (f64, f64) {
    let ts = trace
        .iter()
        .map(|p| p.t_s)
        .chain(holds.iter().flat_map(|h| [h.start_s, h.end_s]));
    let (t0, t1) = ts.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| {
        (a.min(t), b.max(t))
    });
    if t0.is_finite() && t1 > t0 {
        (t0, t1)
    } else {
        (0.0, 1.0)
    }
}

/// `|raw|` over time, the holds shaded by what became of them.
pub(super) fn timeline_svg(trace: &[TracePoint], holds: &[Hold]) -> io::Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 330)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        // The legend beside the plot, not on it: every part of the stream may hold data.
        let (root, side) = root.split_horizontally(790);
        draw_outcome_key(&side)?;
        let (t0, t1) = time_span(trace, holds);
        let vals: Vec<f64> = trace.iter().flat_map(|p| [p.min, p.max]).collect();
        let (lo, hi) = y_range(&vals);
        // Decimals enough to tell the axis labels apart, and no more.
        let decimals = (2.0 - (hi - lo).log10().floor()).clamp(0.0, 6.0) as usize;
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
        // A hold shorter than a pixel or two (a discarded flicker) still shows as a bar.
        draw_hold_bars(&mut chart, holds, (lo, hi), (t1 - t0) / 400.0)?;
        draw_trace_envelope(&mut chart, trace)?;
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

/// The hold outcomes' colours, as a key in the strip right of the time line.
fn draw_outcome_key(side: &DrawingArea<SVGBackend<'_>, Shift>) -> io::Result<()> {
    for (k, o) in [
        HoldOutcome::Added,
        HoldOutcome::Merged,
        HoldOutcome::Discarded,
        HoldOutcome::Held,
    ]
    .into_iter()
    .enumerate()
    {
        let y = 60 + 24 * k as i32;
        let c = hold_colour(o);
        side.draw(&Rectangle::new(
            [(4, y - 7), (22, y + 7)],
            c.mix(0.5).filled(),
        ))
        .map_err(plot_err)?;
        side.draw(&Text::new(o.as_str(), (28, y - 8), (FONT, 15)))
            .map_err(plot_err)?;
    }
    Ok(())
}

/// A full-height bar per hold, at least `min_width` seconds
/// wide; discarded holds darker, since they are what a reader looks for.
fn draw_hold_bars(
    chart: &mut Chart<'_, '_>,
    holds: &[Hold],
    (lo, hi): (f64, f64),
    min_width: f64,
) -> io::Result<()> {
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
                let end = h.end_s.max(h.start_s + min_width);
                Rectangle::new([(h.start_s, lo), (end, hi)], c.mix(alpha).filled())
            }))
            .map_err(plot_err)?;
    }
    Ok(())
}

/// The trace's upper and lower lines: the range of `|raw|` in each of its bins.
fn draw_trace_envelope(chart: &mut Chart<'_, '_>, trace: &[TracePoint]) -> io::Result<()> {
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
    Ok(())
}

/// Points per pose index, one panel per series (before and after differ by orders of
/// magnitude, so a shared axis would flatten "after" to a line).
pub(super) fn residual_panels_svg(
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
            draw_reference_lines(&mut chart, n, hlines)?;
            draw_pose_points(&mut chart, vals, *colour, rejected)?;
            if !hlines.is_empty() {
                draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
            }
        }
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

/// The zero line across `n` poses, then each labelled horizontal line (a held-out figure).
fn draw_reference_lines(
    chart: &mut Chart<'_, '_>,
    n: f64,
    hlines: &[(f64, &str, RGBColor)],
) -> io::Result<()> {
    chart
        .draw_series(LineSeries::new(
            [(-0.5, 0.0), (n - 0.5, 0.0)],
            BLACK.stroke_width(1),
        ))
        .map_err(plot_err)?;
    for &(y, label, c) in hlines {
        chart
            .draw_series(LineSeries::new(
                [(-0.5, y), (n - 0.5, y)],
                c.stroke_width(2),
            ))
            .map_err(plot_err)?
            .label(label)
            .legend(move |(x, yy)| PathElement::new([(x, yy), (x + 16, yy)], c));
    }
    Ok(())
}

/// A dot per used pose and a red cross per rejected one; non-finite values are left out.
fn draw_pose_points(
    chart: &mut Chart<'_, '_>,
    vals: &[f64],
    colour: RGBColor,
    rejected: &[usize],
) -> io::Result<()> {
    let finite = vals
        .iter()
        .enumerate()
        .filter(|(_, v)| v.is_finite())
        .map(|(i, v)| (i as f64, *v));
    chart
        .draw_series(
            finite
                .clone()
                .filter(|(i, _)| !rejected.contains(&(*i as usize)))
                .map(move |p| Circle::new(p, 5, colour.filled())),
        )
        .map_err(plot_err)?;
    chart
        .draw_series(
            finite
                .filter(|(i, _)| rejected.contains(&(*i as usize)))
                .map(|p| Cross::new(p, 7, RED.stroke_width(2))),
        )
        .map_err(plot_err)?;
    Ok(())
}
