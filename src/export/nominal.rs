//! The driver's unit: how many raw units make one g for targets that correct a driver's m/s²
//! (ArduPilot, Kalibr's ROS messages), recognised from the fitted scale or given.

use super::ExportError;
use crate::model::{Params, STANDARD_GRAVITY};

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
pub(super) fn driver_unit(p: &Params, given: Option<f64>) -> Result<NominalUnit, ExportError> {
    match given {
        Some(n) if n.is_finite() && n > 0.0 => Ok(NominalUnit {
            raw_per_g: n,
            what: format!("--nominal-scale {n} raw units per g"),
        }),
        Some(n) => Err(ExportError::BadNominalScale(n)),
        None => Ok(nominal_unit(p)),
    }
}
