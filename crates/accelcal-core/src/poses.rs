//! The well-spread pose set: what the fit is given, and what is still missing.
//!
//! # Merging near-duplicates
//! The seed's phone 3 had two nearly identical positions, and including both made the held-out
//! error four times worse: a fit with two poses in one spot weights that spot twice and the
//! rest of the sphere less. So a pose within `merge_deg` of one already in the set never
//! enters as an independent pose. What happens instead depends on whether the two are the
//! *same physical position*:
//!
//! - **Same position** (angle ≤ `same_deg`, or within [`SAME_SIGMAS`] standard deviations of
//!   the two means' direction noise): they are two measurements of one point, and the
//!   sample-weighted mean with the pooled variance is a better measurement of it
//!   ([`MergeHow::Averaged`]).
//! - **Different positions** closer than `merge_deg`: averaging would fabricate a pose. Two
//!   raw vectors 10° apart average to a point `1 − cos 5° = 0.4 %` inside the ellipsoid — forty
//!   times a typical noise floor of 1e-4 g — which the fit would read as a scale error. So one
//!   of them is kept whole: the one whose mean is more precise (smaller `Σ var/n`),
//!   [`MergeHow::KeptBetter`] or [`MergeHow::ReplacedByNew`].
//!
//! Directions come from a caller-supplied map (the current calibration, or
//! [`nominal_direction`] before the first fit), so the same set can be re-judged as the
//! calibration improves.
//!
//! # Invalid poses
//! A pose whose mean or variance is not finite, or whose direction cannot be computed, is
//! refused ([`Offer::Rejected`]) and the set is unchanged: one NaN must not poison the
//! averages or the nearest-neighbour search.

// Three-axis loops index several parallel arrays; the indexed form reads like the maths.
#![allow(clippy::needless_range_loop)]

use crate::pose::Pose;
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// How many standard deviations of direction noise still count as "the same position".
pub const SAME_SIGMAS: f64 = 3.0;

/// The angles that decide when two poses are one and when a direction is covered.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PoseSetConfig {
    /// Poses closer than this are one orientation. Default 0.5°, the same as `same_deg`: only
    /// a re-take of the same position is merged (averaged). A 10° merge looks natural, but on
    /// the real Xsens recording (`xsens_acc.mat`) treating holds 0.5°–10° apart as duplicates
    /// throws away 17 genuinely different positions and doubles the held-out error
    /// (0.027 % → 0.0124 % of g with them kept; docs/design.md). Between `same_deg` and
    /// `merge_deg` the better-measured pose is kept — raise `merge_deg` to get that.
    pub merge_deg: f64,
    /// Below this angle two poses are the same physical position and are averaged. 0.5°:
    /// re-placing a device on the same face of a jig repeats to a few tenths of a degree,
    /// and the cost of averaging two positions 0.5° apart is `1 − cos 0.25° ≈ 1e-5` of g,
    /// an order of magnitude below a typical noise floor.
    pub same_deg: f64,
    /// A reference direction is covered when a pose is within this angle. 25°: just over
    /// half the 35° spacing of the reference set, so a set that covers all 26 leaves no
    /// direction more than ~25° from a pose.
    pub cover_deg: f64,
    /// Watch for another sensor on the link (see [`crate::pipeline`], "Another sensor"):
    /// poses that the current calibration cannot explain start a new calibration instead of
    /// joining this one. On by default; a shell that knows the identity of every unit may
    /// still leave it on (two units announced under one name are caught too).
    pub detect_swap: bool,
    /// At most this many poses (0: no cap). A permanently mounted sensor offers a new
    /// orientation with every random hold (about 19 000 a day with the default merge), and
    /// every pose costs a fit over the whole set and a state write: the cap keeps both bounded.
    /// When a new pose would exceed it, one of the two closest poses goes — the less well
    /// measured, or the older of two measured alike (a sensor that drifts is described better
    /// by its recent poses) — so the set stays spread. 200: eight times the 26 reference
    /// directions, where σ has long stopped improving in proportion to the pose count.
    pub max_poses: usize,
    /// Two poses whose temperatures differ by more than this (°C) are never merged, however
    /// close their directions: a rig that repeats its orientations as the unit warms is
    /// measuring the drift, and averaging the two would average it away. `None`: no limit,
    /// unless the core fits or applies a thermal model, which sets
    /// [`THERMAL_MERGE_TEMP_C`]. Poses without a temperature merge by direction alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub merge_temp_c: Option<f64>,
}

