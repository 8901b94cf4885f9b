//! A one-page HTML report of a calibration: where the poses were, how much the calibration
//! helped, how well it predicts poses it did not see, and the parameters with their σ.
//!
//! The page is self-contained (inline SVG, inline CSS, no scripts, no external assets) so it
//! can be mailed, attached to an issue or opened on a lab machine without network. The plots
//! are SVG from `plotters` without a font backend: text is emitted as `<text>` and the browser
//! lays it out, so no font files are needed at build or run time.

use std::fmt::Write as _;
use std::io;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use plotters::prelude::*;

use crate::decode::DecodeStats;
use crate::fit::FitResult;
use crate::model::Params;
use crate::pose::Pose;

/// Context the fit itself does not know.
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
    pub stats: Option<DecodeStats>,
    /// Program and version, e.g. "accelcal 0.1.0".
    pub generated_by: String,
}

/// A pose counts as covering a reference direction within this angle: about half the 54.7°
/// between a face and a corner direction, so neighbouring references are not covered by one
/// pose.
pub const COVER_DEG: f64 = 25.0;

/// Writes `dir/index.html` (creating `dir`) and returns its path.
///
/// `poses` must be the slice that was passed to [`crate::fit::fit`]: `fit.used` and
/// `fit.rejected` index into it, and rejected poses are drawn as red crosses.
pub fn write_report(
    dir: &Path,
    fit: &FitResult,
    poses: &[Pose],
    info: &ReportInfo,
) -> io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let html = render_report(fit, poses, info)?;
    let path = dir.join("index.html");
    std::fs::write(&path, html)?;
    Ok(path)
}

fn plot_err<E: std::fmt::Display>(e: E) -> io::Error {
    io::Error::other(format!("plot: {e}"))
}

/// The 26 directions of a cube seen from its centre: 6 faces, 12 edges, 8 corners.
pub fn reference_directions() -> Vec<([f64; 3], String)> {
    let mut v = Vec::with_capacity(26);
    for x in -1i32..=1 {
        for y in -1i32..=1 {
            for z in -1i32..=1 {
                let nz = (x != 0) as u8 + (y != 0) as u8 + (z != 0) as u8;
                if nz == 0 {
                    continue;
                }
                let d = Vector3::new(x as f64, y as f64, z as f64).normalize();
                let mut name = String::new();
                for (c, ax) in [(x, 'X'), (y, 'Y'), (z, 'Z')] {
                    match c {
                        1 => {
                            name.push('+');
                            name.push(ax);
                        }
                        -1 => {
                            name.push('−');
                            name.push(ax);
                        }
                        _ => {}
                    }
                }
                v.push(([d[0], d[1], d[2]], name));
            }
        }
    }
    v
}

/// The up-direction of each pose under the fitted calibration.
fn pose_directions(p: &Params, poses: &[Pose]) -> Vec<[f64; 3]> {
    let Ok(cal) = p.calibration() else {
        return poses
            .iter()
            .map(|q| crate::fit::nominal_direction(q.mean))
            .collect();
    };
    poses
        .iter()
        .map(|q| {
            let a = Vector3::from(cal.apply(q.mean));
            let n = a.norm();
            if n > 0.0 && n.is_finite() {
                [a[0] / n, a[1] / n, a[2] / n]
            } else {
                [0.0; 3]
            }
        })
        .collect()
}

/// Which reference directions have a pose within [`COVER_DEG`].
pub fn coverage(dirs: &[[f64; 3]]) -> Vec<([f64; 3], String, bool)> {
    let lim = COVER_DEG.to_radians().cos();
    reference_directions()
        .into_iter()
        .map(|(r, name)| {
            let hit = dirs
                .iter()
                .any(|d| d[0] * r[0] + d[1] * r[1] + d[2] * r[2] >= lim);
            (r, name, hit)
        })
        .collect()
}

/// `|a| − g` per pose "before calibration": the raw vector with only a nominal offset removed
/// (mid-scale 32768 when every reading looks like an unsigned 16-bit count, else 0) and one
/// common scale that makes the median pose read `g`. That is what a user gets from the
/// datasheet sensitivity, up to its tolerance — errors a calibration is meant to remove —
/// without pretending to know the sensor's unit.
pub fn before_residuals(poses: &[Pose], g: f64) -> Vec<f64> {
    let unsigned = !poses.is_empty()
        && poses
            .iter()
            .all(|p| p.mean.iter().all(|v| (8192.0..57344.0).contains(v)));
    let off = if unsigned { 32768.0 } else { 0.0 };
    let norms: Vec<f64> = poses
        .iter()
        .map(|p| (Vector3::from(p.mean) - Vector3::from_element(off)).norm())
        .collect();
    let mut sorted: Vec<f64> = norms.iter().copied().filter(|v| v.is_finite()).collect();
    sorted.sort_by(f64::total_cmp);
    let med = sorted.get(sorted.len() / 2).copied().unwrap_or(f64::NAN);
    norms.iter().map(|n| n * g / med - g).collect()
}

