//! How far an estimate is from the truth: per parameter, in σ, and in what matters to a user,
//! the error of `|a|` over all directions.

use crate::model::{ModelError, Params};
use crate::params_doc::ParamsDoc;
use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ParamDiff {
    pub name: &'static str,
    pub truth: f64,
    pub estimate: f64,
    /// estimate − truth, in the document's units (raw units, raw per m/s², rad).
    pub error: f64,
    pub sigma: Option<f64>,
    /// error / σ.
    pub error_sigma: Option<f64>,
    pub ok: bool,
}

/// The extremes of `|a_est| − g` over all true specific forces of magnitude `g`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WorstCase {
    /// max |·| of the two extremes below (m/s², the unit of `g`).
    pub max_abs_error: f64,
    /// The direction (truth's sensor frame) where it is reached.
    pub direction: [f64; 3],
    pub min_error: f64,
    pub max_error: f64,
    /// A closed-form upper bound on `max_abs_error` (singular values of the relative map plus
    /// the offset term); the search result must not exceed it.
    pub bound: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    pub params: Vec<ParamDiff>,
    pub worst: WorstCase,
    pub g: f64,
    pub max_sigma: f64,
    /// Every parameter within `max_sigma` σ (or exactly equal where there is no σ).
    pub within: bool,
    /// Largest worst-case `||a| − g|` that passes, relative to `g`.
    pub max_error_rel: f64,
    /// The worst-case error is within `max_error_rel · g`.
    pub error_ok: bool,
}

/// The default `--max-error`: 0.1 % of g in the worst direction.
pub const DEFAULT_MAX_ERROR_REL: f64 = 1e-3;

/// An error that is zero up to rounding passes without a σ: identical documents agree.
fn negligible(err: f64, truth: f64) -> bool {
    err.abs() <= 1e-12 * truth.abs().max(1.0)
}

/// [`compare_with`] at the default absolute limit ([`DEFAULT_MAX_ERROR_REL`]).
pub fn compare(
    truth: &ParamsDoc,
    estimate: &ParamsDoc,
    max_sigma: f64,
) -> Result<Comparison, ModelError> {
    compare_with(truth, estimate, max_sigma, DEFAULT_MAX_ERROR_REL)
}

/// Compare an estimate with the truth; the `g` is the truth's (the world the data came from).
/// Two tests: every parameter within `max_sigma` of its own σ, and the worst-case error of
/// `|a|` over all directions within `max_error_rel · g`. The second does not trust σ: a fit
/// whose σ are inflated by the same misfit that makes it wrong passes the first, not this one.
///
/// Both are first brought to positive scales (ERRATA 5): an estimate with a flipped axis sign
/// is the same calibration of `|a|`, and should not be reported as a 200 % scale error.
pub fn compare_with(
    truth: &ParamsDoc,
    estimate: &ParamsDoc,
    max_sigma: f64,
    max_error_rel: f64,
) -> Result<Comparison, ModelError> {
    let tp = truth.params().with_positive_scales();
    let ep = estimate.params().with_positive_scales();
    let t = tp.to_array();
    let e = ep.to_array();
    let s = estimate.sigma.map(|s| s.to_array());
    let params: Vec<ParamDiff> = (0..9)
        .map(|i| {
            let error = e[i] - t[i];
            let sigma = s.map(|s| s[i]).filter(|v| v.is_finite() && *v > 0.0);
            let error_sigma = sigma.map(|sg| error / sg);
            let ok = negligible(error, t[i]) || error_sigma.is_some_and(|z| z.abs() <= max_sigma);
            ParamDiff {
                name: Params::NAMES[i],
                truth: t[i],
                estimate: e[i],
                error,
                sigma,
                error_sigma,
                ok,
            }
        })
        .collect();
    let worst = worst_abs_a_error(&tp, &ep, truth.g)?;
    let within = params.iter().all(|p| p.ok);
    let error_ok = worst.max_abs_error <= max_error_rel * truth.g;
    Ok(Comparison {
        params,
        worst,
        g: truth.g,
        max_sigma,
        within,
        max_error_rel,
        error_ok,
    })
}

