//! The daemon's metrics in the Prometheus text format (`prometheus-client`): served on
//! `[metrics] listen` at `/metrics`, and/or written to `[metrics] textfile` for
//! node_exporter's textfile collector (which needs no listening socket: it fits a unit with
//! `IPAddressDeny=any`).
//!
//! The pipeline updates atomics, nothing else: a scrape or a slow disk never reaches it.
//! Counters the core keeps (frames, decode errors, spikes, discarded holds) are sampled from
//! it once a second and added as differences, so they keep counting across a new unit on
//! the rig (which starts a fresh core).

pub mod serve;

use crate::decode::DecodeStats;
use crate::pipeline::{CalState, Core, Event, PoseAction};
use crate::still::{DiscardCounts, FrameRejects};
use prometheus_client::encoding::text::encode;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::Histogram;
use prometheus_client::registry::Registry;
use std::sync::atomic::AtomicU64;
use std::sync::Arc;

type Label = [(&'static str, &'static str); 1];
type FGauge = Gauge<f64, AtomicU64>;

/// The broker connection's metrics, shared with the publisher task.
#[derive(Clone, Default)]
pub struct MqttMetrics {
    pub connected: Gauge,
    pub dropped: Counter,
    pub reconnects: Counter,
    pub published: Counter,
    pub last_publish_s: FGauge,
}

pub struct Metrics {
    registry: Registry,
    build_info: Family<Label, Gauge>,
    pub frames: Counter,
    pub bytes: Counter,
    decode_errors: Family<Label, Counter>,
    spikes: Counter,
    rejected_frames: Family<Label, Counter>,
    pub input_connected: Gauge,
    pub input_reconnects: Counter,
    holds: Family<Label, Counter>,
    poses: Gauge,
    pose_actions: Family<Label, Counter>,
    fits: Family<Label, Counter>,
    fit_rms_ms2: FGauge,
    fit_holdout_rel: FGauge,
    fit_worst_sigma_ratio: FGauge,
    fit_reduced_chi2: FGauge,
    pub fit_duration_s: Histogram,
    state: Family<Label, Gauge>,
    last_publish_s: FGauge,
    pub socket_clients: Gauge,
    pub client_drops: Counter,
    pub client_input_closes: Counter,
    pub mqtt: MqttMetrics,
    outbox_pending: Family<Label, Gauge>,
    outbox_delivered: Family<Label, Gauge>,
    outbox_failing: Family<Label, Gauge>,
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}

impl Metrics {
    pub fn new() -> Metrics {
        let mut r = Registry::with_prefix("accelcal");
        let m = Metrics::unregistered();
        m.register_outbox(&mut r);
        m.register_build_info(&mut r);
        m.register_input(&mut r);
        m.register_poses(&mut r);
        m.register_fits(&mut r);
        m.register_outputs(&mut r);
        m.register_mqtt(&mut r);
        m.preset_labels();
        Metrics { registry: r, ..m }
    }

    /// Every metric at zero, registered nowhere yet: [`Metrics::new`] registers them and puts
    /// its registry in place of this empty one.
    fn unregistered() -> Metrics {
        Metrics {
            registry: Registry::default(),
            build_info: Family::default(),
            frames: Counter::default(),
            bytes: Counter::default(),
            decode_errors: Family::default(),
            spikes: Counter::default(),
            rejected_frames: Family::default(),
            input_connected: Gauge::default(),
            input_reconnects: Counter::default(),
            holds: Family::default(),
            poses: Gauge::default(),
            pose_actions: Family::default(),
            fits: Family::default(),
            fit_rms_ms2: FGauge::default(),
            fit_holdout_rel: FGauge::default(),
            fit_worst_sigma_ratio: FGauge::default(),
            fit_reduced_chi2: FGauge::default(),
            // 1 ms … 4 s: a fit over 10–100 poses takes well under a second.
            fit_duration_s: Histogram::new(
                prometheus_client::metrics::histogram::exponential_buckets(0.001, 2.0, 13),
            ),
            state: Family::default(),
            last_publish_s: FGauge::default(),
            socket_clients: Gauge::default(),
            client_drops: Counter::default(),
            client_input_closes: Counter::default(),
            mqtt: MqttMetrics::default(),
            outbox_pending: Family::default(),
            outbox_delivered: Family::default(),
            outbox_failing: Family::default(),
        }
    }

