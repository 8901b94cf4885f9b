//! The core: decoder → stillness detector → pose set → incremental fit, as one synchronous,
//! deterministic state machine with no I/O and no clock. Bytes in, [`Event`]s out.
//!
//! The daemon runs it on a serial port, `accelcal fit` on a file, the session on a port, the
//! tests on simulator bytes: the same bytes give the same events and bit-identical parameters
//! however they are chunked, live or replayed, because nothing here looks at anything but the
//! bytes (time comes from the frames). The exception is [`Status::decode`], a snapshot of the
//! decoder's counters, which may already include the rest of the chunk being processed.
//!
//! # Another sensor on the link
//! A rig unplugs one unit and plugs in the next; without an identity on the wire the stream
//! looks the same. Pooling the two would publish a calibration that fits neither (a second
//! unit merged into the first's poses gave a document 4 % of g wrong in its worst
//! direction). So once there is a fit, each new pose is first compared with what that fit
//! predicts for it ([`fit::consistency`]): its `|a| − g` against the noise of its mean, the
//! fit's model error and the fit's own uncertainty in that direction. A pose beyond
//! [`SWAP_Z`] of that σ (and beyond [`SWAP_MIN_REL`] of g, so that a tiny σ cannot make a
//! tenth of a per mille a verdict) is *held*, not added: neither the set nor the published
//! fit sees it. Poses after it are held too, until either
//! - [`SWAP_RUN`] held poses are inconsistent ([`SWAP_RUN_AFTER_GAP`] when the first came
//!   after a disconnect, where a swap is most likely): another sensor. An
//!   [`Event::DeviceChanged`] with the reason is emitted, the pose set starts empty and the
//!   held poses become its first poses, so nothing of the new unit is lost; or
//! - [`RELEASE_RUN`] poses in a row agree with the fit: a knocked or badly held pose, not
//!   another sensor. The consistent held poses join the set; the inconsistent ones are
//!   discarded with the reason (the fit's outlier screen would have rejected them: they are
//!   further off than its threshold).
//!
//! Consistent poses inside a run are held, not released one by one: a second unit agrees
//! with the first in the directions where their difference vanishes (a 4 % scale error on x
//! is invisible with x horizontal), and those poses belong to the new unit.
//!
//! A noisy sensor is judged against its own noise (the σ grows with the variance of the pose
//! mean), so it does not look like another unit; one knocked pose never makes a run. What it
//! cannot do: tell two units apart before the first fit (nothing to compare with), or a unit
//! that agrees with the first within noise (then pooling them costs nothing measurable).
//! Held poses are not in the state file: a restart forgets them.

pub mod event;
pub mod verdict;

pub use event::{CalState, Event, FitEvent, PoseAction, PoseEvent, Status, Suggestion};
pub use verdict::{Verdict, VerdictKind};

use crate::decode::{decoder_for, DecodeStats, Decoder, FormatSpec};
use crate::fit::{self, FitError, FitOptions, FitResult};
use crate::frame::Frame;
use crate::model::Params;
use crate::pose::Pose;
use crate::poses::{describe_direction, Coverage, Offer, PoseSet, PoseSetConfig};
use crate::still::{
    DiscardCounts, FrameRejects, StillConfig, StillDetector, StillEvent, StillState,
};
use serde::{Deserialize, Serialize};

/// When a calibration counts as converged. Defaults are those of a hand-held session with a
/// consumer MEMS part; a rig with a jig can ask for more.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Targets {
    /// σ of each offset, in m/s² (σ_s / b).
    pub sigma_offset_ms2: f64,
    /// σ of each scale, relative (σ_b / b).
    pub sigma_scale_rel: f64,
    /// σ of each angle, degrees.
    pub sigma_angle_deg: f64,
    /// RMS held-out relative error `|a − g|/g` (the seed's check: 0.21 % on phone 1).
    pub holdout_rel: f64,
}

impl Targets {
    /// The σ targets in the units of `p`'s parameters (seed order): offsets and scales scale
    /// with the sensor's own scale, angles in radians.
    pub fn in_units_of(&self, p: &Params) -> [f64; 9] {
        std::array::from_fn(|k| match k {
            0..=2 => self.sigma_offset_ms2 * p.scale[k].abs(),
            3..=5 => self.sigma_scale_rel * p.scale[k - 3].abs(),
            _ => self.sigma_angle_deg.to_radians(),
        })
    }

    /// The σ targets for an ideal sensor that reads g as 1: offsets in units of g.
    pub fn relative(&self, g: f64) -> [f64; 9] {
        std::array::from_fn(|k| match k {
            0..=2 => self.sigma_offset_ms2 / g,
            3..=5 => self.sigma_scale_rel,
            _ => self.sigma_angle_deg.to_radians(),
        })
    }
}

impl Default for Targets {
    fn default() -> Self {
        Targets {
            sigma_offset_ms2: 0.005,
            sigma_scale_rel: 5e-4,
            sigma_angle_deg: 0.05,
            holdout_rel: 2e-3,
        }
    }
}

