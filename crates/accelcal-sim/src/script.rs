//! The motion: a list of holds (an "up" direction in the sensor frame and a duration) and the
//! moves a hand makes between them.
//!
//! Only the direction of gravity in the sensor frame matters to `|a| = g`, so an orientation is
//! represented by the unit vector `up` (the specific force at rest is `g·up`: the axis that
//! points up reads +1 g). Moves are not instantaneous: a pose detector must find the still
//! parts itself, so the moves have an eased rotation, hand tremor and a small linear
//! acceleration, and each hold begins with a decaying wobble.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Deserialize;
use std::f64::consts::PI;

/// One scripted hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoldSpec {
    /// Unit vector: the direction of the specific force at rest, in the sensor frame.
    pub up: [f64; 3],
    pub hold_s: f64,
}

/// Where the holds come from.
#[derive(Debug, Clone, PartialEq)]
pub enum ScriptSpec {
    /// `poses` well-spread directions (a Fibonacci sphere, rotated by the seed).
    Spread {
        poses: usize,
        hold_s: f64,
    },
    /// All poses within [`CLUSTER_HALF_ANGLE_DEG`] of +Z plus one tilted pose: the bad session a
    /// fit must refuse rather than extrapolate from.
    Clustered {
        poses: usize,
        hold_s: f64,
    },
    Listed(Vec<HoldSpec>),
    /// Driven from outside ([`crate::Simulator::push_hold`]): the device starts lying
    /// flat (+Z up) and, once a hold is over and no request has come, stays where it is for
    /// `idle_s` before turning to a random direction by itself — as a person would rather than
    /// freeze, and so a session that keeps asking for the same thing still gets new poses.
    Follow {
        hold_s: f64,
        idle_s: f64,
    },
}

pub const CLUSTER_HALF_ANGLE_DEG: f64 = 20.0;
/// How long the settling wobble at the start of a hold takes to become negligible (< 0.1 mrad).
pub const SETTLE_S: f64 = 0.5;
/// Hand tremor, stationary RMS angle per axis (rad) at mid-move.
pub const TREMOR_RAD: f64 = 3e-3;
const TREMOR_TAU_S: f64 = 0.15;
/// Peak of the linear acceleration during a move (m/s²).
pub const MOVE_ACCEL_MS2: f64 = 0.3;
const WOBBLE_RAD: f64 = 8e-3;
const WOBBLE_HZ: f64 = 4.0;
const WOBBLE_TAU_S: f64 = 0.08;

#[derive(Debug, thiserror::Error)]
#[error("line {line}: {msg}")]
pub struct ScriptError {
    pub line: usize,
    pub msg: String,
}

fn normalise(v: [f64; 3]) -> Option<[f64; 3]> {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    (n.is_finite() && n > 1e-9).then(|| v.map(|x| x / n))
}

