//! The incremental refit: a converged fit that takes one more pose for the price of one pass
//! over the set.
//!
//! Why it can be that cheap: at a converged solution `Jᵀr ≈ 0`, so a new pose changes the
//! normal equations by a rank-one term `jjᵀ`, `jr` that is known after evaluating that pose
//! alone, and the kept inverse `(JᵀJ)⁻¹` gives the updated one by Sherman–Morrison. One
//! Gauss–Newton step lands, to second order in the step, on the new minimum; one pass over all
//! poses at the candidate evaluates `χ²` and `Jᵀr` afresh and checks them with the same
//! stationarity test the Levenberg–Marquardt solver uses. With few poses a new one can move
//! the fit far enough that a second step (and pass) is needed; if Gauss–Newton goes uphill, or
//! the weights would move, the full solver takes over. `JᵀJ` itself is carried forward and
//! re-evaluated only once the fit has moved (see [`Refit::push`]). So the usual refit costs one
//! pose evaluation and one pass, no factorisation — not the two or three passes of a warm
//! restart — and its answer is the full solver's answer, which the tests check.

use super::chol::Chol9;
use super::lm::{stationary, Problem, M9, V9};
use super::residual::Linearisation;
use super::{
    floored, model_variance, sigma_scale, solve, start_for, variance_from_grad, weight_of,
    ALL_FREE, MIN_POSES, MODEL_VAR_MOVED, NOISE_VAR_MOVED, WEIGHT_ROUNDS,
};
use crate::model::Params;
use crate::pose::Pose;

/// Relative move of the parameters (see [`relative_size`]) after which `JᵀJ` is evaluated
/// afresh rather than carried forward.
const RELINEARISE_AT: f64 = 1e-4;

/// The size of a parameter step relative to the parameters: offsets in units of the reading
/// of g (`Δs/(b·g)`), scales relative (`Δb/b`), angles in radians — the largest of the nine.
/// The Jacobian of `|a|` changes by about this fraction of itself over the step.
fn relative_size(step: &V9, p: &Params, g: f64) -> f64 {
    (0..3)
        .map(|i| {
            let b = p.scale[i].abs().max(1e-300);
            (step[i].abs() / (b * g)).max(step[3 + i].abs() / b)
        })
        .chain((6..9).map(|k| step[k].abs()))
        .fold(0.0, f64::max)
}

/// A converged nine-parameter fit that accepts more poses ([`Refit::push`]).
///
/// It holds the bare solver state (no outlier screening, hold-out or six-parameter model:
/// that is [`super::fit`]'s report).
#[derive(Debug)]
pub struct Refit {
    poses: Vec<Pose>,
    /// Per pose: variance of its mean (per axis), the noise variance of its residual
    /// (floored), and the weight 1/σ of its residual (noise and model error). The noise
    /// variances are fixed while the fit barely moves: they depend on the calibration only
    /// through the pose's direction (see [`super::solve`]).
    var_of_mean: Vec<[f64; 3]>,
    noise_var: Vec<f64>,
    weights: Vec<f64>,
    /// Floor of a noise variance (a millionth of the median when the weights were set).
    var_floor: f64,
    /// The common model-error variance in the weights ([`super::model_variance`]); a push
    /// that moves it re-weights every pose (one more pass, still no damped solver).
    model_var: f64,
    /// Per pose: the residual at the last pass (what the model-error variance is made of).
    resid: Vec<f64>,
    g: f64,
    /// As solved (the normal equations belong to these; scales may be negative).
    params: Params,
    chi2: f64,
    jtj: M9,
    jtr: V9,
    /// `(JᵀJ)⁻¹`: σ², and the Sherman–Morrison form of the next pose's step.
    inv: M9,
    /// The linearisation at `params`, left over from the pass that accepted them.
    lin: Linearisation,
    /// How far the fit has moved, relative to the parameters' own size and summed along the
    /// path, since `jtj` was last evaluated afresh at a single point; see [`Refit::push`].
    lag: f64,
    /// Column buffer of a pass, kept so that a pass does not allocate.
    scratch: Vec<f64>,
    /// Refits answered by Gauss–Newton alone, those that needed the full solver, and how
    /// often `JᵀJ` was evaluated afresh.
    fast: u32,
    slow: u32,
    relinearised: u32,
}

/// A clone keeps room to grow, as the original has: the next push must not reallocate.
impl Clone for Refit {
    fn clone(&self) -> Self {
        fn roomy<T: Clone>(v: &[T]) -> Vec<T> {
            let mut c = Vec::with_capacity(v.len() + 16);
            c.extend_from_slice(v);
            c
        }
        Refit {
            poses: roomy(&self.poses),
            var_of_mean: roomy(&self.var_of_mean),
            noise_var: roomy(&self.noise_var),
            weights: roomy(&self.weights),
            resid: roomy(&self.resid),
            scratch: Vec::with_capacity(self.scratch.capacity()),
            ..*self
        }
    }
}