/// `|a| − g` per pose after calibration (every pose offered, rejected ones included).
pub fn after_residuals(p: &Params, poses: &[Pose], g: f64) -> Vec<f64> {
    match p.calibration() {
        Ok(c) => poses.iter().map(|q| c.magnitude(q.mean) - g).collect(),
        Err(_) => vec![f64::NAN; poses.len()],
    }
}

/// Equal-area projection of one hemisphere (centred on +z or −z), radius √2 at the rim.
fn lambert(d: [f64; 3], upper: bool) -> (f64, f64) {
    let z = if upper { d[2] } else { -d[2] };
    let k = (2.0 / (1.0 + z).max(1e-12)).sqrt();
    (d[0] * k, d[1] * k)
}

fn sphere_svg(dirs: &[[f64; 3]], cov: &[([f64; 3], String, bool)]) -> io::Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (760, 400)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let (left, right) = root.split_horizontally(380);
        for (area, upper) in [(left, true), (right, false)] {
            let title = if upper {
                "upper hemisphere, z ≥ 0 (from +z)"
            } else {
                "lower hemisphere, z < 0 (through the sphere)"
            };
            let mut chart = ChartBuilder::on(&area)
                .caption(title, ("sans-serif", 15))
                .margin(12)
                .build_cartesian_2d(-1.55f64..1.55f64, -1.55f64..1.55f64)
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
                .draw_series(
                    cov.iter()
                        .filter(|(d, _, _)| on_side(d))
                        .map(|(d, _, hit)| {
                            let style = if *hit {
                                GREEN.mix(0.8).filled()
                            } else {
                                RED.stroke_width(2)
                            };
                            Circle::new(lambert(*d, upper), 7, style)
                        }),
                )
                .map_err(plot_err)?;
            chart
                .draw_series(
                    cov.iter()
                        .filter(|(d, _, _)| on_side(d))
                        .map(|(d, name, _)| {
                            let (x, y) = lambert(*d, upper);
                            Text::new(name.clone(), (x + 0.06, y + 0.06), ("sans-serif", 10))
                        }),
                )
                .map_err(plot_err)?;
            chart
                .draw_series(
                    dirs.iter()
                        .filter(|d| on_side(d))
                        .map(|d| Cross::new(lambert(*d, upper), 5, BLUE.stroke_width(2))),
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
        let h = 230 * panels.len() as u32;
        let root = SVGBackend::with_string(&mut svg, (760, h.max(230))).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let areas = root.split_evenly((panels.len().max(1), 1));
        for (area, (title, vals, colour)) in areas.iter().zip(panels) {
            let n = vals.len().max(1) as f64;
            let mut all: Vec<f64> = vals.to_vec();
            all.extend(hlines.iter().map(|h| h.0));
            all.push(0.0);
            let (lo, hi) = y_range(&all);
            let mut chart = ChartBuilder::on(area)
                .caption(*title, ("sans-serif", 15))
                .margin(10)
                .x_label_area_size(30)
                .y_label_area_size(70)
                .build_cartesian_2d(-0.5f64..n - 0.5, lo..hi)
                .map_err(plot_err)?;
            chart
                .configure_mesh()
                .x_desc("pose")
                .y_desc(y_label)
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
                        .map(move |p| Circle::new(p, 4, c.filled())),
                )
                .map_err(plot_err)?;
            chart
                .draw_series(
                    finite
                        .filter(|(i, _)| rejected.contains(&(*i as usize)))
                        .map(|p| Cross::new(p, 6, RED.stroke_width(2))),
                )
                .map_err(plot_err)?;
            if !hlines.is_empty() {
                chart
                    .configure_series_labels()
                    .position(SeriesLabelPosition::UpperLeft)
                    .background_style(WHITE.mix(0.8))
                    .border_style(BLACK)
                    .draw()
                    .map_err(plot_err)?;
            }
        }
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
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

/// The page as a string (what [`write_report`] writes).
pub fn render_report(fit: &FitResult, poses: &[Pose], info: &ReportInfo) -> io::Result<String> {
    let g = fit.g;
    let dirs = pose_directions(&fit.params, poses);
    let cov = coverage(&dirs);
    let covered = cov.iter().filter(|c| c.2).count();
    let before = before_residuals(poses, g);
    let after = after_residuals(&fit.params, poses, g);
    let rejected: Vec<usize> = fit.rejected.iter().map(|r| r.pose).collect();
    let in_sample_rel: Vec<f64> = after.iter().map(|r| r.abs() / g).collect();

    let sphere = sphere_svg(&dirs, &cov)?;
    let resid = residual_panels_svg(
        &[
            (
                "before: nominal offset, common scale (median pose = g)",
                &before,
                RGBColor(230, 120, 20),
            ),
            ("after: the nine-parameter calibration", &after, BLUE),
        ],
        &rejected,
        &[],
        "|a| − g  (m/s²)",
    )?;
    let held = residual_panels_svg(
        &[(
            "in-sample |(|a| − g)| / g per pose, with the k-fold held-out error",
            &in_sample_rel,
            BLUE,
        )],
        &rejected,
        &[
            (fit.holdout.rms, "held-out RMS", RGBColor(0, 150, 0)),
            (fit.holdout.max, "held-out max", RGBColor(200, 0, 160)),
        ],
        "relative error",
    )?;

    let title = if info.title.is_empty() {
        "accelcal calibration report".to_string()
    } else {
        info.title.clone()
    };
    let mut h = String::new();
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n\
         <style>body{{font-family:sans-serif;max-width:800px;margin:2em auto;color:#222}}\
         table{{border-collapse:collapse;margin:1em 0}}td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right}}\
         th{{background:#eee}}td.l,th.l{{text-align:left}}.bad{{color:#b00}}.ok{{color:#070}}</style>\n</head>\n<body>\n",
        esc(&title)
    );
    let _ = writeln!(h, "<h1>{}</h1>", esc(&title));
    let _ = writeln!(h, "<table>");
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
    row(
        &mut h,
        "poses",
        &format!(
            "{} used, {} rejected, {} offered",
            fit.used.len(),
            fit.rejected.len(),
            poses.len()
        ),
    );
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

    // (d) parameters.
    let _ = writeln!(h, "<h2>Parameters</h2>");
    let _ = writeln!(h, "<p>a = M·(raw − s), M = E<sup>−T</sup>·diag(1/b). Offsets in raw units, scales in raw units per m/s², angles between the sensing axes.</p>");
    let _ = writeln!(h, "<table>\n<tr><th class=\"l\">parameter</th><th>value</th><th>1σ</th><th>|angle − 90°| / σ</th></tr>");
    let p = fit.params.to_array();
    for (k, name) in Params::NAMES.iter().enumerate() {
        let (v, s, z) = if k >= 6 {
            (
                format!("{:.4}°", p[k].to_degrees()),
                format!("{:.4}°", fit.sigma[k].to_degrees()),
                format!("{:.1}", fit.skew_z[k - 6]),
            )
        } else {
            (
                format!("{:.6e}", p[k]),
                format!("{:.2e}", fit.sigma[k]),
                String::new(),
            )
        };
        let _ = writeln!(
            h,
            "<tr><td class=\"l\">{name}</td><td>{v}</td><td>{s}</td><td>{z}</td></tr>"
        );
    }
    let _ = writeln!(h, "</table>");
    let m = fit.params.matrix().ok();
    if let Some(m) = m {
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
    let _ = writeln!(h, "<table>");
    let q = |h: &mut String, k: &str, v: String| {
        let _ = writeln!(h, "<tr><th class=\"l\">{}</th><td>{}</td></tr>", esc(k), v);
    };
    q(
        &mut h,
        "RMS |a| − g (nine parameters)",
        format!("{:.3e} m/s²", fit.rms_residual),
    );
    q(
        &mut h,
        "RMS |a| − g (six parameters, axes at 90°)",
        format!("{:.3e} m/s²", fit.six_param_rms_residual),
    );
    q(
        &mut h,
        "max relative error (in sample)",
        format!("{:.3e}", fit.max_relative_error),
    );
    q(
        &mut h,
        "held-out relative error, RMS / max",
        format!("{:.3e} / {:.3e}", fit.holdout.rms, fit.holdout.max),
    );
    q(&mut h, "reduced χ²", format!("{:.3}", fit.reduced_chi2));
    q(
        &mut h,
        "skew significant (some |angle − 90°| > 3σ)",
        if fit.skew_significant {
            "<span class=\"bad\">yes: the nine-parameter model is needed</span>".into()
        } else {
            "<span class=\"ok\">no: six parameters would do</span>".into()
        },
    );
    let _ = writeln!(h, "</table>");
    if !fit.rejected.is_empty() {
        let _ = writeln!(h, "<h3>Rejected poses</h3><ul>");
        for r in &fit.rejected {
            let _ = writeln!(h, "<li>pose {}: {}</li>", r.pose, esc(&r.reason));
        }
        let _ = writeln!(h, "</ul>");
    }

    // (a) coverage.
    let _ = writeln!(h, "<h2>Pose directions</h2>");
    let _ = writeln!(
        h,
        "<p>Lambert azimuthal equal-area projection of the up-direction of each pose (blue ×) under the calibration. \
         Circles: the 26 directions of a cube (faces, edges, corners); filled green = a pose within {COVER_DEG}°, \
         red ring = missing. {covered} of 26 covered.</p>"
    );
    let missing: Vec<&str> = cov.iter().filter(|c| !c.2).map(|c| c.1.as_str()).collect();
    if !missing.is_empty() {
        let _ = writeln!(h, "<p>Missing: {}</p>", esc(&missing.join(", ")));
    }
    let _ = writeln!(h, "<div class=\"plot\" id=\"sphere\">{sphere}</div>");

    // (b) before/after.
    let _ = writeln!(h, "<h2>|a| − g per pose, before and after</h2>");
    let _ = writeln!(
        h,
        "<p>“Before” removes only a nominal offset (mid-scale for unsigned counts, else zero) and scales all poses \
         by one factor so that the median pose reads g: the datasheet view. Red × = rejected pose.</p>"
    );
    let _ = writeln!(h, "<div class=\"plot\" id=\"residuals\">{resid}</div>");

    // (c) held-out.
    let _ = writeln!(h, "<h2>Held-out error</h2>");
    let _ = writeln!(
        h,
        "<p>Each fold is fitted without some poses and checked on them; the lines are the RMS and maximum of \
         those checks, the points the in-sample error of each pose. Held-out far above in-sample means the \
         fit is following noise.</p>"
    );
    let _ = writeln!(h, "<div class=\"plot\" id=\"holdout\">{held}</div>");
    let _ = writeln!(h, "</body>\n</html>");
    Ok(h)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::tests::synthetic;

    #[test]
    fn report_cube_has_26_distinct_directions() {
        let r = reference_directions();
        assert_eq!(r.len(), 26);
        let names: std::collections::BTreeSet<&str> = r.iter().map(|x| x.1.as_str()).collect();
        assert_eq!(names.len(), 26);
        // The synthetic set holds exactly these directions.
        let (f, poses, _) = synthetic();
        let cov = coverage(&pose_directions(&f.params, &poses));
        assert!(cov.iter().all(|c| c.2));
        let cov = coverage(&pose_directions(&f.params, &poses[..9]));
        assert!(cov.iter().any(|c| !c.2));
    }

    #[test]
    fn report_before_is_worse_than_after() {
        let (f, poses, _) = synthetic();
        let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        let b = before_residuals(&poses, f.g);
        let a = after_residuals(&f.params, &poses, f.g);
        assert!(rms(&b) > 10.0 * rms(&a), "{} {}", rms(&b), rms(&a));
        assert!(before_residuals(&[], 9.8).is_empty());
    }

    #[test]
    fn report_page_is_self_contained() {
        let (f, poses, _) = synthetic();
        let dir = tempfile::tempdir().expect("tmp");
        let info = ReportInfo {
            source: "<session>.csv".into(),
            format: "text x,y,z,_,_,_".into(),
            g_source: "standard gravity".into(),
            generated_by: "accelcal test".into(),
            ..ReportInfo::default()
        };
        let path = write_report(&dir.path().join("rep"), &f, &poses, &info).expect("write");
        let html = std::fs::read_to_string(&path).expect("read");
        assert!(html.starts_with("<!DOCTYPE html>"));
        assert!(html.trim_end().ends_with("</html>"));
        assert_eq!(html.matches("<svg").count(), 3);
        assert_eq!(html.matches("</svg>").count(), 3);
        for name in Params::NAMES {
            assert!(html.contains(&format!(">{name}<")), "{name}");
        }
        assert!(html.contains("reduced χ²") && html.contains("standard gravity"));
        assert!(html.contains("&lt;session&gt;.csv"), "escaped");
        assert!(html.contains("26 of 26 covered"));
        let lower = html.to_ascii_lowercase();
        for bad in ["src=", "href=", "<script", "<link", "@import", "url("] {
            assert!(!lower.contains(bad), "external reference {bad}");
        }
        chromium_loads(&path);
    }

    /// Loads the page in headless Chromium (a skip note without it; a failure under CI).
    fn chromium_loads(path: &Path) {
        let Some(bin) = crate::testdata::tool("Chromium", &["chromium", "chromium-browser"]) else {
            return;
        };
        let out = std::process::Command::new(bin)
            .args(["--headless", "--no-sandbox", "--disable-gpu", "--dump-dom"])
            .arg(format!("file://{}", path.display()))
            .output()
            .expect("run chromium");
        let dom = String::from_utf8_lossy(&out.stdout);
        assert!(
            dom.contains("id=\"sphere\"") && dom.contains("<svg"),
            "{dom}"
        );
        assert_eq!(dom.matches("<svg").count(), 3);
    }
}