    /// The outbox's account per durable sink.
    fn register_outbox(&self, r: &mut Registry) {
        r.register(
            "outbox_pending",
            "Calibration versions a durable sink (archive, mqtt) has not confirmed",
            self.outbox_pending.clone(),
        );
        r.register(
            "outbox_delivered",
            "Calibration versions a durable sink confirmed since start",
            self.outbox_delivered.clone(),
        );
        r.register(
            "outbox_failing",
            "1 while a durable sink's last delivery failed",
            self.outbox_failing.clone(),
        );
    }

    /// The version, as a gauge that is always 1.
    fn register_build_info(&self, r: &mut Registry) {
        // A gauge, not OpenMetrics' `info`: the classic text format has no such type.
        r.register("build_info", "accelcal's version", self.build_info.clone());
        self.build_info
            .get_or_create(&[("version", env!("CARGO_PKG_VERSION"))])
            .set(1);
    }

    /// What the input delivers and what the decoder and the stillness detector make of it.
    fn register_input(&self, r: &mut Registry) {
        r.register("frames", "Frames decoded", self.frames.clone());
        r.register(
            "input_bytes",
            "Bytes read from the input",
            self.bytes.clone(),
        );
        r.register(
            "decode_errors",
            "Input the decoder could not use, by kind",
            self.decode_errors.clone(),
        );
        r.register(
            "spikes",
            "Frames dropped as single-sample spikes",
            self.spikes.clone(),
        );
        r.register(
            "rejected_frames",
            "Frames the stillness detector kept out, by reason",
            self.rejected_frames.clone(),
        );
        r.register(
            "input_connected",
            "1 while the input (port, phone, file) is open",
            self.input_connected.clone(),
        );
        r.register(
            "input_reconnects",
            "Times the input was lost and opened again",
            self.input_reconnects.clone(),
        );
    }

    /// The holds and the pose set.
    fn register_poses(&self, r: &mut Registry) {
        r.register(
            "holds",
            "Still intervals by outcome: pose, or why it was discarded",
            self.holds.clone(),
        );
        r.register("poses", "Poses in the set", self.poses.clone());
        r.register(
            "pose_actions",
            "Pose events by action",
            self.pose_actions.clone(),
        );
    }

    /// The refits and the last fit's figures.
    fn register_fits(&self, r: &mut Registry) {
        r.register("fits", "Refits by result", self.fits.clone());
        r.register(
            "fit_rms_ms2",
            "The last fit's RMS residual (m/s²)",
            self.fit_rms_ms2.clone(),
        );
        r.register(
            "fit_holdout_rel",
            "The last fit's held-out relative error",
            self.fit_holdout_rel.clone(),
        );
        r.register(
            "fit_worst_sigma_ratio",
            "The last fit's largest σ relative to its target",
            self.fit_worst_sigma_ratio.clone(),
        );
        r.register(
            "fit_reduced_chi2",
            "The last fit's reduced χ²",
            self.fit_reduced_chi2.clone(),
        );
        r.register(
            "fit_duration_seconds",
            "Time of the pipeline step that produced a fit",
            self.fit_duration_s.clone(),
        );
    }

    /// The calibration's state and where it goes: the last publish and the socket clients.
    fn register_outputs(&self, r: &mut Registry) {
        r.register(
            "state",
            "1 for the calibration's state (waiting, calibrating, converged)",
            self.state.clone(),
        );
        r.register(
            "last_publish_timestamp_seconds",
            "When the last parameters were published (Unix time)",
            self.last_publish_s.clone(),
        );
        r.register(
            "socket_clients",
            "Clients on the event socket",
            self.socket_clients.clone(),
        );
        r.register(
            "socket_client_drops",
            "Clients dropped because they did not read",
            self.client_drops.clone(),
        );
        r.register(
            "socket_client_input_closes",
            "Clients closed because they sent more than 4096 bytes (the event stream is one-way)",
            self.client_input_closes.clone(),
        );
    }

