//! The calibration in other tools' formats, so a user can drop it into the stack they already
//! run (imu_tk, Kalibr, ArduPilot, firmware) instead of re-implementing our model.
//!
//! Every export is written from the same `a = M·(raw − s)` (M lower triangular,
//! `M = E⁻ᵀ·diag(1/b)`, see [`crate::model`]); where a target cannot hold all of it, the file
//! says in a comment what was dropped, because a silently partial calibration is worse than an
//! obviously partial one. Each file's header says how to apply it. A target that corrects a
//! driver's m/s² (ArduPilot) is refused for raw counts unless the driver's scale is given, and
//! values outside the target's accepted ranges are flagged in the file and to the user.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use nalgebra::{Matrix3, Vector3};

use crate::fit::FitResult;
use crate::model::{Params, STANDARD_GRAVITY};
use crate::pose::Pose;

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
    /// PX4 temperature compensation (`TC_A*`): [`crate::export_thermal`].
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
        ExportFormat::ImuTk => Ok(one(imu_tk(input.fit, input.g_source))),
        ExportFormat::Kalibr => kalibr(input),
        ExportFormat::ArduPilot => ardupilot(input),
        ExportFormat::CHeader => Ok(one(c_header(input.fit, input.g_source))),
        ExportFormat::Px4 => {
            let m = input.thermal.ok_or(ExportError::NoThermal("px4"))?;
            crate::export_thermal::px4(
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
            crate::export_thermal::ardupilot(
                m,
                &input.fit.params,
                input.fit.g,
                input.nominal_raw_per_g,
            )
        }
    }
}

/// `M`, or NaNs for a geometry that cannot be inverted (a fit never returns one, but the
/// export must not panic on a hand-built result).
fn matrix(p: &Params) -> Matrix3<f64> {
    p.matrix()
        .unwrap_or_else(|_| Matrix3::from_element(f64::NAN))
}