impl Refit {
    /// A full fit of `poses` from the closed-form start (or `warm`). `None` for fewer than
    /// [`MIN_POSES`] poses or a set the solver cannot fit; [`super::fit`] says why.
    pub fn new(poses: &[Pose], g: f64, warm: Option<&Params>) -> Option<Self> {
        let ps: Vec<&Pose> = poses.iter().collect();
        if ps.len() < MIN_POSES {
            return None;
        }
        let params = start_for(&ps, g, warm)?;
        let mut r = Refit {
            lin: Linearisation::new(&params)?,
            poses: poses.to_vec(),
            var_of_mean: Vec::new(),
            noise_var: Vec::new(),
            weights: Vec::new(),
            var_floor: 0.0,
            model_var: 0.0,
            resid: Vec::new(),
            g,
            params,
            chi2: 0.0,
            jtj: M9::zeros(),
            jtr: V9::zeros(),
            inv: M9::zeros(),
            lag: 0.0,
            // Room for the columns of a pass over this set and a few dozen more poses.
            scratch: Vec::with_capacity(10 * (poses.len() + 32)),
            fast: 0,
            slow: 0,
            relinearised: 0,
        };
        r.resolve()?;
        Some(r)
    }

    /// The full solver from the current parameters, weights renewed.
    fn resolve(&mut self) -> Option<()> {
        let refs: Vec<&Pose> = self.poses.iter().collect();
        let core = solve(&refs, self.g, self.params, ALL_FREE, 100, self.model_var)?;
        let inv = Chol9::new(&core.jtj)?.inverse();
        let lin = Linearisation::new(&core.solved)?;
        self.var_of_mean = self.poses.iter().map(Pose::var_of_mean).collect();
        self.noise_var = core.noise_var;
        self.weights = core.weights;
        self.var_floor = core.var_floor;
        self.model_var = core.model_var;
        self.resid.resize(self.poses.len(), 0.0);
        self.params = core.solved;
        self.chi2 = core.chi2;
        self.jtj = core.jtj;
        self.jtr = core.jtr;
        self.inv = inv;
        self.lin = lin;
        self.lag = 0.0;
        Some(())
    }

