//! `accelcal thermal SOAKLOG`: the thermal model from a warm-up soak in one orientation (the
//! PX4 `TC_A*` / ArduPilot `INS_TCAL*` procedure), attached to a calibration's document when
//! one is given; and the pose-set fit `fit --thermal` shares its helpers here.

use crate::decode::{Columns, FormatSpec, TextSpec};
use crate::params_doc::ParamsDoc;
use crate::params_file::ParamsDocFile;
use crate::pose::Pose;
use crate::thermal::soak::{fit_soak, SoakBin, SoakBins};
use crate::thermal::{ThermalOptions, ThermalSource};
use anyhow::{bail, Context};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The soak log: one orientation held still while the temperature changes (any log `fit`
    /// reads that carries a temperature).
    pub file: PathBuf,
    /// auto | text | witmotion | mavlink | xsens | vectornav | mip | …, as for `fit`.
    #[arg(long, default_value = "auto", value_parser = crate::log_format::parse_format_arg)]
    pub format: crate::log_format::FormatArg,
    /// Field map for text logs, e.g. `t,x,y,z,temp`.
    #[arg(long)]
    pub columns: Option<String>,
    /// The calibration the model belongs to (`fit --output`): the document gains the `thermal`
    /// section, referred to its mean pose temperature.
    #[arg(long, value_name = "FILE")]
    pub params: Option<PathBuf>,
    /// Reference temperature (°C) [default: the --params document's mean pose temperature,
    /// else the centre of the soak].
    #[arg(long)]
    pub t_ref_c: Option<f64>,
    /// Width of the temperature bins (°C).
    #[arg(long, default_value_t = 0.5)]
    pub bin_c: f64,
    /// Least temperature span of the soak (°C).
    #[arg(long, default_value_t = 10.0)]
    pub min_span_c: f64,
    /// Highest order of the offset polynomial (0–3).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u8).range(0..=3))]
    pub max_order: u8,
    /// Write the document (with --params) here (JSON, or TOML by extension).
    #[arg(long, value_name = "FILE", requires = "params")]
    pub output: Option<PathBuf>,
    /// Print the document (or, without --params, the thermal section) as JSON only.
    #[arg(long)]
    pub json: bool,
    /// px4 or ardupilot-tcal, as FMT or FMT=PATH (repeatable).
    #[arg(long = "export", value_name = "FMT[=PATH]")]
    pub exports: Vec<String>,
    /// The driver's raw units per g (as for `fit --export ardupilot`).
    #[arg(long, value_name = "RAW_PER_G")]
    pub nominal_scale: Option<f64>,
    /// PX4's device id of the accelerometer (`TC_A0_ID`; `listener sensor_accel`).
    #[arg(long, default_value_t = 0)]
    pub px4_device_id: u32,
}

/// The format of a log, as `fit` resolves it (`--columns` first, else detection).
pub fn format_of(
    path: &Path,
    format: crate::log_format::FormatArg,
    columns: Option<&str>,
) -> anyhow::Result<FormatSpec> {
    if let Some(c) = columns {
        let cols = Columns::parse(c).map_err(|e| anyhow::anyhow!("--columns {c:?}: {e}"))?;
        return Ok(FormatSpec::Text(TextSpec::new(cols)));
    }
    let head = crate::log_format::read_head(path)?;
    if head.is_empty() {
        bail!("{}: the file is empty", path.display());
    }
    Ok(crate::log_format::resolve(path, &head, format)?.spec)
}

/// A soak log's temperature bins (constant memory: frames are binned as they decode).
pub fn soak_bins(
    path: &Path,
    spec: &FormatSpec,
    opts: &ThermalOptions,
) -> anyhow::Result<(Vec<SoakBin>, u64)> {
    let mut bins = SoakBins::new(opts.bin_c);
    let window = crate::pipeline::TimeWindow::default();
    let dec = crate::log_format::for_each_frame(path, spec, window, |f| bins.push(f))
        .with_context(|| path.display().to_string())?;
    if let Some(r) = dec.refusal() {
        bail!("{}: {r}", path.display());
    }
    crate::cmd::fit::check_decoded(&path.display().to_string(), dec.stats())?;
    Ok((bins.bins(opts.min_bin_samples), bins.without_temp))
}

/// `doc` with the joint fit's nine parameters at `T_ref`, their σ and residual, and the
/// thermal model, from `poses` (a log's pose set) and a soak's bins (each a still pose at its
/// temperature); the lines to print about it.
pub fn attach_poses(
    doc: &ParamsDoc,
    poses: &[Pose],
    soak: &[SoakBin],
    fit_opts: &crate::fit::FitOptions,
) -> Result<(ParamsDoc, Vec<String>), crate::thermal::ThermalRefusal> {
    let mut all = poses.to_vec();
    all.extend(soak.iter().map(SoakBin::to_pose));
    let mut f = crate::fit::thermal::fit_poses(&all, &ThermalOptions::default(), fit_opts)?;
    if !soak.is_empty() {
        f.model.source = ThermalSource::SoakAndPoses;
    }
    let mut d = doc.clone();
    crate::pipeline::thermal::with_thermal_fit(&mut d, &f);
    let mut lines = vec![describe_model(&f.model, Some(&f))];
    lines.extend(f.model.notes.iter().cloned());
    Ok((d, lines))
}

