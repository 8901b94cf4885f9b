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

use super::config::{BrokerUrl, MqttConfig};
use super::message::{stamp, ParamsEnvelope, StatusMsg, PARAMS_SCHEMA};
use super::topic::Topics;
use crate::metrics::MqttMetrics;
use crate::pipeline::{Event, FitEvent};
use crate::timestamp::utc_ms;
use rumqttc::{AsyncClient, EventLoop, LastWill, MqttOptions, Outgoing, Packet, QoS};
use std::collections::HashSet;
use std::time::{Duration, Instant, SystemTime};
use tokio::sync::{mpsc, oneshot, watch};

pub const RECONNECT_FIRST: Duration = Duration::from_millis(100);
pub const DROP_LOG_EVERY: Duration = Duration::from_secs(10);
/// How long a shutdown waits for the broker to take the offline status.
pub const SHUTDOWN_WAIT: Duration = Duration::from_secs(2);
/// Parameters documents with their uncertainty run to a few kB; leave room.
const MAX_PACKET_BYTES: usize = 256 * 1024;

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

impl Settings {
    /// `rig_default`: the rig's name when `[mqtt] rig` is not given.
    pub fn from_config(m: &MqttConfig, rig_default: &str) -> anyhow::Result<Settings> {
        let broker = BrokerUrl::parse(&m.url).map_err(|e| anyhow::anyhow!("mqtt.url: {e}"))?;
        let site = m.site.clone().unwrap_or_else(|| "lab".into());
        let rig = m.rig.clone().unwrap_or_else(|| rig_default.to_string());
        let prefix = m
            .topic_prefix
            .clone()
            .unwrap_or_else(|| Topics::default_prefix(&site, &rig));
        let client_id = m.client_id.clone().unwrap_or_else(|| {
            format!(
                "accelcal-{}-{}",
                super::topic::segment(&site),
                super::topic::segment(&rig)
            )
        });
        let credentials = match (&m.username, m.password_path()) {
            (Some(u), Some(p)) => {
                let p = p.map_err(|e| anyhow::anyhow!("mqtt.password_file: {e}"))?;
                let text = std::fs::read_to_string(&p)
                    .map_err(|e| anyhow::anyhow!("mqtt.password_file: {}: {e}", p.display()))?;
                let pw = text.lines().next().unwrap_or("").to_string();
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

    fn options(&self) -> MqttOptions {
        let mut o = MqttOptions::new(&self.client_id, &self.broker.host, self.broker.port);
        o.set_keep_alive(self.keep_alive);
        o.set_clean_session(true);
        o.set_max_packet_size(MAX_PACKET_BYTES, MAX_PACKET_BYTES);
        o.set_last_will(LastWill::new(
            &self.topics.status,
            StatusMsg::offline(&self.site, &self.rig, "connection lost", false).to_json(),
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

/// The pipeline's handle. Every method returns at once.
pub struct Publisher {
    settings: Settings,
    status: watch::Sender<StatusMsg>,
    params: watch::Sender<Option<String>>,
    state: watch::Sender<Option<String>>,
    events: mpsc::Sender<String>,
    stop: Option<oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<()>,
    metrics: MqttMetrics,
    seq: u64,
    device: String,
    dropped_since_log: u64,
    last_drop_log: Option<Instant>,
}

impl Publisher {
    /// Starts the connection task on the current runtime; it connects in the background (a
    /// broker that is down at start is retried, never waited for).
    pub fn start(settings: Settings, device: &str, metrics: MqttMetrics) -> Publisher {
        let (client, eventloop) = AsyncClient::new(settings.options(), 64);
        let (status, status_rx) =
            watch::channel(StatusMsg::online(&settings.site, &settings.rig, device));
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
            seq: 0,
            device: device.to_string(),
            dropped_since_log: 0,
            last_drop_log: None,
        }
    }

    fn next_seq(&mut self) -> u64 {
        self.seq += 1;
        self.seq
    }

    /// Events dropped because the queue was full, since start.
    pub fn dropped(&self) -> u64 {
        self.metrics.dropped.get()
    }

    pub fn connected(&self) -> bool {
        self.metrics.connected.get() == 1
    }

    /// An event as the clients got it (`line`: the socket's line, device-tagged), and for a
    /// fit, the calibration it belongs to.
    pub fn on_event(&mut self, e: &Event, line: &str, device: &str, cal: &crate::rig::Calibration) {
        if device != self.device {
            self.device = device.to_string();
            self.status.send_replace(StatusMsg::online(
                &self.settings.site,
                &self.settings.rig,
                device,
            ));
        }
        match e {
            Event::Status(_) => {
                let seq = self.next_seq();
                let l = stamp(line, &self.settings.rig, seq);
                self.state.send_replace(Some(l));
            }
            Event::Fit(f) => {
                let seq = self.next_seq();
                self.params
                    .send_replace(Some(self.envelope(f, device, cal, seq)));
            }
            _ => {}
        }
        let kind = e.kind();
        if self.settings.events.contains(kind) {
            let seq = self.next_seq();
            let l = stamp(line, &self.settings.rig, seq);
            match self.events.try_send(l) {
                Ok(()) => {}
                Err(_) => self.drop_one(),
            }
        }
    }

    fn envelope(
        &self,
        f: &FitEvent,
        device: &str,
        cal: &crate::rig::Calibration,
        seq: u64,
    ) -> String {
        let e = ParamsEnvelope {
            schema: PARAMS_SCHEMA.into(),
            site: self.settings.site.clone(),
            rig: self.settings.rig.clone(),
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

struct Inputs {
    status: watch::Receiver<StatusMsg>,
    params: watch::Receiver<Option<String>>,
    state: watch::Receiver<Option<String>>,
    events: mpsc::Receiver<String>,
    stop: oneshot::Receiver<()>,
}

async fn run(
    s: Settings,
    client: AsyncClient,
    eventloop: EventLoop,
    mut inp: Inputs,
    metrics: MqttMetrics,
) {
    // The session number, bumped on every CONNACK; `None` while disconnected.
    let (link_tx, mut link) = watch::channel(None);
    let pump = tokio::spawn(pump(eventloop, link_tx, metrics.clone(), s.reconnect_max));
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
                // A new session: everything retained, again.
                let status = fresh(&inp.status.borrow_and_update());
                let params = inp.params.borrow_and_update().clone();
                let state = inp.state.borrow_and_update().clone();
                publish(&client, &s.topics.status, true, status, &metrics).await;
                if let Some(p) = params {
                    publish(&client, &s.topics.params, true, p, &metrics).await;
                }
                if let Some(st) = state {
                    publish(&client, &s.topics.state, true, st, &metrics).await;
                }
                continue;
            }
            Some(_) => {}
        }
        tokio::select! {
            biased;
            _ = &mut inp.stop => break,
            r = link.changed() => if r.is_err() { break },
            Ok(()) = inp.status.changed() => {
                let p = fresh(&inp.status.borrow_and_update());
                publish(&client, &s.topics.status, true, p, &metrics).await;
            }
            Ok(()) = inp.params.changed() => {
                let latest = inp.params.borrow_and_update().clone();
                if let Some(p) = latest {
                    publish(&client, &s.topics.params, true, p, &metrics).await;
                }
            }
            Ok(()) = inp.state.changed() => {
                let latest = inp.state.borrow_and_update().clone();
                if let Some(p) = latest {
                    publish(&client, &s.topics.state, true, p, &metrics).await;
                }
            }
            Some(e) = inp.events.recv() => {
                publish(&client, &s.topics.events, false, e, &metrics).await;
            }
        }
    }
    // Shutdown (or the pump ended).
    if link.borrow().is_some() {
        let off = StatusMsg::offline(&s.site, &s.rig, "shutdown", true).to_json();
        publish(&client, &s.topics.status, true, off, &metrics).await;
        let _ = client.disconnect().await;
        let _ = pump.await;
    } else {
        pump.abort();
    }
    metrics.connected.set(0);
}

/// The status as of now: its `ts` says when this session (re)published it.
fn fresh(s: &StatusMsg) -> String {
    let mut s = s.clone();
    s.ts = Some(utc_ms(SystemTime::now()));
    s.to_json()
}

async fn publish(c: &AsyncClient, topic: &str, retain: bool, payload: String, m: &MqttMetrics) {
    if c.publish(topic, QoS::AtLeastOnce, retain, payload.into_bytes())
        .await
        .is_ok()
    {
        m.published.inc();
        m.last_publish_s.set(
            SystemTime::now()
                .duration_since(SystemTime::UNIX_EPOCH)
                .map(|d| d.as_secs_f64())
                .unwrap_or(0.0),
        );
    }
}

/// Drives the connection: reconnects with backoff, tells the feeder when a session starts or
/// ends, and ends after the shutdown's DISCONNECT is written.
async fn pump(
    mut el: EventLoop,
    link: watch::Sender<Option<u64>>,
    m: MqttMetrics,
    reconnect_max: Duration,
) {
    let mut generation = 0u64;
    let mut backoff = RECONNECT_FIRST;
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
                backoff = RECONNECT_FIRST;
                failing_since = None;
                let _ = link.send(Some(generation));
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
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(reconnect_max);
            }
        }
    }
}