/// The merge limit (°C) when a thermal model is fitted or applied and none is given: with a
/// drift of 2 mg/°C the mean of two holds 1 °C apart is the reading at their mean temperature
/// to within the drift's curvature (≤ 0.02 mg/°C² × 0.25 °C², far below any noise).
pub const THERMAL_MERGE_TEMP_C: f64 = 1.0;

impl Default for PoseSetConfig {
    fn default() -> Self {
        PoseSetConfig {
            merge_deg: 0.5,
            same_deg: 0.5,
            cover_deg: 25.0,
            detect_swap: true,
            max_poses: 200,
            merge_temp_c: None,
        }
    }
}

/// How a near-duplicate was resolved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MergeHow {
    /// Same position: sample-weighted mean and pooled variance.
    Averaged,
    /// Different positions; the pose already in the set was measured better and stays.
    KeptBetter,
    /// Different positions; the new pose was measured better and took the old one's place.
    ReplacedByNew,
}

impl MergeHow {
    /// The pipeline's words for it, in the pose event's `reason` (and so in the time line's
    /// holds, which the report reads back to tell the holds averaged into a pose).
    pub fn reason(self) -> &'static str {
        match self {
            MergeHow::Averaged => "same position: averaged",
            MergeHow::KeptBetter => "near an existing pose: kept the better-measured one",
            MergeHow::ReplacedByNew => {
                "near an existing pose: the new one is better measured and replaced it"
            }
        }
    }
}

/// What [`PoseSet::offer`] did.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "offer", rename_all = "snake_case")]
pub enum Offer {
    /// A new orientation, appended.
    Added {
        /// Its index in the set.
        index: usize,
        /// The set was full: the pose that made room for it.
        #[serde(skip_serializing_if = "Option::is_none")]
        evicted: Option<Evicted>,
    },
    /// Close to a pose in the set (within `merge_deg`).
    Merged {
        /// The index of the pose it met.
        index: usize,
        /// The angle between them (degrees).
        angle_deg: f64,
        /// Which of the two the set keeps.
        how: MergeHow,
    },
    /// Not finite, or no direction: the set is unchanged.
    Rejected {
        /// Why, in words.
        reason: String,
    },
}

/// A pose dropped to keep the set within `max_poses`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Evicted {
    /// Its index before it was removed.
    pub index: usize,
    /// The index (after the removal) of the pose it was closest to.
    pub near: usize,
    /// The angle between the two (degrees).
    pub angle_deg: f64,
}

/// One of the 26 reference directions (faces, edges and corners of a cube).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RefDir {
    /// Its index in [`reference_directions`].
    pub index: usize,
    /// Unit up-vector in the sensor frame.
    pub dir: [f64; 3],
    /// In words: "+X up", "halfway between +X up and +Y up".
    pub name: String,
    /// Angle to the nearest pose, `None` for an empty set.
    pub nearest_deg: Option<f64>,
}

/// Which reference directions have a pose nearby.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Coverage {
    /// Directions with a pose within `cover_deg`.
    pub covered: Vec<RefDir>,
    /// Directions without.
    pub missing: Vec<RefDir>,
    /// Smallest eigenvalue of the direction scatter `Σ u uᵀ / n`: 1/3 for a perfect spread,
    /// 0 when all poses lie in a plane (then one combination of parameters is unobservable).
    pub spread: f64,
}

/// The well-spread set of poses the fit uses: near-duplicates merged, never unbounded in
/// one direction.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PoseSet {
    cfg: PoseSetConfig,
    poses: Vec<Pose>,
}