/// Only frames with `from_s ≤ t ≤ to_s` (stream time) reach the detector: `fit --from/--to`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TimeWindow {
    /// Earliest stream time kept (s); `None`: from the start.
    pub from_s: Option<f64>,
    /// Latest stream time kept (s); `None`: to the end.
    pub to_s: Option<f64>,
}

impl TimeWindow {
    /// Whether a sample at `t_s` is inside the window (both ends included).
    pub fn contains(&self, t_s: f64) -> bool {
        self.from_s.is_none_or(|f| t_s >= f) && self.to_s.is_none_or(|t| t_s <= t)
    }
}

/// Everything that decides what the core computes from the bytes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CoreConfig {
    /// Which part of the stream is used.
    pub window: TimeWindow,
    /// The wire format.
    pub format: FormatSpec,
    /// The stillness detector's tuning.
    pub still: StillConfig,
    /// The pose set's merge and coverage angles.
    pub poses: PoseSetConfig,
    /// The fit's tuning.
    pub fit: FitOptions,
    /// Refit only once the set has this many poses (never fewer than [`fit::MIN_POSES`]).
    pub min_poses: usize,
    /// The σ and held-out targets that make a calibration converged.
    pub targets: Targets,
    /// Where `g` came from, for the report.
    pub g_source: String,
    /// Acceptance limits: every fit carries its verdict.
    pub accept: Option<crate::accept::AcceptLimits>,
    /// A pose set whose pose temperatures span more than this (°C) gets a warning: the
    /// nine-parameter model has no temperature term, and a MEMS part's offsets move with it.
    pub max_temp_span_c: f64,
}

impl Default for CoreConfig {
    fn default() -> Self {
        CoreConfig {
            window: TimeWindow::default(),
            format: FormatSpec::Text(crate::decode::TextSpec::new(
                crate::decode::Columns::parse("t,x,y,z").unwrap_or_else(|_| unreachable!()),
            )),
            still: StillConfig::default(),
            poses: PoseSetConfig::default(),
            fit: FitOptions::default(),
            min_poses: 12,
            targets: Targets::default(),
            g_source: "standard gravity".into(),
            accept: None,
            max_temp_span_c: 5.0,
        }
    }
}

/// A spike is a single frame at least this many noise σ from both neighbours (on one axis),
/// while the neighbours agree with each other to within half of it.
const SPIKE_SIGMAS: f64 = 12.0;

/// A single-sample glitch: garbage bytes that happen to form a valid number (a digit inserted
/// into `31000.5` makes `310070.5`) or a bit flip on the wire. No accelerometer signal jumps
/// away and straight back within one sample while its neighbours agree, so such a frame is
/// dropped rather than let it break a hold. A knock spans several samples and is left to the
/// stillness detector.
fn is_spike(prev: &Frame, p: &Frame, next: &Frame, floor: &[f64; 3]) -> bool {
    // A corrupted timestamp: out of order between two neighbours that are in order.
    if prev.t_s <= next.t_s && !(prev.t_s <= p.t_s && p.t_s <= next.t_s) {
        return true;
    }
    let mut out = false;
    for i in 0..3 {
        let thr = SPIKE_SIGMAS * floor[i].max(1e-300).sqrt();
        if (next.raw[i] - prev.raw[i]).abs() > 0.5 * thr {
            return false;
        }
        let (a, b) = (p.raw[i] - prev.raw[i], p.raw[i] - next.raw[i]);
        if a.abs() > thr && b.abs() > thr && a.signum() == b.signum() {
            out = true;
        }
    }
    out
}

/// How often a `hold` progress event is emitted, in stream seconds.
const HOLD_EVENT_EVERY_S: f64 = 0.25;
/// How many suggestions a status carries: every missing reference direction, best first.
const SUGGESTIONS: usize = 26;

/// A new pose this many σ (noise of its mean, model error and the fit's uncertainty in its
/// direction) from the current fit's prediction is inconsistent with it. A pose of the same
/// sensor is beyond 8 σ with a probability of about 1e-15 if the σ is right; the margin is
/// for σ being wrong (a model error measured from few poses).
pub const SWAP_Z: f64 = 8.0;
/// … and at least this fraction of g from it (0.05 %), whatever its σ.
pub const SWAP_MIN_REL: f64 = 5e-4;
/// Inconsistent poses among the held ones that mean another sensor.
pub const SWAP_RUN: usize = 3;
/// The same, when the run began right after a disconnect.
pub const SWAP_RUN_AFTER_GAP: usize = 2;
/// Consistent poses in a row that end a run of held poses: it was a knock.
pub const RELEASE_RUN: usize = 3;

