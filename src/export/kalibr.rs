//! Kalibr's IMU files: `imu.yaml` (the noise figures and rate `kalibr_calibrate_imu_camera
//! --imu` reads) and beside it the accelerometer intrinsics in the `imu0:` layout of Kalibr's
//! results, through the driver's m/s².

use std::fmt::Write as _;

use nalgebra::{Matrix3, Vector3};

use super::kalibr_noise::KalibrNoise;
use super::nominal::driver_unit;
use super::{
    matrix, one_line, yaml_num, ExportError, ExportFile, ExportInput, Exported, NominalUnit,
};
use crate::fit::FitResult;
use crate::noise::{NoiseEstimate, RandomWalkBasis};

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
pub(super) fn kalibr(input: &ExportInput) -> Result<Exported, ExportError> {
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
    let fig = KalibrNoise::choose(
        input.noise_record,
        density,
        noise.random_walk,
        &random_walk_basis_words(&noise.random_walk_basis),
    );
    Ok(Exported {
        files: vec![
            ExportFile {
                tag: "",
                text: imu_yaml(input, &noise, rate, &fig),
            },
            ExportFile {
                tag: "intrinsics",
                text: intrinsics_yaml(input, &nom, rate, &fig),
            },
        ],
        warnings,
    })
}

/// What the accelerometer random walk of the holds' shortcut rests on, for its line's comment.
fn random_walk_basis_words(basis: &RandomWalkBasis) -> String {
    match basis {
        RandomWalkBasis::LongestHold { hold_s } => {
            format!("upper bound from the variance of the longest quiet hold ({hold_s:.1} s)")
        }
        RandomWalkBasis::Session { span_s } => {
            format!("upper bound from the fit's residuals over the session ({span_s:.0} s)")
        }
        RandomWalkBasis::Conservative => {
            "no timing: a deliberately large conservative value".into()
        }
    }
}

/// The main file: how to apply it, where its noise figures come from, then Kalibr's keys.
fn imu_yaml(input: &ExportInput, noise: &NoiseEstimate, rate_hz: f64, fig: &KalibrNoise) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Kalibr IMU configuration written by accelcal: the file `kalibr_calibrate_imu_camera --imu` reads.\n\
         # Apply: kalibr_calibrate_imu_camera --imu THIS_FILE --imu-models scale-misalignment ...; the\n\
         #   accelerometer intrinsics (Kalibr's accelerometers.M) are in the -intrinsics file beside it."
    );
    write_noise_sources(&mut s, input, noise, rate_hz, fig);
    write_noise_figures(&mut s, fig);
    let _ = writeln!(s, "rostopic: /imu0  # the IMU's ROS topic: edit to yours");
    let _ = writeln!(
        s,
        "update_rate: {}  # Hz, measured from the sample times",
        yaml_num(rate_hz)
    );
    s
}

/// The comment on where the noise figures come from: the noise record's Allan deviation, the
/// holds' shortcut, or both (a record without a white part).
fn write_noise_sources(
    s: &mut String,
    input: &ExportInput,
    noise: &NoiseEstimate,
    rate_hz: f64,
    fig: &KalibrNoise,
) {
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
            noise.poses, rate_hz, noise.sample_sigma_ms2
        );
    }
}

/// Kalibr's four noise keys, each with what it rests on.
fn write_noise_figures(s: &mut String, fig: &KalibrNoise) {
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
}

/// The companion file: how Kalibr's scale-misalignment model takes accelcal's calibration,
/// then the `imu0:` block.
fn intrinsics_yaml(
    input: &ExportInput,
    nom: &NominalUnit,
    rate_hz: f64,
    fig: &KalibrNoise,
) -> String {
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
    write_imu0_block(&mut s, input, nom, rate_hz, fig);
    s
}

/// `imu0:` as Kalibr's IMU results lay it out, with accelcal's offset and `g` under
/// `accelcal:` (keys Kalibr does not read).
fn write_imu0_block(
    s: &mut String,
    input: &ExportInput,
    nom: &NominalUnit,
    rate_hz: f64,
    fig: &KalibrNoise,
) {
    let fit = input.fit;
    let (mk, off) = kalibr_matrix(fit, nom);
    let row = |m: &Matrix3<f64>, i: usize| {
        format!(
            "[{}, {}, {}]",
            yaml_num(m[(i, 0)]),
            yaml_num(m[(i, 1)]),
            yaml_num(m[(i, 2)])
        )
    };
    let _ = writeln!(s, "imu0:");
    let _ = writeln!(s, "  model: scale-misalignment");
    let _ = writeln!(s, "  rostopic: /imu0");
    let _ = writeln!(s, "  update_rate: {}", yaml_num(rate_hz));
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
}