/// imu_tk's accelerometer triad for accelcal's calibration: `(T, K, b, R)` with
/// `T·K·(raw − b) = R·M·(raw − s)`.
///
/// imu_tk applies `a = T·K·(raw − b)` (`CalibratedTriad::unbiasNormalize`, `T` its
/// misalignment matrix, `K` diagonal scale) with
/// `T = [[1, −mis_yz, mis_zy], [mis_xz, 1, −mis_zx], [−mis_xy, mis_yx, 1]]`, and its
/// accelerometer fit frees only `mis_yz`, `mis_zy`, `mis_zx`: `T` is unit *upper* triangular,
/// the frame whose z axis is the sensor's z axis and whose y axis lies in the sensor's y–z
/// plane. accelcal's `M` is lower triangular (x axis fixed, y in the x–y plane), so the two
/// frames differ by a rotation `R`: the QR factorisation `M = Rᵀ·U` (signs chosen so `U` has a
/// positive diagonal) gives `U = T·K` upper triangular, `K = diag(U)`, `T = U·K⁻¹`. `|a|` is
/// the same in both frames; a vector of imu_tk's frame is `R` times accelcal's. The bias is
/// accelcal's offset `s` unchanged (raw units).
pub fn imu_tk_factors(p: &Params) -> (Matrix3<f64>, Matrix3<f64>, Vector3<f64>, Matrix3<f64>) {
    let m = matrix(p);
    let qr = m.qr();
    let (mut q, mut u) = (qr.q(), qr.r());
    for i in 0..3 {
        if u[(i, i)] < 0.0 {
            q.column_mut(i).neg_mut();
            u.row_mut(i).neg_mut();
        }
    }
    let k = Matrix3::from_diagonal(&u.diagonal());
    let mut t = Matrix3::identity();
    for i in 0..3 {
        for j in i + 1..3 {
            t[(i, j)] = u[(i, j)] / u[(j, j)];
        }
    }
    (t, k, Vector3::from(p.offset), q.transpose())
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

fn imu_tk(fit: &FitResult, g_source: &str) -> String {
    let (t, k, b, r) = imu_tk_factors(&fit.params);
    let mut s = String::new();
    // Layout of `CalibratedTriad::save`: the 3×3 misalignment, the 3×3 scale, the 3×1 bias,
    // blank-line separated; `load` reads exactly 21 numbers with `>>`, so the comment after
    // them is never read.
    for m in [&t, &k] {
        for i in 0..3 {
            let _ = writeln!(
                s,
                "{} {} {}",
                num(m[(i, 0)]),
                num(m[(i, 1)]),
                num(m[(i, 2)])
            );
        }
        s.push('\n');
    }
    for i in 0..3 {
        let _ = writeln!(s, "{}", num(b[i]));
    }
    s.push('\n');
    let _ = writeln!(
        s,
        "# accelcal (seed9 model) for imu_tk: CalibratedTriad acc_calib; acc_calib.load(\"this file\");\n\
         # then a = acc_calib.unbiasNormalize(raw) = T*K*(raw - b), in m/s^2 (|a| = g = {} m/s^2 at rest, {}).",
        fit.g,
        one_line(g_source)
    );
    let _ = writeln!(
        s,
        "# T is unit upper triangular as imu_tk's accelerometer model has it (mis_xz = mis_xy = mis_yx = 0):\n\
         # as an initial guess, CalibratedTriad(mis_yz, mis_zy, mis_zx, 0, 0, 0, s_x, s_y, s_z, b_x, b_y, b_z) with\n\
         # mis_yz = {}, mis_zy = {}, mis_zx = {}, s = diag(K), b = the bias above (raw units).",
        num(-t[(0, 1)]),
        num(t[(0, 2)]),
        num(-t[(1, 2)])
    );
    let _ = writeln!(
        s,
        "# imu_tk's frame has z along the sensor's z axis; accelcal's has x along the sensor's x axis. The same\n\
         # vector in accelcal's frame is R^T * a, R (rows) = [{} {} {}; {} {} {}; {} {} {}].",
        num(r[(0, 0)]),
        num(r[(0, 1)]),
        num(r[(0, 2)]),
        num(r[(1, 0)]),
        num(r[(1, 1)]),
        num(r[(1, 2)]),
        num(r[(2, 0)]),
        num(r[(2, 1)]),
        num(r[(2, 2)])
    );
    s
}

/// How the raw unit relates to m/s², for targets that expect m/s² on input (ArduPilot's
/// driver and Kalibr's ROS messages have already applied a datasheet scale).
#[derive(Debug, Clone, PartialEq)]
pub struct NominalUnit {
    /// Raw units per 1 g that the target's driver is assumed to divide by.
    pub raw_per_g: f64,
    /// In words, for the file's comment.
    pub what: String,
}

impl NominalUnit {
    /// m/s² per raw unit.
    pub fn m_s2_per_raw(&self) -> f64 {
        STANDARD_GRAVITY / self.raw_per_g
    }

    /// Whether the raw readings are already m/s².
    pub fn is_ms2(&self) -> bool {
        self.raw_per_g == STANDARD_GRAVITY
    }
}

/// Guesses the nominal unit from the fitted scale: g (1 per g), m/s² (9.80665 per g), or
/// counts at a power-of-two sensitivity (2^6…2^16 LSB/g, the ranges of MEMS parts), whichever
/// is within 15 %. Otherwise the measured mean scale is used and the comment says so.
pub fn nominal_unit(p: &Params) -> NominalUnit {
    let mean_b = p.scale.iter().map(|b| b.abs()).sum::<f64>() / 3.0;
    let per_g = mean_b * STANDARD_GRAVITY;
    let mut cands: Vec<(f64, String)> = vec![
        (1.0, "raw readings in g".into()),
        (STANDARD_GRAVITY, "raw readings in m/s²".into()),
    ];
    for k in 6..=16 {
        let c = f64::from(1u32 << k);
        cands.push((c, format!("raw counts at a nominal {c} LSB/g")));
    }
    let best = cands
        .into_iter()
        .map(|(c, w)| ((per_g / c).ln().abs(), c, w))
        .filter(|(d, _, _)| d.is_finite())
        .min_by(|a, b| a.0.total_cmp(&b.0));
    match best {
        Some((d, c, what)) if d < 1.15f64.ln() => NominalUnit { raw_per_g: c, what },
        _ if per_g.is_finite() && per_g > 0.0 => NominalUnit {
            raw_per_g: per_g,
            what: format!(
                "no nominal unit recognised: the measured mean scale {per_g:.6} raw/g is used"
            ),
        },
        _ => NominalUnit {
            raw_per_g: 1.0,
            what: "scale unusable: raw readings assumed in g".into(),
        },
    }
}

/// The driver scale: `--nominal-scale` when given, else recognised from `p`.
fn driver_unit(p: &Params, given: Option<f64>) -> Result<NominalUnit, ExportError> {
    match given {
        Some(n) if n.is_finite() && n > 0.0 => Ok(NominalUnit {
            raw_per_g: n,
            what: format!("--nominal-scale {n} raw units per g"),
        }),
        Some(n) => Err(ExportError::BadNominalScale(n)),
        None => Ok(nominal_unit(p)),
    }
}

/// ArduPilot's limits on an accelerometer calibration: offsets within ±3.5 m/s²
/// (`AP_InertialSensor::_accel_max_abs_offsets`, the default), scales within 0.8–1.2.
pub const ARDUPILOT_MAX_ABS_OFFSET_MS2: f64 = 3.5;
/// See [`ARDUPILOT_MAX_ABS_OFFSET_MS2`].
pub const ARDUPILOT_SCALE_RANGE: (f64, f64) = (0.8, 1.2);

/// ArduPilot's `INS_ACCOFFS_*` (m/s²) and `INS_ACCSCAL_*` (multipliers).
///
/// ArduPilot corrects a driver's m/s² reading `r` as `(r − OFFS)·SCAL` per axis
/// (`AP_InertialSensor_Backend::_rotate_and_correct_accel`, in the sensor frame). With the
/// driver's `r = k·raw` (k = [`NominalUnit::m_s2_per_raw`]) and the axis-wise model
/// `a = (raw − s)/b`: `OFFS = k·s`, `SCAL = 1/(k·b)`. The skew cannot be expressed, so the
/// offsets and scales are those of the six-parameter fit (angles held at 90°), the best
/// diagonal calibration, not the nine-parameter ones with the angles cut off.
pub fn ardupilot_params(fit: &FitResult, nom: &NominalUnit) -> ([f64; 3], [f64; 3]) {
    let p = &fit.six_param;
    let k = nom.m_s2_per_raw();
    (p.offset.map(|s| k * s), p.scale.map(|b| 1.0 / (k * b)))
}

fn ardupilot(input: &ExportInput) -> Result<Exported, ExportError> {
    let fit = input.fit;
    let nom = driver_unit(&fit.six_param, input.nominal_raw_per_g)?;
    if input.nominal_raw_per_g.is_none() && !nom.is_ms2() {
        return Err(ExportError::NeedsNominalScale {
            target: "ardupilot",
            what: nom.what,
        });
    }
    let (offs, scal) = ardupilot_params(fit, &nom);
    let mut warnings = Vec::new();
    for (i, ax) in ["X", "Y", "Z"].iter().enumerate() {
        if !(offs[i].abs() <= ARDUPILOT_MAX_ABS_OFFSET_MS2) {
            warnings.push(format!(
                "INS_ACCOFFS_{ax} = {:.6} m/s² is outside ArduPilot's ±{ARDUPILOT_MAX_ABS_OFFSET_MS2} m/s²: ArduPilot will reject it; check --nominal-scale",
                offs[i]
            ));
        }
        let (lo, hi) = ARDUPILOT_SCALE_RANGE;
        if !(lo <= scal[i] && scal[i] <= hi) {
            warnings.push(format!(
                "INS_ACCSCAL_{ax} = {:.6} is outside ArduPilot's {lo}–{hi}: ArduPilot will reject it; check --nominal-scale",
                scal[i]
            ));
        }
    }
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# ArduPilot accelerometer parameters written by accelcal.\n\
         # Apply: load this file in the ground station (Mission Planner: Config > Full Parameter List >\n\
         #   Load from file; MAVProxy: `param load FILE`), then reboot. ArduPilot applies\n\
         #   a = (r - INS_ACCOFFS)*INS_ACCSCAL per axis, r the driver's m/s^2 reading:\n\
         #   INS_ACCOFFS in m/s^2 (the reading at zero specific force), INS_ACCSCAL a multiplier (~1).\n\
         # Keeps only offsets and scales: the axis skew (non-orthogonality) is DROPPED;\n\
         #   they come from accelcal's six-parameter fit (angles held at 90 deg)."
    );
    let _ = writeln!(
        s,
        "# six-parameter RMS |a|-g = {:.4e} m/s^2, nine-parameter {:.4e} m/s^2; skew significant: {}.",
        fit.six_param_rms_residual, fit.rms_residual, fit.skew_significant
    );
    let _ = writeln!(
        s,
        "# Driver scale: {} (r = raw * {:.9e} m/s^2).",
        nom.what,
        nom.m_s2_per_raw()
    );
    s.push_str(
        "# Assumes accelcal's x,y,z are the driver's sensor axes (same order and signs, before\n\
         # AHRS_ORIENTATION). If the driver negates an axis, negate that offset; its scale is unchanged.\n",
    );
    let _ = writeln!(s, "# g = {} m/s^2 ({}).", fit.g, one_line(input.g_source));
    for w in &warnings {
        let _ = writeln!(s, "# OUT OF RANGE: {w}");
    }
    for (i, ax) in ["X", "Y", "Z"].iter().enumerate() {
        let _ = writeln!(s, "INS_ACCOFFS_{ax},{:.6}", offs[i]);
    }
    for (i, ax) in ["X", "Y", "Z"].iter().enumerate() {
        let _ = writeln!(s, "INS_ACCSCAL_{ax},{:.6}", scal[i]);
    }
    Ok(Exported {
        files: vec![ExportFile { tag: "", text: s }],
        warnings,
    })
}

