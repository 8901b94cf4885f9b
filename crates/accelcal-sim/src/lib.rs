//! `accelcal simulate`: a simulated accelerometer on a serial link.
//!
//! The core, [`Simulator`], is deterministic and does no I/O: for a seed it yields the same
//! bytes every time, each chunk stamped with the simulated time it belongs to and the script
//! events (holds, knocks, unplugs) that happen at it. The shells in [`sink`] only pace and
//! write, so every property of the stream can be tested without a pty or a clock, and the pty
//! tests only have to test the pty.
//!
//! Independent random streams (one per concern: truth, script, noise, tremor, faults) keep
//! e.g. `--garbage-rate` from changing the noise draws: the same seed gives the same sensor and
//! the same session whatever faults are added on top.
//!
//! The binary re-exports this crate as `accelcal::simulate`.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
#![allow(clippy::needless_range_loop)]

pub mod device;
pub mod encode;
pub mod encode_vendor;
pub mod faults;
pub mod script;
pub mod sink;
pub mod thermal;

// The core's modules under the names the simulator has always used for them.
use accelcal_core::{model, params_doc};

use crate::model::{ModelError, Params, STANDARD_GRAVITY};
use device::{Truth, Units};
use encode::Format;
use faults::{FaultConfig, FaultStats, RecordKind};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::Distribution;
use script::{HoldSpec, Motion, ScriptSpec, Segment, Timeline};
use serde::Serialize;

/// Everything that determines the byte stream.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    pub seed: u64,
    pub units: Units,
    /// The true parameters; `None` draws them from `seed` within the `units` preset.
    pub params: Option<Params>,
    pub g: f64,
    /// White-noise σ per sample in m/s² of specific force (scaled into raw units per axis).
    pub noise_ms2: f64,
    /// The accelerometer's bias random walk (m/s³/√Hz, per axis in specific force): each sample
    /// period the bias takes an independent step of σ `K·√τ0`, so its Allan deviation rises as
    /// `K·√(τ/3)`. 0: a constant bias.
    pub accel_random_walk_ms3: f64,
    pub rate_hz: f64,
    pub temperature: Temperature,
    /// The warm-up curve and the readings' dependence on temperature (both off by default).
    pub thermal: thermal::Thermal,
    /// The unit's gyroscope (on the wire only with `text_columns`, in text and WitMotion).
    pub gyro: Gyro,
    pub script: ScriptSpec,
    pub faults: FaultConfig,
    pub format: Format,
    /// Text formats: announce this identity as `# id: ID` at the start and at every hold, as
    /// a rig's units do, so a reader that joins late (or reconnects) learns it soon.
    pub id: Option<String>,
}

/// The sensor's temperature: constant plus a slow linear drift (a warming device). WitMotion's
/// 0x51 frames and MAVLink's RAW_IMU (in 0.01 °C) always carry it; text streams as a last column (`t,x,y,z,temp`) with
/// `text_column`. It affects the readings only through a [`thermal::ThermalTruth`]
/// ([`SimConfig::thermal`]); [`thermal::Warmup`] adds a first-order warm-up to the drift.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Temperature {
    pub start_c: f64,
    pub drift_c_per_min: f64,
    /// Text formats: send it as a last column.
    pub text_column: bool,
}

/// The sensor's gyroscope: a constant true bias per axis plus white noise, on top of the rate
/// of the scripted turns (the minimal rotation that turns the up direction as scripted; a turn
/// about the vertical, tremor and the settle wobble are not in it). Earth's rotation
/// (7.3e-5 rad/s) is left out, so the holds agree on the bias within their noise; a real
/// unit's holds also differ by Earth's rate as projected in each orientation, which
/// `accelcal_core::gyro` allows for. Text formats send it as `gx,gy,gz` (rad/s, 6 decimals)
/// after the temperature column, in the MPU-6050's register order, with `text_columns`;
/// WitMotion then sends it as a `0x52` frame after every `0x51` (±2000 °/s in int16 steps).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Gyro {
    /// True bias per axis (rad/s); `None` draws it from the seed, uniform within
    /// ±[`GYRO_BIAS_MAX_RAD_S`] per axis.
    pub bias_rad_s: Option<[f64; 3]>,
    /// White-noise σ per sample and axis (rad/s).
    pub noise_rad_s: f64,
    /// The bias random walk (rad/s²/√Hz): a step of σ `K·√τ0` per sample period.
    pub random_walk_rad_s2: f64,
    /// Text formats: send `gx,gy,gz` as the last three columns; WitMotion: a `0x52` frame
    /// with every acceleration.
    pub text_columns: bool,
}