impl PoseSet {
    /// An empty set.
    pub fn new(cfg: PoseSetConfig) -> Self {
        PoseSet {
            cfg,
            poses: Vec::new(),
        }
    }

    /// Restores a saved set as it was, with the default configuration: no merging, since the
    /// saved set was already merged (under the calibration of its time); non-finite poses are
    /// dropped.
    pub fn from_poses(poses: Vec<Pose>) -> Self {
        Self::from_poses_with(PoseSetConfig::default(), poses)
    }

    /// [`PoseSet::from_poses`] with a given configuration.
    /// More than `max_poses` are thinned as offers would have thinned them (the shells
    /// refuse such a file before it gets here; this keeps the bound whatever the caller).
    pub fn from_poses_with(cfg: PoseSetConfig, poses: Vec<Pose>) -> Self {
        let mut s = PoseSet {
            cfg,
            poses: poses.into_iter().filter(pose_is_finite).collect(),
        };
        while s.cfg.max_poses > 0 && s.poses.len() > s.cfg.max_poses {
            if s.evict(&nominal_direction).is_none() {
                s.poses.truncate(s.cfg.max_poses);
            }
        }
        s
    }

    /// The configuration it merges with.
    pub fn config(&self) -> &PoseSetConfig {
        &self.cfg
    }

    /// The poses, in the order they joined.
    pub fn poses(&self) -> &[Pose] {
        &self.poses
    }

    /// How many poses.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether the set is empty.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Removes and returns pose `index`, `None` if out of range.
    pub fn remove(&mut self, index: usize) -> Option<Pose> {
        (index < self.poses.len()).then(|| self.poses.remove(index))
    }

    /// Adds a pose, or resolves it against its nearest neighbour if that is within
    /// `merge_deg` (see the module documentation for the rule and why).
    pub fn offer(&mut self, pose: Pose, dir: &dyn Fn([f64; 3]) -> [f64; 3]) -> Offer {
        if !pose_is_finite(&pose) {
            return Offer::Rejected {
                reason: "pose mean or variance is not finite".into(),
            };
        }
        let Some(u) = unit_dir(dir, pose.mean) else {
            return Offer::Rejected {
                reason: "pose has no direction".into(),
            };
        };
        let nearest = self
            .poses
            .iter()
            .enumerate()
            .filter(|(_, p)| self.same_temperature(p, &pose))
            .filter_map(|(i, p)| unit_dir(dir, p.mean).map(|v| (i, angle_deg(u, v))))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let Some((index, angle)) = nearest.filter(|(_, a)| *a < self.cfg.merge_deg) else {
            self.poses.push(pose);
            let new = self.poses.len() - 1;
            if self.cfg.max_poses == 0 || self.poses.len() <= self.cfg.max_poses {
                return Offer::Added {
                    index: new,
                    evicted: None,
                };
            }
            let Some(e) = self.evict(dir) else {
                return Offer::Added {
                    index: new,
                    evicted: None,
                };
            };
            if e.index == new {
                // The new pose is the one that goes: as if it had met a better one.
                return Offer::Merged {
                    index: e.near,
                    angle_deg: e.angle_deg,
                    how: MergeHow::KeptBetter,
                };
            }
            return Offer::Added {
                index: self.poses.len() - 1,
                evicted: Some(e),
            };
        };
        let old = self.poses[index];
        let sigma_deg = (direction_sigma_deg(&old, dir).powi(2)
            + direction_sigma_deg(&pose, dir).powi(2))
        .sqrt();
        let how = if angle <= self.cfg.same_deg || angle <= SAME_SIGMAS * sigma_deg {
            self.poses[index] = average(&old, &pose);
            MergeHow::Averaged
        } else if precision_cost(&pose) < precision_cost(&old) {
            self.poses[index] = pose;
            MergeHow::ReplacedByNew
        } else {
            MergeHow::KeptBetter
        };
        Offer::Merged {
            index,
            angle_deg: angle,
            how,
        }
    }