/// A direction name like `+x`, `-y`, `+x+y`, `+x-y+z` (axes may appear once each).
pub fn parse_direction_name(s: &str) -> Option<[f64; 3]> {
    let b = s.trim().as_bytes();
    if b.is_empty() || !b.len().is_multiple_of(2) {
        return None;
    }
    let mut v = [0.0; 3];
    for pair in b.chunks(2) {
        let sign = match pair[0] {
            b'+' => 1.0,
            b'-' => -1.0,
            _ => return None,
        };
        let i = match pair[1].to_ascii_lowercase() {
            b'x' => 0,
            b'y' => 1,
            b'z' => 2,
            _ => return None,
        };
        if v[i] != 0.0 {
            return None;
        }
        v[i] = sign;
    }
    normalise(v)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TomlScript {
    #[serde(default)]
    hold_s: Option<f64>,
    hold: Vec<TomlHold>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum TomlDir {
    Name(String),
    Vector([f64; 3]),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TomlHold {
    up: TomlDir,
    #[serde(default)]
    hold_s: Option<f64>,
}

fn check_hold(line: usize, hold_s: f64) -> Result<f64, ScriptError> {
    if hold_s.is_finite() && hold_s > 0.0 && hold_s < 1e6 {
        Ok(hold_s)
    } else {
        Err(ScriptError {
            line,
            msg: format!("hold time must be a positive number of seconds, got {hold_s}"),
        })
    }
}

/// A script file: TOML (`[[hold]] up = "+x"` or `up = [0, 0.7, 0.7]`, optional `hold_s`, and a
/// top-level default `hold_s`) or plain text, one hold per line: a direction name or three
/// numbers, then optionally the hold time in seconds; `#` starts a comment.
pub fn parse_script(
    text: &str,
    is_toml: bool,
    default_hold_s: f64,
) -> Result<Vec<HoldSpec>, ScriptError> {
    let holds = if is_toml {
        let doc: TomlScript = toml::from_str(text).map_err(|e| ScriptError {
            line: e
                .span()
                .map(|s| text[..s.start.min(text.len())].lines().count().max(1))
                .unwrap_or(0),
            msg: e.message().to_string(),
        })?;
        let dflt = doc.hold_s.unwrap_or(default_hold_s);
        let mut out = Vec::new();
        for (i, h) in doc.hold.iter().enumerate() {
            let up = match &h.up {
                TomlDir::Name(n) => parse_direction_name(n),
                TomlDir::Vector(v) => normalise(*v),
            }
            .ok_or_else(|| ScriptError {
                line: 0,
                msg: format!("hold {}: not a direction", i + 1),
            })?;
            out.push(HoldSpec {
                up,
                hold_s: check_hold(0, h.hold_s.unwrap_or(dflt))?,
            });
        }
        out
    } else {
        let mut out = Vec::new();
        for (n, raw_line) in text.lines().enumerate() {
            let line = n + 1;
            let body = raw_line.split('#').next().unwrap_or("").trim();
            if body.is_empty() {
                continue;
            }
            let toks: Vec<&str> = body
                .split(|c: char| c.is_whitespace() || c == ',')
                .filter(|t| !t.is_empty())
                .collect();
            let err = |msg: String| ScriptError { line, msg };
            let num = |t: &str| {
                t.parse::<f64>()
                    .map_err(|_| err(format!("{t:?} is not a number")))
            };
            let (up, rest) = if let Some(v) = parse_direction_name(toks[0]) {
                (v, &toks[1..])
            } else if toks.len() >= 3 {
                let v = [num(toks[0])?, num(toks[1])?, num(toks[2])?];
                let v = normalise(v).ok_or_else(|| err("zero direction vector".into()))?;
                (v, &toks[3..])
            } else {
                return Err(err(format!(
                    "expected a direction like +x, -y+z or three numbers, got {body:?}"
                )));
            };
            let hold_s = match rest {
                [] => default_hold_s,
                [t] => num(t)?,
                _ => return Err(err(format!("too many fields in {body:?}"))),
            };
            out.push(HoldSpec {
                up,
                hold_s: check_hold(line, hold_s)?,
            });
        }
        out
    };
    if holds.is_empty() {
        return Err(ScriptError {
            line: 0,
            msg: "the script has no holds".into(),
        });
    }
    Ok(holds)
}

pub(crate) fn random_unit<R: Rng>(rng: &mut R) -> [f64; 3] {
    loop {
        let v: [f64; 3] = [
            StandardNormal.sample(rng),
            StandardNormal.sample(rng),
            StandardNormal.sample(rng),
        ];
        if let Some(u) = normalise(v) {
            return u;
        }
    }
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn add(a: [f64; 3], b: [f64; 3], k: f64) -> [f64; 3] {
    [a[0] + k * b[0], a[1] + k * b[1], a[2] + k * b[2]]
}

/// A unit vector perpendicular to `u`.
fn perpendicular(u: [f64; 3]) -> [f64; 3] {
    let other = if u[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    normalise(cross(u, other)).unwrap_or([0.0, 0.0, 1.0])
}

/// Rotate `v` about the unit `axis` by `angle_rad` (Rodrigues).
pub(crate) fn rotate(v: [f64; 3], axis: [f64; 3], angle_rad: f64) -> [f64; 3] {
    let (s, c) = angle_rad.sin_cos();
    let kxv = cross(axis, v);
    let kdv = dot(axis, v);
    [
        v[0] * c + kxv[0] * s + axis[0] * kdv * (1.0 - c),
        v[1] * c + kxv[1] * s + axis[1] * kdv * (1.0 - c),
        v[2] * c + kxv[2] * s + axis[2] * kdv * (1.0 - c),
    ]
}

/// Directions well spread over the sphere: a Fibonacci lattice (near-uniform for any count,
/// unlike the 26 cube directions) under a random rotation so that seeds differ, ordered from top
/// to bottom so that consecutive poses are near each other, as a person would turn a device.
pub fn spread_directions<R: Rng>(rng: &mut R, n: usize) -> Vec<[f64; 3]> {
    let golden = PI * (3.0 - 5f64.sqrt());
    let axis = random_unit(rng);
    let angle = rng.random_range(0.0..2.0 * PI);
    (0..n)
        .map(|i| {
            let z = 1.0 - (2.0 * i as f64 + 1.0) / n as f64;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let a = golden * i as f64;
            rotate([r * a.cos(), r * a.sin(), z], axis, angle)
        })
        .collect()
}

/// `n` directions uniform in the cap of [`CLUSTER_HALF_ANGLE_DEG`] around +Z and, when `n ≥ 3`,
/// one more tilted by 45°: looks like a session, cannot support a nine-parameter fit.
pub fn clustered_directions<R: Rng>(rng: &mut R, n: usize) -> Vec<[f64; 3]> {
    let cos_max = CLUSTER_HALF_ANGLE_DEG.to_radians().cos();
    let mut out: Vec<[f64; 3]> = (0..n)
        .map(|_| {
            let z = rng.random_range(cos_max..=1.0);
            let a = rng.random_range(0.0..2.0 * PI);
            let r = (1.0 - z * z).max(0.0).sqrt();
            [r * a.cos(), r * a.sin(), z]
        })
        .collect();
    if n >= 3 {
        let a = rng.random_range(0.0..2.0 * PI);
        let t = 45f64.to_radians();
        out[n - 1] = [t.sin() * a.cos(), t.sin() * a.sin(), t.cos()];
    }
    out
}

/// The holds of a spec (random parts drawn from `rng`).
pub fn holds<R: Rng>(spec: &ScriptSpec, rng: &mut R) -> Vec<HoldSpec> {
    match spec {
        ScriptSpec::Spread { poses, hold_s } => spread_directions(rng, *poses)
            .into_iter()
            .map(|up| HoldSpec {
                up,
                hold_s: *hold_s,
            })
            .collect(),
        ScriptSpec::Clustered { poses, hold_s } => clustered_directions(rng, *poses)
            .into_iter()
            .map(|up| HoldSpec {
                up,
                hold_s: *hold_s,
            })
            .collect(),
        ScriptSpec::Listed(h) => h.clone(),
        ScriptSpec::Follow { hold_s, .. } => vec![HoldSpec {
            up: [0.0, 0.0, 1.0],
            hold_s: *hold_s,
        }],
    }
}

/// A piece of the timeline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Segment {
    Hold {
        index: usize,
        up: [f64; 3],
        start_s: f64,
        end_s: f64,
        /// Axis of the settling wobble (⊥ `up`); `None` for the first hold, where the device
        /// is already lying still when the stream starts.
        wobble_axis: Option<[f64; 3]>,
    },
    Move {
        from: [f64; 3],
        to: [f64; 3],
        start_s: f64,
        end_s: f64,
        /// Direction of the linear acceleration of the hand.
        accel_dir: [f64; 3],
    },
}

impl Segment {
    pub fn start_s(&self) -> f64 {
        match self {
            Segment::Hold { start_s, .. } | Segment::Move { start_s, .. } => *start_s,
        }
    }
    pub fn end_s(&self) -> f64 {
        match self {
            Segment::Hold { end_s, .. } | Segment::Move { end_s, .. } => *end_s,
        }
    }
}

/// The timed script: holds and the moves between them.
#[derive(Debug, Clone, PartialEq)]
pub struct Timeline {
    pub segments: Vec<Segment>,
    pub end_s: f64,
}

impl Timeline {
    /// Moves take 1–2 s, longer for larger turns, with some human variation.
    pub fn build<R: Rng>(holds: &[HoldSpec], rng: &mut R) -> Timeline {
        let mut tl = Timeline {
            segments: Vec::with_capacity(2 * holds.len()),
            end_s: 0.0,
        };
        for h in holds {
            tl.push(h, rng);
        }
        tl
    }

    /// Append a hold (and the move to it) at the end: `build` is this in a loop, so a script
    /// appended hold by hold draws exactly what the same script built at once draws.
    pub fn push<R: Rng>(&mut self, h: &HoldSpec, rng: &mut R) {
        let index = self
            .segments
            .iter()
            .filter(|s| matches!(s, Segment::Hold { .. }))
            .count();
        let prev = self.segments.iter().rev().find_map(|s| match s {
            Segment::Hold { up, .. } => Some(*up),
            Segment::Move { .. } => None,
        });
        let mut t = self.end_s;
        if let Some(from) = prev {
            let angle = dot(from, h.up).clamp(-1.0, 1.0).acos();
            let dur = 1.0 + 0.8 * angle / PI + rng.random_range(0.0..0.2);
            self.segments.push(Segment::Move {
                from,
                to: h.up,
                start_s: t,
                end_s: t + dur,
                accel_dir: random_unit(rng),
            });
            t += dur;
        }
        let wobble_axis = prev.map(|_| {
            let p = perpendicular(h.up);
            rotate(p, h.up, rng.random_range(0.0..2.0 * PI))
        });
        self.segments.push(Segment::Hold {
            index,
            up: h.up,
            start_s: t,
            end_s: t + h.hold_s,
            wobble_axis,
        });
        self.end_s = t + h.hold_s;
    }

    /// Make the last hold last until `end_s` (a device waiting where it is).
    pub fn extend_last_hold(&mut self, end_s: f64) {
        if let Some(Segment::Hold { end_s: e, .. }) = self.segments.last_mut() {
            if end_s > *e {
                *e = end_s;
                self.end_s = end_s;
            }
        }
    }
}

/// Ease-in-out (smoothstep of degree 5): zero velocity and acceleration at both ends, as a
/// hand starts and stops a turn.
fn ease(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (s * (6.0 * s - 15.0) + 10.0)
}

/// Spherical interpolation of unit vectors; the antipodal case turns about an arbitrary
/// perpendicular axis, as any real hand would pick one.
fn slerp(a: [f64; 3], b: [f64; 3], s: f64) -> [f64; 3] {
    let c = dot(a, b).clamp(-1.0, 1.0);
    let angle = c.acos();
    if angle < 1e-9 {
        return a;
    }
    let axis = normalise(cross(a, b)).unwrap_or_else(|| perpendicular(a));
    rotate(a, axis, angle * s)
}

/// The stateful part of the motion: tremor is a random walk (Ornstein–Uhlenbeck, so it stays
/// bounded), integrated sample by sample.
#[derive(Debug, Clone)]
pub struct Motion {
    timeline: Timeline,
    cursor: usize,
    tremor_rad: [f64; 3],
}

/// What the motion gives at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionState {
    /// Specific force without knocks (m/s²).
    pub force_ms2: [f64; 3],
    /// Index of the hold the instant belongs to, if it is in one.
    pub hold: Option<usize>,
    /// The nominal up direction at that instant (for WitMotion's angle frames).
    pub up: [f64; 3],
}

impl Motion {
    pub fn new(timeline: Timeline) -> Motion {
        Motion {
            timeline,
            cursor: 0,
            tremor_rad: [0.0; 3],
        }
    }

    pub fn timeline(&self) -> &Timeline {
        &self.timeline
    }

    /// For appending (followed scripts); only the future may change.
    pub fn timeline_mut(&mut self) -> &mut Timeline {
        &mut self.timeline
    }

    /// The state at `t_s`; calls must come with non-decreasing `t_s`, `dt_s` apart.
    pub fn at<R: Rng>(&mut self, t_s: f64, dt_s: f64, g: f64, rng: &mut R) -> MotionState {
        let segs = &self.timeline.segments;
        while self.cursor + 1 < segs.len() && t_s >= segs[self.cursor].end_s() {
            self.cursor += 1;
        }
        // Tremor random walk, advanced every sample whatever the segment so that the draws do
        // not depend on where the segments fall.
        let decay = (-dt_s / TREMOR_TAU_S).exp();
        let kick = TREMOR_RAD * (1.0 - decay * decay).sqrt();
        for w in &mut self.tremor_rad {
            let n: f64 = StandardNormal.sample(rng);
            *w = *w * decay + kick * n;
        }
        match segs[self.cursor] {
            Segment::Hold {
                index,
                up,
                start_s,
                wobble_axis,
                ..
            } => {
                let mut u = up;
                if let Some(axis) = wobble_axis {
                    let dt = t_s - start_s;
                    let a =
                        WOBBLE_RAD * (-dt / WOBBLE_TAU_S).exp() * (2.0 * PI * WOBBLE_HZ * dt).sin();
                    u = rotate(up, axis, a);
                }
                MotionState {
                    force_ms2: u.map(|x| x * g),
                    hold: Some(index),
                    up,
                }
            }
            Segment::Move {
                from,
                to,
                start_s,
                end_s,
                accel_dir,
            } => {
                let s = ((t_s - start_s) / (end_s - start_s)).clamp(0.0, 1.0);
                let nominal = slerp(from, to, ease(s));
                // Tremor fades in and out so the motion is continuous at the hold boundaries.
                let env = (PI * s).sin();
                let w = self.tremor_rad.map(|x| x * env);
                let u = normalise(add(nominal, cross(w, nominal), 1.0)).unwrap_or(nominal);
                // sin(2πs) integrates to zero: the hand is at rest again at the end.
                let lin = MOVE_ACCEL_MS2 * (2.0 * PI * s).sin();
                MotionState {
                    force_ms2: add(u.map(|x| x * g), accel_dir, lin),
                    hold: None,
                    up: nominal,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn direction_names() {
        assert_eq!(parse_direction_name("+x"), Some([1.0, 0.0, 0.0]));
        assert_eq!(parse_direction_name("-Z"), Some([0.0, 0.0, -1.0]));
        let v = parse_direction_name("+x-y").unwrap();
        assert!((v[0] - 0.5f64.sqrt()).abs() < 1e-15 && (v[1] + 0.5f64.sqrt()).abs() < 1e-15);
        assert_eq!(parse_direction_name("+x+x"), None);
        assert_eq!(parse_direction_name("x"), None);
    }

    #[test]
    fn text_and_toml_scripts() {
        let h = parse_script("# six faces\n+x 2\n-x\n0 0 2 1.5\n+x+y+z, 4\n", false, 3.0).unwrap();
        assert_eq!(h.len(), 4);
        assert_eq!(h[0].hold_s, 2.0);
        assert_eq!(h[1].hold_s, 3.0);
        assert_eq!(h[2].up, [0.0, 0.0, 1.0]);
        assert_eq!(h[3].hold_s, 4.0);
        assert!(parse_script("+q\n", false, 3.0).is_err());
        assert!(parse_script("+x -1\n", false, 3.0).is_err());
        let t = "hold_s = 2.5\n[[hold]]\nup = \"-y\"\n[[hold]]\nup = [1, 1, 0]\nhold_s = 1\n";
        let h = parse_script(t, true, 3.0).unwrap();
        assert_eq!(h[0].up, [0.0, -1.0, 0.0]);
        assert_eq!(h[0].hold_s, 2.5);
        assert_eq!(h[1].hold_s, 1.0);
    }

    #[test]
    fn spread_is_spread_and_clustered_is_not() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let d = spread_directions(&mut rng, 20);
        let mut min_sep: f64 = PI;
        for i in 0..d.len() {
            for j in 0..i {
                min_sep = min_sep.min(dot(d[i], d[j]).clamp(-1.0, 1.0).acos());
            }
        }
        assert!(min_sep.to_degrees() > 30.0, "{}", min_sep.to_degrees());
        let c = clustered_directions(&mut rng, 10);
        for u in &c[..9] {
            assert!(u[2] >= CLUSTER_HALF_ANGLE_DEG.to_radians().cos() - 1e-12);
        }
    }

    #[test]
    fn motion_is_continuous_and_holds_are_still() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let holds = [
            HoldSpec {
                up: [0.0, 0.0, 1.0],
                hold_s: 1.0,
            },
            HoldSpec {
                up: [0.0, 0.0, -1.0],
                hold_s: 1.0,
            },
        ];
        let tl = Timeline::build(&holds, &mut rng);
        let mut m = Motion::new(tl.clone());
        let dt = 0.001;
        let mut prev: Option<[f64; 3]> = None;
        let mut t = 0.0;
        while t < tl.end_s {
            let s = m.at(t, dt, 9.8, &mut rng);
            if let Some(p) = prev {
                let jump = ((s.force_ms2[0] - p[0]).powi(2)
                    + (s.force_ms2[1] - p[1]).powi(2)
                    + (s.force_ms2[2] - p[2]).powi(2))
                .sqrt();
                assert!(jump < 0.1, "jump {jump} at t={t}");
            }
            prev = Some(s.force_ms2);
            if let Segment::Hold { start_s, .. } = tl.segments[2] {
                if t > start_s + SETTLE_S {
                    assert_eq!(s.hold, Some(1));
                    assert!((s.force_ms2[2] + 9.8).abs() < 1e-5);
                }
            }
            t += dt;
        }
    }
}