/// Bound of a drawn gyro bias per axis (rad/s): about 1 °/s, a consumer MEMS gyro's zero-rate
/// offset before calibration.
pub const GYRO_BIAS_MAX_RAD_S: f64 = 0.02;

/// Decimals of the gyro columns: a 1e-6 rad/s step, far below any gyro's noise, so the printed
/// value is the simulated one for every purpose and `SimSample::gyro_rad_s` is it exactly.
pub const GYRO_TEXT_DECIMALS: usize = 6;

impl Default for Gyro {
    /// No gyro on the wire; when switched on, a drawn bias and 1e-3 rad/s of noise per sample
    /// (a consumer part at 100 Hz, e.g. an MPU-6050's 0.005 °/s/√Hz over 50 Hz is 6e-4).
    fn default() -> Self {
        Gyro {
            bias_rad_s: None,
            noise_rad_s: 1e-3,
            random_walk_rad_s2: 0.0,
            text_columns: false,
        }
    }
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            seed: 1,
            units: Units::Ms2,
            params: None,
            g: STANDARD_GRAVITY,
            noise_ms2: 0.01,
            accel_random_walk_ms3: 0.0,
            rate_hz: 100.0,
            temperature: Temperature {
                start_c: 25.0,
                drift_c_per_min: 0.0,
                text_column: false,
            },
            thermal: thermal::Thermal::default(),
            gyro: Gyro::default(),
            script: ScriptSpec::Spread {
                poses: 12,
                hold_s: 3.0,
            },
            faults: FaultConfig::default(),
            format: Format::Text,
            id: None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("{0}")]
    Config(String),
    #[error("the true parameters are not a valid sensor: {0}")]
    Model(#[from] ModelError),
    #[error("{what}: {err}")]
    Io { what: String, err: std::io::Error },
}

impl SimError {
    pub(crate) fn io(what: impl Into<String>, err: std::io::Error) -> Self {
        SimError::Io {
            what: what.into(),
            err,
        }
    }
}

/// Something the script does at a moment of simulated time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum SimEvent {
    /// The device comes to rest in pose `index`. Until `still_from_s` it is still settling
    /// (a decaying wobble of a few mrad).
    HoldStart {
        index: usize,
        t_s: f64,
        still_from_s: f64,
        up: [f64; 3],
    },
    HoldEnd {
        index: usize,
        t_s: f64,
    },
    Knock {
        hold: usize,
        t_s: f64,
        duration_s: f64,
    },
    /// The device disappears for `down_s`; the samples of that interval are never sent.
    Unplug {
        t_s: f64,
        down_s: f64,
    },
    Replug {
        t_s: f64,
    },
    End {
        t_s: f64,
    },
}

/// One sample as sent (before byte faults).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SimSample {
    pub index: u64,
    pub t_s: f64,
    /// Exactly what a correct decoder reads back (already quantised by the wire format).
    pub raw: [f64; 3],
    /// The true specific force (m/s²), knocks included.
    pub force_ms2: [f64; 3],
    pub temp_c: Option<f64>,
    /// The angular rate on the wire (rad/s, as a decoder reads it back): the gyro columns of
    /// a text stream, the gyro of the IMU protocols; `None` where none is sent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gyro_rad_s: Option<[f64; 3]>,
    pub hold: Option<usize>,
}

