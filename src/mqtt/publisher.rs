//! The daemon's side of the broker: a task that owns the MQTT connection, fed by the pipeline
//! through channels that never block it.
//!
//! - parameters, state and status are `watch` values: only the newest waits, however long the
//!   broker is away, and each is published again (retained) on every connection;
//! - events go through a bounded queue filled with `try_send`: when it is full (the broker is
//!   away or stalled) an event is dropped and counted, in the status, the metrics and a log
//!   line at most every [`DROP_LOG_EVERY`];
//! - the connection is retried with a wait doubling from [`RECONNECT_FIRST`] to
//!   `reconnect_max_s`;
//! - the Last Will (`online:false`, `connection lost`) covers a crash or a cut; a shutdown
//!   publishes `online:false`, `shutdown` itself before disconnecting (a clean disconnect
//!   discards the will).

use super::message::{ParamsEnvelope, StatusMsg, PARAMS_SCHEMA};
use super::topic::Topics;
use crate::config::mqtt::{BrokerUrl, MqttConfig};
use crate::identity::host_name;
use crate::metrics::MqttMetrics;
use crate::pipeline::{Event, FitEvent};
use crate::publish::envelope::Stamped;
use crate::publish::outbox::{self, Entry, MQTT};
use crate::timestamp::utc_ms;
use rumqttc::{AsyncClient, EventLoop, LastWill, MqttOptions, Outgoing, Packet, QoS};
use std::collections::HashSet;
use std::time::{Duration, Instant, SystemTime};
use tokio::sync::{mpsc, oneshot, watch};

pub const RECONNECT_FIRST: Duration = Duration::from_millis(100);
pub const DROP_LOG_EVERY: Duration = Duration::from_secs(10);
/// How long a shutdown waits for the broker to take the offline status.
pub const SHUTDOWN_WAIT: Duration = Duration::from_secs(2);

/// Everything the publisher needs, resolved at start (the password read from its file).
#[derive(Debug, Clone)]
pub struct Settings {
    pub broker: BrokerUrl,
    pub client_id: String,
    pub site: String,
    pub rig: String,
    pub topics: Topics,
    pub credentials: Option<(String, String)>,
    pub events: HashSet<String>,
    pub queue: usize,
    pub keep_alive: Duration,
    pub reconnect_max: Duration,
}

/// What tells two machines apart when their host names are the same: systemd's machine id,
/// else the host name.
fn machine_id() -> String {
    ["/etc/machine-id", "/var/lib/dbus/machine-id"]
        .iter()
        .find_map(|p| std::fs::read_to_string(p).ok())
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(host_name)
}

/// The default client id: `accelcal-<site>-<rig>-<8 hex>`, the hex a hash (FNV-1a) of the
/// exact site and rig names, this machine's id and the daemon's `instance` (its state
/// file). A broker lets one connection per client id live and drops the older one, so two
/// daemons sharing an id knock each other off in turn, for ever. This one differs between
/// names that clean up alike (`bench 1`, `bench/1`), between hosts with one name, and between
/// two daemons on one machine; and it stays the same across restarts of one daemon, so the
/// broker replaces a dead session of its own at once.
pub fn default_client_id(site: &str, rig: &str, instance: &str) -> String {
    let mut h: u32 = 0x811c_9dc5;
    for part in [site, rig, &machine_id(), instance] {
        for b in part.bytes().chain([0]) {
            h = (h ^ b as u32).wrapping_mul(0x0100_0193);
        }
    }
    format!(
        "accelcal-{}-{}-{h:08x}",
        super::topic::segment(site),
        super::topic::segment(rig)
    )
}

