//! Acceptance limits (`[accept]`, `fit --accept FILE`) and the verdict they give a
//! calibration: a production rig passes or fails each unit on the parameters themselves
//! (a sensor whose offset is out of its datasheet range is scrap however well it was
//! measured) and on the quality of the fit (a unit whose readings the model cannot explain).
//!
//! Pure: a document in, a verdict out, no clock and no I/O, so the core can attach it to every
//! fit and a replay gives the same verdict.

// The verdict is part of the parameters document, which carries it; it is named here too, as
// what the limits give.
use crate::params_doc::ParamsDoc;
pub use crate::params_doc::{Failed, Outcome, Verdict};
use serde::{Deserialize, Serialize};

/// Every limit is optional: only the given ones are checked. All are "largest allowed".
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AcceptLimits {
    /// Largest |offset| on any axis, m/s² of specific force.
    pub max_offset_ms2: Option<f64>,
    /// Largest |scale − nominal| / nominal on any axis. Without `nominal_scale`, relative to
    /// the mean of the three scales (axes must match each other).
    pub max_scale_rel: Option<f64>,
    /// The datasheet scale, in the document's raw units per m/s² (e.g. 1671.8 counts for
    /// 16384 LSB/g).
    pub nominal_scale: Option<f64>,
    /// Largest |angle − 90°| of any of the three axis angles, degrees.
    pub max_angle_deg: Option<f64>,
    /// Largest RMS of `|a| − g` over the poses, m/s².
    pub max_rms_ms2: Option<f64>,
    /// Largest held-out RMS relative error `| |a| − g | / g`.
    pub max_holdout_rel: Option<f64>,
}

const AXES: [&str; 3] = ["x", "y", "z"];
const ANGLES: [&str; 3] = ["phi", "psi", "theta"];

impl AcceptLimits {
    /// Every limit given must be a positive number (a zero limit fails every unit, a negative
    /// or NaN one is a typo).
    pub fn check(&self) -> Result<(), String> {
        for (name, v) in [
            ("max_offset_ms2", self.max_offset_ms2),
            ("max_scale_rel", self.max_scale_rel),
            ("nominal_scale", self.nominal_scale),
            ("max_angle_deg", self.max_angle_deg),
            ("max_rms_ms2", self.max_rms_ms2),
            ("max_holdout_rel", self.max_holdout_rel),
        ] {
            if let Some(v) = v {
                if !(v.is_finite() && v > 0.0) {
                    return Err(format!("accept.{name} = {v}: expected a positive number"));
                }
            }
        }
        if self.nominal_scale.is_some() && self.max_scale_rel.is_none() {
            return Err("accept.nominal_scale is given without accept.max_scale_rel".into());
        }
        Ok(())
    }

    /// No limit is given (every unit passes).
    pub fn is_empty(&self) -> bool {
        *self == AcceptLimits::default()
    }