/// The output for one sample period: its bytes (faults applied), the sample if it was sent,
/// and the events that happen in it.
#[derive(Debug, Clone, PartialEq)]
pub struct Chunk {
    pub t_s: f64,
    pub bytes: Vec<u8>,
    pub sample: Option<SimSample>,
    pub events: Vec<SimEvent>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct KnockPlan {
    hold: usize,
    t_s: f64,
    dir: [f64; 3],
}

/// WitMotion modules send a burst of frame types per period; every this many samples the
/// simulator adds a 0x52 and a 0x53 so a decoder has to skip them.
pub const WITMOTION_EXTRA_EVERY: u64 = 10;

/// A flight controller sends a HEARTBEAT once a second whatever it streams; the simulator
/// sends one every this many seconds of stream time.
pub const MAVLINK_HEARTBEAT_S: f64 = 1.0;

/// The mid-scale of the unsigned counts preset, removed for MAVLink's signed RAW_IMU counts.
pub const MAVLINK_COUNTS_CENTRE: f64 = 30000.0;
/// The body rate that turns the (fixed) up direction from `prev` to `up` in the sensor frame
/// within `dt`: du/dt = u × ω for ω ⟂ u, so ω = du/dt × u (rotation about the vertical is not
/// simulated).
fn turn_rate_rad_s(prev: Option<[f64; 3]>, up: [f64; 3], dt: f64) -> [f64; 3] {
    prev.map_or([0.0; 3], |p| {
        let d: [f64; 3] = std::array::from_fn(|i| (up[i] - p[i]) / dt);
        [
            d[1] * up[2] - d[2] * up[1],
            d[2] * up[0] - d[0] * up[2],
            d[0] * up[1] - d[1] * up[0],
        ]
    })
}

/// The deterministic generator.
#[derive(Debug, Clone)]
pub struct Simulator {
    cfg: SimConfig,
    truth: Truth,
    holds: Vec<HoldSpec>,
    motion: Motion,
    knocks: Vec<KnockPlan>,
    unplugs: Vec<(f64, f64)>,
    rng_noise: ChaCha8Rng,
    rng_tremor: ChaCha8Rng,
    rng_faults: ChaCha8Rng,
    rng_gyro: ChaCha8Rng,
    k: u64,
    n_total: u64,
    last_hold: Option<usize>,
    /// The segment of the hold in progress (for settling holds).
    cur_hold: Option<Segment>,
    next_unplug: usize,
    down_until_s: Option<f64>,
    prev_up: Option<[f64; 3]>,
    stats: FaultStats,
    done: bool,
    /// Draws of the script (move durations, wobble): kept for holds appended while running.
    rng_script: ChaCha8Rng,
    follow: Option<FollowState>,
    /// MAVLink sequence number of the next frame (every frame sent counts, heartbeats too).
    mav_seq: u8,
    /// The bias random walks' own draws (accelerometer, gyro) and where they are.
    rng_walk: ChaCha8Rng,
    accel_walk_ms2: [f64; 3],
    gyro_walk_rad_s: [f64; 3],
}

/// An externally driven script: what the generator does between requests.
#[derive(Debug, Clone, Copy, PartialEq)]
struct FollowState {
    hold_s: f64,
    idle_s: f64,
    /// Since when the device has been waiting past the end of its last hold.
    idle_since_s: Option<f64>,
    /// `end()` was called: finish at the end of the current timeline.
    ending: bool,
}

fn stream(seed: u64, id: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(id);
    r
}

impl Simulator {
    pub fn new(cfg: SimConfig) -> Result<Simulator, SimError> {
        let bad = |m: String| Err(SimError::Config(m));
        if !(cfg.rate_hz.is_finite() && cfg.rate_hz > 0.0 && cfg.rate_hz <= 100_000.0) {
            return bad(format!(
                "sample rate must be in (0, 100000] Hz, got {}",
                cfg.rate_hz
            ));
        }
        if !(cfg.g.is_finite() && cfg.g > 0.0) {
            return bad(format!(
                "g must be a positive number of m/s², got {}",
                cfg.g
            ));
        }
        if !(cfg.noise_ms2.is_finite() && cfg.noise_ms2 >= 0.0) {
            return bad(format!("noise must be ≥ 0 m/s², got {}", cfg.noise_ms2));
        }
        if let Some(u) = cfg.format.fixed_units().filter(|u| *u != cfg.units) {
            return bad(format!(
                "the {:?} format carries {}: use units {}",
                cfg.format,
                u.name(),
                match u {
                    Units::G => "g",
                    Units::Ms2 => "ms2",
                    Units::Counts => "counts",
                }
            ));
        }
        if !(cfg.accel_random_walk_ms3.is_finite() && cfg.accel_random_walk_ms3 >= 0.0) {
            return bad(format!(
                "accelerometer random walk must be ≥ 0 m/s³/√Hz, got {}",
                cfg.accel_random_walk_ms3
            ));
        }
        if !(cfg.gyro.random_walk_rad_s2.is_finite() && cfg.gyro.random_walk_rad_s2 >= 0.0) {
            return bad(format!(
                "gyro random walk must be ≥ 0 rad/s²/√Hz, got {}",
                cfg.gyro.random_walk_rad_s2
            ));
        }
        if !(cfg.gyro.noise_rad_s.is_finite() && cfg.gyro.noise_rad_s >= 0.0) {
            return bad(format!(
                "gyro noise must be ≥ 0 rad/s, got {}",
                cfg.gyro.noise_rad_s
            ));
        }
        if let Some(b) = cfg.gyro.bias_rad_s {
            if !b.iter().all(|v| v.is_finite()) {
                return bad(format!("gyro bias must be finite rad/s, got {b:?}"));
            }
        }
        cfg.faults.validate().map_err(SimError::Config)?;
        let mut truth = match cfg.params {
            Some(p) => Truth::new(p, cfg.units, cfg.g, cfg.noise_ms2),
            None => {
                let t = Truth::random(&mut stream(cfg.seed, 0), cfg.units, cfg.g, cfg.noise_ms2);
                if cfg.format == Format::Mavlink {
                    // RAW_IMU counts are signed int16 around zero (an MPU-6000's registers),
                    // not an unsigned ADC's around mid-scale: the same draw, centred.
                    let mut p = t.params;
                    p.offset = p.offset.map(|o| o - MAVLINK_COUNTS_CENTRE);
                    Truth::new(p, cfg.units, cfg.g, cfg.noise_ms2)
                } else {
                    t
                }
            }
        };
        // Its own stream: switching the gyro on changes no other draw.
        // Text and WitMotion carry a gyro when asked; the IMU protocols always do.
        let on_request = matches!(
            cfg.format,
            Format::Text | Format::TextNotime | Format::Witmotion
        );
        if cfg.format.is_vendor_imu() || (cfg.gyro.text_columns && on_request) {
            truth.gyro_bias_rad_s = Some(cfg.gyro.bias_rad_s.unwrap_or_else(|| {
                let mut r = stream(cfg.seed, 7);
                std::array::from_fn(|_| r.random_range(-GYRO_BIAS_MAX_RAD_S..=GYRO_BIAS_MAX_RAD_S))
            }));
        }
        truth.params.matrix()?;
        let mut rng_script = stream(cfg.seed, 1);
        let holds = script::holds(&cfg.script, &mut rng_script);
        if holds.is_empty() {
            return bad("the script has no poses".into());
        }
        let timeline = Timeline::build(&holds, &mut rng_script);
        let n_total = (timeline.end_s * cfg.rate_hz).ceil() as u64;
        if let Some(w) = cfg.thermal.warmup {
            if !(w.end_c.is_finite() && w.tau_s.is_finite() && w.tau_s > 0.0) {
                return bad(format!(
                    "warm-up: end temperature must be finite and τ > 0 s, got {} °C and {} s",
                    w.end_c, w.tau_s
                ));
            }
        }
        if let Some(th) = cfg.thermal.truth {
            let flat = th.offset_ms2_per_c_k.iter().flatten();
            if !(th.t_ref_c.is_finite() && flat.chain(&th.scale_slope_per_c).all(|v| v.is_finite()))
            {
                return bad("thermal truth: every coefficient must be a finite number".into());
            }
            // The range the stream's temperature covers (sampled: drift and warm-up together
            // need not be monotonic), for the truth file.
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for k in 0..=256 {
                let t = thermal::temperature_at(
                    &cfg.temperature,
                    cfg.thermal.warmup,
                    timeline.end_s * k as f64 / 256.0,
                );
                (lo, hi) = (lo.min(t), hi.max(t));
            }
            truth.thermal = Some((th, (lo, hi)));
        }
        let knocks = plan_knocks(&timeline, cfg.faults.knocks, &mut stream(cfg.seed, 4));
        let mut unplugs = Vec::new();
        plan_unplugs(&mut unplugs, &cfg.faults, timeline.end_s);
        let follow = match cfg.script {
            ScriptSpec::Follow { hold_s, idle_s } => {
                if !(hold_s.is_finite() && hold_s > 0.0 && idle_s.is_finite() && idle_s >= 0.0) {
                    return bad(format!(
                        "follow: hold time must be > 0 and idle time ≥ 0 s, got {hold_s} and {idle_s}"
                    ));
                }
                Some(FollowState {
                    hold_s,
                    idle_s,
                    idle_since_s: None,
                    ending: false,
                })
            }
            _ => None,
        };
        Ok(Simulator {
            rng_script,
            follow,
            truth,
            holds,
            motion: Motion::new(timeline),
            knocks,
            unplugs,
            rng_noise: stream(cfg.seed, 2),
            rng_tremor: stream(cfg.seed, 3),
            rng_faults: stream(cfg.seed, 5),
            rng_gyro: stream(cfg.seed, 6),
            k: 0,
            n_total,
            last_hold: None,
            cur_hold: None,
            next_unplug: 0,
            down_until_s: None,
            prev_up: None,
            stats: FaultStats::default(),
            done: false,
            mav_seq: 0,
            rng_walk: stream(cfg.seed, 8),
            accel_walk_ms2: [0.0; 3],
            gyro_walk_rad_s: [0.0; 3],
            cfg,
        })
    }