impl Settings {
    /// `rig_default`: the rig's name when `[mqtt] rig` is not given; `instance`: what tells
    /// this daemon from another on the same machine (its state file).
    pub fn from_config(
        m: &MqttConfig,
        rig_default: &str,
        instance: &str,
    ) -> anyhow::Result<Settings> {
        let broker = BrokerUrl::parse(&m.url).map_err(|e| anyhow::anyhow!("mqtt.url: {e}"))?;
        let site = m.site.clone().unwrap_or_else(|| "lab".into());
        let rig = m.rig.clone().unwrap_or_else(|| rig_default.to_string());
        let prefix = m
            .topic_prefix
            .clone()
            .unwrap_or_else(|| Topics::default_prefix(&site, &rig));
        let client_id = m
            .client_id
            .clone()
            .unwrap_or_else(|| default_client_id(&site, &rig, instance));
        let credentials = match (&m.username, m.password_path()) {
            (Some(u), Some(p)) => {
                let p = p.map_err(|e| anyhow::anyhow!("mqtt.password_file: {e}"))?;
                let pw = crate::config::credentials::read_password("mqtt.password_file", &p)
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
                Some((u.clone(), pw))
            }
            (Some(u), None) => Some((u.clone(), String::new())),
            _ => None,
        };
        Ok(Settings {
            broker,
            client_id,
            site,
            rig,
            topics: Topics::new(&prefix),
            credentials,
            events: m.events.iter().cloned().collect(),
            queue: m.queue,
            keep_alive: Duration::from_secs_f64(m.keep_alive_s),
            reconnect_max: Duration::from_secs_f64(m.reconnect_max_s),
        })
    }

    /// `online: true` for `device`, naming this daemon as the owner of the topics.
    fn status_online(&self, device: &str) -> StatusMsg {
        StatusMsg::online(&self.site, &self.rig, device).owned_by(&self.client_id, &host_name())
    }

    fn options(&self) -> MqttOptions {
        let mut o = MqttOptions::new(&self.client_id, &self.broker.host, self.broker.port);
        o.set_keep_alive(self.keep_alive);
        o.set_clean_session(true);
        o.set_max_packet_size(super::MAX_MESSAGE_BYTES, super::MAX_MESSAGE_BYTES);
        o.set_last_will(LastWill::new(
            &self.topics.status,
            StatusMsg::offline(&self.site, &self.rig, "connection lost", false)
                .owned_by(&self.client_id, &host_name())
                .to_json(),
            QoS::AtLeastOnce,
            true,
        ));
        if let Some((u, p)) = &self.credentials {
            o.set_credentials(u, p);
        }
        #[cfg(feature = "mqtt-tls")]
        if self.broker.tls {
            o.set_transport(rumqttc::Transport::tls_with_default_config());
        }
        o
    }
}

/// A parameters envelope and the outbox version it confirms.
#[derive(Debug, Clone)]
struct ParamsOut {
    key: String,
    doc_version: u64,
    text: String,
}

/// How long a confirmed publish waits for its PUBACK before the link is taken as bad.
const ACK_WAIT: Duration = Duration::from_secs(5);

/// The pipeline's handle. Every method returns at once.
pub struct Publisher {
    settings: Settings,
    status: watch::Sender<StatusMsg>,
    params: watch::Sender<Option<ParamsOut>>,
    state: watch::Sender<Option<String>>,
    events: mpsc::Sender<String>,
    stop: Option<oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<()>,
    metrics: MqttMetrics,
    device: String,
    dropped_since_log: u64,
    last_drop_log: Option<Instant>,
}

impl Publisher {
    /// Starts the connection task on the current runtime; it connects in the background (a
    /// broker that is down at start is retried, never waited for).
    pub fn start(
        settings: Settings,
        device: &str,
        metrics: MqttMetrics,
        outbox: outbox::Shared,
    ) -> Publisher {
        let (client, eventloop) = AsyncClient::new(settings.options(), 64);
        let (status, status_rx) = watch::channel(settings.status_online(device));
        let (params, params_rx) = watch::channel(None);
        let (state, state_rx) = watch::channel(None);
        let (events, events_rx) = mpsc::channel(settings.queue);
        let (stop, stop_rx) = oneshot::channel();
        tracing::info!(
            broker = %format!("{}:{}", settings.broker.host, settings.broker.port),
            client_id = %settings.client_id,
            topics = %settings.topics.status.trim_end_matches("/status"),
            "mqtt: publishing"
        );
        let task = tokio::spawn(run(
            settings.clone(),
            client,
            eventloop,
            Inputs {
                status: status_rx,
                params: params_rx,
                state: state_rx,
                events: events_rx,
                stop: stop_rx,
            },
            metrics.clone(),
            outbox,
        ));
        Publisher {
            settings,
            status,
            params,
            state,
            events,
            stop: Some(stop),
            task,
            metrics,
            device: device.to_string(),
            dropped_since_log: 0,
            last_drop_log: None,
        }
    }

