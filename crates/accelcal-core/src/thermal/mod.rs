//! The thermal model: how a MEMS accelerometer's offset and scale move with its temperature,
//! fitted from the temperatures the stream carries, and applied before the nine-parameter
//! model.
//!
//! A MEMS bias drifts by about 1–2 mg/°C and a scale by up to a few hundred ppm/°C, so a unit
//! calibrated at 25 °C and flown at 45 °C can carry 20–40 mg of offset error, far beyond the
//! nine-parameter fit's own σ. Per axis `i`, with `ΔT = T − T_ref`:
//!
//! ```text
//! s_i(T) = s_i + c1_i·ΔT + c2_i·ΔT² + c3_i·ΔT³        (offset, raw units)
//! b_i(T) = b_i · (1 + k_i·ΔT)                         (scale, optional)
//! ```
//!
//! where `s`, `b` (and the three angles, which are taken as fixed) are the nine parameters at
//! `T_ref`. A raw reading at `T` is first brought back to what the sensor would have read at
//! `T_ref` ([`ThermalModel::correct`]), then the nine-parameter model calibrates it. This order
//! is the autopilots' too (PX4 subtracts its thermal offset before `CAL_ACC*`, ArduPilot
//! applies `INS_TCAL*` before `INS_ACCOFFS`/`INS_ACCSCAL`), so the exports are the model itself
//! and not a re-fit of it.
//!
//! Two ways to measure it:
//!
//! - [`soak`]: one orientation held still while the unit warms (the PX4 `TC_A*` and ArduPilot
//!   `INS_TCAL*` procedure). In one orientation the change of the raw reading is the offset's
//!   drift; a scale drift shows up there too, as `k_i·b_i·(e_i·a)` in `c1_i` (nothing on an
//!   axis that reads zero, all of it on the axis along gravity), because one orientation
//!   cannot tell them apart. Neither autopilot models a scale over temperature, for that
//!   reason.
//! - `fit::thermal`: the pose sets a rig collects at changing temperature: one joint fit of the nine
//!   parameters, the offset polynomial and, when the poses cover every face at two
//!   temperatures far enough apart, the scale slope.
//!
//! The order of the offset polynomial comes from the data ([`poly::select_order`]: the
//! smallest Bayesian information criterion among orders 0–3), and every coefficient carries a
//! 1-σ from the weighted least-squares covariance, scaled by the reduced χ² when the residuals
//! exceed the measured noise (never below what the noise implies, as in [`crate::fit`]).
//! What the data cannot support is a [`ThermalRefusal`] that says what temperature span and
//! which poses are missing.

pub mod poly;
pub mod soak;

use crate::model::Params;
use serde::{Deserialize, Serialize};

/// How the order was chosen, as the document names it.
pub const CRITERION: &str = "bic";

/// Where a thermal model's coefficients were measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ThermalSource {
    /// One orientation held while the temperature changed: offsets only.
    Soak,
    /// Pose sets at several temperatures: offsets, and the scale slope where the poses allow.
    Poses,
    /// Both: the soak's temperature bins entered the joint fit as poses.
    SoakAndPoses,
}

/// The thermal model of one unit, valid over `t_min_c..=t_max_c` (the temperatures it was
/// measured at). Outside that range it is held at the nearest end, as PX4 and ArduPilot hold
/// theirs: a cubic extrapolated beyond its data runs away.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThermalModel {
    /// The temperature (°C) at which the nine parameters hold and the drift is zero.
    pub t_ref_c: f64,
    /// Lowest temperature (°C) of the data the model was fitted on.
    pub t_min_c: f64,
    /// Highest temperature (°C) of the data the model was fitted on.
    pub t_max_c: f64,
    /// Where the coefficients come from.
    pub source: ThermalSource,
    /// Order (0–3) of each axis's offset polynomial.
    pub order: [u8; 3],
    /// How the order was chosen ([`CRITERION`]).
    pub criterion: String,
    /// Offset drift coefficients per axis: `[axis][k − 1]` is `c_k`, in raw units per °C^k
    /// (zero above the axis's order).
    pub offset_raw_per_c_k: [[f64; 3]; 3],
    /// 1-σ of [`Self::offset_raw_per_c_k`], same layout (zero above the order).
    pub offset_sigma_raw_per_c_k: [[f64; 3]; 3],
    /// Relative scale slope per axis (1/°C; 100e-6 is 100 ppm/°C), when it was fitted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale_slope_per_c: Option<[f64; 3]>,
    /// 1-σ of [`Self::scale_slope_per_c`] (1/°C).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale_slope_sigma_per_c: Option<[f64; 3]>,
    /// What was not fitted and why (e.g. the scale slope), one line each.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub notes: Vec<String>,
}