    pub fn truth(&self) -> &Truth {
        &self.truth
    }

    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    pub fn holds(&self) -> &[HoldSpec] {
        &self.holds
    }

    pub fn timeline(&self) -> &Timeline {
        self.motion.timeline()
    }

    /// Simulated length of the session.
    pub fn duration_s(&self) -> f64 {
        self.motion.timeline().end_s
    }

    /// What the faults actually did so far.
    pub fn stats(&self) -> FaultStats {
        self.stats
    }

    /// Append a hold: the device turns to `h.up` after what is already scripted and holds
    /// there. For a followed script (a rig, or `simulate --follow`); the bytes depend only on the
    /// holds and the sample at which each was pushed, so a replayed request log replays exactly.
    pub fn push_hold(&mut self, h: HoldSpec) {
        let rate = self.cfg.rate_hz;
        let now_s = self.k as f64 / rate;
        let tl = self.motion.timeline_mut();
        // A device waiting past its last hold turns now, not at the end of its scripted hold.
        tl.extend_last_hold(now_s);
        tl.push(&h, &mut self.rng_script);
        let end_s = tl.end_s;
        self.holds.push(h);
        self.n_total = (end_s * rate).ceil() as u64;
        plan_unplugs(&mut self.unplugs, &self.cfg.faults, end_s);
        if let Some(f) = self.follow.as_mut() {
            f.idle_since_s = None;
        }
    }