/// The whole calibration as one synchronous state machine: bytes in, events out. The daemon,
/// the guided session, `fit` on a log and replay all drive this one type, so the same bytes
/// give the same parameters whichever shell fed them.
pub struct Core {
    cfg: CoreConfig,
    decoder: Box<dyn Decoder>,
    detector: StillDetector,
    set: PoseSet,
    fit: Option<FitResult>,
    fit_event: Option<FitEvent>,
    refused: Option<String>,
    frames: Vec<Frame>,
    still_events: Vec<StillEvent>,
    last_t_s: f64,
    last_hold_event_s: f64,
    /// Decode counters of decoders replaced by `reset_decoder` (a reconnect).
    decode_before: DecodeStats,
    /// The frame waiting for its successor before the spike check.
    pending: Option<Frame>,
    /// The last frame the detector saw.
    prev: Option<Frame>,
    spikes: u64,
    /// Still intervals that did not become poses, by reason.
    discarded: DiscardCounts,
    /// Per reference direction, its place in the order of requests before the first fit
    /// ([`fit::design_order`] for these targets).
    design_rank: Vec<usize>,
    /// Poses held back from the set: the first was inconsistent with the fit (module doc);
    /// with how far off each inconsistent one was.
    held: Vec<(Pose, Option<fit::Consistency>)>,
    /// How many of them are inconsistent.
    held_bad: usize,
    /// Consistent poses in a row at the end of `held`.
    held_good_run: usize,
    /// The stream broke since the last pose was judged consistent.
    after_gap: bool,
    /// The temperature span of the set was already reported as too wide.
    temp_warned: bool,
    /// Bytes fed since the last decoded frame, and the last of them (for [`Status::hints`]).
    bytes_since_frame: u64,
    tail: Vec<u8>,
    /// What the readings and holds say about the kind of sensor (see [`crate::sensor`]).
    signs: crate::sensor::SensorSigns,
    /// Whether the stream's time and columns read like a sensor's.
    clock: crate::stream_clock::StreamClock,
}

/// Bytes without a single decoded frame after which the status says what they look like.
pub const HINT_AFTER_BYTES: u64 = 4096;

impl Core {
    /// A core with an empty pose set.
    pub fn new(cfg: CoreConfig) -> Self {
        Self::with_poses(cfg, Vec::new())
    }

    /// Resume from saved poses (the daemon's state file). Poses are re-offered in order so the
    /// set is exactly what the same offers would have built; the fit is redone once.
    pub fn with_poses(cfg: CoreConfig, poses: Vec<Pose>) -> Self {
        let decoder = decoder_for(&cfg.format);
        let detector = StillDetector::new(cfg.still.clone());
        let set = PoseSet::from_poses_with(cfg.poses.clone(), poses);
        let mut core = Core {
            decoder,
            detector,
            set,
            fit: None,
            fit_event: None,
            refused: None,
            frames: Vec::with_capacity(4096),
            still_events: Vec::with_capacity(8),
            last_t_s: 0.0,
            last_hold_event_s: f64::NEG_INFINITY,
            decode_before: DecodeStats::default(),
            pending: None,
            prev: None,
            spikes: 0,
            discarded: DiscardCounts::default(),
            design_rank: {
                let order = fit::design_order(
                    &crate::poses::reference_directions(),
                    &cfg.targets.relative(cfg.fit.g),
                );
                let mut rank = vec![usize::MAX; order.len()];
                for (r, &i) in order.iter().enumerate() {
                    rank[i] = r;
                }
                rank
            },
            held: Vec::new(),
            held_bad: 0,
            held_good_run: 0,
            after_gap: false,
            temp_warned: false,
            bytes_since_frame: 0,
            tail: Vec::new(),
            signs: crate::sensor::SensorSigns::default(),
            clock: crate::stream_clock::StreamClock::default(),
            cfg,
        };
        if !core.set.is_empty() {
            let mut sink = Vec::new();
            core.refit(&mut sink);
        }
        core
    }

    /// The configuration it runs with.
    pub fn config(&self) -> &CoreConfig {
        &self.cfg
    }

    /// The current pose set.
    pub fn poses(&self) -> &[Pose] {
        self.set.poses()
    }

    /// The latest published fit.
    pub fn fit(&self) -> Option<&FitResult> {
        self.fit.as_ref()
    }

    /// The latest published fit as the event that announced it.
    pub fn fit_event(&self) -> Option<&FitEvent> {
        self.fit_event.as_ref()
    }

    /// Where the stillness detector is (moving, settling, holding).
    pub fn still_state(&self) -> StillState {
        self.detector.state()
    }

    /// How far the current hold is towards a capture (0–1), `None` when not holding.
    pub fn hold_progress(&self) -> Option<f64> {
        self.detector.hold_progress()
    }

    /// The decoder's counters over the whole stream, across format restarts.
    pub fn decode_stats(&self) -> DecodeStats {
        let mut s = self.decode_before.clone();
        let d = self.decoder.stats();
        s.frames += d.frames;
        s.skipped_lines += d.skipped_lines;
        s.bad_field_count += d.bad_field_count;
        s.bad_number += d.bad_number;
        s.non_finite += d.non_finite;
        s.overlong_line += d.overlong_line;
        s.bad_checksum += d.bad_checksum;
        s.garbage_bytes += d.garbage_bytes;
        s.other_frames += d.other_frames;
        if s.first_error.is_none() {
            s.first_error = d.first_error.clone();
        }
        s
    }

    /// The decoder's verdict that this input cannot calibrate (gravity removed, …).
    pub fn refusal(&self) -> Option<crate::decode::Refusal> {
        self.decoder.refusal()
    }