    /// Events dropped because the queue was full, since start.
    pub fn dropped(&self) -> u64 {
        self.metrics.dropped.get()
    }

    pub fn connected(&self) -> bool {
        self.metrics.connected.get() == 1
    }

    /// An event as the clients got it (`line`: the socket's line, with its `seq`), and for a
    /// fit, the calibration it belongs to and its document's outbox version.
    pub fn on_event(
        &mut self,
        e: &Event,
        line: &Stamped,
        device: &str,
        cal: &crate::publish::calibration::Calibration,
        doc_version: u64,
    ) {
        if device != self.device {
            self.device = device.to_string();
            self.status
                .send_replace(self.settings.status_online(device));
        }
        match e {
            Event::Status(_) => {
                self.state.send_replace(Some(line.text.clone()));
            }
            Event::Fit(f) => {
                let text = envelope_json(&self.settings, f, device, cal, line.seq);
                self.params.send_replace(Some(ParamsOut {
                    key: cal.key.clone(),
                    doc_version,
                    text,
                }));
            }
            _ => {}
        }
        let kind = e.kind();
        if self.settings.events.contains(kind) {
            match self.events.try_send(line.text.clone()) {
                Ok(()) => {}
                Err(_) => self.drop_one(),
            }
        }
    }

    fn drop_one(&mut self) {
        self.metrics.dropped.inc();
        self.dropped_since_log += 1;
        let due = self
            .last_drop_log
            .is_none_or(|t| t.elapsed() >= DROP_LOG_EVERY);
        if due {
            tracing::warn!(
                dropped = self.dropped_since_log,
                total = self.metrics.dropped.get(),
                "mqtt: broker not keeping up; events dropped"
            );
            self.dropped_since_log = 0;
            self.last_drop_log = Some(Instant::now());
        }
    }

    /// Publish `online:false, shutdown` and disconnect, waiting at most [`SHUTDOWN_WAIT`].
    pub async fn shutdown(mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        match tokio::time::timeout(SHUTDOWN_WAIT, &mut self.task).await {
            Ok(_) => {}
            Err(_) => {
                tracing::warn!("mqtt: broker did not take the shutdown status in time");
                self.task.abort();
            }
        }
    }
}

impl Drop for Publisher {
    fn drop(&mut self) {
        self.task.abort();
    }
}

/// A fit's envelope.
fn envelope_json(
    s: &Settings,
    f: &FitEvent,
    device: &str,
    cal: &crate::publish::calibration::Calibration,
    seq: u64,
) -> String {
    let e = ParamsEnvelope {
        schema: PARAMS_SCHEMA.into(),
        site: s.site.clone(),
        rig: s.rig.clone(),
        device: device.to_string(),
        key: cal.key.clone(),
        started_utc: cal.started_utc.clone(),
        seq,
        ts: utc_ms(SystemTime::now()),
        state: f.state.as_str().to_string(),
        reduced_chi2: Some(f.reduced_chi2).filter(|x| x.is_finite()),
        worst_sigma_ratio: Some(f.worst_sigma_ratio).filter(|x| x.is_finite()),
        params: f.params.clone(),
    };
    serde_json::to_string(&e).unwrap_or_default()
}

/// An outbox entry's envelope, for a redelivery (`seq` 0: not a line of this run's stream).
fn entry_envelope(s: &Settings, e: &Entry) -> Option<ParamsOut> {
    let doc = e.document.clone()?;
    let env = ParamsEnvelope {
        schema: PARAMS_SCHEMA.into(),
        site: s.site.clone(),
        rig: e.rig.clone(),
        device: e.device.clone(),
        key: e.key.clone(),
        started_utc: e.started_utc.clone(),
        seq: 0,
        ts: utc_ms(SystemTime::now()),
        state: doc
            .state
            .map_or("calibrating", |st| st.as_str())
            .to_string(),
        reduced_chi2: None,
        worst_sigma_ratio: None,
        params: doc,
    };
    Some(ParamsOut {
        key: e.key.clone(),
        doc_version: e.doc_version,
        text: serde_json::to_string(&env).ok()?,
    })
}

struct Inputs {
    status: watch::Receiver<StatusMsg>,
    params: watch::Receiver<Option<ParamsOut>>,
    state: watch::Receiver<Option<String>>,
    events: mpsc::Receiver<String>,
    stop: oneshot::Receiver<()>,
}

