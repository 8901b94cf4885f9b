//! The pose sets of a rig at changing temperature: one joint fit of the nine parameters at
//! `T_ref`, the offset polynomial per axis and, where the poses allow, a scale slope per axis.
//!
//! Residual per pose, as in [`crate::fit`] but for the reading brought back to `T_ref`:
//! `|M·d_k| − g` with `d_k,i = (x̄_k,i − s_i − p_i(ΔT_k)) / (1 + k_i·ΔT_k)`, weighted by the
//! pose's noise (`var/n` propagated through the start calibration). Levenberg–Marquardt on a
//! central-difference Jacobian (the parameters are at most 21 and the poses a few hundred);
//! σ from `(JᵀWJ)⁻¹` scaled by the reduced χ² when it exceeds one.
//!
//! The order (0–3, one for all three axes, so that the comparison is between nested joint
//! fits) is the smallest BIC ([`super::poly::bic`]), capped by the distinct temperatures
//! (a cubic needs four). The scale slope is tried only when the colder and the warmer half of
//! the poses (below and above the middle of their temperature range) each cover every face
//! and their mean temperatures are at least
//! [`ThermalOptions::min_slope_separation_c`] apart, and kept only when its σ is below
//! [`ThermalOptions::max_slope_sigma_per_c`]; otherwise a note in the model says why.

use super::{direction_with, missing_faces, FitOptions};
use crate::model::Params;
use crate::pose::Pose;
use crate::thermal::{
    poly, ThermalModel, ThermalOptions, ThermalRefusal, ThermalSource, CRITERION,
};
use nalgebra::{DMatrix, DVector, Vector3};

/// The joint fit's outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct PosesFit {
    /// The thermal model.
    pub model: ThermalModel,
    /// The nine parameters at `T_ref`.
    pub params: Params,
    /// 1-σ of the nine parameters (seed order).
    pub sigma9: [f64; 9],
    /// RMS of `|a| − g` over the poses after the model (m/s²).
    pub rms_residual_ms2: f64,
    /// Reduced χ² against the poses' own noise.
    pub reduced_chi2: f64,
    /// Poses fitted.
    pub poses: usize,
    /// The criterion's value per order (NaN where the order was not fitted).
    pub bic: [f64; 4],
}

#[derive(Debug, Clone, Copy)]
struct Layout {
    order: usize,
    slopes: bool,
}

impl Layout {
    fn len(&self) -> usize {
        9 + if self.slopes { 3 } else { 0 } + 3 * self.order
    }
}

/// The parameters a vector stands for: the nine, the slopes, the offset coefficients.
fn unpack(th: &[f64], l: Layout) -> (Params, [f64; 3], [[f64; 3]; 3]) {
    let mut p9 = [0.0; 9];
    p9.copy_from_slice(&th[..9]);
    let mut k = [0.0; 3];
    let mut at = 9;
    if l.slopes {
        k.copy_from_slice(&th[9..12]);
        at = 12;
    }
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..l.order {
            c[i][j] = th[at + 3 * j + i];
        }
    }
    (Params::from_array(&p9), k, c)
}

struct Prepared {
    pose: Pose,
    dt: f64,
    sd: f64,
}

/// `|a| − g` of each pose (m/s²), `None` where the geometry is not valid.
fn raw_residuals(th: &[f64], l: Layout, ps: &[Prepared], g: f64) -> Option<Vec<f64>> {
    let (p, k, c) = unpack(th, l);
    let m = p.matrix().ok()?;
    let out = ps
        .iter()
        .map(|q| {
            let d = Vector3::from_fn(|i, _| {
                let drift = poly::eval_no_constant(&c[i], q.dt);
                (q.pose.mean[i] - p.offset[i] - drift) / (1.0 + k[i] * q.dt)
            });
            ((m * d).norm_squared() + q.pose.turn_term(&m)).sqrt() - g
        })
        .collect();
    Some(out)
}

fn weighted(th: &[f64], l: Layout, ps: &[Prepared], g: f64) -> Option<DVector<f64>> {
    let r = raw_residuals(th, l, ps, g)?;
    let v = DVector::from_fn(r.len(), |k, _| r[k] / ps[k].sd);
    v.iter().all(|x| x.is_finite()).then_some(v)
}