/// Kalibr's accelerometer `M` (true → measured, `alpha = M·(C_i_b·a) + b` in Kalibr's
/// `IccScaledMisalignedImu`, measured in m/s² through the driver scale) and the constant
/// offset in the same unit: `M_kalibr = k·M⁻¹ = k·diag(b)·Eᵀ`, lower triangular like Kalibr's,
/// `offset = k·s`.
pub fn kalibr_matrix(fit: &FitResult, nom: &NominalUnit) -> (Matrix3<f64>, Vector3<f64>) {
    let k = nom.m_s2_per_raw();
    let m = matrix(&fit.params)
        .try_inverse()
        .unwrap_or_else(|| Matrix3::from_element(f64::NAN));
    (m * k, Vector3::from(fit.params.offset) * k)
}

/// Gyroscope figures Kalibr requires in its IMU file. accelcal calibrates no gyroscope: these
/// are deliberately large placeholders (they only make Kalibr trust the gyroscope less) and
/// the file says so on their lines.
pub(crate) const GYRO_NOISE_DENSITY_PLACEHOLDER: f64 = 1e-2;
pub(crate) const GYRO_RANDOM_WALK_PLACEHOLDER: f64 = 1e-3;

/// `imu.yaml`, the input `kalibr_calibrate_imu_camera --imu` reads (Kalibr's `ImuParameters`:
/// top-level `rostopic`, `update_rate` and the four noise figures, each > 0), and beside it
/// the intrinsics in the `imu0:` layout of Kalibr's IMU results.
fn kalibr(input: &ExportInput) -> Result<Exported, ExportError> {
    let fit = input.fit;
    let noise = crate::noise::estimate(fit, input.poses).ok_or(ExportError::NoTiming)?;
    let (Some(rate), Some(density)) = (noise.rate_hz, noise.noise_density) else {
        return Err(ExportError::NoTiming);
    };
    let nom = driver_unit(&fit.params, input.nominal_raw_per_g)?;
    let mut warnings = Vec::new();
    if input.nominal_raw_per_g.is_none() && !nom.is_ms2() {
        warnings.push(format!(
            "kalibr: the intrinsics assume a driver that publishes m/s² with {}; pass --nominal-scale if the driver uses another",
            nom.what
        ));
    }
    let rw_basis = match noise.random_walk_basis {
        crate::noise::RandomWalkBasis::LongestHold { hold_s } => {
            format!("upper bound from the variance of the longest quiet hold ({hold_s:.1} s)")
        }
        crate::noise::RandomWalkBasis::Session { span_s } => {
            format!("upper bound from the fit's residuals over the session ({span_s:.0} s)")
        }
        crate::noise::RandomWalkBasis::Conservative => {
            "no timing: a deliberately large conservative value".into()
        }
    };
    let fig = crate::kalibr_noise::KalibrNoise::choose(
        input.noise_record,
        density,
        noise.random_walk,
        &rw_basis,
    );
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Kalibr IMU configuration written by accelcal: the file `kalibr_calibrate_imu_camera --imu` reads.\n\
         # Apply: kalibr_calibrate_imu_camera --imu THIS_FILE --imu-models scale-misalignment ...; the\n\
         #   accelerometer intrinsics (Kalibr's accelerometers.M) are in the -intrinsics file beside it."
    );
    match input.noise_record {
        Some((r, source)) => {
            let _ = writeln!(
                s,
                "# Noise from the Allan deviation of a still record (accelcal noise, {source}: {:.0} s at\n\
                 #   {:.3} Hz): density = the -1/2 line read at tau = 1 s, random walk = the +1/2 line read\n\
                 #   at tau = 3 s, worst axis of each sensor. Kalibr's docs advise inflating noise figures.",
                r.duration_s, r.rate_hz
            );
            if fig.accel_density_from_holds {
                let _ = writeln!(s, "#   The record showed no white part: the accelerometer density is the holds' shortcut below.");
            }
        }
        None => {
            let _ = writeln!(s, "# No noise record (fit --noise FILE, from `accelcal noise`): the noise figures are shortcuts.");
        }
    }
    if input.noise_record.is_none() || fig.accel_density_from_holds {
        let _ = writeln!(
            s,
            "# Accelerometer noise density estimated by accelcal from {} still holds at {:.3} Hz (median\n\
             #   per-sample sigma {:.3e} m/s^2, worst axis; density = sigma / sqrt(update_rate), Kalibr's\n\
             #   convention, valid only for an undecimated output). Holds that were not perfectly still only raise it.",
            noise.poses, rate, noise.sample_sigma_ms2
        );
    }
    let _ = writeln!(
        s,
        "accelerometer_noise_density: {}  # m/s^2/sqrt(Hz), {}",
        yaml_num(fig.accel_density),
        fig.accel_density_words
    );
    let _ = writeln!(
        s,
        "accelerometer_random_walk: {}  # m/s^3/sqrt(Hz), {}",
        yaml_num(fig.accel_random_walk),
        fig.accel_random_walk_words
    );
    let _ = writeln!(
        s,
        "gyroscope_noise_density: {}  # rad/s/sqrt(Hz), {}",
        yaml_num(fig.gyro_density),
        fig.gyro_words
    );
    let _ = writeln!(
        s,
        "gyroscope_random_walk: {}  # rad/s^2/sqrt(Hz), {}",
        yaml_num(fig.gyro_random_walk),
        fig.gyro_rw_words
    );
    let _ = writeln!(s, "rostopic: /imu0  # the IMU's ROS topic: edit to yours");
    let _ = writeln!(
        s,
        "update_rate: {}  # Hz, measured from the sample times",
        yaml_num(rate)
    );
    let main = s;

    let (mk, off) = kalibr_matrix(fit, &nom);
    let row = |m: &Matrix3<f64>, i: usize| {
        format!(
            "[{}, {}, {}]",
            yaml_num(m[(i, 0)]),
            yaml_num(m[(i, 1)]),
            yaml_num(m[(i, 2)])
        )
    };
    let mut s = String::new();
    s.push_str(
        "# Kalibr IMU intrinsics written by accelcal (the imu0 block of Kalibr's IMU results).\n\
         # Apply: Kalibr's scale-misalignment model, alpha = M * (C_i_b * a) + bias\n\
         #   (IccScaledMisalignedImu), alpha in m/s^2 as the driver publishes it: use accelerometers.M\n\
         #   as the initial/fixed M; true a = M^-1 * (alpha - offset_m_s2). M = k * diag(b) * E^T, the\n\
         #   inverse of accelcal's M, lower triangular like Kalibr's; accelcal pins the frame to the\n\
         #   sensor axes, so C_i_b is the identity here.\n",
    );
    let _ = writeln!(
        s,
        "#   k = {:.9e} m/s^2 per raw unit: {}.",
        nom.m_s2_per_raw(),
        nom.what
    );
    s.push_str(
        "# Kalibr's bias is a random-walk state it estimates itself, so the constant offset is given\n\
         #   under `accelcal` (not a Kalibr key) for use as an initial bias or to subtract upstream.\n\
",
    );
    if fig.gyro_measured {
        s.push_str("# Gyroscope: not calibrated by accelcal; its noise figures are from the noise record.\n");
    } else {
        s.push_str(
            "# Gyroscope: NOT CALIBRATED by accelcal; its noise figures are placeholders.\n",
        );
    }
    let _ = writeln!(s, "imu0:");
    let _ = writeln!(s, "  model: scale-misalignment");
    let _ = writeln!(s, "  rostopic: /imu0");
    let _ = writeln!(s, "  update_rate: {}", yaml_num(rate));
    let _ = writeln!(
        s,
        "  accelerometer_noise_density: {}",
        yaml_num(fig.accel_density)
    );
    let _ = writeln!(
        s,
        "  accelerometer_random_walk: {}",
        yaml_num(fig.accel_random_walk)
    );
    let gyro_note = if fig.gyro_measured {
        ""
    } else {
        "  # NOT CALIBRATED: placeholder"
    };
    let _ = writeln!(
        s,
        "  gyroscope_noise_density: {}{gyro_note}",
        yaml_num(fig.gyro_density)
    );
    let _ = writeln!(
        s,
        "  gyroscope_random_walk: {}{gyro_note}",
        yaml_num(fig.gyro_random_walk)
    );
    let _ = writeln!(s, "  accelerometers:");
    let _ = writeln!(s, "    M:");
    for i in 0..3 {
        let _ = writeln!(s, "    - {}", row(&mk, i));
    }
    let _ = writeln!(s, "  accelcal:");
    let _ = writeln!(
        s,
        "    offset_m_s2: [{}, {}, {}]",
        yaml_num(off[0]),
        yaml_num(off[1]),
        yaml_num(off[2])
    );
    let _ = writeln!(s, "    g: {}", yaml_num(fit.g));
    let _ = writeln!(s, "    g_source: {:?}", one_line(input.g_source));
    let _ = writeln!(s, "    gyroscope: not calibrated");
    Ok(Exported {
        files: vec![
            ExportFile {
                tag: "",
                text: main,
            },
            ExportFile {
                tag: "intrinsics",
                text: s,
            },
        ],
        warnings,
    })
}