impl ThermalModel {
    /// `T − T_ref` with `T` held inside the valid range (°C).
    pub fn delta_c(&self, t_c: f64) -> f64 {
        t_c.clamp(
            self.t_min_c.min(self.t_max_c),
            self.t_max_c.max(self.t_min_c),
        ) - self.t_ref_c
    }

    /// Whether `t_c` lies in the range the model was measured over.
    pub fn in_range(&self, t_c: f64) -> bool {
        (self.t_min_c..=self.t_max_c).contains(&t_c)
    }

    /// Offset drift per axis at `t_c` relative to `T_ref` (raw units): `s_i(T) − s_i`.
    pub fn offset_drift(&self, t_c: f64) -> [f64; 3] {
        let d = self.delta_c(t_c);
        std::array::from_fn(|i| poly::eval_no_constant(&self.offset_raw_per_c_k[i], d))
    }

    /// Scale factor per axis at `t_c` relative to `T_ref`: `b_i(T) / b_i`.
    pub fn scale_factor(&self, t_c: f64) -> [f64; 3] {
        let d = self.delta_c(t_c);
        let k = self.scale_slope_per_c.unwrap_or([0.0; 3]);
        std::array::from_fn(|i| 1.0 + k[i] * d)
    }

    /// The nine parameters as they stand at `t_c`: the reference offsets plus the drift, the
    /// reference scales times the slope. `compare` evaluates two documents with this at one
    /// temperature.
    pub fn params_at(&self, p: &Params, t_c: f64) -> Params {
        let ds = self.offset_drift(t_c);
        let f = self.scale_factor(t_c);
        Params {
            offset: std::array::from_fn(|i| p.offset[i] + ds[i]),
            scale: std::array::from_fn(|i| p.scale[i] * f[i]),
            ..*p
        }
    }

    /// The raw reading the sensor would have given at `T_ref` for a reading `raw` taken at
    /// `t_c`: `s + (raw − s − drift) / factor` per axis. `p` is the nine-parameter calibration
    /// at `T_ref`, which then applies to the result unchanged.
    pub fn correct(&self, p: &Params, raw: [f64; 3], t_c: f64) -> [f64; 3] {
        let ds = self.offset_drift(t_c);
        let f = self.scale_factor(t_c);
        std::array::from_fn(|i| p.offset[i] + (raw[i] - p.offset[i] - ds[i]) / f[i])
    }

    /// Why a model read from a file cannot be applied, if it cannot: every number finite, the
    /// range ordered, orders 0–3 with no coefficient above the order.
    pub fn check(&self) -> Result<(), String> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        let flat = |m: &[[f64; 3]; 3]| m.iter().flatten().copied().collect::<Vec<f64>>();
        if !finite(&[self.t_ref_c, self.t_min_c, self.t_max_c]) || self.t_min_c > self.t_max_c {
            return Err(format!(
                "thermal range {}..{} °C (reference {} °C) is not an ordered pair of finite temperatures",
                self.t_min_c, self.t_max_c, self.t_ref_c
            ));
        }
        if !finite(&flat(&self.offset_raw_per_c_k))
            || !finite(&flat(&self.offset_sigma_raw_per_c_k))
        {
            return Err("a thermal offset coefficient or its σ is not a finite number".into());
        }
        if let Some(k) = self.scale_slope_per_c {
            if !finite(&k) || k.iter().any(|k| k.abs() > 0.01) {
                return Err(format!(
                    "thermal scale slope {k:?} per °C is not finite or beyond 1 %/°C"
                ));
            }
        }
        for (i, &o) in self.order.iter().enumerate() {
            let above = self.offset_raw_per_c_k[i][(o as usize).min(3)..].iter();
            if o > 3 || above.clone().any(|c| *c != 0.0) {
                return Err(format!(
                    "thermal offset order {o} of axis {i} is not 0–3, or it has coefficients above it"
                ));
            }
        }
        Ok(())
    }
}