fn fibonacci_sphere(n: usize) -> impl Iterator<Item = Vector3<f64>> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n).map(move |i| {
        let z = 1.0 - (2.0 * i as f64 + 1.0) / n as f64;
        let r = (1.0 - z * z).max(0.0).sqrt();
        let a = golden * i as f64;
        Vector3::new(r * a.cos(), r * a.sin(), z)
    })
}

/// The worst `| |a_est| − g |` over all directions of a true `|a| = g`.
///
/// A true force `g·u` gives `raw = s₁ + M₁⁻¹·g·u`, which the estimate maps to
/// `a = c + g·K·u` with `K = M₂·M₁⁻¹`, `c = M₂·(s₁ − s₂)`. With `c = 0` the extremes of `|a|`
/// are `g` times the singular values of `K`; with an offset error they are not in closed form
/// (a trust-region-like secular equation), so: 20 000 directions of a Fibonacci sphere (spacing
/// ≈ 1.6°), then from the 8 best for each extreme a projected gradient ascent on the sphere with
/// step halving down to 1e-12 rad. The closed-form `bound = g·max(σ_max − 1, 1 − σ_min) + |c|`
/// caps the result and is reported alongside.
pub fn worst_abs_a_error(truth: &Params, est: &Params, g: f64) -> Result<WorstCase, ModelError> {
    let m1 = truth.matrix()?;
    let m2 = est.matrix()?;
    let m1_inv = m1.try_inverse().ok_or(ModelError::BadScale)?;
    let k: Matrix3<f64> = m2 * m1_inv * g;
    let c: Vector3<f64> = m2 * (Vector3::from(truth.offset) - Vector3::from(est.offset));
    let f = |u: &Vector3<f64>| (c + k * u).norm() - g;
    let grad = |u: &Vector3<f64>| {
        let v = c + k * u;
        let n = v.norm();
        if n > 0.0 {
            k.transpose() * v / n
        } else {
            Vector3::zeros()
        }
    };
    let mut samples: Vec<(f64, Vector3<f64>)> =
        fibonacci_sphere(20_000).map(|u| (f(&u), u)).collect();
    samples.sort_by(|a, b| a.0.total_cmp(&b.0));
    let refine = |start: Vector3<f64>, sign: f64| -> (f64, Vector3<f64>) {
        let mut u = start;
        let mut val = sign * f(&u);
        let mut step = 0.05;
        for _ in 0..2000 {
            if step < 1e-12 {
                break;
            }
            let gr = grad(&u) * sign;
            let tangent = gr - u * gr.dot(&u);
            let tn = tangent.norm();
            if tn < 1e-15 {
                break;
            }
            let cand = (u + tangent * (step / tn)).normalize();
            let cv = sign * f(&cand);
            if cv > val {
                u = cand;
                val = cv;
                step *= 1.5;
            } else {
                step *= 0.5;
            }
        }
        (sign * val, u)
    };
    let n = samples.len();
    let lows: Vec<_> = samples[..8.min(n)].iter().map(|s| s.1).collect();
    let highs: Vec<_> = samples[n.saturating_sub(8)..].iter().map(|s| s.1).collect();
    let (mut min_e, mut min_u) = (samples[0].0, samples[0].1);
    for u in lows {
        let (v, w) = refine(u, -1.0);
        if v < min_e {
            (min_e, min_u) = (v, w);
        }
    }
    let (mut max_e, mut max_u) = (samples[n - 1].0, samples[n - 1].1);
    for u in highs {
        let (v, w) = refine(u, 1.0);
        if v > max_e {
            (max_e, max_u) = (v, w);
        }
    }
    let sv = k.singular_values();
    let (smax, smin) = (sv.max() / g, sv.min() / g);
    let bound = g * (smax - 1.0).max(1.0 - smin).max(0.0) + c.norm();
    let (max_abs_error, dir) = if max_e.abs() >= min_e.abs() {
        (max_e.abs(), max_u)
    } else {
        (min_e.abs(), min_u)
    };
    Ok(WorstCase {
        max_abs_error,
        direction: [dir[0], dir[1], dir[2]],
        min_error: min_e,
        max_error: max_e,
        bound,
    })
}