fn c_header(fit: &FitResult, g_source: &str) -> String {
    let m = matrix(&fit.params);
    let p = &fit.params;
    let sg = &fit.sigma;
    let mut s = String::new();
    s.push_str("/* Accelerometer calibration written by accelcal (seed9 model).\n");
    s.push_str(
        " *\n *   a = ACCEL_M * (raw - ACCEL_OFFSET)   (a in m/s^2, raw in the sensor's units)\n *\n\
         * Apply: #include this header and call accel_calibrate(raw, a) on each reading (raw as the\n\
         * log or stream accelcal calibrated gave it, same axis order); |a| = ACCEL_G at rest.\n *\n",
    );
    let _ = writeln!(
        s,
        " * g = {} m/s^2 ({}).",
        fit.g,
        one_line(g_source).replace("*/", "* /")
    );
    let _ = writeln!(
        s,
        " * offsets s = {:.6e} {:.6e} {:.6e} (1-sigma {:.2e} {:.2e} {:.2e}) raw",
        p.offset[0], p.offset[1], p.offset[2], sg[0], sg[1], sg[2]
    );
    let _ = writeln!(
        s,
        " * scales  b = {:.6e} {:.6e} {:.6e} (1-sigma {:.2e} {:.2e} {:.2e}) raw per m/s^2",
        p.scale[0], p.scale[1], p.scale[2], sg[3], sg[4], sg[5]
    );
    let _ = writeln!(
        s,
        " * angles phi psi theta = {:.4} {:.4} {:.4} deg (1-sigma {:.3} {:.3} {:.3})",
        p.phi_rad.to_degrees(),
        p.psi_rad.to_degrees(),
        p.theta_rad.to_degrees(),
        sg[6].to_degrees(),
        sg[7].to_degrees(),
        sg[8].to_degrees()
    );
    let _ = writeln!(
        s,
        " * RMS |a|-g = {:.3e} m/s^2, held-out error RMS {:.4} % / max {:.4} % of g, {} poses.\n */",
        fit.rms_residual,
        100.0 * fit.holdout.rms,
        100.0 * fit.holdout.max,
        fit.used.len()
    );
    s.push_str("#ifndef ACCELCAL_CALIBRATION_H\n#define ACCELCAL_CALIBRATION_H\n\n");
    s.push_str("static const double ACCEL_M[3][3] = {\n");
    for i in 0..3 {
        let _ = writeln!(
            s,
            "    {{{}, {}, {}}},",
            num(m[(i, 0)]),
            num(m[(i, 1)]),
            num(m[(i, 2)])
        );
    }
    s.push_str("};\n");
    let _ = writeln!(
        s,
        "static const double ACCEL_OFFSET[3] = {{{}, {}, {}}};",
        num(p.offset[0]),
        num(p.offset[1]),
        num(p.offset[2])
    );
    let _ = writeln!(s, "static const double ACCEL_G = {};", num(fit.g));
    s.push_str(
        "\n/* a = ACCEL_M * (raw - ACCEL_OFFSET), m/s^2. */\n\
         static inline void accel_calibrate(const double raw[3], double a[3])\n{\n\
         \x20   double d[3];\n\
         \x20   for (int i = 0; i < 3; i++) d[i] = raw[i] - ACCEL_OFFSET[i];\n\
         \x20   for (int i = 0; i < 3; i++)\n\
         \x20       a[i] = ACCEL_M[i][0] * d[0] + ACCEL_M[i][1] * d[1] + ACCEL_M[i][2] * d[2];\n\
         }\n",
    );
    s.push_str("\n#endif /* ACCELCAL_CALIBRATION_H */\n");
    s
}