    /// The sample rate the input's metadata declared, if any.
    pub fn metadata_rate_hz(&self) -> Option<f64> {
        self.decoder.metadata_rate_hz()
    }

    /// Feed bytes; return what happened.
    pub fn feed(&mut self, bytes: &[u8]) -> Vec<Event> {
        let mut out = Vec::new();
        self.feed_into(bytes, &mut out);
        out
    }

    /// Feed bytes, appending events to `out` (no allocation when nothing happens).
    pub fn feed_into(&mut self, bytes: &[u8], out: &mut Vec<Event>) {
        let mut frames = std::mem::take(&mut self.frames);
        frames.clear();
        self.decoder.feed(bytes, &mut frames);
        if frames.is_empty() {
            self.bytes_since_frame += bytes.len() as u64;
            // Keep the last 1 KiB of undecodable input to say what it looks like.
            let keep = 1024usize;
            let from = bytes.len().saturating_sub(keep);
            self.tail.extend_from_slice(&bytes[from..]);
            let excess = self.tail.len().saturating_sub(keep);
            self.tail.drain(..excess);
        } else {
            self.bytes_since_frame = 0;
            self.tail.clear();
        }
        self.frames_into(&frames, out);
        self.frames = frames;
    }

    /// What is probably wrong with the input, in words, from the bytes and frames alone:
    /// bytes but no frame (and what the bytes look like), a clock that does not advance.
    pub fn hints(&self) -> Vec<String> {
        let mut h = Vec::new();
        if self.bytes_since_frame >= HINT_AFTER_BYTES {
            let is_text = matches!(self.cfg.format, FormatSpec::Text(_));
            let what = match (crate::decode::sniff(&self.tail), is_text) {
                (Some("mavlink"), _) => match &self.cfg.format {
                    FormatSpec::Mavlink(m) => format!(
                        "MAVLink frames, but no {} passing the filters; does the flight \
                         controller stream it (it may need a heartbeat and a \
                         SET_MESSAGE_INTERVAL request), and are id/sysid/compid right?",
                        m.message.name()
                    ),
                    _ => "bytes look like MAVLink frames; format = \"mavlink\"?".to_string(),
                },
                (Some("witmotion"), true) => {
                    "bytes look like WitMotion frames; format = \"witmotion\"?".to_string()
                }
                (Some("text"), false) => {
                    "bytes look like text lines; format = \"text\" with columns?".to_string()
                }
                (Some(v @ ("xsens" | "vectornav" | "mip")), _) => {
                    format!("bytes look like {v} frames; format = \"{v}\"?")
                }
                (Some("text"), true) => {
                    "text lines that do not match columns (field count or numbers); check \
                     columns and label"
                        .to_string()
                }
                _ => "the bytes look like neither text lines nor WitMotion frames; check the \
                      baud rate and format"
                    .to_string(),
            };
            h.push(format!(
                "over {HINT_AFTER_BYTES} bytes and no decoded frame: {what}"
            ));
        }
        // Only while nothing comes of the stream: a clock that looks odd but gives poses is
        // not wrong enough to say so.
        if self.set.poses().is_empty() {
            h.extend(self.clock.hint());
        }
        if self.detector.clock_frozen() {
            h.push(format!(
                "timestamps do not advance (t stuck at {} s): frames are rejected; is the \
                 device's clock running, and is the right column t?",
                self.last_t_s
            ));
        }
        h
    }

    /// Frames that were decoded elsewhere (tests, other front ends).
    pub fn frames_into(&mut self, frames: &[Frame], out: &mut Vec<Event>) {
        for f in frames {
            if !self.cfg.window.contains(f.t_s) {
                continue;
            }
            // One frame of delay: a frame is judged by its neighbours before the detector sees
            // it (see `is_spike`).
            match self.pending.replace(*f) {
                None => {}
                Some(p) => {
                    let spike = match (self.prev, self.detector.noise_floor()) {
                        (Some(prev), Some(floor)) => is_spike(&prev, &p, f, &floor),
                        _ => false,
                    };
                    if spike {
                        self.spikes += 1;
                    } else {
                        self.step(&p, out);
                    }
                }
            }
        }
    }

    /// The frame held back for the spike check goes to the detector (end of stream or gap:
    /// there is no next frame to judge it by).
    fn flush_pending(&mut self, out: &mut Vec<Event>) {
        if let Some(p) = self.pending.take() {
            self.step(&p, out);
        }
    }

    fn step(&mut self, f: &Frame, out: &mut Vec<Event>) {
        let mut se = std::mem::take(&mut self.still_events);
        se.clear();
        self.detector.push(f, &mut se);
        self.signs.frame(f.raw);
        self.clock.frame(f);
        self.prev = Some(*f);
        self.last_t_s = f.t_s;
        for e in se.drain(..) {
            self.on_still(e, out);
        }
        self.still_events = se;
        if let StillState::Holding { held_s, .. } = self.detector.state() {
            if f.t_s - self.last_hold_event_s >= HOLD_EVENT_EVERY_S
                && held_s < self.cfg.still.min_hold_s
            {
                self.last_hold_event_s = f.t_s;
                out.push(Event::Hold {
                    t_s: f.t_s,
                    held_s,
                    need_s: self.cfg.still.min_hold_s,
                });
            }
        }
    }