/// What the connection reports about publishes: written (with its packet id) or
/// acknowledged.
#[derive(Debug, Clone)]
enum Wire {
    Sent(u16),
    Acked(u16),
    SubAcked,
    /// A retained message the broker sent on a subscription.
    Retained(Vec<u8>),
}

/// After the SUBACK of the claim check, how long the retained status may take to follow.
const CLAIM_GRACE: Duration = Duration::from_millis(250);

/// The feeder's side of the connection: the client, and the packet reports.
struct Link {
    client: AsyncClient,
    wire: mpsc::UnboundedReceiver<Wire>,
    metrics: MqttMetrics,
}

impl Link {
    /// Publish and wait for the broker's PUBACK. Every publish goes through here, one at a
    /// time, so the first packet written after the request is this one. `false`: not
    /// confirmed (the link dropped, or no PUBACK within [`ACK_WAIT`]).
    async fn send(&mut self, topic: &str, retain: bool, payload: String) -> bool {
        // Larger would be refused by the client library as a connection error, and the same
        // message sent again at the next connection: say it once here and keep the link.
        if payload.len() + topic.len() + 16 > super::MAX_MESSAGE_BYTES {
            tracing::error!(
                topic,
                bytes = payload.len(),
                limit = super::MAX_MESSAGE_BYTES,
                "mqtt: message over the size limit; not published"
            );
            return false;
        }
        while self.wire.try_recv().is_ok() {}
        if self
            .client
            .publish(topic, QoS::AtLeastOnce, retain, payload.into_bytes())
            .await
            .is_err()
        {
            return false;
        }
        let confirmed = tokio::time::timeout(ACK_WAIT, async {
            let mut pkid = None;
            while let Some(w) = self.wire.recv().await {
                match (w, pkid) {
                    (Wire::Sent(p), None) => pkid = Some(p),
                    (Wire::Acked(p), Some(mine)) if p == mine => return true,
                    _ => {}
                }
            }
            false
        })
        .await
        .unwrap_or(false);
        if confirmed {
            self.metrics.published.inc();
            self.metrics.last_publish_s.set(
                SystemTime::now()
                    .duration_since(SystemTime::UNIX_EPOCH)
                    .map(|d| d.as_secs_f64())
                    .unwrap_or(0.0),
            );
        }
        confirmed
    }

    /// Before anything is published in a session: the retained status on our topic. `Err`
    /// with it when another daemon (another owner) is online there — a rig whose names clean
    /// up to ours, or a copy of this configuration on another machine.
    async fn claim(&mut self, s: &Settings) -> Result<(), StatusMsg> {
        while self.wire.try_recv().is_ok() {}
        if self
            .client
            .subscribe(&s.topics.status, QoS::AtLeastOnce)
            .await
            .is_err()
        {
            return Ok(());
        }
        let seen = tokio::time::timeout(ACK_WAIT, async {
            let mut acked: Option<tokio::time::Instant> = None;
            loop {
                let w = match acked {
                    Some(at) => match tokio::time::timeout_at(at, self.wire.recv()).await {
                        Ok(w) => w,
                        Err(_) => return None,
                    },
                    None => self.wire.recv().await,
                };
                match w? {
                    Wire::Retained(p) => return Some(p),
                    Wire::SubAcked => acked = Some(tokio::time::Instant::now() + CLAIM_GRACE),
                    _ => {}
                }
            }
        })
        .await
        .ok()
        .flatten();
        let _ = self.client.unsubscribe(&s.topics.status).await;
        match seen.and_then(|p| serde_json::from_slice::<StatusMsg>(&p).ok()) {
            Some(m) if m.online && m.owner.as_deref().is_some_and(|o| o != s.client_id) => Err(m),
            _ => Ok(()),
        }
    }

    /// A parameters envelope, counted delivered in the outbox on its PUBACK.
    async fn send_params(
        &mut self,
        topic: &str,
        retain: bool,
        p: &ParamsOut,
        ob: &outbox::Shared,
    ) -> bool {
        let ok = self.send(topic, retain, p.text.clone()).await;
        let mut o = outbox::lock(ob);
        if ok {
            if let Err(e) = o.delivered(&p.key, MQTT, p.doc_version) {
                tracing::warn!(error = %e, "outbox: confirmation not written (delivered again later; harmless)");
            }
        } else {
            o.failed(MQTT, "no PUBACK from the broker".into());
        }
        ok
    }
}