    /// Add one pose and move the fit to the new minimum. `None` (and the fit unchanged) if the
    /// pose is not finite or the set can no longer be fitted.
    ///
    /// `JᵀJ` and its inverse are carried forward by rank-one updates, as recursive least
    /// squares does: each pose's term stays linearised where it was last evaluated. The
    /// gradient `Jᵀr` that decides convergence is always evaluated afresh, so the parameters
    /// are the solver's; `JᵀJ` (and with it σ) is re-evaluated at the current point once the
    /// fit has moved by [`RELINEARISE_AT`] of its own size since the last evaluation. The
    /// Jacobian changes by about that fraction of itself over such a move, so the carried σ
    /// is the fresh one to that order — the tests compare it with cold fits.
    pub fn push(&mut self, pose: Pose) -> Option<()> {
        if pose
            .mean
            .iter()
            .chain(pose.var.iter())
            .any(|v| !v.is_finite())
        {
            return None;
        }
        let (n, grad) = self.lin.magnitude_and_grad(&pose.mean);
        let vm = pose.var_of_mean();
        let v = floored(variance_from_grad(&grad, &vm), self.var_floor);
        let w = weight_of(v, self.model_var);
        let r = (n - self.g) * w;
        let j = V9::from(grad) * w;
        // The rank-one update, and (JᵀJ + jjᵀ)⁻¹ = A⁻¹ − A⁻¹j(A⁻¹j)ᵀ/(1 + jᵀA⁻¹j)
        // (Sherman–Morrison): no factorisation.
        let mut chi2 = self.chi2 + r * r;
        let mut jtr = self.jtr + j * r;
        let mut jtj = self.jtj;
        jtj.ger(1.0, &j, &j, 1.0);
        let aj = self.inv * j;
        let mut inv = self.inv;
        inv.ger(-1.0 / (1.0 + j.dot(&aj)), &aj, &aj, 1.0);
        self.poses.push(pose);
        self.var_of_mean.push(vm);
        self.noise_var.push(v);
        self.weights.push(w);
        self.resid.push(n - self.g);
        let dof = (self.poses.len() - 9) as f64;

        // Gauss–Newton: nearly always one step, at most a few (it converges quadratically),
        // each checked by one pass with the solver's own stationarity test. Then the
        // model-error variance from that pass's residuals: if it moved, every weight moves,
        // so the normal equations are evaluated afresh (one pass) and Gauss–Newton goes on.
        let old_model_var = self.model_var;
        let mut model_var = self.model_var;
        let mut p = self.params;
        let mut lag = self.lag;
        let mut found = None;
        'rounds: for _ in 0..WEIGHT_ROUNDS {
            let mut at_minimum = None;
            for _ in 0..4 {
                let step = -(inv * jtr);
                let x = V9::from(p.to_array()) + step;
                let cand = Params::from_array(&x.into());
                let Some(lin) = Linearisation::new(&cand) else {
                    break 'rounds;
                };
                let prob = Problem {
                    poses: &self.poses,
                    weights: &self.weights,
                    g: self.g,
                    free: ALL_FREE,
                };
                let mut noise_moved = false;
                let (vm, nv, floor) = (&self.var_of_mean, &self.noise_var, self.var_floor);
                let resid = &mut self.resid;
                // The same gradient gives each pose's noise variance, so the pass that checks
                // the step also sees how far the weights moved.
                let Some((c, jr)) = prob.gradient_visiting(&lin, |k, r, g| {
                    let v = floored(variance_from_grad(g, &vm[k]), floor);
                    noise_moved |= (v - nv[k]).abs() > NOISE_VAR_MOVED * (nv[k] + model_var);
                    resid[k] = r;
                }) else {
                    break 'rounds;
                };
                // Uphill, or a pose that pulls the fit far enough to move the poses' directions
                // and so their weights: the full solver takes over (and renews the weights, as
                // a warm restart would).
                if c > chi2 || noise_moved {
                    break 'rounds;
                }
                lag += relative_size(&step, &p, self.g);
                (p, chi2, jtr) = (cand, c, jr);
                if stationary(chi2, &jtj, &jtr, ALL_FREE) {
                    at_minimum = Some(lin);
                    break;
                }
            }
            let Some(lin) = at_minimum else {
                break;
            };
            let mv = model_variance(&self.resid, &self.noise_var, dof);
            let smallest =
                self.noise_var.iter().copied().fold(f64::INFINITY, f64::min) + mv.max(model_var);
            if (mv - model_var).abs() <= MODEL_VAR_MOVED * smallest {
                found = Some(lin);
                break;
            }
            model_var = mv;
            for (w, v) in self.weights.iter_mut().zip(&self.noise_var) {
                *w = weight_of(*v, model_var);
            }
            let prob = Problem {
                poses: &self.poses,
                weights: &self.weights,
                g: self.g,
                free: ALL_FREE,
            };
            let Some((c, jj, jr)) =
                prob.normal_equations_visiting(&lin, &mut self.scratch, |_, _| {})
            else {
                break;
            };
            let Some(ch) = Chol9::new(&jj) else {
                break;
            };
            (chi2, jtj, jtr, inv) = (c, jj, jr, ch.inverse());
            lag = 0.0;
        }
        if let Some(lin) = found {
            self.fast += 1;
            (self.params, self.chi2, self.jtj, self.jtr) = (p, chi2, jtj, jtr);
            (self.inv, self.lin, self.lag) = (inv, lin, lag);
            self.model_var = model_var;
            // A failed re-evaluation (a singular fresh `JᵀJ`, which the carried one is not)
            // leaves the carried equations in place and is tried again on the next push.
            if lag > RELINEARISE_AT {
                let _ = self.relinearise();
            }
            return Some(());
        }
        self.slow += 1;
        let before = self.params;
        self.params = p;
        self.model_var = model_var;
        if self.resolve().is_none() {
            self.params = before;
            self.model_var = old_model_var;
            self.poses.pop();
            self.var_of_mean.pop();
            self.noise_var.pop();
            self.weights.pop();
            self.resid.pop();
            for (w, v) in self.weights.iter_mut().zip(&self.noise_var) {
                *w = weight_of(*v, old_model_var);
            }
            return None;
        }
        Some(())
    }

    /// `JᵀJ` and its inverse afresh at the current parameters (one full pass).
    fn relinearise(&mut self) -> Option<()> {
        let prob = Problem {
            poses: &self.poses,
            weights: &self.weights,
            g: self.g,
            free: ALL_FREE,
        };
        let (c, jj, jr) =
            prob.normal_equations_visiting(&self.lin, &mut self.scratch, |_, _| {})?;
        let inv = Chol9::new(&jj)?.inverse();
        (self.chi2, self.jtj, self.jtr, self.inv) = (c, jj, jr, inv);
        self.lag = 0.0;
        self.relinearised += 1;
        Some(())
    }

    /// The parameters (scales positive, as [`super::fit`] reports them).
    pub fn params(&self) -> Params {
        self.params.with_positive_scales()
    }

    /// 1-σ of the nine parameters, seed order (as [`super::calibrate`] reports them).
    pub fn sigma(&self) -> Option<[f64; 9]> {
        let dof = self.poses.len().checked_sub(9).filter(|d| *d > 0)? as f64;
        let s2 = sigma_scale(self.chi2, dof);
        Some(std::array::from_fn(|k| {
            (self.inv[(k, k)] * s2).max(0.0).sqrt()
        }))
    }

    /// The common model-error σ in the weights (m/s², the unit of `g`).
    pub fn model_error(&self) -> f64 {
        self.model_var.sqrt()
    }

    /// The poses the state was built from, in push order.
    pub fn poses(&self) -> &[Pose] {
        &self.poses
    }

    /// How many pushes Gauss–Newton answered alone and how many needed the full solver.
    pub fn paths(&self) -> (u32, u32) {
        (self.fast, self.slow)
    }

    /// How often `JᵀJ` was re-evaluated because the fit had moved by [`RELINEARISE_AT`].
    pub fn relinearisations(&self) -> u32 {
        self.relinearised
    }
}