    /// Evidence that the stream is a gyroscope's (or another rate sensor's), not an
    /// accelerometer's: its still holds all read the same while the readings swing between
    /// them. A shell refusing a log says this first.
    pub fn rate_sensor(&self) -> Option<crate::sensor::RateSensorEvidence> {
        self.signs.rate_sensor()
    }

    /// Frames dropped as single-sample spikes.
    pub fn spikes(&self) -> u64 {
        self.spikes
    }

    /// Still intervals that did not become poses, by reason (since the start).
    pub fn discarded_holds(&self) -> DiscardCounts {
        self.discarded
    }

    /// Frames the detector kept out of its window (not finite, absurd, stuck, frozen clock).
    pub fn frame_rejects(&self) -> FrameRejects {
        self.detector.frame_rejects()
    }

    /// End of stream: the last line without newline is decoded and a hold in progress becomes
    /// a pose (a log usually ends at rest).
    pub fn finish(&mut self) -> Vec<Event> {
        let mut out = Vec::new();
        let mut frames = std::mem::take(&mut self.frames);
        frames.clear();
        self.decoder.finish(&mut frames);
        self.frames_into(&frames, &mut out);
        self.frames = frames;
        self.flush_pending(&mut out);
        let mut se = Vec::new();
        self.detector.finish(&mut se);
        for e in se {
            self.on_still(e, &mut out);
        }
        out
    }

    /// The stream broke (device unplugged): a hold that already reached the minimum time is
    /// kept as a pose — a captured pose is never lost — and nothing spans the gap. The decoder
    /// starts afresh (a partial line or frame from before the gap is dropped).
    pub fn disconnected(&mut self) -> Vec<Event> {
        let mut out = Vec::new();
        self.flush_pending(&mut out);
        self.prev = None;
        let mut se = Vec::new();
        self.detector.finish(&mut se);
        for e in se {
            self.on_still(e, &mut out);
        }
        self.detector.reset_stream();
        self.reset_decoder();
        self.after_gap = self.fit.is_some();
        out
    }

    fn reset_decoder(&mut self) {
        self.decode_before = self.decode_stats();
        self.decoder = decoder_for(&self.cfg.format);
    }

    /// New fit settings and targets (the daemon's SIGHUP); the poses stay and are refitted.
    pub fn reconfigure(
        &mut self,
        fit: FitOptions,
        min_poses: usize,
        targets: Targets,
        g_source: String,
    ) -> Vec<Event> {
        self.cfg.fit = fit;
        self.cfg.min_poses = min_poses;
        self.cfg.targets = targets;
        self.cfg.g_source = g_source;
        self.fit = None;
        let mut out = Vec::new();
        self.refit(&mut out);
        out
    }

    /// Start over with no poses (`--fresh`, or a `reset` command).
    pub fn reset(&mut self) -> Vec<Event> {
        self.set = PoseSet::new(self.cfg.poses.clone());
        self.signs = crate::sensor::SensorSigns::default();
        self.fit = None;
        self.fit_event = None;
        self.refused = None;
        self.held.clear();
        self.held_bad = 0;
        self.held_good_run = 0;
        vec![Event::Status(Box::new(self.status()))]
    }

    fn current_params(&self) -> Option<&Params> {
        self.fit.as_ref().map(|f| &f.params)
    }