    /// A followed script is waiting for its next request (its last hold is over).
    pub fn is_idle(&self) -> bool {
        self.follow.is_some_and(|f| f.idle_since_s.is_some())
    }

    /// Ask a followed script to end once what is scripted is done.
    pub fn end(&mut self) {
        if let Some(f) = self.follow.as_mut() {
            f.ending = true;
        }
    }

    /// Past the end of the timeline, a followed device waits in place, and after `idle_s`
    /// turns by itself to a random direction (a script draw, so still deterministic).
    fn follow_past_end(&mut self) -> bool {
        let Some(f) = self.follow else {
            return false;
        };
        if f.ending {
            return false;
        }
        let rate = self.cfg.rate_hz;
        let t = self.k as f64 / rate;
        let since = f.idle_since_s.unwrap_or(t);
        if t - since >= f.idle_s {
            let up = script::random_unit(&mut self.rng_script);
            self.push_hold(HoldSpec {
                up,
                hold_s: f.hold_s,
            });
        } else {
            self.motion
                .timeline_mut()
                .extend_last_hold((self.k + 1) as f64 / rate);
            self.n_total = self.k + 1;
            if let Some(fs) = self.follow.as_mut() {
                fs.idle_since_s = Some(since);
            }
        }
        self.k < self.n_total
    }

    /// The next sample period that has bytes or events; `None` after the `End` event.
    pub fn next_chunk(&mut self) -> Option<Chunk> {
        while !self.done {
            let c = self.step();
            if !c.bytes.is_empty() || !c.events.is_empty() {
                return Some(c);
            }
        }
        None
    }