impl Comparison {
    /// Both tests pass: within σ, and within the absolute limit.
    pub fn passed(&self) -> bool {
        self.within && self.error_ok
    }

    /// One line on the absolute test: the worst error against its limit.
    pub fn error_verdict(&self) -> String {
        let pct = 100.0 * self.worst.max_abs_error / self.g;
        let lim = 100.0 * self.max_error_rel;
        if self.error_ok {
            format!("worst-case error {pct:.4} % of g ≤ {lim} %")
        } else {
            format!("worst-case error {pct:.4} % of g > {lim} % (NOT within the absolute limit)")
        }
    }

    /// Both tests, e.g. "FAIL: within 4 σ; worst-case error 4.0000 % of g > 0.1 % (…)".
    pub fn verdict(&self) -> String {
        format!(
            "{}: {}; {}",
            if self.passed() { "pass" } else { "FAIL" },
            self.sigma_verdict(),
            self.error_verdict()
        )
    }

    /// One line on the σ test.
    pub fn sigma_verdict(&self) -> String {
        if self.within {
            format!("within {} σ", self.max_sigma)
        } else {
            let bad: Vec<String> = self
                .params
                .iter()
                .filter(|p| !p.ok)
                .map(|p| match p.error_sigma {
                    Some(z) => format!("{} ({z:+.1} σ)", p.name),
                    None => format!("{} (no σ)", p.name),
                })
                .collect();
            format!("NOT within {} σ: {}", self.max_sigma, bad.join(", "))
        }
    }

    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "schema": "accelcal.compare/1",
            "params": self.params,
            "worst_abs_a_error": self.worst.max_abs_error,
            "worst_relative_error": self.worst.max_abs_error / self.g,
            "worst_direction": self.worst.direction,
            "abs_a_error_min": self.worst.min_error,
            "abs_a_error_max": self.worst.max_error,
            "abs_a_error_bound": self.worst.bound,
            "g": self.g,
            "max_sigma": self.max_sigma,
            "within": self.within,
            "max_error_rel": self.max_error_rel,
            "error_ok": self.error_ok,
            "passed": self.passed(),
            "verdict": self.verdict(),
        })
    }

    /// A readable table; angles shown in degrees.
    pub fn to_text(&self) -> String {
        let mut s = format!(
            "{:<8} {:>15} {:>15} {:>13} {:>11} {:>8}\n",
            "param", "truth", "estimate", "error", "σ", "error/σ"
        );
        for p in &self.params {
            let angle = p.name == "phi" || p.name == "psi" || p.name == "theta";
            let k = if angle {
                180.0 / std::f64::consts::PI
            } else {
                1.0
            };
            let name = if angle {
                format!("{} °", p.name)
            } else {
                p.name.to_string()
            };
            let sig = p
                .sigma
                .map_or_else(|| "-".into(), |v| format!("{:.3e}", v * k));
            let z = p
                .error_sigma
                .map_or_else(|| "-".into(), |v| format!("{v:+.2}"));
            s.push_str(&format!(
                "{:<8} {:>15.6} {:>15.6} {:>13.3e} {:>11} {:>8}{}\n",
                name,
                p.truth * k,
                p.estimate * k,
                p.error * k,
                sig,
                z,
                if p.ok { "" } else { "  ✗" }
            ));
        }
        let d = self.worst.direction;
        s.push_str(&format!(
            "worst-case | |a| − g | over all directions: {:.3e} m/s² ({:.4} % of g = {}), at ({:+.3}, {:+.3}, {:+.3}); range {:+.3e} … {:+.3e}\n",
            self.worst.max_abs_error,
            100.0 * self.worst.max_abs_error / self.g,
            self.g,
            d[0], d[1], d[2],
            self.worst.min_error,
            self.worst.max_error,
        ));
        s.push_str(&format!("verdict: {}\n", self.verdict()));
        s
    }
}