    /// The verdict on a fitted document. A quality limit on a document without that quality
    /// (a truth file) fails: nothing that was not measured passes.
    pub fn verdict(&self, doc: &ParamsDoc) -> Verdict {
        let mut failed = Vec::new();
        let mut check = |limit: &str, what: &str, value: f64, max: Option<f64>| {
            if let Some(max) = max {
                // `!(v <= max)`: NaN fails.
                if !(value.abs() <= max) {
                    failed.push(Failed {
                        limit: limit.into(),
                        what: what.into(),
                        value: value.abs(),
                        max,
                    });
                }
            }
        };
        let off = doc.offset_ms2();
        for k in 0..3 {
            check("max_offset_ms2", AXES[k], off[k], self.max_offset_ms2);
        }
        let nominal = self
            .nominal_scale
            .unwrap_or_else(|| doc.scale.iter().sum::<f64>() / 3.0);
        for k in 0..3 {
            let rel = (doc.scale[k] - nominal) / nominal;
            check("max_scale_rel", AXES[k], rel, self.max_scale_rel);
        }
        let a = &doc.angles;
        for (k, angle) in [a.phi, a.psi, a.theta].into_iter().enumerate() {
            let dev_deg = angle.to_degrees() - 90.0;
            check("max_angle_deg", ANGLES[k], dev_deg, self.max_angle_deg);
        }
        check(
            "max_rms_ms2",
            "",
            doc.rms_residual.unwrap_or(f64::NAN),
            self.max_rms_ms2,
        );
        check(
            "max_holdout_rel",
            "",
            doc.holdout_relative_error.map_or(f64::NAN, |h| h.rms),
            self.max_holdout_rel,
        );
        Verdict {
            result: if failed.is_empty() {
                Outcome::Pass
            } else {
                Outcome::Fail
            },
            failed,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Params;
    use crate::params_doc::Holdout;

    fn unit(offset_ms2: [f64; 3]) -> ParamsDoc {
        let scale = [1672.0, 1655.0, 1690.0];
        let p = Params {
            offset: std::array::from_fn(|k| offset_ms2[k] * scale[k]),
            scale,
            phi_rad: 90.3f64.to_radians(),
            psi_rad: 89.6f64.to_radians(),
            theta_rad: 90.2f64.to_radians(),
        };
        let mut d = ParamsDoc::from_params(&p, 9.80665, "standard gravity");
        d.rms_residual = Some(0.004);
        d.holdout_relative_error = Some(Holdout {
            rms: 5e-4,
            max: 1e-3,
        });
        d
    }

    fn limits() -> AcceptLimits {
        AcceptLimits {
            max_offset_ms2: Some(0.5),
            max_scale_rel: Some(0.02),
            nominal_scale: Some(1671.8),
            max_angle_deg: Some(0.5),
            max_rms_ms2: Some(0.01),
            max_holdout_rel: Some(2e-3),
        }
    }

    #[test]
    fn accept_passes_a_good_unit_and_fails_one_on_offset() {
        let good = limits().verdict(&unit([0.07, -0.05, 0.12]));
        assert!(good.passed(), "{}", good.describe());
        assert!(good.failed.is_empty());
        let bad = limits().verdict(&unit([0.07, -0.61, 0.12]));
        assert_eq!(bad.result, Outcome::Fail);
        assert_eq!(bad.failed.len(), 1, "{}", bad.describe());
        let f = &bad.failed[0];
        assert_eq!((f.limit.as_str(), f.what.as_str()), ("max_offset_ms2", "y"));
        assert!((f.value - 0.61).abs() < 1e-9, "{}", f.value);
        assert_eq!(bad.describe(), "fail: max_offset_ms2 y 0.6100 > 0.5");
    }

    #[test]
    fn accept_checks_scale_angles_and_quality() {
        let mut d = unit([0.0; 3]);
        // Scale relative to the mean when no nominal is given: 1690 vs mean 1672.3 is 1.06 %,
        // 1655 is 1.04 % below it.
        let rel = AcceptLimits {
            max_scale_rel: Some(0.0105),
            ..Default::default()
        };
        let v = rel.verdict(&d);
        assert_eq!(v.failed.len(), 1, "{}", v.describe());
        assert_eq!(v.failed[0].what, "z");
        let angle = AcceptLimits {
            max_angle_deg: Some(0.35),
            ..Default::default()
        };
        let v = angle.verdict(&d);
        assert_eq!(v.failed.len(), 1, "{}", v.describe());
        assert_eq!(v.failed[0].what, "psi");
        d.rms_residual = Some(0.02);
        d.holdout_relative_error = None;
        let v = limits().verdict(&d);
        let names: Vec<&str> = v.failed.iter().map(|f| f.limit.as_str()).collect();
        assert_eq!(
            names,
            ["max_rms_ms2", "max_holdout_rel"],
            "{}",
            v.describe()
        );
        assert!(AcceptLimits::default().verdict(&d).passed());
    }
}