    fn step(&mut self) -> Chunk {
        let dt = 1.0 / self.cfg.rate_hz;
        if self.k >= self.n_total && !self.follow_past_end() {
            self.done = true;
            let end = self.duration_s();
            let mut events = Vec::new();
            if let Some(i) = self.last_hold.take() {
                events.push(SimEvent::HoldEnd { index: i, t_s: end });
            }
            events.push(SimEvent::End { t_s: end });
            return Chunk {
                t_s: end,
                bytes: Vec::new(),
                sample: None,
                events,
            };
        }
        let k = self.k;
        self.k += 1;
        // Division, not k·dt: 35/100 is the double nearest 0.35, 35·0.01 is not.
        let t = k as f64 / self.cfg.rate_hz;
        let mut events = Vec::new();
        let st = self.motion.at(t, dt, self.truth.g, &mut self.rng_tremor);
        if st.hold != self.last_hold {
            if let Some(i) = self.last_hold {
                let end_s = self.hold_segment(i).map_or(t, |s| s.end_s());
                events.push(SimEvent::HoldEnd {
                    index: i,
                    t_s: end_s,
                });
            }
            if let Some(j) = st.hold {
                if let Some(Segment::Hold {
                    start_s,
                    wobble_axis,
                    up,
                    ..
                }) = self.hold_segment(j)
                {
                    let settle = if wobble_axis.is_some() {
                        script::SETTLE_S
                    } else {
                        0.0
                    };
                    events.push(SimEvent::HoldStart {
                        index: j,
                        t_s: start_s,
                        still_from_s: start_s + settle,
                        up,
                    });
                }
            }
            self.last_hold = st.hold;
            self.cur_hold = st.hold.and_then(|j| self.hold_segment(j));
        }
        let mut force = st.force_ms2;
        if let (
            Some(settle),
            Some(Segment::Hold {
                start_s,
                end_s,
                wobble_axis: Some(axis),
                ..
            }),
        ) = (
            self.cfg.faults.settle,
            // A followed script extends its last hold while it waits: look its end up again.
            if self.follow.is_some() {
                st.hold.and_then(|j| self.hold_segment(j))
            } else {
                self.cur_hold
            },
        ) {
            let a = settle.tilt_at(t - start_s, end_s - start_s);
            force = script::rotate(force, axis, a);
        }
        for kn in &self.knocks {
            let dtk = t - kn.t_s;
            if (0.0..faults::KNOCK_S).contains(&dtk) {
                if dtk < dt {
                    events.push(SimEvent::Knock {
                        hold: kn.hold,
                        t_s: kn.t_s,
                        duration_s: faults::KNOCK_S,
                    });
                    self.stats.knocks += 1;
                }
                let a = faults::KNOCK_G
                    * self.truth.g
                    * (std::f64::consts::PI * dtk / faults::KNOCK_S).sin();
                for (f, d) in force.iter_mut().zip(kn.dir) {
                    *f += a * d;
                }
            }
        }
        if let Some(until) = self.down_until_s {
            if t >= until {
                self.down_until_s = None;
                events.push(SimEvent::Replug { t_s: until });
            }
        }
        if self.down_until_s.is_none() {
            if let Some(&(at, until)) = self.unplugs.get(self.next_unplug) {
                if t >= at {
                    self.next_unplug += 1;
                    self.stats.unplugs += 1;
                    events.push(SimEvent::Unplug {
                        t_s: at,
                        down_s: until - at,
                    });
                    if t >= until {
                        events.push(SimEvent::Replug { t_s: until });
                    } else {
                        self.down_until_s = Some(until);
                    }
                }
            }
        }
        // The random walks step every period, sent or not, from their own stream: switching
        // them on changes no other draw, and with both at zero nothing is drawn.
        let step = dt.sqrt();
        if self.cfg.accel_random_walk_ms3 > 0.0 {
            for i in 0..3 {
                let n: f64 = rand_distr::StandardNormal.sample(&mut self.rng_walk);
                self.accel_walk_ms2[i] += self.cfg.accel_random_walk_ms3 * step * n;
                force[i] += self.accel_walk_ms2[i];
            }
        }
        if self.cfg.gyro.random_walk_rad_s2 > 0.0 {
            for i in 0..3 {
                let n: f64 = rand_distr::StandardNormal.sample(&mut self.rng_walk);
                self.gyro_walk_rad_s[i] += self.cfg.gyro.random_walk_rad_s2 * step * n;
            }
        }
        // Noise is drawn for every period, sent or not, so unplugs do not shift the draws.
        let true_temp_c =
            thermal::temperature_at(&self.cfg.temperature, self.cfg.thermal.warmup, t);
        let raw = match self.truth.reading_at(
            force,
            self.cfg.thermal.truth.map(|th| (th, true_temp_c)),
            &mut self.rng_noise,
            self.cfg.format,
        ) {
            Ok(r) => r,
            // Unreachable: the geometry was checked in `new`; end the stream rather than panic.
            Err(_) => {
                self.done = true;
                return Chunk {
                    t_s: t,
                    bytes: Vec::new(),
                    sample: None,
                    events,
                };
            }
        };
        let up = st.up;
        let prev_up = self.prev_up.replace(up);
        // Drawn for every period, sent or not, like the readings' noise.
        let vendor = self.cfg.format.is_vendor_imu();
        let witmotion = self.cfg.format == Format::Witmotion;
        let gyro_rad_s = self.truth.gyro_bias_rad_s.map(|bias| {
            let w = turn_rate_rad_s(prev_up, up, dt);
            let k = 10f64.powi(GYRO_TEXT_DECIMALS as i32);
            std::array::from_fn(|i| {
                let n: f64 = rand_distr::StandardNormal.sample(&mut self.rng_gyro);
                let rate = w[i] + bias[i] + self.gyro_walk_rad_s[i] + self.cfg.gyro.noise_rad_s * n;
                // What the wire carries: float32 in the vendor protocols, WitMotion's int16
                // steps of 2000/32768 °/s, 6 decimals in text.
                if vendor {
                    encode_vendor::f32_value(rate)
                } else if witmotion {
                    encode::witmotion_gyro_value_rad_s(encode::witmotion_gyro_word(rate))
                } else {
                    (rate * k).round() / k
                }
            })
        });
        if self.down_until_s.is_some() {
            return Chunk {
                t_s: t,
                bytes: Vec::new(),
                sample: None,
                events,
            };
        }
        let sends_temp = matches!(
            self.cfg.format,
            Format::Witmotion | Format::Mavlink | Format::Xsens | Format::Vectornav
        );
        let mut temp_c = (sends_temp || self.cfg.temperature.text_column).then_some(true_temp_c);
        if self.cfg.format == Format::Mavlink {
            // What the decoder reads back: the cdegC on the wire.
            temp_c = temp_c.map(|c| encode::mavlink_temp_cdeg(c) as f64 / 100.0);
        }
        let mut bytes = Vec::with_capacity(40);
        if let Some(id) = &self.cfg.id {
            let hold_starts = events
                .iter()
                .any(|e| matches!(e, SimEvent::HoldStart { .. }));
            let is_text = matches!(self.cfg.format, Format::Text | Format::TextNotime);
            if is_text && (k == 0 || hold_starts) {
                bytes.extend_from_slice(format!("# id: {id}\r\n").as_bytes());
            }
        }
        let decimals = self.cfg.units.text_decimals();
        let fc = self.cfg.faults;
        match self.cfg.format {
            Format::Text | Format::TextNotime => {
                let ts = (self.cfg.format == Format::Text).then_some(t);
                let line = encode::text_line_full(ts, raw, decimals, temp_c, gyro_rad_s);
                faults::damage(
                    &fc,
                    &mut self.rng_faults,
                    line,
                    RecordKind::Line,
                    &mut self.stats,
                    &mut bytes,
                );
            }
            Format::Mavlink => {
                let mut records = Vec::with_capacity(2);
                let every = (MAVLINK_HEARTBEAT_S * self.cfg.rate_hz).round().max(1.0) as u64;
                if k.is_multiple_of(every) {
                    records.push(encode::mavlink_heartbeat(self.mav_seq));
                    self.mav_seq = self.mav_seq.wrapping_add(1);
                }
                records.push(encode::mavlink_raw_imu(
                    self.mav_seq,
                    (t * 1e6).round() as u64,
                    raw.map(encode::mavlink_count),
                    [0; 3],
                    0,
                    encode::mavlink_temp_cdeg(temp_c.unwrap_or(0.0)),
                ));
                self.mav_seq = self.mav_seq.wrapping_add(1);
                for r in records {
                    faults::damage(
                        &fc,
                        &mut self.rng_faults,
                        r,
                        RecordKind::Mavlink,
                        &mut self.stats,
                        &mut bytes,
                    );
                }
            }
            Format::Witmotion => {
                let mut records = vec![encode::witmotion_accel(raw, temp_c.unwrap_or(0.0))];
                if let Some(w) = gyro_rad_s {
                    // A simulated gyro: the module's burst carries the rate every period.
                    records.push(encode::witmotion_gyro(w.map(f64::to_degrees)));
                }
                if k % WITMOTION_EXTRA_EVERY == WITMOTION_EXTRA_EVERY - 1 {
                    if gyro_rad_s.is_none() {
                        let w = turn_rate_rad_s(prev_up, up, dt).map(f64::to_degrees);
                        records.push(encode::witmotion_gyro(w));
                    }
                    let roll = up[1].atan2(up[2]).to_degrees();
                    let pitch = (-up[0]).atan2(up[1].hypot(up[2])).to_degrees();
                    records.push(encode::witmotion_angle(roll, pitch, 0.0));
                }
                for r in records {
                    faults::damage(
                        &fc,
                        &mut self.rng_faults,
                        r.to_vec(),
                        RecordKind::Frame,
                        &mut self.stats,
                        &mut bytes,
                    );
                }
            }
            Format::Xsens | Format::Vectornav | Format::Mip => {
                let w = gyro_rad_s.unwrap_or([0.0; 3]);
                let temp = temp_c.unwrap_or(0.0);
                let mut records = vec![match self.cfg.format {
                    Format::Xsens => encode_vendor::xsens_mtdata2(
                        k as u16,
                        encode_vendor::xsens_sample_time_fine(t),
                        raw,
                        w,
                        temp,
                    ),
                    Format::Vectornav => {
                        encode_vendor::vectornav_imu(encode_vendor::nanoseconds(t), raw, w, temp)
                    }
                    _ => encode_vendor::mip_imu(encode_vendor::nanoseconds(t), raw, w),
                }];
                if self.cfg.format == Format::Mip
                    && k % WITMOTION_EXTRA_EVERY == WITMOTION_EXTRA_EVERY - 1
                {
                    records.push(encode_vendor::mip_filter_status());
                }
                for r in records {
                    faults::damage(
                        &fc,
                        &mut self.rng_faults,
                        r,
                        RecordKind::Frame,
                        &mut self.stats,
                        &mut bytes,
                    );
                }
            }
        }
        Chunk {
            t_s: t,
            bytes,
            sample: Some(SimSample {
                index: k,
                t_s: t,
                raw,
                force_ms2: force,
                temp_c,
                gyro_rad_s,
                hold: st.hold,
            }),
            events,
        }
    }