    /// Whether two poses may merge as far as their temperatures go (see
    /// [`PoseSetConfig::merge_temp_c`]).
    fn same_temperature(&self, a: &Pose, b: &Pose) -> bool {
        match (self.cfg.merge_temp_c, a.temp_c, b.temp_c) {
            (Some(limit), Some(ta), Some(tb)) => (ta - tb).abs() <= limit,
            _ => true,
        }
    }

    /// Removes one of the two closest poses (see [`PoseSetConfig::max_poses`]): the less well
    /// measured, or the older when their precision is within 10 %. A pose without a direction
    /// goes first. O(n²) in dot products: 20 000 for 200 poses.
    fn evict(&mut self, dir: &dyn Fn([f64; 3]) -> [f64; 3]) -> Option<Evicted> {
        let us: Vec<Option<[f64; 3]>> = self.poses.iter().map(|p| unit_dir(dir, p.mean)).collect();
        if let Some(i) = us.iter().position(Option::is_none) {
            self.poses.remove(i);
            return Some(Evicted {
                index: i,
                near: i.min(self.poses.len().saturating_sub(1)),
                angle_deg: f64::NAN,
            });
        }
        let us: Vec<[f64; 3]> = us.into_iter().flatten().collect();
        let mut best: Option<(f64, usize, usize)> = None;
        for i in 0..us.len() {
            for j in i + 1..us.len() {
                let (a, b) = (us[i], us[j]);
                let d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
                if best.is_none_or(|(bd, _, _)| d > bd) {
                    best = Some((d, i, j));
                }
            }
        }
        let (_, i, j) = best?;
        let angle = angle_deg(us[i], us[j]);
        // `i < j`: `i` joined first.
        let (ci, cj) = (
            precision_cost(&self.poses[i]),
            precision_cost(&self.poses[j]),
        );
        let (drop, keep) = if cj > 1.1 * ci { (j, i) } else { (i, j) };
        self.poses.remove(drop);
        Some(Evicted {
            index: drop,
            near: if keep > drop { keep - 1 } else { keep },
            angle_deg: angle,
        })
    }

    /// Which of the 26 reference directions have a pose within `cover_deg`, and how well the
    /// poses span all three dimensions. Poses without a direction are ignored.
    pub fn coverage(&self, dir: &dyn Fn([f64; 3]) -> [f64; 3]) -> Coverage {
        let us: Vec<[f64; 3]> = self
            .poses
            .iter()
            .filter_map(|p| unit_dir(dir, p.mean))
            .collect();
        let mut covered = Vec::new();
        let mut missing = Vec::new();
        for (index, r) in reference_directions().into_iter().enumerate() {
            let nearest_deg = us
                .iter()
                .map(|u| angle_deg(*u, r))
                .min_by(|a, b| a.total_cmp(b));
            let rd = RefDir {
                index,
                dir: r,
                name: reference_name(r).unwrap_or_default(),
                nearest_deg,
            };
            if nearest_deg.is_some_and(|a| a <= self.cfg.cover_deg) {
                covered.push(rd);
            } else {
                missing.push(rd);
            }
        }
        let spread = if us.is_empty() {
            0.0
        } else {
            let mut s = Matrix3::zeros();
            for u in &us {
                let v = nalgebra::Vector3::from(*u);
                s += v * v.transpose();
            }
            s /= us.len() as f64;
            s.symmetric_eigenvalues().min().max(0.0)
        };
        Coverage {
            covered,
            missing,
            spread,
        }
    }
}

fn pose_is_finite(p: &Pose) -> bool {
    p.mean.iter().chain(&p.var).all(|v| v.is_finite())
}