/// Step of the central difference per parameter: relative to the parameter, with a floor on
/// the scale of its kind (raw units for offsets and coefficients, 1/°C for slopes).
fn steps(th: &[f64], l: Layout) -> Vec<f64> {
    let b = (th[3].abs() + th[4].abs() + th[5].abs()) / 3.0;
    (0..th.len())
        .map(|j| {
            let typ = match j {
                0..=5 => b,
                6..=8 => 1.0,
                _ if l.slopes && j < 12 => 1e-3,
                _ => {
                    let kk = (j - if l.slopes { 12 } else { 9 }) / 3 + 1;
                    b * 1e-2 / 10f64.powi(kk as i32)
                }
            };
            1e-6 * (th[j].abs() + typ)
        })
        .collect()
}

fn jacobian(th: &[f64], l: Layout, ps: &[Prepared], g: f64) -> Option<DMatrix<f64>> {
    let h = steps(th, l);
    let mut j = DMatrix::zeros(ps.len(), th.len());
    let mut t = th.to_vec();
    for c in 0..th.len() {
        t[c] = th[c] + h[c];
        let up = weighted(&t, l, ps, g)?;
        t[c] = th[c] - h[c];
        let dn = weighted(&t, l, ps, g)?;
        t[c] = th[c];
        j.set_column(c, &((up - dn) / (2.0 * h[c])));
    }
    Some(j)
}

struct Solved {
    theta: Vec<f64>,
    cov: DMatrix<f64>,
    chi2: f64,
}