    fn hold_segment(&self, index: usize) -> Option<Segment> {
        self.motion
            .timeline()
            .segments
            .iter()
            .find(|s| matches!(s, Segment::Hold { index: i, .. } if *i == index))
            .copied()
    }
}

impl Iterator for Simulator {
    type Item = Chunk;
    fn next(&mut self) -> Option<Chunk> {
        self.next_chunk()
    }
}

/// Unplug times up to `end_s`, continuing the list (a followed script grows).
fn plan_unplugs(unplugs: &mut Vec<(f64, f64)>, faults: &FaultConfig, end_s: f64) {
    if let Some(every) = faults.unplug_every_s {
        let mut t = unplugs.last().map_or(every, |&(at, _)| at + every);
        while t < end_s {
            unplugs.push((t, t + faults.unplug_s));
            t += every;
        }
    }
}

/// Knocks go in distinct random holds, inside the still part and clear of its end, so that a
/// pose detector that ignores them would visibly bias the mean.
fn plan_knocks<R: Rng>(tl: &Timeline, n: usize, rng: &mut R) -> Vec<KnockPlan> {
    let mut candidates: Vec<(usize, f64, f64)> = tl
        .segments
        .iter()
        .filter_map(|s| match *s {
            Segment::Hold {
                index,
                start_s,
                end_s,
                wobble_axis,
                ..
            } => {
                let lo = start_s
                    + if wobble_axis.is_some() {
                        script::SETTLE_S
                    } else {
                        0.0
                    }
                    + 0.1;
                let hi = end_s - 0.2 - faults::KNOCK_S;
                (hi > lo).then_some((index, lo, hi))
            }
            _ => None,
        })
        .collect();
    let mut out = Vec::new();
    for _ in 0..n.min(candidates.len()) {
        let pick = rng.random_range(0..candidates.len());
        let (hold, lo, hi) = candidates.swap_remove(pick);
        let dir = {
            let z: f64 = rng.random_range(-1.0..=1.0);
            let a: f64 = rng.random_range(0.0..2.0 * std::f64::consts::PI);
            let r = (1.0 - z * z).max(0.0).sqrt();
            [r * a.cos(), r * a.sin(), z]
        };
        out.push(KnockPlan {
            hold,
            t_s: rng.random_range(lo..hi),
            dir,
        });
    }
    out.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    out
}