/// Feeds the broker connection for the daemon's life: on every new session the claim check,
/// then what the broker has not confirmed and everything retained; between, each change of
/// status, parameters and state, and each event; at the end the offline status.
async fn run(
    s: Settings,
    client: AsyncClient,
    eventloop: EventLoop,
    mut inp: Inputs,
    metrics: MqttMetrics,
    ob: outbox::Shared,
) {
    // The session number, bumped on every CONNACK; `None` while disconnected.
    let (link_tx, mut link) = watch::channel(None);
    let (wire_tx, wire) = mpsc::unbounded_channel();
    let pump = tokio::spawn(pump(
        eventloop,
        link_tx,
        wire_tx,
        metrics.clone(),
        s.reconnect_max,
    ));
    let mut l = Link {
        client,
        wire,
        metrics: metrics.clone(),
    };
    let mut served: Option<u64> = None;
    loop {
        let now = *link.borrow_and_update();
        match now {
            None => {
                tokio::select! {
                    _ = &mut inp.stop => break,
                    r = link.changed() => if r.is_err() { break },
                }
                continue;
            }
            Some(generation) if served != Some(generation) => {
                served = Some(generation);
                if let Err(other) = l.claim(&s).await {
                    refused(&s, &other, &ob);
                    let _ = l.client.disconnect().await;
                    take_until_stopped(&mut inp).await;
                    let _ = tokio::time::timeout(SHUTDOWN_WAIT, pump).await;
                    metrics.connected.set(0);
                    return;
                }
                start_session(&mut l, &s, &mut inp, &ob).await;
                continue;
            }
            Some(_) => {}
        }
        if !forward_next(&mut l, &s, &mut inp, &mut link, &ob).await {
            break;
        }
    }
    // Shutdown (or the pump ended).
    if link.borrow().is_some() {
        let off = StatusMsg::offline(&s.site, &s.rig, "shutdown", true).to_json();
        l.send(&s.topics.status, true, off).await;
        let _ = l.client.disconnect().await;
        let _ = pump.await;
    } else {
        pump.abort();
    }
    metrics.connected.set(0);
}

/// Keeps taking the pipeline's messages (so it counts nothing as dropped) until the daemon
/// stops; the outbox keeps every calibration for MQTT.
async fn take_until_stopped(inp: &mut Inputs) {
    loop {
        tokio::select! {
            _ = &mut inp.stop => break,
            e = inp.events.recv() => if e.is_none() { break },
        }
    }
}

/// A new session: what the broker has not confirmed, then everything retained (status,
/// the latest parameters, the state).
async fn start_session(l: &mut Link, s: &Settings, inp: &mut Inputs, ob: &outbox::Shared) {
    let status = fresh(&inp.status.borrow_and_update());
    l.send(&s.topics.status, true, status).await;
    let latest = inp.params.borrow_and_update().clone();
    redeliver(l, s, ob, latest.as_ref().map(|p| p.key.as_str())).await;
    if let Some(p) = latest {
        l.send_params(&s.topics.params, true, &p, ob).await;
    }
    let state = inp.state.borrow_and_update().clone();
    if let Some(st) = state {
        l.send(&s.topics.state, true, st).await;
    }
}

/// Publishes the next thing that changes, or returns when the session changes; `false` when
/// the daemon stops or the connection's task is gone.
async fn forward_next(
    l: &mut Link,
    s: &Settings,
    inp: &mut Inputs,
    link: &mut watch::Receiver<Option<u64>>,
    ob: &outbox::Shared,
) -> bool {
    tokio::select! {
        biased;
        _ = &mut inp.stop => return false,
        r = link.changed() => if r.is_err() { return false },
        Ok(()) = inp.status.changed() => {
            let p = fresh(&inp.status.borrow_and_update());
            l.send(&s.topics.status, true, p).await;
        }
        Ok(()) = inp.params.changed() => {
            let latest = inp.params.borrow_and_update().clone();
            if let Some(p) = latest {
                // A unit finished since: its last document first, then this one.
                redeliver(l, s, ob, Some(&p.key)).await;
                l.send_params(&s.topics.params, true, &p, ob).await;
            }
        }
        Ok(()) = inp.state.changed() => {
            let latest = inp.state.borrow_and_update().clone();
            if let Some(p) = latest {
                l.send(&s.topics.state, true, p).await;
            }
        }
        Some(e) = inp.events.recv() => {
            l.send(&s.topics.events, false, e).await;
        }
    }
    true
}