/// Free text (a g source given by the user) kept on one comment line.
fn one_line(s: &str) -> String {
    s.replace(['\n', '\r'], " ")
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::fit::{fit, FitOptions};

    /// A fit of an MPU-6050-like sensor (counts, 16384 LSB/g nominal, a few % off, skewed) from
    /// 26 cube directions with a little deterministic noise; 4 s holds at 100 Hz, 5 s apart.
    pub(crate) fn synthetic() -> (FitResult, Vec<Pose>, Params) {
        let truth = Params {
            offset: [310.0, -205.0, 1850.0],
            scale: [1710.0, 1655.0, 1698.0],
            phi_rad: 90.4f64.to_radians(),
            psi_rad: 89.7f64.to_radians(),
            theta_rad: 90.2f64.to_radians(),
        };
        let g = STANDARD_GRAVITY;
        let mut poses = Vec::new();
        let mut k = 0u32;
        for x in -1i32..=1 {
            for y in -1i32..=1 {
                for z in -1i32..=1 {
                    if x == 0 && y == 0 && z == 0 {
                        continue;
                    }
                    let d = Vector3::new(x as f64, y as f64, z as f64).normalize() * g;
                    let mut raw = truth.invert([d[0], d[1], d[2]]).expect("valid truth");
                    for r in raw.iter_mut() {
                        k = k.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                        *r += ((k >> 16) % 100) as f64 / 100.0 - 0.5;
                    }
                    let mut p = Pose::from_mean(raw, [9.0; 3], 400);
                    p.t_start_s = 5.0 * poses.len() as f64;
                    p.t_end_s = p.t_start_s + 3.99;
                    poses.push(p);
                }
            }
        }
        let f = fit(&poses, &FitOptions::default(), None).expect("fit");
        (f, poses, truth)
    }

    fn input<'a>(f: &'a FitResult, poses: &'a [Pose], nominal: Option<f64>) -> ExportInput<'a> {
        ExportInput {
            fit: f,
            poses,
            g_source: "standard gravity",
            nominal_raw_per_g: nominal,
            noise_record: None,
            thermal: None,
        }
    }

    fn main_text(fmt: ExportFormat, i: &ExportInput) -> String {
        export(fmt, i).expect("export").files[0].text.clone()
    }

    fn numbers(s: &str) -> Vec<f64> {
        s.lines()
            .take_while(|l| !l.starts_with('#'))
            .flat_map(|l| l.split_whitespace())
            .filter_map(|t| t.parse().ok())
            .collect()
    }

    fn raws() -> [[f64; 3]; 3] {
        [
            [16700.0, 300.0, 2000.0],
            [-15000.0, 9000.0, -3000.0],
            [100.0, -200.0, -14000.0],
        ]
    }

    #[test]
    fn export_imu_tk_is_upper_triangular_and_gives_the_same_vectors() {
        let (f, poses, _) = synthetic();
        let text = main_text(ExportFormat::ImuTk, &input(&f, &poses, None));
        // What `CalibratedTriad::load` reads: the first 21 whitespace-separated numbers.
        let v = numbers(&text);
        assert_eq!(v.len(), 21, "{text}");
        let t = Matrix3::from_row_slice(&v[0..9]);
        let k = Matrix3::from_row_slice(&v[9..18]);
        let b = Vector3::new(v[18], v[19], v[20]);
        // imu_tk's accelerometer structure: mis_xz = mis_xy = mis_yx = 0, unit diagonal.
        for i in 0..3 {
            assert_eq!(t[(i, i)], 1.0);
            for j in 0..i {
                assert_eq!(t[(i, j)], 0.0, "T[{i},{j}]");
            }
            for j in 0..3 {
                if i != j {
                    assert_eq!(k[(i, j)], 0.0);
                }
            }
            assert!(k[(i, i)] > 0.0);
        }
        // The skew is kept: T is not the identity.
        assert!(t[(0, 1)].abs() > 1e-4 || t[(1, 2)].abs() > 1e-4, "{t}");
        // The rotation from the comment takes imu_tk's vector into accelcal's frame.
        let rline = text
            .lines()
            .find(|l| l.contains("R (rows) = ["))
            .expect("R");
        let inner = rline.split_once("= [").unwrap().1.trim_end_matches("].");
        let r: Vec<f64> = inner
            .split([' ', ';'])
            .filter_map(|x| x.parse().ok())
            .collect();
        assert_eq!(r.len(), 9, "{rline}");
        let r = Matrix3::from_row_slice(&r);
        assert!((r * r.transpose() - Matrix3::identity()).abs().max() < 1e-12);
        assert!((r.determinant() - 1.0).abs() < 1e-12);
        let cal = f.params.calibration().expect("cal");
        for raw in raws() {
            let ours = Vector3::from(cal.apply(raw));
            let theirs = t * k * (Vector3::from(raw) - b);
            assert!((theirs.norm() - ours.norm()).abs() < 1e-12 * ours.norm());
            let back = r.transpose() * theirs;
            assert!((back - ours).norm() < 1e-12 * ours.norm(), "{back} {ours}");
        }
        assert!(text.contains("in m/s^2") && !text.contains("unit of g"));
    }

    #[test]
    fn export_c_header_reads_back() {
        let (f, poses, _) = synthetic();
        let i = ExportInput {
            g_source: "standard gravity */ evil",
            ..input(&f, &poses, None)
        };
        let text = main_text(ExportFormat::CHeader, &i);
        assert!(text.contains("static const double ACCEL_M[3][3]"));
        assert!(text.contains("accel_calibrate(const double raw[3], double a[3])"));
        assert!(!text.contains("*/ evil"));
        let grab = |key: &str| -> Vec<f64> {
            let start = text.find(key).expect("key");
            let body = &text[start..];
            let end = body.find(';').expect("end");
            body[..end]
                .split(['{', '}', ',', '=', ' ', '\n'])
                .filter_map(|t| t.parse().ok())
                .collect()
        };
        // "ACCEL_M[3][3]" stays one token (brackets are not split), so it adds no numbers.
        let m = grab("ACCEL_M[3][3] =");
        assert_eq!(m.len(), 9);
        let o = grab("ACCEL_OFFSET[3] =");
        assert_eq!(o.len(), 3);
        let mm = matrix(&f.params);
        for i in 0..3 {
            assert_eq!(o[i], f.params.offset[i]);
            for j in 0..3 {
                assert_eq!(m[3 * i + j], mm[(i, j)]);
            }
        }
    }

    fn ap_value(text: &str, name: &str) -> f64 {
        text.lines()
            .find_map(|l| l.strip_prefix(&format!("{name},")))
            .and_then(|v| v.parse().ok())
            .expect(name)
    }

    #[test]
    fn export_ardupilot_refuses_counts_without_a_driver_scale() {
        let (f, poses, _) = synthetic();
        let e = export(ExportFormat::ArduPilot, &input(&f, &poses, None)).unwrap_err();
        assert!(matches!(e, ExportError::NeedsNominalScale { .. }), "{e}");
        assert!(e.to_string().contains("--nominal-scale"), "{e}");
        assert!(e.to_string().contains("16384 LSB/g"), "{e}");
        assert!(export(ExportFormat::ArduPilot, &input(&f, &poses, Some(-1.0))).is_err());
    }

    #[test]
    fn export_ardupilot_offsets_and_scales() {
        let (f, poses, truth) = synthetic();
        let out = export(ExportFormat::ArduPilot, &input(&f, &poses, Some(16384.0))).unwrap();
        assert!(out.warnings.is_empty(), "{:?}", out.warnings);
        let text = &out.files[0].text;
        assert!(text.contains("skew") && text.contains("DROPPED"));
        assert!(text.contains("Apply:"), "{text}");
        let k = STANDARD_GRAVITY / 16384.0;
        let get = |n: &str| ap_value(text, n);
        let offs = [
            get("INS_ACCOFFS_X"),
            get("INS_ACCOFFS_Y"),
            get("INS_ACCOFFS_Z"),
        ];
        let scal = [
            get("INS_ACCSCAL_X"),
            get("INS_ACCSCAL_Y"),
            get("INS_ACCSCAL_Z"),
        ];
        // Offsets in m/s², scales near 1 — ArduPilot's conventions and ranges.
        for i in 0..3 {
            assert!((offs[i] - truth.offset[i] * k).abs() < 0.01, "{offs:?}");
            assert!(offs[i].abs() <= ARDUPILOT_MAX_ABS_OFFSET_MS2);
            assert!((scal[i] - 1.0).abs() < 0.1, "{scal:?}");
        }
        // ArduPilot's correction of the driver reading equals the six-parameter calibration.
        let six = f.six_param.calibration().expect("six");
        for raw in raws() {
            let ours = six.apply(raw);
            for i in 0..3 {
                let ap = (raw[i] * k - offs[i]) * scal[i];
                assert!(
                    (ap - ours[i]).abs() < 1e-4 * ours[i].abs().max(1.0),
                    "{ap} {}",
                    ours[i]
                );
            }
        }
    }

    #[test]
    fn export_ardupilot_flags_values_outside_its_ranges() {
        let (f, poses, _) = synthetic();
        // The wrong driver scale (half the sensitivity): scales near 0.5, offsets doubled.
        let out = export(ExportFormat::ArduPilot, &input(&f, &poses, Some(8192.0))).unwrap();
        let text = &out.files[0].text;
        assert!(
            out.warnings.iter().any(|w| w.starts_with("INS_ACCSCAL_X")),
            "{:?}",
            out.warnings
        );
        assert_eq!(text.matches("# OUT OF RANGE:").count(), out.warnings.len());
        // An offset of 3.5 m/s² and more is flagged: the +Z offset of 1850 counts at 4096 LSB/g.
        let out = export(ExportFormat::ArduPilot, &input(&f, &poses, Some(4096.0))).unwrap();
        assert!(
            out.warnings.iter().any(|w| w.starts_with("INS_ACCOFFS_Z")),
            "{:?}",
            out.warnings
        );
        // In m/s² (a phone): no flag needed, no driver scale asked.
        let ms2 = Params::orthogonal([0.1, -0.2, 0.3], [1.01, 0.99, 1.0]);
        let mut g = f.clone();
        g.six_param = ms2;
        g.params = ms2;
        let out = export(ExportFormat::ArduPilot, &input(&g, &poses, None)).unwrap();
        assert!(out.warnings.is_empty(), "{:?}", out.warnings);
        assert!((ap_value(&out.files[0].text, "INS_ACCOFFS_X") - 0.1).abs() < 1e-6);
    }

    #[test]
    fn export_kalibr_input_and_intrinsics() {
        let (f, poses, _) = synthetic();
        let out = export(ExportFormat::Kalibr, &input(&f, &poses, None)).unwrap();
        assert_eq!(out.files.len(), 2);
        assert_eq!(out.files[1].tag, "intrinsics");
        let main = &out.files[0].text;
        assert!(!main.contains(".nan"), "{main}");
        let value = |text: &str, key: &str| -> f64 {
            text.lines()
                .find_map(|l| l.trim().strip_prefix(&format!("{key}:")))
                .and_then(|v| v.split('#').next())
                .and_then(|v| v.trim().parse().ok())
                .unwrap_or_else(|| panic!("{key} in {text}"))
        };
        for key in [
            "accelerometer_noise_density",
            "accelerometer_random_walk",
            "gyroscope_noise_density",
            "gyroscope_random_walk",
            "update_rate",
        ] {
            let v = value(main, key);
            assert!(v.is_finite() && v > 0.0, "{key} {v}");
        }
        assert!((value(main, "update_rate") - 100.0).abs() < 1e-9);
        // 3 counts of σ per sample through M (≈ 1/1700 m/s² per count), at 100 Hz.
        let d = value(main, "accelerometer_noise_density");
        assert!((d - 3.0 / 1655.0 / 10.0).abs() < 0.05 * d, "{d}");
        assert!(main
            .lines()
            .filter(|l| l.starts_with("gyroscope_"))
            .all(|l| l.contains("NOT CALIBRATED")));

        let text = &out.files[1].text;
        assert!(text.contains("model: scale-misalignment"));
        assert!(!text.contains(".nan"));
        let rows: Vec<Vec<f64>> = text
            .lines()
            .filter_map(|l| l.trim().strip_prefix("- ["))
            .map(|l| {
                l.trim_end_matches(']')
                    .split(',')
                    .filter_map(|t| t.trim().parse().ok())
                    .collect()
            })
            .collect();
        assert_eq!(rows.len(), 3);
        // Every float in both files in PyYAML's float form.
        for tok in [main.as_str(), text.as_str()]
            .iter()
            .flat_map(|t| t.lines())
            .filter_map(|l| l.split('#').next())
            .flat_map(|l| l.split([' ', '[', ']', ',']))
            .filter(|t| t.parse::<f64>().is_ok())
        {
            assert!(tok.contains('.'), "{tok}");
            if let Some((_, e)) = tok.split_once('e') {
                assert!(e.starts_with(['+', '-']), "{tok}");
            }
        }
        for n in [0.0, 1.0, -2.5e-7, 9.80665, 1.0235199966885027, 3e20] {
            let y = yaml_num(n);
            // PyYAML's float pattern: a dot, and a signed exponent if any.
            assert!(
                y.contains('.') && !y.contains("e0") && !y.contains("e2"),
                "{y}"
            );
            assert_eq!(y.parse::<f64>().ok(), Some(n), "{y}");
        }
        let mk = Matrix3::from_fn(|i, j| rows[i][j]);
        let off: Vec<f64> = text
            .lines()
            .find_map(|l| l.trim().strip_prefix("offset_m_s2: ["))
            .expect("offset")
            .trim_end_matches(']')
            .split(',')
            .filter_map(|t| t.trim().parse().ok())
            .collect();
        let k = STANDARD_GRAVITY / 16384.0;
        let cal = f.params.calibration().expect("cal");
        let inv = mk.try_inverse().expect("invertible");
        for raw in raws() {
            // Kalibr's true acceleration from the driver's m/s² reading.
            let r = Vector3::from(raw) * k;
            let a = inv * (r - Vector3::new(off[0], off[1], off[2]));
            let ours = cal.apply(raw);
            for i in 0..3 {
                assert!((a[i] - ours[i]).abs() < 1e-9, "{a:?} {ours:?}");
            }
        }
        // Poses without timing: refused, not a placeholder.
        let untimed: Vec<Pose> = poses
            .iter()
            .map(|p| Pose::from_mean(p.mean, p.var, p.n))
            .collect();
        assert_eq!(
            export(ExportFormat::Kalibr, &input(&f, &untimed, None)),
            Err(ExportError::NoTiming)
        );
    }

    #[test]
    fn export_nominal_unit_guess_and_companion_path() {
        let p = |b: f64| Params::orthogonal([0.0; 3], [b; 3]);
        assert_eq!(nominal_unit(&p(1.0)).raw_per_g, STANDARD_GRAVITY);
        assert!(nominal_unit(&p(1.0)).is_ms2());
        assert_eq!(nominal_unit(&p(1.02 / STANDARD_GRAVITY)).raw_per_g, 1.0);
        assert_eq!(nominal_unit(&p(415.0)).raw_per_g, 4096.0);
        let odd = nominal_unit(&p(40.0));
        assert!(odd.what.contains("no nominal unit"), "{}", odd.what);
        assert_eq!(
            "C-Header".parse::<ExportFormat>(),
            Ok(ExportFormat::CHeader)
        );
        assert!("pdf".parse::<ExportFormat>().is_err());
        assert_eq!(
            companion_path(Path::new("out/imu.yaml"), "intrinsics"),
            PathBuf::from("out/imu-intrinsics.yaml")
        );
        assert_eq!(companion_path(Path::new("imu"), ""), PathBuf::from("imu"));
    }
}