/// The direction of a raw mean, or `None` if the map gives nothing usable.
fn unit_dir(dir: &dyn Fn([f64; 3]) -> [f64; 3], raw: [f64; 3]) -> Option<[f64; 3]> {
    let v = dir(raw);
    let n = norm(v);
    (n.is_finite() && n > 1e-12).then(|| v.map(|c| c / n))
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Angle between two vectors (of any length), accurate at small angles (atan2 of |u×v| and
/// u·v, where acos of the dot product loses half its digits).
pub fn angle_deg(u: [f64; 3], v: [f64; 3]) -> f64 {
    let c = [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ];
    let d = u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
    norm(c).atan2(d).to_degrees()
}

/// Standard deviation (degrees) of a pose's mean direction: each axis' standard error pushed
/// through the direction map, combined in quadrature. 0 when unknown.
fn direction_sigma_deg(p: &Pose, dir: &dyn Fn([f64; 3]) -> [f64; 3]) -> f64 {
    let Some(u) = unit_dir(dir, p.mean) else {
        return 0.0;
    };
    let vom = p.var_of_mean();
    let mut s2 = 0.0;
    for (i, v) in vom.iter().enumerate() {
        let mut m = p.mean;
        m[i] += v.sqrt();
        if let Some(w) = unit_dir(dir, m) {
            s2 += angle_deg(u, w).powi(2);
        }
    }
    if s2.is_finite() {
        s2.sqrt()
    } else {
        0.0
    }
}

/// The sum of the per-axis variances of the mean: smaller is better measured.
fn precision_cost(p: &Pose) -> f64 {
    p.var_of_mean().iter().sum()
}

/// Mean and sample variance of the union of two sets of `na` and `nb` samples, from each
/// one's mean and sample variance: the within-set sums of squares pooled plus the spread
/// between the two means.
fn pooled(
    na: f64,
    ma: &[f64; 3],
    va: &[f64; 3],
    nb: f64,
    mb: &[f64; 3],
    vb: &[f64; 3],
) -> ([f64; 3], [f64; 3]) {
    let n = na + nb;
    let mut mean = [0.0; 3];
    let mut var = [0.0; 3];
    for i in 0..3 {
        mean[i] = (na * ma[i] + nb * mb[i]) / n;
        let d = ma[i] - mb[i];
        var[i] =
            ((na - 1.0) * va[i] + (nb - 1.0) * vb[i] + na * nb / n * d * d) / (n - 1.0).max(1.0);
    }
    (mean, var)
}

/// Two measurements of one position: sample-weighted mean, and the variance of the union of
/// their samples (within-pose variances pooled plus the spread between the two means).
fn average(a: &Pose, b: &Pose) -> Pose {
    let (na, nb) = (a.n.max(1) as f64, b.n.max(1) as f64);
    let n = na + nb;
    let (mean, var) = pooled(na, &a.mean, &a.var, nb, &b.mean, &b.var);
    // The gyro as the union of both holds' samples, exactly like the readings: only when both
    // carry one, because `n` is the gyro's sample count only then (a merged pose whose gyro
    // covered half its samples would weigh that half as the whole in the bias estimate).
    let gyro = match (a.gyro(), b.gyro()) {
        (Some((ma, va)), Some((mb, vb))) => Some(pooled(na, &ma, &va, nb, &mb, &vb)),
        _ => None,
    };
    Pose {
        mean,
        var,
        n: a.n.max(1) + b.n.max(1),
        t_start_s: a.t_start_s.min(b.t_start_s),
        t_end_s: a.t_end_s.max(b.t_end_s),
        temp_c: match (a.temp_c, b.temp_c) {
            (Some(ta), Some(tb)) => Some((na * ta + nb * tb) / n),
            (t, None) | (None, t) => t,
        },
        gyro_mean_rad_s: gyro.map(|g| g.0),
        gyro_var: gyro.map(|g| g.1),
        // The two means are two points of the ellipsoid: their spread is a turn too, and the
        // union's slow part is the pooled one plus it.
        tilt_cov: {
            let d: [f64; 3] = std::array::from_fn(|i| a.mean[i] - b.mean[i]);
            let w = na * nb / (n * n);
            let pairs = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)];
            std::array::from_fn(|k| {
                let (i, j) = pairs[k];
                (na * a.tilt_cov[k] + nb * b.tilt_cov[k]) / n + w * d[i] * d[j]
            })
        },
    }
}

