//! The simulated unit's temperature and what it does to the readings: a first-order warm-up
//! beside the linear drift, and a thermal truth (offset cubic and scale slope per axis).
//!
//! Off by default: without a [`ThermalTruth`] the readings do not depend on the temperature
//! and every seed gives the bytes it gave before; the draws of [`draw`] come from their own
//! random stream, so switching it on changes no other draw.

use crate::model::Params;
use accelcal_core::thermal::{ThermalModel, ThermalSource, CRITERION};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// The random stream of the thermal draws (the others use 0–8).
pub const STREAM: u64 = 9;

/// A warm-up towards `end_c` with time constant `tau_s`: `T(t) = T_end − (T_end − T_start)·e^(−t/τ)`,
/// as a board heats after power-on (its own dissipation against the air around it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Warmup {
    /// The temperature it settles at (°C).
    pub end_c: f64,
    /// Time constant (s).
    pub tau_s: f64,
}

/// How the unit's offset and scale depend on its temperature, per axis, in specific force:
/// `s_i(T) = s_i + b_i·Σ c_k·ΔT^k`, `b_i(T) = b_i·(1 + k_i·ΔT)`, `ΔT = T − t_ref_c`; the nine
/// parameters hold at `t_ref_c`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ThermalTruth {
    /// Where the drift is zero (°C).
    pub t_ref_c: f64,
    /// `[axis][k − 1]`: offset drift in m/s² per °C^k.
    pub offset_ms2_per_c_k: [[f64; 3]; 3],
    /// Relative scale slope per axis (1/°C).
    pub scale_slope_per_c: [f64; 3],
}

/// The temperature and its effect, both optional.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Thermal {
    /// The readings' dependence on temperature; `None`: none.
    pub truth: Option<ThermalTruth>,
    /// A warm-up on top of the linear drift; `None`: the drift alone.
    pub warmup: Option<Warmup>,
}

/// The temperature at stream time `t_s`: start plus the linear drift, plus the warm-up's
/// approach to its end (the same arithmetic as before when there is no warm-up).
pub fn temperature_at(t: &crate::Temperature, w: Option<Warmup>, t_s: f64) -> f64 {
    let mut c = t.start_c + t.drift_c_per_min * t_s / 60.0;
    if let Some(w) = w.filter(|w| w.tau_s > 0.0) {
        c += (w.end_c - t.start_c) * (1.0 - (-t_s / w.tau_s).exp());
    }
    c
}

/// A typical consumer MEMS part's thermal truth from `seed` (own stream): offset drift within
/// ±2 mg/°C, ±0.02 mg/°C², ±5e-4 mg/°C³, scale slope within ±300 ppm/°C.
pub fn draw(seed: u64, t_ref_c: f64) -> ThermalTruth {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(STREAM);
    let mg = crate::model::STANDARD_GRAVITY * 1e-3;
    let lim = [2.0 * mg, 0.02 * mg, 5e-4 * mg];
    ThermalTruth {
        t_ref_c,
        offset_ms2_per_c_k: std::array::from_fn(|_| {
            std::array::from_fn(|k| r.random_range(-lim[k]..=lim[k]))
        }),
        scale_slope_per_c: std::array::from_fn(|_| r.random_range(-300e-6..=300e-6)),
    }
}

impl ThermalTruth {
    /// The same truth as the core's model, in raw units of `p`, valid over `range_c`: the
    /// truth file's `thermal` section (σ zero, orders from the coefficients).
    pub fn model(&self, p: &Params, range_c: (f64, f64)) -> ThermalModel {
        let c: [[f64; 3]; 3] = std::array::from_fn(|i| {
            std::array::from_fn(|k| self.offset_ms2_per_c_k[i][k] * p.scale[i].abs())
        });
        let order = std::array::from_fn(|i| {
            (0..3)
                .rev()
                .find(|&k| c[i][k] != 0.0)
                .map_or(0, |k| k as u8 + 1)
        });
        ThermalModel {
            t_ref_c: self.t_ref_c,
            t_min_c: range_c.0.min(range_c.1),
            t_max_c: range_c.0.max(range_c.1),
            source: ThermalSource::Poses,
            order,
            criterion: CRITERION.into(),
            offset_raw_per_c_k: c,
            offset_sigma_raw_per_c_k: [[0.0; 3]; 3],
            scale_slope_per_c: Some(self.scale_slope_per_c),
            scale_slope_sigma_per_c: Some([0.0; 3]),
            notes: vec!["simulator truth".into()],
        }
    }
}