/// One line about a model: its range and reference, the offset order, whether the scale
/// slope was fitted, and with the joint fit at hand its poses and residual.
pub fn describe_model(
    m: &crate::thermal::ThermalModel,
    fit: Option<&crate::fit::thermal::PosesFit>,
) -> String {
    let slope = if m.scale_slope_per_c.is_some() {
        "fitted"
    } else {
        "not fitted"
    };
    let mut line = format!(
        "thermal model over {:.1}–{:.1} °C (reference {:.1} °C): offset order {}, scale slope {slope}",
        m.t_min_c, m.t_max_c, m.t_ref_c, m.order[0]
    );
    if let Some(f) = fit {
        line.push_str(&format!(
            "; from {} poses, RMS |a| − g {:.3e} m/s², reduced χ² {:.2}",
            f.poses, f.rms_residual_ms2, f.reduced_chi2
        ));
    }
    line
}

/// The soak's reference temperature: given, else the calibration's mean pose temperature.
fn reference(a: &Args, doc: Option<&ParamsDoc>) -> Option<f64> {
    a.t_ref_c
        .or_else(|| doc.and_then(|d| d.temperature_c.map(|t| t.mean)))
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let name = a.file.display().to_string();
    let doc = match &a.params {
        Some(p) => Some(ParamsDoc::load(p).map_err(|e| anyhow::anyhow!("{e}"))?),
        None => None,
    };
    let opts = ThermalOptions {
        bin_c: a.bin_c,
        min_span_soak_c: a.min_span_c,
        max_order: a.max_order,
        t_ref_c: reference(&a, doc.as_ref()),
        ..ThermalOptions::default()
    };
    if !(a.bin_c > 0.0 && a.bin_c <= 5.0) {
        bail!(
            "--bin-c {}: expected a bin width above 0 and at most 5 °C",
            a.bin_c
        );
    }
    for spec in &a.exports {
        match crate::export::ExportFormat::parse_arg(spec) {
            Ok((crate::export::ExportFormat::Px4 | crate::export::ExportFormat::ArduPilotTcal, _)) => {}
            _ => bail!("--export {spec:?}: `thermal` writes px4 or ardupilot-tcal; the other exports come from `fit`"),
        }
    }
    let spec = format_of(&a.file, a.format, a.columns.as_deref())?;
    let (bins, without) = soak_bins(&a.file, &spec, &opts)?;
    if bins.is_empty() && without > 0 {
        eprintln!(
            "accelcal: {name}: no thermal model: {}",
            crate::thermal::ThermalRefusal::NoTemperature { what: "sample" }
        );
        return Ok(ExitCode::from(crate::cmd::fit::exit::NO_CALIBRATION));
    }
    let fit = match fit_soak(&bins, &opts) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("accelcal: {name}: no thermal model: {e}");
            return Ok(ExitCode::from(crate::cmd::fit::exit::NO_CALIBRATION));
        }
    };
    let m = &fit.model;
    eprintln!(
        "note: {name}: {} bins over {:.1}–{:.1} °C, reference {:.1} °C, offset orders {:?} (smallest BIC), reduced χ² {:.2} {:.2} {:.2}",
        fit.bins, m.t_min_c, m.t_max_c, m.t_ref_c, m.order, fit.reduced_chi2[0], fit.reduced_chi2[1], fit.reduced_chi2[2]
    );
    // Without a calibration, the soak's own reading gives the raw unit's size (|reading| ≈ g).
    let params = match &doc {
        Some(d) => d.params(),
        None => {
            let b = fit.reading_at_ref.iter().map(|v| v * v).sum::<f64>().sqrt()
                / crate::model::STANDARD_GRAVITY;
            crate::model::Params::orthogonal([0.0; 3], [b; 3])
        }
    };
    let g = doc.as_ref().map_or(crate::model::STANDARD_GRAVITY, |d| d.g);
    write_exports(&a, m, &params, g)?;
    match doc {
        Some(mut d) => {
            d.thermal = Some(fit.model.clone());
            if let Some(out) = &a.output {
                crate::publish::document::save(out, &d)?;
            }
            if a.json {
                println!("{}", d.to_json());
            } else {
                print!("{}", d.to_toml());
            }
        }
        None => println!(
            "{}",
            serde_json::to_string_pretty(&fit.model).context("thermal section")?
        ),
    }
    Ok(ExitCode::from(crate::cmd::fit::exit::CALIBRATED))
}

fn write_exports(
    a: &Args,
    m: &crate::thermal::ThermalModel,
    p: &crate::model::Params,
    g: f64,
) -> anyhow::Result<()> {
    for spec in &a.exports {
        let (fmt, path) = crate::export::ExportFormat::parse_arg(spec)?;
        let out = match fmt {
            crate::export::ExportFormat::Px4 => {
                crate::export::thermal::px4(m, p, g, a.nominal_scale, a.px4_device_id)
            }
            _ => crate::export::thermal::ardupilot(m, p, g, a.nominal_scale),
        }
        .map_err(|e| anyhow::anyhow!("{e}"))?;
        std::fs::write(&path, &out.files[0].text).with_context(|| path.display().to_string())?;
        eprintln!("note: wrote {}", path.display());
        for w in &out.warnings {
            eprintln!("warning: {}: {w}", path.display());
        }
    }
    Ok(())
}
