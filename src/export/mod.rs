//! The calibration in other tools' formats, so a user can drop it into the stack they already
//! run (imu_tk, Kalibr, ArduPilot, firmware) instead of re-implementing our model.
//!
//! Every export is written from the same `a = M·(raw − s)` (M lower triangular,
//! `M = E⁻ᵀ·diag(1/b)`, see [`crate::model`]); where a target cannot hold all of it, the file
//! says in a comment what was dropped, because a silently partial calibration is worse than an
//! obviously partial one. Each file's header says how to apply it. A target that corrects a
//! driver's m/s² (ArduPilot) is refused for raw counts unless the driver's scale is given, and
//! values outside the target's accepted ranges are flagged in the file and to the user.

mod ardupilot;
mod c_header;
mod imu_tk;
mod kalibr;
pub mod kalibr_noise;
mod nominal;
#[cfg(test)]
pub(crate) mod tests;
pub mod thermal;

use std::path::{Path, PathBuf};
use std::str::FromStr;

use nalgebra::Matrix3;

use crate::fit::FitResult;
use crate::model::Params;
use crate::pose::Pose;

pub use ardupilot::{ardupilot_params, ARDUPILOT_MAX_ABS_OFFSET_MS2, ARDUPILOT_SCALE_RANGE};
pub use imu_tk::imu_tk_factors;
pub use kalibr::kalibr_matrix;
pub use nominal::{nominal_unit, NominalUnit};

/// Target formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExportFormat {
    /// imu_tk `CalibratedTriad::load` text: misalignment, scale, bias.
    ImuTk,
    /// Kalibr IMU YAML (scale-misalignment model).
    Kalibr,
    /// ArduPilot parameter file (`INS_ACCOFFS_*`, `INS_ACCSCAL_*`).
    ArduPilot,
    /// C header with `ACCEL_M[3][3]` and `ACCEL_OFFSET[3]`.
    CHeader,
    /// PX4 temperature compensation (`TC_A*`): [`thermal`].
    Px4,
    /// ArduPilot temperature calibration (`INS_TCAL1_*`, `INS_ACC1_CALTEMP`).
    ArduPilotTcal,
}

impl ExportFormat {
    pub const NAMES: [&'static str; 6] = [
        "imu-tk",
        "kalibr",
        "ardupilot",
        "c-header",
        "px4",
        "ardupilot-tcal",
    ];

    /// A conventional file name for `--export FMT` without an explicit path.
    pub fn default_file_name(self) -> &'static str {
        match self {
            ExportFormat::ImuTk => "acc_calib.txt",
            ExportFormat::Kalibr => "imu.yaml",
            ExportFormat::ArduPilot => "accel.param",
            ExportFormat::CHeader => "accel_calibration.h",
            ExportFormat::Px4 => "tc_accel.params",
            ExportFormat::ArduPilotTcal => "tcal.param",
        }
    }

    /// `--export FMT[=PATH]` (`fit`, `thermal`): the format, and the path — the format's
    /// conventional name in the current directory when none is given. The error names the
    /// argument as given.
    pub fn parse_arg(spec: &str) -> anyhow::Result<(ExportFormat, PathBuf)> {
        let (name, path) = match spec.split_once('=') {
            Some((f, p)) => (f, Some(PathBuf::from(p))),
            None => (spec, None),
        };
        let fmt: ExportFormat = name
            .parse()
            .map_err(|e| anyhow::anyhow!("--export {spec:?}: {e}"))?;
        let path = path.unwrap_or_else(|| PathBuf::from(fmt.default_file_name()));
        Ok((fmt, path))
    }
}

/// An unknown `--export` name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown export format `{0}`; expected imu-tk, kalibr, ardupilot, c-header, px4 or ardupilot-tcal")]
pub struct UnknownExport(pub String);

impl FromStr for ExportFormat {
    type Err = UnknownExport;
    fn from_str(s: &str) -> Result<Self, UnknownExport> {
        match s.trim().to_ascii_lowercase().replace('_', "-").as_str() {
            "imu-tk" | "imutk" => Ok(ExportFormat::ImuTk),
            "kalibr" => Ok(ExportFormat::Kalibr),
            "ardupilot" | "apm" | "param" => Ok(ExportFormat::ArduPilot),
            "c-header" | "c" | "h" | "header" => Ok(ExportFormat::CHeader),
            "px4" | "px4-tc" => Ok(ExportFormat::Px4),
            "ardupilot-tcal" | "tcal" => Ok(ExportFormat::ArduPilotTcal),
            _ => Err(UnknownExport(s.to_string())),
        }
    }
}

/// What an export is made from: the fit, the poses it was given (for the noise figures), where
/// `g` came from, and the driver scale the target tool sits behind when the user knows it.
#[derive(Debug, Clone, Copy)]
pub struct ExportInput<'a> {
    /// The calibration.
    pub fit: &'a FitResult,
    /// The slice given to the fit (`fit.used` indexes into it).
    pub poses: &'a [Pose],
    /// Where `fit.g` came from, for the file's comment.
    pub g_source: &'a str,
    /// `--nominal-scale`: raw units per g of the driver in front of ArduPilot or Kalibr, which
    /// hand on `raw / nominal · 9.80665` m/s². `None`: recognised from the fitted scale.
    pub nominal_raw_per_g: Option<f64>,
    /// A noise record (`fit --noise FILE`: `accelcal noise --json` output or a still log) and
    /// what it was read from; the Kalibr export takes its noise figures from it.
    pub noise_record: Option<(&'a crate::allan::NoiseSummary, &'a str)>,
    /// The thermal model (`fit --thermal`), for `px4` and `ardupilot-tcal`.
    pub thermal: Option<&'a crate::thermal::ThermalModel>,
}