/// The two documents as they stand at one temperature, when either carries a thermal model
/// (`None` when neither does): each one's nine parameters moved by its own model to `t_c`
/// (default: the estimate's reference, else its mean pose temperature, else the truth's
/// reference), so that a calibration referred to
/// 32 °C is not judged against a truth referred to 25 °C. A drifted offset's σ adds the
/// coefficients' σ times `ΔT^k` in quadrature (their correlation with the offset left out).
pub fn at_temperature(
    truth: &ParamsDoc,
    estimate: &ParamsDoc,
    t_c: Option<f64>,
) -> Option<(ParamsDoc, ParamsDoc, f64)> {
    if truth.thermal.is_none() && estimate.thermal.is_none() {
        return None;
    }
    let t = t_c
        .or(estimate.thermal.as_ref().map(|m| m.t_ref_c))
        .or(estimate.temperature_c.map(|t| t.mean))
        .or(truth.thermal.as_ref().map(|m| m.t_ref_c))?;
    let moved = |d: &ParamsDoc| -> ParamsDoc {
        let Some(m) = &d.thermal else {
            return d.clone();
        };
        let p = m.params_at(&d.params(), t);
        let mut out = ParamsDoc {
            sigma: d.sigma,
            ..ParamsDoc::from_params(&p, d.g, &d.g_source)
        };
        if let Some(s) = out.sigma.as_mut() {
            let dt = m.delta_c(t);
            for i in 0..3 {
                let drift: f64 = (0..3)
                    .map(|k| (m.offset_sigma_raw_per_c_k[i][k] * dt.powi(k as i32 + 1)).powi(2))
                    .sum();
                s.offset[i] = (s.offset[i].powi(2) + drift).sqrt();
            }
        }
        out
    };
    Some((moved(truth), moved(estimate), t))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> Params {
        Params {
            offset: [0.1, -0.2, 0.3],
            scale: [1.01, 0.99, 1.02],
            phi_rad: 1.56,
            psi_rad: 1.58,
            theta_rad: 1.575,
        }
    }

    #[test]
    fn identical_is_zero() {
        let w = worst_abs_a_error(&p(), &p(), 9.8).unwrap();
        assert!(w.max_abs_error < 1e-12);
    }

    #[test]
    fn pure_scale_error_matches_closed_form() {
        // Estimate reads every axis 1 % low in scale → |a| 1 % high everywhere.
        let mut e = p();
        e.scale = e.scale.map(|b| b * 0.99);
        let w = worst_abs_a_error(&p(), &e, 9.8).unwrap();
        let expect = 9.8 * (1.0 / 0.99 - 1.0);
        assert!((w.max_abs_error - expect).abs() < 1e-9, "{w:?}");
        assert!((w.min_error - expect).abs() < 1e-9);
    }

    #[test]
    fn offset_error_is_found_along_its_axis() {
        // Orthogonal unit sensor, offset error δ on x: |g·u + δ·x̂| − g is largest, = δ, at u = +x.
        let t = Params::orthogonal([0.0; 3], [1.0; 3]);
        let mut e = t;
        e.offset[0] = -0.05;
        let w = worst_abs_a_error(&t, &e, 9.8).unwrap();
        assert!((w.max_error - 0.05).abs() < 1e-9, "{w:?}");
        assert!((w.min_error + 0.05).abs() < 1e-9, "{w:?}");
        assert!(w.max_abs_error <= w.bound + 1e-12);
    }
}