    /// The broker connection (shared with the publisher task).
    fn register_mqtt(&self, r: &mut Registry) {
        r.register(
            "mqtt_connected",
            "1 while connected to the broker",
            self.mqtt.connected.clone(),
        );
        r.register(
            "mqtt_dropped_events",
            "Events not published because the broker queue was full",
            self.mqtt.dropped.clone(),
        );
        r.register(
            "mqtt_reconnects",
            "Broker sessions after the first",
            self.mqtt.reconnects.clone(),
        );
        r.register(
            "mqtt_published",
            "Messages handed to the broker connection",
            self.mqtt.published.clone(),
        );
        r.register(
            "mqtt_last_publish_timestamp_seconds",
            "When the last message was handed to the broker connection (Unix time)",
            self.mqtt.last_publish_s.clone(),
        );
    }

    /// The states and fit results that exist before the first event, so a dashboard sees
    /// them at zero rather than absent.
    fn preset_labels(&self) {
        for s in [
            CalState::Waiting,
            CalState::Calibrating,
            CalState::Converged,
        ] {
            self.state.get_or_create(&[("state", s.as_str())]).set(0);
        }
        for a in ["published", "refused"] {
            let _ = self.fits.get_or_create(&[("result", a)]);
        }
    }

    /// The classic Prometheus text format (0.0.4), which both a Prometheus scrape and
    /// node_exporter's textfile collector parse (the latter reads nothing else).
    pub fn render(&self) -> String {
        let mut s = String::new();
        let _ = encode(&mut s, &self.registry);
        classic_text(&s)
    }

    /// An event on its way to the clients.
    /// The outbox's account per sink.
    pub fn observe_outbox(&self, o: &crate::publish::outbox::OutboxStatus) {
        for (name, st) in &o.sinks {
            let sink: &'static str = match name.as_str() {
                crate::publish::outbox::ARCHIVE => crate::publish::outbox::ARCHIVE,
                crate::publish::outbox::MQTT => crate::publish::outbox::MQTT,
                _ => "other",
            };
            let l = [("sink", sink)];
            self.outbox_pending.get_or_create(&l).set(st.pending as i64);
            self.outbox_delivered
                .get_or_create(&l)
                .set(st.delivered as i64);
            self.outbox_failing
                .get_or_create(&l)
                .set(i64::from(st.last_error.is_some() || st.unwritten > 0));
        }
    }

    pub fn on_event(&self, e: &Event) {
        match e {
            Event::Pose(p) => {
                let a = match p.action {
                    PoseAction::Captured => "captured",
                    PoseAction::Added => "added",
                    PoseAction::Merged => "merged",
                    PoseAction::Discarded => "discarded",
                    PoseAction::Held => "held",
                };
                self.pose_actions.get_or_create(&[("action", a)]).inc();
                if matches!(p.action, PoseAction::Added | PoseAction::Merged) {
                    self.holds.get_or_create(&[("outcome", "pose")]).inc();
                }
                self.poses.set(p.poses as i64);
            }
            Event::Fit(f) => {
                self.fits.get_or_create(&[("result", "published")]).inc();
                let d = &f.params;
                self.fit_rms_ms2.set(d.rms_residual.unwrap_or(f64::NAN));
                self.fit_holdout_rel.set(
                    d.holdout_relative_error
                        .as_ref()
                        .map_or(f64::NAN, |h| h.rms),
                );
                self.fit_worst_sigma_ratio.set(f.worst_sigma_ratio);
                self.fit_reduced_chi2.set(f.reduced_chi2);
                self.last_publish_s.set(unix_s());
                self.set_state(f.state);
            }
            Event::Refused { .. } => {
                self.fits.get_or_create(&[("result", "refused")]).inc();
            }
            Event::Status(s) => {
                self.poses.set(s.poses as i64);
                self.set_state(s.state);
            }
            _ => {}
        }
    }

    fn set_state(&self, st: CalState) {
        for s in [
            CalState::Waiting,
            CalState::Calibrating,
            CalState::Converged,
        ] {
            self.state
                .get_or_create(&[("state", s.as_str())])
                .set(i64::from(s == st));
        }
    }
}