/// Says why this daemon publishes nothing: another one is online on its topics.
fn refused(s: &Settings, other: &StatusMsg, ob: &outbox::Shared) {
    let prefix = s.topics.status.trim_end_matches("/status");
    let why = format!(
        "another daemon is online on {prefix}: rig `{}` ({}) on host `{}`; this rig is `{}` ({}). \
         Give one of them another `[mqtt] rig` (or `site`); this daemon publishes nothing until restarted",
        other.rig.as_deref().unwrap_or("?"),
        other.owner.as_deref().unwrap_or("?"),
        other.host.as_deref().unwrap_or("?"),
        s.rig,
        s.client_id,
    );
    tracing::error!("mqtt: refused: {why}");
    outbox::lock(ob).failed(MQTT, why);
}

/// The documents of calibrations the broker has not confirmed, oldest first, except the
/// current one (`current`), which the caller publishes retained last. Not retained: the
/// retained `params` is the newest.
async fn redeliver(l: &mut Link, s: &Settings, ob: &outbox::Shared, current: Option<&str>) {
    let pending = outbox::lock(ob).pending(MQTT);
    for e in pending.iter().filter(|e| Some(e.key.as_str()) != current) {
        if let Some(p) = entry_envelope(s, e) {
            if !l.send_params(&s.topics.params, false, &p, ob).await {
                return;
            }
            tracing::info!(key = %e.key, "mqtt: delivered a calibration the broker had not confirmed");
        }
    }
}

/// The status as of now: its `ts` says when this session (re)published it.
fn fresh(s: &StatusMsg) -> String {
    let mut s = s.clone();
    s.ts = Some(utc_ms(SystemTime::now()));
    s.to_json()
}

/// Drives the connection: reconnects with backoff, tells the feeder when a session starts or
/// ends, and ends after the shutdown's DISCONNECT is written.
async fn pump(
    mut el: EventLoop,
    link: watch::Sender<Option<u64>>,
    wire: mpsc::UnboundedSender<Wire>,
    m: MqttMetrics,
    reconnect_max: Duration,
) {
    let mut generation = 0u64;
    let mut backoff = crate::backoff::Backoff::new(RECONNECT_FIRST, reconnect_max);
    let mut failing_since: Option<Instant> = None;
    loop {
        match el.poll().await {
            Ok(rumqttc::Event::Incoming(Packet::ConnAck(_))) => {
                generation += 1;
                if generation > 1 {
                    m.reconnects.inc();
                }
                tracing::info!(session = generation, "mqtt: connected");
                m.connected.set(1);
                backoff.reset();
                failing_since = None;
                let _ = link.send(Some(generation));
            }
            Ok(rumqttc::Event::Outgoing(Outgoing::Publish(p))) => {
                let _ = wire.send(Wire::Sent(p));
            }
            Ok(rumqttc::Event::Incoming(Packet::PubAck(a))) => {
                let _ = wire.send(Wire::Acked(a.pkid));
            }
            Ok(rumqttc::Event::Incoming(Packet::SubAck(_))) => {
                let _ = wire.send(Wire::SubAcked);
            }
            Ok(rumqttc::Event::Incoming(Packet::Publish(p))) if p.retain => {
                let _ = wire.send(Wire::Retained(p.payload.to_vec()));
            }
            Ok(rumqttc::Event::Outgoing(Outgoing::Disconnect)) => {
                m.connected.set(0);
                let _ = link.send(None);
                return;
            }
            Ok(_) => {}
            Err(e) => {
                let was_up = link.borrow().is_some();
                m.connected.set(0);
                let _ = link.send(None);
                // One line per outage, not per attempt.
                if was_up || failing_since.is_none() {
                    tracing::warn!(error = %e, retry_max_s = reconnect_max.as_secs_f64(), "mqtt: not connected; retrying");
                    failing_since = Some(Instant::now());
                } else {
                    tracing::debug!(error = %e, "mqtt: connect failed");
                }
                tokio::time::sleep(backoff.next_wait()).await;
            }
        }
    }
}