/// Tuning of the thermal fits. The defaults follow the autopilots' procedures where they
/// state a number (a rise of at least 10 °C for a soak) and the measurements otherwise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ThermalOptions {
    /// Highest order of the offset polynomial (at most 3, the autopilots' cubic).
    pub max_order: u8,
    /// Width of a soak's temperature bins (°C): ArduPilot averages every 0.5 °C of rise.
    pub bin_c: f64,
    /// Samples a soak bin needs to count (its variance must be measurable).
    pub min_bin_samples: u64,
    /// Least temperature span of a soak (°C): ArduPilot's and PX4's procedures ask for ≥ 10.
    pub min_span_soak_c: f64,
    /// Least temperature span of a pose set (°C) before an offset drift is fitted.
    pub min_span_poses_c: f64,
    /// Least distance (°C) between the mean temperatures of the colder and the warmer half of
    /// the poses before a scale slope is tried.
    pub min_slope_separation_c: f64,
    /// Largest σ of a scale slope (1/°C) that is kept: a slope known to worse than this
    /// cannot tell a typical 100–300 ppm/°C drift from none, and it is left out with a note.
    pub max_slope_sigma_per_c: f64,
    /// The reference temperature (°C); `None`: the mean of the data (the centre of a soak's
    /// span, the mean pose temperature of a pose set).
    pub t_ref_c: Option<f64>,
}

impl Default for ThermalOptions {
    fn default() -> Self {
        ThermalOptions {
            max_order: 3,
            bin_c: 0.5,
            min_bin_samples: 50,
            min_span_soak_c: 10.0,
            min_span_poses_c: 5.0,
            min_slope_separation_c: 4.0,
            max_slope_sigma_per_c: 30e-6,
            t_ref_c: None,
        }
    }
}

/// Why no thermal model came of the data, with what to do about it (one line each).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ThermalRefusal {
    /// Nothing in the stream carries a temperature.
    #[error("no {what} carries a temperature: record with a temperature column (text: t,x,y,z,temp) or in a format that sends one (WitMotion, MAVLink RAW_IMU, Xsens, VectorNav, MIP)")]
    NoTemperature {
        /// "sample" or "pose".
        what: &'static str,
    },
    /// The temperatures cover too narrow a span.
    #[error("the {what} cover {span_c:.1} °C ({lo_c:.1}–{hi_c:.1} °C); a thermal model needs ≥ {need_c:.1} °C: {todo}")]
    SpanTooSmall {
        /// "soak's samples" or "poses".
        what: &'static str,
        /// The span (°C).
        span_c: f64,
        /// Lowest temperature (°C).
        lo_c: f64,
        /// Highest temperature (°C).
        hi_c: f64,
        /// Least span (°C) needed.
        need_c: f64,
        /// What to record.
        todo: String,
    },
    /// Too few temperature bins or poses for even a constant and a slope.
    #[error("{have} usable {what} of the {need} needed: {todo}")]
    TooFew {
        /// "temperature bins" or "poses with a temperature".
        what: &'static str,
        /// How many there are.
        have: usize,
        /// How many are needed.
        need: usize,
        /// What to record.
        todo: String,
    },
    /// The fit did not solve (a degenerate set, a failed base fit).
    #[error("the thermal fit did not solve: {0}")]
    Fit(String),
}