/// OpenMetrics text → the classic format: a counter family is named with its `_total`
/// samples' name (OpenMetrics names it without), and no `# EOF` / `# UNIT` lines.
pub fn classic_text(om: &str) -> String {
    let counters: std::collections::HashSet<&str> = om
        .lines()
        .filter_map(|l| l.strip_prefix("# TYPE ")?.strip_suffix(" counter"))
        .collect();
    let mut out = String::with_capacity(om.len() + 64);
    for l in om.lines() {
        if l == "# EOF" || l.starts_with("# UNIT ") {
            continue;
        }
        let meta = l
            .strip_prefix("# HELP ")
            .map(|r| ("# HELP ", r))
            .or_else(|| l.strip_prefix("# TYPE ").map(|r| ("# TYPE ", r)));
        match meta {
            Some((tag, rest)) => {
                let (name, tail) = rest.split_once(' ').unwrap_or((rest, ""));
                if counters.contains(name) {
                    out.push_str(&format!("{tag}{name}_total {tail}\n"));
                } else {
                    out.push_str(l);
                    out.push('\n');
                }
            }
            None => {
                out.push_str(l);
                out.push('\n');
            }
        }
    }
    out
}

fn unix_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// The core's own counters as last sampled, to add the differences.
#[derive(Default)]
pub struct CoreSample {
    decode: DecodeStats,
    spikes: u64,
    rejects: FrameRejects,
    discards: DiscardCounts,
}

/// `new - old`, or `new` when the counter started again (a fresh core).
fn delta(new: u64, old: u64) -> u64 {
    if new >= old {
        new - old
    } else {
        new
    }
}

impl CoreSample {
    pub fn sample(&mut self, core: &Core, m: &Metrics) {
        let d = core.decode_stats();
        let o = &self.decode;
        m.frames.inc_by(delta(d.frames, o.frames));
        for (kind, n, was) in [
            ("bad_field_count", d.bad_field_count, o.bad_field_count),
            ("bad_number", d.bad_number, o.bad_number),
            ("non_finite", d.non_finite, o.non_finite),
            ("overlong_line", d.overlong_line, o.overlong_line),
            ("bad_checksum", d.bad_checksum, o.bad_checksum),
            ("garbage_bytes", d.garbage_bytes, o.garbage_bytes),
        ] {
            m.decode_errors
                .get_or_create(&[("kind", kind)])
                .inc_by(delta(n, was));
        }
        let sp = core.spikes();
        m.spikes.inc_by(delta(sp, self.spikes));
        let r = core.frame_rejects();
        let or = &self.rejects;
        for (why, n, was) in [
            ("not_finite", r.not_finite, or.not_finite),
            ("absurd", r.absurd, or.absurd),
            ("stuck", r.stuck, or.stuck),
            ("frozen_clock", r.frozen_clock, or.frozen_clock),
        ] {
            m.rejected_frames
                .get_or_create(&[("reason", why)])
                .inc_by(delta(n, was));
        }
        let h = core.discarded_holds();
        let oh = &self.discards;
        for (why, n, was) in [
            ("too_short", h.too_short, oh.too_short),
            ("too_few_samples", h.too_few_samples, oh.too_few_samples),
            ("not_finite", h.not_finite, oh.not_finite),
            ("no_noise_floor", h.no_noise_floor, oh.no_noise_floor),
            ("noisy", h.noisy, oh.noisy),
            ("creeping", h.creeping, oh.creeping),
        ] {
            m.holds
                .get_or_create(&[("outcome", why)])
                .inc_by(delta(n, was));
        }
        m.poses.set(core.poses().len() as i64);
        self.decode = d;
        self.spikes = sp;
        self.rejects = r;
        self.discards = h;
    }
}

/// Shared between the pipeline and the serving tasks.
pub type Shared = Arc<Metrics>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_render_in_the_classic_text_format() {
        let m = Metrics::new();
        m.frames.inc_by(5);
        let t = m.render();
        assert!(
            t.contains("# TYPE accelcal_frames_total counter\naccelcal_frames_total 5\n"),
            "{t}"
        );
        assert!(t.contains("accelcal_build_info{version=\""), "{t}");
        assert!(t.contains("accelcal_state{state=\"waiting\"} 0"), "{t}");
        assert!(!t.contains("# EOF"), "{t}");
    }
}
