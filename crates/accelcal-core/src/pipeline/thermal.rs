//! Temperature in the live fit ([`ThermalUse`]): poses brought back to a given model's
//! `T_ref` before the nine-parameter fit, or the thermal model fitted beside it, and what the
//! published document says of either.

use super::{Core, ThermalUse};
use crate::fit::{self, FitResult};
use crate::model::Params;
use crate::params_doc::{ParamsDoc, Sigma};
use crate::pose::Pose;
use crate::poses::{PoseSetConfig, THERMAL_MERGE_TEMP_C};
use crate::thermal::{ThermalModel, ThermalOptions};
use std::borrow::Cow;

/// The pose set's configuration as the core applies it: with a temperature term in the fit,
/// re-takes at different temperatures are never merged (`merge_temp_c` defaults to
/// [`THERMAL_MERGE_TEMP_C`]).
pub(super) fn effective_poses_config(cfg: &super::CoreConfig) -> PoseSetConfig {
    let mut p = cfg.poses.clone();
    if cfg.thermal.is_on() && p.merge_temp_c.is_none() {
        p.merge_temp_c = Some(THERMAL_MERGE_TEMP_C);
    }
    p
}

/// `pose` as the sensor would have read it at the model's `T_ref` (its mean; the variance is
/// scaled with the reading). `offset` is the calibration's offset at `T_ref`, which the scale
/// slope turns about; a pose without a temperature is returned as it is.
pub fn corrected_pose(model: &ThermalModel, pose: &Pose, offset: [f64; 3]) -> Pose {
    let Some(t_c) = pose.temp_c else {
        return *pose;
    };
    let p = Params {
        offset,
        ..Params::identity()
    };
    let f = model.scale_factor(t_c);
    let mut out = *pose;
    out.mean = model.correct(&p, pose.mean, t_c);
    out.var = std::array::from_fn(|i| pose.var[i] / (f[i] * f[i]));
    out
}

impl Core {
    /// The poses the nine-parameter fit sees: under [`ThermalUse::Apply`] each brought back to
    /// the model's `T_ref`, about the offsets `offset_hint`; otherwise the set as it is.
    pub(super) fn poses_for_fit(&self, offset_hint: Option<[f64; 3]>) -> Cow<'_, [Pose]> {
        let ThermalUse::Apply(model) = &self.cfg.thermal else {
            return Cow::Borrowed(self.set.poses());
        };
        let offset = offset_hint.unwrap_or([0.0; 3]);
        Cow::Owned(
            self.set
                .poses()
                .iter()
                .map(|p| corrected_pose(model, p, offset))
                .collect(),
        )
    }

    /// A new pose as the current fit sees the set, for judging it against that fit (another
    /// sensor?): under [`ThermalUse::Apply`] brought back to `T_ref` like the poses the fit
    /// was made of (a unit warming on a rig drifts by tens of mg, which would otherwise read
    /// as another sensor). Under [`ThermalUse::Fit`] the judging fit is the temperature-blind
    /// one, made of the poses as read, so the pose is judged as read too.
    pub(super) fn as_fitted(&self, pose: &Pose) -> Pose {
        match (&self.cfg.thermal, &self.fit) {
            (ThermalUse::Apply(m), Some(f)) => corrected_pose(m, pose, f.params.offset),
            _ => *pose,
        }
    }

    /// The nine-parameter fit of the set, through [`Core::poses_for_fit`]. A model with a
    /// scale slope turns each reading about the offset, which the first fit only estimates:
    /// without an earlier fit to start from, the poses are corrected again about the first
    /// fit's offsets and fitted once more (the offset's error then enters as `δs·k·ΔT`, below
    /// 1e-3 of the first pass's).
    pub(super) fn fit_set(&self, warm: Option<&Params>) -> Result<FitResult, fit::FitError> {
        let first = fit::fit(
            &self.poses_for_fit(warm.map(|p| p.offset)),
            &self.cfg.fit,
            warm,
        )?;
        let slope = matches!(&self.cfg.thermal,
            ThermalUse::Apply(m) if m.scale_slope_per_c.is_some());
        if !slope || warm.is_some() {
            return Ok(first);
        }
        let again = self.poses_for_fit(Some(first.params.offset));
        fit::fit(&again, &self.cfg.fit, Some(&first.params))
    }

    /// What the document says of temperature beyond the poses' range: the applied model (and
    /// the poses it could not correct), or the fitted one (its nine parameters replace the
    /// temperature-blind fit's), or why none could be fitted yet.
    pub(super) fn thermal_into(&self, doc: &mut ParamsDoc) {
        match &self.cfg.thermal {
            ThermalUse::Off => {}
            ThermalUse::Apply(model) => {
                let poses = self.set.poses();
                let bare = poses.iter().filter(|p| p.temp_c.is_none()).count();
                if bare > 0 {
                    doc.unavailable.insert(
                        "thermal".into(),
                        format!(
                            "{bare} of {} poses carry no temperature and were fitted as read: \
                             the stream needs a temperature (text: a temp column) for the \
                             model to apply",
                            poses.len()
                        ),
                    );
                }
                let outside = poses
                    .iter()
                    .filter_map(|p| p.temp_c)
                    .filter(|t| !model.in_range(*t))
                    .count();
                let mut m = (**model).clone();
                if outside > 0 {
                    m.notes.push(format!(
                        "{outside} poses lie outside the model's {:.1}–{:.1} °C and were \
                         corrected as at its nearest end",
                        m.t_min_c, m.t_max_c
                    ));
                }
                doc.thermal = Some(m);
            }
            ThermalUse::Fit => {
                match fit::thermal::fit_poses(
                    self.set.poses(),
                    &ThermalOptions::default(),
                    &self.cfg.fit,
                ) {
                    Ok(f) => with_thermal_fit(doc, &f),
                    Err(e) => {
                        doc.unavailable.insert("thermal".into(), e.to_string());
                    }
                }
            }
        }
    }
}

/// `doc` with the joint thermal fit's nine parameters at `T_ref`, their σ, RMS residual and
/// the model: what `fit --thermal`, `accelcal thermal` and the daemon publish alike.
pub fn with_thermal_fit(doc: &mut ParamsDoc, f: &fit::thermal::PosesFit) {
    let base = ParamsDoc::from_params(&f.params, doc.g, &doc.g_source);
    (doc.offset, doc.scale, doc.angles, doc.matrix) =
        (base.offset, base.scale, base.angles, base.matrix);
    doc.sigma = f
        .sigma9
        .iter()
        .all(|s| s.is_finite())
        .then(|| Sigma::from_array(&f.sigma9));
    doc.rms_residual = Some(f.rms_residual_ms2).filter(|r| r.is_finite());
    doc.unavailable.remove("thermal");
    doc.thermal = Some(f.model.clone());
}