    /// Up-directions by the current calibration (nominal before the first fit).
    fn directions(&self) -> impl Fn([f64; 3]) -> [f64; 3] + 'static {
        fit::direction_with(self.current_params())
    }

    /// The event for what happened to `pose`, with its direction under the current parameters
    /// (in words too) and the size of the set after it.
    fn pose_event(
        &self,
        action: PoseAction,
        pose: Pose,
        index: Option<usize>,
        angle_deg: Option<f64>,
        reason: Option<String>,
    ) -> Event {
        let d = self.directions()(pose.mean);
        Event::Pose(PoseEvent {
            action,
            t_s: pose.t_end_s,
            index,
            pose: Some(pose),
            dir: Some(d),
            dir_name: Some(describe_direction(d)),
            angle_deg,
            reason,
            poses: self.set.len(),
        })
    }

    fn on_still(&mut self, e: StillEvent, out: &mut Vec<Event>) {
        match e {
            StillEvent::Still { t_s } => out.push(Event::Still { t_s }),
            StillEvent::Moving { t_s } => out.push(Event::Moving { t_s }),
            StillEvent::Captured { pose } => {
                out.push(self.pose_event(PoseAction::Captured, pose, None, None, None))
            }
            StillEvent::Discarded { t_s, reason, kind } => {
                self.discarded.add(kind);
                out.push(Event::Pose(PoseEvent {
                    action: PoseAction::Discarded,
                    t_s,
                    index: None,
                    pose: None,
                    dir: None,
                    dir_name: None,
                    angle_deg: None,
                    reason: Some(reason),
                    poses: self.set.len(),
                }))
            }
            StillEvent::Final { pose } => self.on_pose(pose, out),
        }
    }

    /// Poses held back as possibly another sensor's (see the module documentation).
    pub fn held_poses(&self) -> Vec<Pose> {
        self.held.iter().map(|(p, _)| *p).collect()
    }

    /// `Some` when `pose` is inconsistent with the current fit (module documentation).
    fn inconsistent(&self, pose: &Pose) -> Option<fit::Consistency> {
        if !self.cfg.poses.detect_swap {
            return None;
        }
        let f = self.fit.as_ref()?;
        let c = fit::consistency(f, pose)?;
        (c.residual.abs() > SWAP_Z * c.sigma && c.residual.abs() > SWAP_MIN_REL * f.g).then_some(c)
    }

    fn on_pose(&mut self, pose: Pose, out: &mut Vec<Event>) {
        let bad = self.inconsistent(&pose);
        if self.held.is_empty() && bad.is_none() {
            self.after_gap = false;
            self.accept_pose(pose, out);
            return;
        }
        self.held.push((pose, bad));
        let reason = match bad {
            Some(c) => {
                self.held_bad += 1;
                self.held_good_run = 0;
                format!(
                    "inconsistent with the current calibration: |a|−g {:+.3e} ({:.0} σ); held \
                     until the next poses tell a knock from another sensor",
                    c.residual,
                    c.z().abs()
                )
            }
            None => {
                self.held_good_run += 1;
                format!(
                    "consistent, held behind {} inconsistent pose(s)",
                    self.held_bad
                )
            }
        };
        let need = if self.after_gap {
            SWAP_RUN_AFTER_GAP
        } else {
            SWAP_RUN
        };
        if self.held_bad >= need {
            self.device_changed(out);
        } else if self.held_good_run >= RELEASE_RUN {
            // A knock or a bad hold, not another sensor: the consistent poses join, the
            // inconsistent ones are dropped with the reason.
            self.after_gap = false;
            self.held_bad = 0;
            self.held_good_run = 0;
            for (p, bad) in std::mem::take(&mut self.held) {
                match bad {
                    None => self.accept_pose(p, out),
                    Some(c) => out.push(Event::Pose(PoseEvent {
                        action: PoseAction::Discarded,
                        t_s: p.t_end_s,
                        index: None,
                        pose: Some(p),
                        dir: None,
                        dir_name: None,
                        angle_deg: None,
                        reason: Some(format!(
                            "inconsistent with the calibration (|a|−g {:+.3e}, {:.0} σ) while \
                             the poses after it agree: a knock or a bad hold",
                            c.residual,
                            c.z().abs()
                        )),
                        poses: self.set.len(),
                    })),
                }
            }
        } else {
            out.push(self.pose_event(PoseAction::Held, pose, None, None, Some(reason)));
        }
    }

    /// The held poses are another sensor's: close this calibration, start the next with them.
    fn device_changed(&mut self, out: &mut Vec<Event>) {
        let held = std::mem::take(&mut self.held);
        self.held_bad = 0;
        let bad: Vec<fit::Consistency> = held.iter().filter_map(|(_, c)| *c).collect();
        let g = self.cfg.fit.g;
        let list = |f: &dyn Fn(&fit::Consistency) -> String| {
            bad.iter().map(f).collect::<Vec<_>>().join(", ")
        };
        let reason = format!(
            "{} of {} new poses inconsistent with the calibration of the previous {} beyond \
             noise and misfit (|a|−g {} % of g; {} σ){}",
            bad.len(),
            held.len(),
            self.set.len(),
            list(&|c| format!("{:+.2}", 100.0 * c.residual / g)),
            list(&|c| format!("{:.0}", c.z().abs())),
            if self.after_gap {
                ", after a disconnect"
            } else {
                ", without a disconnect"
            }
        );
        out.push(Event::DeviceChanged {
            t_s: self.last_t_s,
            from: String::new(),
            to: String::new(),
            reason,
            previous_poses: self.set.len(),
        });
        self.set = PoseSet::new(self.cfg.poses.clone());
        self.fit = None;
        self.fit_event = None;
        self.refused = None;
        self.held_good_run = 0;
        self.after_gap = false;
        for (p, _) in held {
            self.accept_pose(p, out);
        }
    }

    fn accept_pose(&mut self, pose: Pose, out: &mut Vec<Event>) {
        let params = self.current_params().copied();
        let dir_fn = fit::direction_with(params.as_ref());
        let offer = self.set.offer(pose, &dir_fn);
        let (action, index, angle_deg, reason) = match offer {
            Offer::Added { index, evicted } => {
                self.signs.hold(pose.mean);
                (
                    PoseAction::Added,
                    Some(index),
                    None,
                    evicted.map(|e| {
                        format!(
                            "the set holds max_poses = {}: pose {} made room ({:.2}° from pose {}; \
                             the less well measured, or the older)",
                            self.cfg.poses.max_poses,
                            e.index + 1,
                            e.angle_deg,
                            e.near + 1
                        )
                    }),
                )
            }
            Offer::Merged {
                index,
                angle_deg,
                how,
            } => {
                self.signs.hold(pose.mean);
                (
                    PoseAction::Merged,
                    Some(index),
                    Some(angle_deg),
                    Some(match how {
                        crate::poses::MergeHow::Averaged => "same position: averaged".to_string(),
                        crate::poses::MergeHow::KeptBetter => {
                            "near an existing pose: kept the better-measured one".to_string()
                        }
                        crate::poses::MergeHow::ReplacedByNew => {
                            "near an existing pose: the new one is better measured and replaced it"
                                .to_string()
                        }
                    }),
                )
            }
            Offer::Rejected { reason } => (PoseAction::Discarded, None, None, Some(reason)),
        };
        out.push(self.pose_event(action, pose, index, angle_deg, reason));
        if action != PoseAction::Discarded {
            self.check_temperature(out);
            self.refit(out);
        }
    }

    /// Temperature over the poses of the set that carry one.
    pub fn temperature(&self) -> Option<crate::params_doc::TemperatureC> {
        crate::params_doc::TemperatureC::of_poses(self.set.poses())
    }

    /// The gyro bias over the poses `f` used (an outlier the fit left out may be a knocked
    /// hold, whose gyro saw the knock too). Where too few of them carry a gyro, why goes into
    /// `unavailable`; a stream without a gyro adds nothing.
    fn gyro_bias_into(&self, f: &FitResult, doc: &mut crate::params_doc::ParamsDoc) {
        let used: Vec<Pose> = f
            .used
            .iter()
            .filter_map(|&i| self.set.poses().get(i).copied())
            .collect();
        match crate::params_doc::GyroBiasRadS::from_poses(&used) {
            Ok(b) => doc.gyro_bias_rad_s = Some(b),
            Err(crate::gyro::GyroRefusal::NoGyro) => {}
            Err(e) => {
                doc.unavailable
                    .insert("gyro_bias_rad_s".into(), e.to_string());
            }
        }
    }

    /// One warning when the set's temperatures first span more than `max_temp_span_c`.
    fn check_temperature(&mut self, out: &mut Vec<Event>) {
        let Some(t) = self.temperature() else { return };
        let span = t.span();
        if span > self.cfg.max_temp_span_c && !self.temp_warned {
            self.temp_warned = true;
            out.push(Event::Warning {
                t_s: self.last_t_s,
                what: "temperature_span".into(),
                reason: format!(
                    "the poses span {span:.1} °C ({:.1} to {:.1} °C), more than \
                     max_temp_span_c = {} °C: the calibration mixes temperatures (the model has \
                     no temperature term); calibrate at a steady temperature",
                    t.min, t.max, self.cfg.max_temp_span_c
                ),
            });
        } else if span <= self.cfg.max_temp_span_c {
            self.temp_warned = false;
        }
    }

    fn min_poses(&self) -> usize {
        self.cfg.min_poses.max(fit::MIN_POSES)
    }

    fn refit(&mut self, out: &mut Vec<Event>) {
        let n = self.set.len();
        if n >= self.min_poses() {
            let warm = self.fit.as_ref().map(|f| f.params);
            match fit::fit(self.set.poses(), &self.cfg.fit, warm.as_ref()) {
                Ok(f) => {
                    self.refused = None;
                    let ev = self.fit_event_for(&f);
                    self.fit = Some(f);
                    self.fit_event = Some(ev.clone());
                    out.push(Event::Fit(Box::new(ev)));
                }
                Err(e) => {
                    let missing = e.missing().to_vec();
                    self.refused = Some(e.to_string());
                    out.push(Event::Refused {
                        t_s: self.last_t_s,
                        reason: e.to_string(),
                        missing,
                        poses: n,
                    });
                }
            }
        } else if n > 0 {
            // Not an error: say how far there is to go and what would help.
            let e = FitError::TooFewPoses {
                have: n,
                need: self.min_poses(),
                missing: fit::missing_faces(
                    &self.set.poses().iter().collect::<Vec<_>>(),
                    &self.directions(),
                ),
            };
            self.refused = Some(e.to_string());
        }
        out.push(Event::Status(Box::new(self.status())));
    }

    fn fit_event_for(&self, f: &FitResult) -> FitEvent {
        let t = &self.cfg.targets;
        let mut unmet = Vec::new();
        let mut worst: f64 = 0.0;
        let p = &f.params;
        // σ never falls below what the poses' own noise gives (the fit floors it), and a dozen
        // poses measure the residual variance with a handful of degrees of freedom: the
        // targets are held against σ whose excess over the noise's is widened by the Student-t
        // factor for those degrees of freedom, so a lucky dozen does not declare "converged".
        let s = f.sigma_for_targets();
        for i in 0..3 {
            let r_off = s[i] / p.scale[i] / t.sigma_offset_ms2;
            let r_sc = s[3 + i] / p.scale[i] / t.sigma_scale_rel;
            let r_an = s[6 + i].to_degrees() / t.sigma_angle_deg;
            for (r, name) in [
                (r_off, Params::NAMES[i]),
                (r_sc, Params::NAMES[3 + i]),
                (r_an, Params::NAMES[6 + i]),
            ] {
                worst = worst.max(r);
                if !(r <= 1.0) {
                    unmet.push(format!("σ({name}) {:.2}× target", r));
                }
            }
        }
        if !(f.holdout.rms <= t.holdout_rel) {
            unmet.push(format!(
                "held-out error {:.3} % > {:.3} %",
                100.0 * f.holdout.rms,
                100.0 * t.holdout_rel
            ));
        }
        let state = if unmet.is_empty() {
            CalState::Converged
        } else {
            CalState::Calibrating
        };
        let mut params = f.to_doc(&self.cfg.g_source);
        params.state = Some(state.doc_state());
        params.temperature_c = self.temperature();
        self.gyro_bias_into(f, &mut params);
        params.verdict = self.cfg.accept.as_ref().map(|a| a.verdict(&params));
        FitEvent {
            t_s: self.last_t_s,
            state,
            params,
            reduced_chi2: f.reduced_chi2,
            unmet,
            worst_sigma_ratio: worst,
            iterations: f.iterations,
        }
    }

    /// Where the calibration stands.
    pub fn state(&self) -> CalState {
        match &self.fit_event {
            Some(e) if self.refused.is_none() => e.state,
            _ => CalState::Waiting,
        }
    }

    /// The coverage of the 26 reference directions as a person holding the device sees it:
    /// the pose set plus `held`, a pose captured (a [`PoseAction::Captured`] event) whose hold
    /// has not ended yet — it is final in all but its last samples, and a screen that waited
    /// for the hold to end would show it one pose late.
    pub fn coverage_with(&self, held: Option<&Pose>) -> Coverage {
        let dir = self.directions();
        match held {
            None => self.set.coverage(&dir),
            Some(h) => {
                let mut poses = self.set.poses().to_vec();
                poses.push(*h);
                PoseSet::from_poses_with(self.cfg.poses.clone(), poses).coverage(&dir)
            }
        }
    }

    /// Where the calibration stands, and what to do next.
    pub fn status(&self) -> Status {
        let dir = self.directions();
        let cov = self.set.coverage(&dir);
        let mut next: Vec<Suggestion> = match &self.fit {
            Some(f) => {
                // Every direction covered and the targets still not met (a rig's tight
                // targets): ask again where a second pose helps most. A re-take lands a degree
                // or more from the first (a hand, a fixture's play) and counts as a pose of its
                // own; one within `same_deg` is averaged with it.
                let again = cov.missing.is_empty() && self.state() != CalState::Converged;
                let cands: Vec<(&[f64; 3], String)> = if again {
                    cov.covered
                        .iter()
                        .map(|c| (&c.dir, format!("{} (again)", c.name)))
                        .collect()
                } else {
                    cov.missing
                        .iter()
                        .map(|m| (&m.dir, m.name.clone()))
                        .collect()
                };
                let dirs: Vec<[f64; 3]> = cands.iter().map(|(d, _)| **d).collect();
                let gains = fit::expected_gain(f, &dirs, &self.cfg.targets.in_units_of(&f.params));
                cands
                    .into_iter()
                    .zip(gains)
                    .map(|((dir, name), gain)| Suggestion {
                        dir: *dir,
                        name,
                        gain,
                    })
                    .collect()
            }
            // Before a fit: the precomputed design order (`fit::design_order`), skipping what
            // is covered. No gain is known yet.
            None => {
                let refs = crate::poses::reference_directions();
                let mut v: Vec<(usize, Suggestion)> = cov
                    .missing
                    .iter()
                    .map(|m| {
                        let same = |r: &[f64; 3]| {
                            r[0] * m.dir[0] + r[1] * m.dir[1] + r[2] * m.dir[2] > 1.0 - 1e-9
                        };
                        let rank = refs
                            .iter()
                            .position(same)
                            .and_then(|i| self.design_rank.get(i).copied())
                            .unwrap_or(usize::MAX);
                        (
                            rank,
                            Suggestion {
                                dir: m.dir,
                                name: m.name.clone(),
                                gain: 0.0,
                            },
                        )
                    })
                    .collect();
                v.sort_by_key(|(rank, _)| *rank);
                v.into_iter().map(|(_, s)| s).collect()
            }
        };
        next.sort_by(|a, b| b.gain.total_cmp(&a.gain));
        next.truncate(SUGGESTIONS);
        Status {
            t_s: self.last_t_s,
            state: self.state(),
            poses: self.set.len(),
            min_poses: self.min_poses(),
            covered: cov.covered.iter().map(|c| c.name.clone()).collect(),
            missing: cov.missing.iter().map(|c| c.name.clone()).collect(),
            spread: cov.spread,
            next,
            decode: self.decode_stats(),
            spikes: self.spikes,
            rejected_frames: self.detector.frame_rejects(),
            discarded_holds: self.discarded,
            refused: self.refused.clone(),
            held_poses: self.held.len(),
            hints: self.hints(),
            connection: None,
        }
    }
}
