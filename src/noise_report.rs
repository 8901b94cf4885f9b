//! `accelcal noise --report DIR`: one self-contained page (inline SVG, no scripts) with the
//! Allan deviation of each sensor on log–log axes — every axis' points with their intervals,
//! and the lines the figures were read from (the −½ line through the density at τ = 1 s, the
//! +½ line through the random walk at τ = 3 s, the bias-instability floor at 0.664·B) — and
//! the figures' table. Everything on it was computed by the core (`accelcal_core::allan`).

use crate::allan::{AxisNoise, FigureKind, NoiseFigures, NoiseReport, SensorNoise};
use plotters::prelude::*;
use std::fmt::Write as _;
use std::io;
use std::path::{Path, PathBuf};

const FONT: &str = "sans-serif";
const AXIS_COLOURS: [RGBColor; 3] = [
    RGBColor(200, 40, 40),
    RGBColor(30, 130, 30),
    RGBColor(40, 70, 200),
];

fn plot_err<E: std::fmt::Display>(e: E) -> io::Error {
    io::Error::other(format!("plot: {e}"))
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// A log–log chart drawn into an SVG string.
type LogChart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<LogCoord<f64>, LogCoord<f64>>>;

/// The plotted ranges: τ from `t0` to `t1`, σ from `lo` to `hi`.
#[derive(Clone, Copy)]
struct Bounds {
    t0: f64,
    t1: f64,
    lo: f64,
    hi: f64,
}

impl Bounds {
    /// Every point with its interval (clipped to a decade either side of the point), with a
    /// margin; `None` when the points span no positive range to plot.
    fn of(s: &SensorNoise) -> Option<Self> {
        let pts = s.axes.iter().flat_map(|a| a.points.iter());
        let (mut t0, mut t1, mut lo, mut hi) = (f64::INFINITY, 0f64, f64::INFINITY, 0f64);
        for p in pts {
            t0 = t0.min(p.tau_s);
            t1 = t1.max(p.tau_s);
            lo = lo.min(p.low.max(p.adev * 0.1));
            hi = hi.max(p.high.min(p.adev * 10.0));
        }
        if !(t0 > 0.0 && t1 > t0 && lo > 0.0 && hi > lo) {
            return None;
        }
        Some(Bounds {
            t0: t0 / 1.5,
            t1: t1 * 1.5,
            lo: lo / 1.5,
            hi: hi * 1.5,
        })
    }
}

/// The log–log plot of one sensor.
pub fn allan_svg(what: &str, s: &SensorNoise) -> io::Result<String> {
    let Some(bounds) = Bounds::of(s) else {
        return Ok(String::new());
    };
    let Bounds { t0, t1, lo, hi } = bounds;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 520)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("{what}: overlapping Allan deviation"), (FONT, 18))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(95)
            .build_cartesian_2d((t0..t1).log_scale(), (lo..hi).log_scale())
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_desc("τ (s)")
            .y_desc(format!("σ(τ) ({})", s.unit))
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 16))
            .x_label_formatter(&|v| crate::allan::figures::secs(*v))
            .y_label_formatter(&|v| format!("{v:.1e}"))
            .draw()
            .map_err(plot_err)?;
        for (a, c) in s.axes.iter().zip(AXIS_COLOURS) {
            draw_axis_curve(&mut chart, a, c, bounds)?;
            if let Some(f) = &a.figures {
                draw_figure_lines(&mut chart, f, c, bounds)?;
            }
        }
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

/// One axis' curve with its legend entry, and each point's interval as a vertical bar
/// clipped to the plot.
fn draw_axis_curve(
    chart: &mut LogChart<'_, '_>,
    a: &AxisNoise,
    c: RGBColor,
    Bounds { lo, hi, .. }: Bounds,
) -> io::Result<()> {
    chart
        .draw_series(LineSeries::new(
            a.points.iter().map(|p| (p.tau_s, p.adev)),
            c.stroke_width(2),
        ))
        .map_err(plot_err)?
        .label(format!("{} axis", a.axis))
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
    chart
        .draw_series(a.points.iter().map(|p| {
            PathElement::new(
                vec![(p.tau_s, p.low.max(lo)), (p.tau_s, p.high.min(hi))],
                c.stroke_width(1),
            )
        }))
        .map_err(plot_err)?;
    Ok(())
}