/// Levenberg–Marquardt from `th0`; the covariance at the solution, scaled by the reduced χ²
/// when it exceeds one.
fn solve(th0: Vec<f64>, l: Layout, ps: &[Prepared], g: f64) -> Option<Solved> {
    let mut th = th0;
    let mut r = weighted(&th, l, ps, g)?;
    let mut cost = r.norm_squared();
    let mut lambda = 1e-3;
    for _ in 0..60 {
        let j = jacobian(&th, l, ps, g)?;
        let jtj = j.transpose() * &j;
        let jtr = j.transpose() * &r;
        let mut improved = false;
        for _ in 0..12 {
            let mut a = jtj.clone();
            for d in 0..a.nrows() {
                a[(d, d)] += lambda * jtj[(d, d)].max(1e-30);
            }
            let Some(step) = a.cholesky().map(|c| c.solve(&jtr)) else {
                lambda *= 10.0;
                continue;
            };
            let cand: Vec<f64> = th.iter().zip(step.iter()).map(|(a, b)| a - b).collect();
            if let Some(rc) = weighted(&cand, l, ps, g).filter(|rc| rc.norm_squared() <= cost) {
                let new = rc.norm_squared();
                let done = cost - new <= 1e-12 * cost.max(1e-300);
                (th, r, cost, lambda) = (cand, rc, new, (lambda / 10.0).max(1e-12));
                improved = !done;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    let j = jacobian(&th, l, ps, g)?;
    let dof = ps.len().saturating_sub(th.len()).max(1) as f64;
    let cov = (j.transpose() * &j).try_inverse()? * (cost / dof).max(1.0);
    Some(Solved {
        theta: th,
        cov,
        chi2: cost,
    })
}

/// The noise σ of a pose's `|a|` (m/s²) under calibration `p`: `var/n` through `∂|M·d|/∂x̄`.
fn noise_sd(p: &Params, pose: &Pose) -> f64 {
    let Ok(m) = p.matrix() else {
        return f64::NAN;
    };
    let d = Vector3::from_fn(|i, _| pose.mean[i] - p.offset[i]);
    let a = m * d;
    let grad = m.transpose() * a / a.norm().max(1e-300);
    let v = pose.var_of_mean();
    (0..3)
        .map(|i| grad[i] * grad[i] * v[i])
        .sum::<f64>()
        .sqrt()
        .max(1e-12)
}

/// Whether the poses can carry a scale slope: both halves (by temperature) cover every face,
/// far enough apart. `Err` is the note that says why not.
fn slope_check(ps: &[Prepared], p: &Params, opts: &ThermalOptions) -> Result<(), String> {
    let lo = ps.iter().map(|q| q.dt).fold(f64::INFINITY, f64::min);
    let hi = ps.iter().map(|q| q.dt).fold(f64::NEG_INFINITY, f64::max);
    let mid = 0.5 * (lo + hi);
    let (warm, cold): (Vec<&Prepared>, Vec<&Prepared>) = ps.iter().partition(|q| q.dt > mid);
    let mean = |h: &[&Prepared]| h.iter().map(|q| q.dt).sum::<f64>() / h.len().max(1) as f64;
    let sep = mean(&warm) - mean(&cold);
    let need = opts.min_slope_separation_c;
    if !(sep >= need) {
        return Err(format!(
            "scale slope not fitted: the colder and warmer halves of the poses are {sep:.1} °C \
             apart, {need:.1} °C needed: hold every face again at a temperature ≥ {need:.1} °C away"
        ));
    }
    if cold.len() < 6 || warm.len() < 6 {
        return Err(format!(
            "scale slope not fitted: {} poses below and {} above the range's middle; hold every \
             face (six poses at least) in each half",
            cold.len(),
            warm.len()
        ));
    }
    let dir = direction_with(Some(p));
    for (name, half) in [("colder", &cold), ("warmer", &warm)] {
        let refs: Vec<&Pose> = half.iter().map(|q| &q.pose).collect();
        let miss = missing_faces(&refs, &dir);
        if !miss.is_empty() {
            return Err(format!(
                "scale slope not fitted: the {name} half of the poses has no pose with {}; \
                 hold those faces at that temperature too",
                miss.join(", ")
            ));
        }
    }
    Ok(())
}

/// Distinct temperatures (0.5 °C apart) among the poses: caps the order.
fn levels(ps: &[Prepared]) -> usize {
    let mut t: Vec<i64> = ps.iter().map(|q| (q.dt / 0.5).round() as i64).collect();
    t.sort_unstable();
    t.dedup();
    t.len()
}

/// Checks the poses' temperatures and prepares them (ΔT, noise σ); the refusal otherwise.
fn prepare(
    poses: &[Pose],
    opts: &ThermalOptions,
    fit_opts: &FitOptions,
) -> Result<(Vec<Prepared>, Params, f64, f64, f64), ThermalRefusal> {
    let with: Vec<Pose> = poses
        .iter()
        .filter(|p| p.temp_c.is_some_and(f64::is_finite))
        .copied()
        .collect();
    if with.is_empty() {
        return Err(ThermalRefusal::NoTemperature { what: "pose" });
    }
    let ts: Vec<f64> = with.iter().filter_map(|p| p.temp_c).collect();
    let lo = ts.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = ts.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mean = ts.iter().sum::<f64>() / ts.len() as f64;
    let need = opts.min_span_poses_c;
    if !(hi - lo >= need) {
        return Err(ThermalRefusal::SpanTooSmall {
            what: "poses",
            span_c: hi - lo,
            lo_c: lo,
            hi_c: hi,
            need_c: need,
            todo: format!(
                "all {} lie within {:.1} °C of {mean:.1} °C; hold ≥ 10 orientations (±x, ±y, ±z \
                 up among them) again at a temperature ≥ {need:.1} °C away",
                with.len(),
                (hi - lo) / 2.0 + 0.05
            ),
        });
    }
    const NEED: usize = 14;
    if with.len() < NEED {
        return Err(ThermalRefusal::TooFew {
            what: "poses with a temperature",
            have: with.len(),
            need: NEED,
            todo: "hold more orientations across the temperature range".into(),
        });
    }
    let base = super::fit(&with, fit_opts, None).map_err(|e| ThermalRefusal::Fit(e.to_string()))?;
    let t_ref = opts.t_ref_c.unwrap_or(mean);
    let ps = with
        .iter()
        .map(|p| Prepared {
            pose: *p,
            dt: p.temp_c.unwrap_or(t_ref) - t_ref,
            sd: noise_sd(&base.params, p),
        })
        .collect();
    Ok((ps, base.params, t_ref, lo, hi))
}

/// The joint fit of the nine parameters and the thermal model to `poses` (those without a
/// temperature are left out).
pub fn fit_poses(
    poses: &[Pose],
    opts: &ThermalOptions,
    fit_opts: &FitOptions,
) -> Result<PosesFit, ThermalRefusal> {
    let (ps, base, t_ref, lo, hi) = prepare(poses, opts, fit_opts)?;
    let g = fit_opts.g;
    let mut notes = Vec::new();
    let slopes = match slope_check(&ps, &base, opts) {
        Ok(()) => true,
        Err(note) => {
            notes.push(note);
            false
        }
    };
    let max_order = (opts.max_order.min(3) as usize).min(levels(&ps).saturating_sub(1));
    let start = |l: Layout| {
        let mut th = base.to_array().to_vec();
        th.resize(l.len(), 0.0);
        th
    };
    let mut bic = [f64::NAN; 4];
    let mut best: Option<(Layout, Solved)> = None;
    for order in 0..=max_order {
        let l = Layout { order, slopes };
        if ps.len() < l.len() + 2 {
            break;
        }
        let Some(s) = solve(start(l), l, &ps, g) else {
            continue;
        };
        bic[order] = poly::bic(s.chi2, ps.len(), l.len());
        if best
            .as_ref()
            .is_none_or(|(bl, _)| bic[order] < bic[bl.order])
        {
            best = Some((l, s));
        }
    }
    let (mut l, mut s) = best.ok_or_else(|| {
        ThermalRefusal::Fit("no order of the offset polynomial solved on these poses".into())
    })?;
    if l.slopes {
        let worst = (9..12)
            .map(|j| s.cov[(j, j)].max(0.0).sqrt())
            .fold(0.0, f64::max);
        if !(worst <= opts.max_slope_sigma_per_c) {
            notes.push(format!(
                "scale slope not fitted: its σ {:.0} ppm/°C exceeds {:.0} ppm/°C on these poses",
                worst * 1e6,
                opts.max_slope_sigma_per_c * 1e6
            ));
            l.slopes = false;
            s = solve(start(l), l, &ps, g).ok_or_else(|| {
                ThermalRefusal::Fit("the fit without a scale slope did not solve".into())
            })?;
        }
    }
    Ok(result(&s, l, &ps, g, (t_ref, lo, hi), notes, bic))
}

fn result(
    s: &Solved,
    l: Layout,
    ps: &[Prepared],
    g: f64,
    (t_ref, lo, hi): (f64, f64, f64),
    notes: Vec<String>,
    bic: [f64; 4],
) -> PosesFit {
    let (params, k, c) = unpack(&s.theta, l);
    let sd = |j: usize| s.cov[(j, j)].max(0.0).sqrt();
    let at = if l.slopes { 12 } else { 9 };
    let mut sigma_c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..l.order {
            sigma_c[i][j] = sd(at + 3 * j + i);
        }
    }
    let r = raw_residuals(&s.theta, l, ps, g).unwrap_or_default();
    let rms = (r.iter().map(|x| x * x).sum::<f64>() / r.len().max(1) as f64).sqrt();
    let dof = ps.len().saturating_sub(l.len()).max(1) as f64;
    PosesFit {
        model: ThermalModel {
            t_ref_c: t_ref,
            t_min_c: lo,
            t_max_c: hi,
            source: ThermalSource::Poses,
            order: [l.order as u8; 3],
            criterion: CRITERION.into(),
            offset_raw_per_c_k: c,
            offset_sigma_raw_per_c_k: sigma_c,
            scale_slope_per_c: l.slopes.then_some(k),
            scale_slope_sigma_per_c: l.slopes.then(|| [sd(9), sd(10), sd(11)]),
            notes,
        },
        params,
        sigma9: std::array::from_fn(sd),
        rms_residual_ms2: rms,
        reduced_chi2: s.chi2 / dof,
        poses: ps.len(),
        bic,
    }
}

/// The thermal fits (soak and pose sets) on synthetic data with a known truth.
#[cfg(test)]
#[path = "thermal_tests.rs"]
mod tests;