/// One file of an export: `tag` empty for the file at the requested path, else the file goes
/// beside it as [`companion_path`]`(path, tag)`.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportFile {
    /// "" for the main file; e.g. "intrinsics" for a companion.
    pub tag: &'static str,
    /// The file's text.
    pub text: String,
}

/// The files of an export and what the user must know about them.
#[derive(Debug, Clone, PartialEq)]
pub struct Exported {
    /// The main file first.
    pub files: Vec<ExportFile>,
    /// Values the target tool will not accept as they are (also written into the file).
    pub warnings: Vec<String>,
}

/// An export that cannot be written honestly.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExportError {
    /// The target expects m/s² from its driver and the raw unit is something else.
    #[error(
        "{target}: the calibration is not in m/s² ({what}); {target} corrects its driver's m/s² \
         reading, and accelcal cannot know that driver's scale: pass --nominal-scale RAW_PER_G \
         (the driver's raw units per g, e.g. 16384 for an MPU-6050 at ±2 g)"
    )]
    NeedsNominalScale {
        /// Target tool.
        target: &'static str,
        /// The unit accelcal recognised.
        what: String,
    },
    /// `--nominal-scale` that is not a positive number.
    #[error("--nominal-scale {0}: expected raw units per g, a positive number")]
    BadNominalScale(f64),
    /// The poses carry no timing, so no rate or noise density.
    #[error("kalibr: the poses carry no sample timing, so update_rate and the noise density cannot be estimated")]
    NoTiming,
    /// A thermal export of a calibration without a thermal model.
    #[error("{0}: the calibration has no thermal model: fit a log whose poses span temperatures with `fit --thermal`, or a soak with `accelcal thermal`")]
    NoThermal(&'static str),
}

/// Where a companion file goes: `imu.yaml` + `intrinsics` → `imu-intrinsics.yaml`.
pub fn companion_path(main: &Path, tag: &str) -> PathBuf {
    if tag.is_empty() {
        return main.to_path_buf();
    }
    let stem = main
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = match main.extension() {
        Some(e) => format!("{stem}-{tag}.{}", e.to_string_lossy()),
        None => format!("{stem}-{tag}"),
    };
    main.with_file_name(name)
}

/// Renders the calibration in `fmt`.
pub fn export(fmt: ExportFormat, input: &ExportInput) -> Result<Exported, ExportError> {
    let one = |text: String| Exported {
        files: vec![ExportFile { tag: "", text }],
        warnings: Vec::new(),
    };
    match fmt {
        ExportFormat::ImuTk => Ok(one(imu_tk::imu_tk(input.fit, input.g_source))),
        ExportFormat::Kalibr => kalibr::kalibr(input),
        ExportFormat::ArduPilot => ardupilot::ardupilot(input),
        ExportFormat::CHeader => Ok(one(c_header::c_header(input.fit, input.g_source))),
        ExportFormat::Px4 => {
            let m = input.thermal.ok_or(ExportError::NoThermal("px4"))?;
            thermal::px4(
                m,
                &input.fit.params,
                input.fit.g,
                input.nominal_raw_per_g,
                0,
            )
        }
        ExportFormat::ArduPilotTcal => {
            let m = input
                .thermal
                .ok_or(ExportError::NoThermal("ardupilot-tcal"))?;
            thermal::ardupilot(m, &input.fit.params, input.fit.g, input.nominal_raw_per_g)
        }
    }
}

/// `M`, or NaNs for a geometry that cannot be inverted (a fit never returns one, but the
/// export must not panic on a hand-built result).
fn matrix(p: &Params) -> Matrix3<f64> {
    p.matrix()
        .unwrap_or_else(|_| Matrix3::from_element(f64::NAN))
}

/// Shortest text that reads back to the same `f64` (C, C++ `>>` and Rust all accept it).
fn num(v: f64) -> String {
    format!("{v:e}")
}

/// A float YAML 1.1 (PyYAML, which Kalibr uses) reads as a float: it needs a `.` in the
/// mantissa and a signed exponent, else `1e0` is a string. Still the shortest round trip.
fn yaml_num(v: f64) -> String {
    if v.is_nan() {
        return ".nan".into();
    }
    if v.is_infinite() {
        return if v > 0.0 { ".inf" } else { "-.inf" }.into();
    }
    let e = format!("{v:e}");
    let (mant, exp) = e.split_once('e').unwrap_or((e.as_str(), "0"));
    let mant = if mant.contains('.') {
        mant.to_string()
    } else {
        format!("{mant}.0")
    };
    let exp = if exp.starts_with('-') {
        exp.to_string()
    } else {
        format!("+{exp}")
    };
    format!("{mant}e{exp}")
}

/// Free text (a g source given by the user) kept on one comment line.
fn one_line(s: &str) -> String {
    s.replace(['\n', '\r'], " ")
}