/// The faint lines the axis' figures were read from, where read: the −½ line through N at
/// τ = 1 s, the +½ line through K at τ = 3 s, and the bias-instability floor 0.664·B.
fn draw_figure_lines(
    chart: &mut LogChart<'_, '_>,
    f: &NoiseFigures,
    c: RGBColor,
    Bounds { t0, t1, lo, hi }: Bounds,
) -> io::Result<()> {
    let faint = c.mix(0.55).stroke_width(1);
    // Each line only over the τ where it stays inside the plot: an end point outside would be
    // clamped to the border and tilt the line.
    if let Some(n) = &f.noise_density {
        let n = n.value;
        let (a, b) = (t0.max((n / hi).powi(2)), t1.min((n / lo).powi(2)));
        if a < b {
            let line = [a, b].map(|t| (t, n / t.sqrt()));
            chart
                .draw_series(LineSeries::new(line, faint))
                .map_err(plot_err)?;
        }
    }
    if f.random_walk.kind == FigureKind::Read {
        let k = f.random_walk.value;
        let (a, b) = (
            t0.max(3.0 * (lo / k).powi(2)),
            t1.min(3.0 * (hi / k).powi(2)),
        );
        if a < b {
            let line = [a, b].map(|t| (t, k * (t / 3.0).sqrt()));
            chart
                .draw_series(LineSeries::new(line, faint))
                .map_err(plot_err)?;
        }
    }
    if f.bias_instability.kind == FigureKind::Read {
        let b = 0.664 * f.bias_instability.value;
        chart
            .draw_series(LineSeries::new([(t0, b), (t1, b)], faint))
            .map_err(plot_err)?;
    }
    Ok(())
}

/// The page's HTML.
pub fn render(report: &NoiseReport, source: &str, verdict: &str) -> io::Result<String> {
    let mut h = String::new();
    let title = format!("accelcal noise of {source}");
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n\
         <style>body{{font-family:sans-serif;font-size:16px;max-width:920px;margin:2em auto;color:#222}}\
         table{{border-collapse:collapse;margin:1em 0}}td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}\
         th{{background:#eee}}td.l,th.l{{text-align:left}}.verdict{{font-size:1.15em;font-weight:bold;padding:.6em 1em;\
         border-radius:6px;margin:1em 0;background:#eef3fb}}</style>\n</head>\n<body>\n<h1>{}</h1>\n",
        esc(&title),
        esc(&title)
    );
    let _ = writeln!(
        h,
        "<p class=\"verdict\" id=\"verdict\">{}</p>",
        esc(verdict)
    );
    let _ = writeln!(
        h,
        "<p>{} samples at {:.4} Hz, {:.1} s still; accelerometer {}; intervals at {:.1} % confidence. \
         Faint lines: the −½ line through the noise density at τ = 1 s, the +½ line through the random walk at τ = 3 s, \
         the bias-instability floor (0.664·B), where read.</p>",
        report.samples,
        report.rate_hz,
        report.t_to_s - report.t_from_s,
        esc(&report.accel_units),
        100.0 * report.confidence
    );
    for (what, s) in std::iter::once(("accelerometer", &report.accel))
        .chain(report.gyro.as_ref().map(|g| ("gyroscope", g)))
    {
        let _ = writeln!(h, "<h2>{what}</h2>");
        h.push_str(&allan_svg(what, s)?);
        let _ = writeln!(
            h,
            "<table><tr><th class=\"l\">axis</th><th>noise density ({})</th><th>rate random walk ({})</th><th>bias instability ({})</th></tr>",
            esc(s.noise_density_unit),
            esc(s.random_walk_unit),
            esc(s.unit)
        );
        let cell = |f: Option<&crate::allan::Figure>| match f {
            None => "none".to_string(),
            Some(f) if f.kind == FigureKind::UpperBound => format!("≤ {:.3e}", f.high),
            Some(f) => format!("{:.3e} [{:.3e}, {:.3e}]", f.value, f.low, f.high),
        };
        for a in &s.axes {
            let f = a.figures.as_ref();
            let _ = writeln!(
                h,
                "<tr><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                a.axis,
                cell(f.and_then(|f| f.noise_density.as_ref())),
                cell(f.map(|f| &f.random_walk)),
                cell(f.map(|f| &f.bias_instability))
            );
        }
        h.push_str("</table>\n");
    }
    let _ = writeln!(
        h,
        "<p>generated by accelcal {}</p>\n</body>\n</html>",
        env!("CARGO_PKG_VERSION")
    );
    Ok(h)
}

/// Write `DIR/index.html`; its path.
pub fn write(dir: &Path, report: &NoiseReport, source: &str, verdict: &str) -> io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let page = dir.join("index.html");
    std::fs::write(&page, render(report, source, verdict)?)?;
    Ok(page)
}