/// The 26 directions a well-spread set should approach: the 6 faces, 12 edges and 8 corners
/// of a cube, as unit vectors (faces first, then edges, then corners).
pub fn reference_directions() -> [[f64; 3]; 26] {
    let mut out = [[0.0; 3]; 26];
    let mut k = 0;
    // Faces, edges, corners are the sign patterns with 1, 2 and 3 non-zero components.
    for nonzero in 1..=3usize {
        for code in 0..27usize {
            let c = [code % 3, (code / 3) % 3, code / 9].map(|d| d as f64 - 1.0);
            if c.iter().filter(|v| **v != 0.0).count() == nonzero {
                let n = (nonzero as f64).sqrt();
                out[k] = c.map(|v| v / n);
                k += 1;
            }
        }
    }
    out
}

/// The name of one of the [`reference_directions`] (or of any vector with one, two or three
/// components of equal size): "+X up", "halfway between +Y up and +Z up", "a corner up: +X,
/// −Y and +Z equally up". The coverage names all 26 on every status, so this skips the
/// nearest-reference search that [`describe_direction`] needs for an arbitrary direction.
fn reference_name(r: [f64; 3]) -> Option<String> {
    let axes: Vec<String> = (0..3)
        .filter(|i| r[*i] != 0.0)
        .map(|i| axis_name(i, r[i] > 0.0))
        .collect();
    match axes.as_slice() {
        [a] => Some(format!("{a} up")),
        [a, b] => Some(format!("halfway between {a} up and {b} up")),
        [a, b, c] => Some(format!("a corner up: {a}, {b} and {c} equally up")),
        _ => None,
    }
}

fn axis_name(i: usize, positive: bool) -> String {
    format!("{}{}", if positive { '+' } else { '−' }, ["X", "Y", "Z"][i])
}

/// Words for "which way the device must point". `up` is the up direction in the sensor
/// frame: at rest an accelerometer reads +g along the axis that points up, so the mean raw
/// reading, once calibrated, *is* this direction. Faces read "+X up", edges "halfway between
/// +Y up and +Z up", corners "a corner up: +X, −Y and +Z equally up"; a direction more than
/// 5° from every reference is described by the nearest one and the angle to it.
pub fn describe_direction(up: [f64; 3]) -> String {
    let n = norm(up);
    if !(n.is_finite() && n > 0.0) {
        return "an undefined direction".into();
    }
    let u = up.map(|c| c / n);
    let Some((r, angle)) = reference_directions()
        .into_iter()
        .map(|r| (r, angle_deg(u, r)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
    else {
        return "an undefined direction".into();
    };
    let Some(name) = reference_name(r) else {
        return "an undefined direction".into();
    };
    if angle <= 5.0 {
        name
    } else {
        format!("{angle:.0}° from {name}")
    }
}

/// The direction of a raw mean before any fit. Sensors that emit unsigned 16-bit counts sit
/// at mid-scale (32768) at zero force and stay within about ±24576 counts of it for any
/// orientation at common ranges, so when all three components lie in 8192..57344 the nominal
/// offset is taken as 32768; otherwise (signed counts, g, m/s²) it is 0. The rule can misfire
/// only for a signed sensor with 1 g ≥ 14189 counts (8192·√3) pointing near the +X+Y+Z corner;
/// the first fit replaces it anyway. Returns `[0, 0, 0]` when there is no direction (a zero or
/// non-finite reading), which [`PoseSet::offer`] rejects.
pub fn nominal_direction(raw: [f64; 3]) -> [f64; 3] {
    let offset = nominal_offset(raw);
    let v = raw.map(|c| c - offset);
    let n = norm(v);
    if n.is_finite() && n > 0.0 {
        v.map(|c| c / n)
    } else {
        [0.0; 3]
    }
}

/// The zero-force reading assumed before any fit: mid-scale (32768) for unsigned counts, else
/// 0 (the rule of [`nominal_direction`]). The session's "before calibration" error uses it.
pub fn nominal_offset(raw: [f64; 3]) -> f64 {
    if raw.iter().all(|v| (8192.0..=57344.0).contains(v)) {
        32768.0
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests;
