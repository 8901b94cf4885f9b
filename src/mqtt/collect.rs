//! `accelcal collect`: every rig's calibrations from the broker into one archive.
//!
//! A persistent MQTT 5 session (`clean_start = false`, a session that outlives the
//! connection, a fixed client id) with QoS 1: while the collector is down — a restart, an
//! upgrade — the broker keeps what the rigs publish for it, and delivers it when it is back.
//!
//! Nothing is acknowledged before it is stored. The messages go, in the order they arrived,
//! to a thread of their own that owns the archive: it commits what has queued up in one
//! transaction (one fsync for a burst, so a slow disk does not serialise the lab), and only
//! then are those messages acknowledged, in order. A failed commit (a full disk, a locked file)
//! is retried with [`Backoff`] and acknowledged when it lands; a crash in between means a
//! redelivery, never a loss. A redelivery (or the retained copy every new subscription gets)
//! is harmless: rows are keyed by the calibration's key, and writing one again updates it.
//!
//! Several collectors can share the work (`--share-group`): each subscribes through the MQTT 5
//! shared subscription `$share/<group>/accelcal/v1/…`, so the broker hands every message to
//! one of them. Each keeps its own persistent session (its own `--client-id`): a collector
//! that dies keeps what the broker had sent it, unacknowledged, in its session, and gets it
//! again when it is back. A message that two collectors both store (a redelivery after a
//! failover, the same retained document) is still one row: the upsert key.
//!
//! The size limit is the broker's to enforce: the CONNECT carries a Maximum Packet Size of
//! [`MAX_MESSAGE_BYTES`], and an MQTT 5 broker must not send this client anything larger —
//! it drops such a message for us instead (QoS 0, 1 and retained alike). Under MQTT 3.1.1 the
//! client could only refuse it after the broker sent it, which closes the connection, and the
//! broker redelivers it at the next one: a loop that stopped the lab's archive.

use super::message::{ParamsEnvelope, StatusMsg};
use super::topic::{fleet_filter, split};
use super::MAX_MESSAGE_BYTES;
use crate::archive::{Archive, Location, Record};
use crate::backoff::Backoff;
use rumqttc::v5::mqttbytes::v5::{Packet, Publish};
use rumqttc::v5::mqttbytes::QoS;
use rumqttc::v5::{AsyncClient, Event, MqttOptions};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc;

/// At most this many messages are committed in one transaction.
const BATCH_MAX: usize = 64;
/// QoS 1 messages the broker may have in flight towards us before our acknowledgements: with
/// the store thread's queue, what bounds the collector's memory whatever the lab sends.
const RECEIVE_MAXIMUM: u16 = 256;
/// How long the broker keeps the session (and queues for it) while the collector is away.
const SESSION_EXPIRY_S: u32 = 7 * 24 * 3600;
/// The first wait after a failed commit; doubled up to the connection's `reconnect_max`.
const STORE_RETRY_FIRST: Duration = Duration::from_millis(100);

#[derive(Debug, Clone)]
pub struct Options {
    pub broker: crate::config::mqtt::BrokerUrl,
    pub archive: Location,
    /// Subscribe through `$share/<group>/…`: the broker shares the messages among the
    /// collectors of the group.
    pub share_group: Option<String>,
    /// Fixed: the broker keeps the session under this name.
    pub client_id: String,
    pub credentials: Option<(String, String)>,
    pub reconnect_max: Duration,
}

/// What a run did, for the log at the end.
#[derive(Debug, Default, Clone, Copy)]
pub struct Counts {
    pub messages: u64,
    pub archived: u64,
    pub rejected: u64,
    /// Transactions committed (each one or more messages).
    pub commits: u64,
}

/// Collects until `stop`: the archive opened on its own thread, then every message from the
/// broker handed to it; at the end what was committed is acknowledged and the session kept.
pub async fn run(
    o: Options,
    mut stop: impl std::future::Future<Output = ()> + Unpin,
) -> anyhow::Result<Counts> {
    let (client, mut el) = AsyncClient::new(session_options(&o), 256);
    let (ack_tx, acker) = spawn_acker(&client);
    let stopping = Arc::new(AtomicBool::new(false));
    let (store_tx, store_rx) = mpsc::channel::<Publish>(RECEIVE_MAXIMUM as usize);
    let (store, opened_rx) = spawn_store(&o, store_rx, ack_tx, stopping.clone())?;
    match opened_rx.await {
        Ok(Ok(())) => {}
        Ok(Err(e)) if e.contains("; check ") => anyhow::bail!("archive {e}"),
        Ok(Err(e)) => anyhow::bail!(
            "archive {e}; check that the archive is reachable and writable, then start again"
        ),
        Err(_) => anyhow::bail!("the archive thread ended before opening the archive"),
    }
    tracing::info!(
        broker = %format!("{}:{}", o.broker.host, o.broker.port),
        client_id = %o.client_id,
        archive = %o.archive,
        share_group = o.share_group.as_deref().unwrap_or(""),
        max_message_bytes = MAX_MESSAGE_BYTES,
        "collecting"
    );
    let messages = receive(&o, &client, &mut el, &store_tx, &mut stop).await?;
    stopping.store(true, Ordering::Relaxed);
    drop(store_tx);
    let counts = tokio::task::spawn_blocking(move || store.join())
        .await
        .ok()
        .and_then(Result::ok)
        .unwrap_or_default();
    let _ = tokio::time::timeout(Duration::from_secs(1), acker).await;
    // A clean disconnect keeps the session (session expiry): the broker queues for us.
    let _ = client.disconnect().await;
    let _ = tokio::time::timeout(Duration::from_secs(2), async {
        while let Ok(ev) = el.poll().await {
            if matches!(ev, Event::Outgoing(rumqttc::Outgoing::Disconnect)) {
                break;
            }
        }
    })
    .await;
    let counts = Counts { messages, ..counts };
    tracing::info!(
        messages = counts.messages,
        archived = counts.archived,
        rejected = counts.rejected,
        commits = counts.commits,
        "stopped"
    );
    Ok(counts)
}

/// The persistent session's CONNECT: a fixed client id, no clean start, manual
/// acknowledgements, and the size and in-flight limits the broker must respect.
fn session_options(o: &Options) -> MqttOptions {
    let mut mo = MqttOptions::new(&o.client_id, &o.broker.host, o.broker.port);
    mo.set_clean_start(false);
    mo.set_session_expiry_interval(Some(SESSION_EXPIRY_S));
    mo.set_manual_acks(true);
    mo.set_keep_alive(Duration::from_secs(30));
    mo.set_max_packet_size(Some(MAX_MESSAGE_BYTES as u32));
    mo.set_receive_maximum(Some(RECEIVE_MAXIMUM));
    if let Some((u, p)) = &o.credentials {
        mo.set_credentials(u, p);
    }
    #[cfg(feature = "mqtt-tls")]
    if o.broker.tls {
        mo.set_transport(rumqttc::Transport::tls_with_default_config());
    }
    mo
}

/// Acknowledgements go through the client's request channel, which only the event loop
/// drains: awaited in the receiving loop, a burst that fills the channel would deadlock it. A
/// task of their own sends them in order while the loop keeps polling.
fn spawn_acker(
    client: &AsyncClient,
) -> (mpsc::UnboundedSender<Publish>, tokio::task::JoinHandle<()>) {
    let (ack_tx, mut ack_rx) = mpsc::unbounded_channel::<Publish>();
    let client = client.clone();
    let acker = tokio::spawn(async move {
        while let Some(p) = ack_rx.recv().await {
            if client.ack(&p).await.is_err() {
                return;
            }
        }
    });
    (ack_tx, acker)
}

/// Whether the store thread opened the archive: `Err` with why not.
type Opened = tokio::sync::oneshot::Receiver<Result<(), String>>;

/// The archive is opened on its own thread and stays there: a PostgreSQL client blocks on its
/// calls, which must not happen on this runtime's thread. The receiver says whether it opened.
fn spawn_store(
    o: &Options,
    store_rx: mpsc::Receiver<Publish>,
    ack_tx: mpsc::UnboundedSender<Publish>,
    stopping: Arc<AtomicBool>,
) -> std::io::Result<(std::thread::JoinHandle<Counts>, Opened)> {
    let (opened_tx, opened_rx) = tokio::sync::oneshot::channel::<Result<(), String>>();
    let retry_max = o.reconnect_max;
    let location = o.archive.clone();
    let store = std::thread::Builder::new()
        .name("accelcal-collect-store".into())
        .spawn(move || {
            let archive = match Archive::connect(&location) {
                Ok((a, set_aside)) => {
                    if let Some(note) = set_aside {
                        tracing::warn!("{note}");
                    }
                    let _ = opened_tx.send(Ok(()));
                    a
                }
                Err(e) => {
                    let _ = opened_tx.send(Err(e.to_string()));
                    return Counts::default();
                }
            };
            store_loop(archive, store_rx, ack_tx, stopping, retry_max)
        })?;
    Ok((store, opened_rx))
}

/// Polls the broker connection until `stop`: subscribes again on every CONNACK, hands each
/// message to the store thread, and retries an unreachable broker with backoff. Returns the
/// messages received.
async fn receive<S: std::future::Future<Output = ()> + Unpin>(
    o: &Options,
    client: &AsyncClient,
    el: &mut rumqttc::v5::EventLoop,
    store_tx: &mpsc::Sender<Publish>,
    stop: &mut S,
) -> anyhow::Result<u64> {
    let mut messages = 0u64;
    let mut backoff = Backoff::new(super::publisher::RECONNECT_FIRST, o.reconnect_max);
    let mut failing = false;
    loop {
        let ev = tokio::select! {
            _ = &mut *stop => break,
            ev = el.poll() => ev,
        };
        match ev {
            Ok(Event::Incoming(Packet::ConnAck(c))) => {
                tracing::info!(session_present = c.session_present, "connected");
                backoff.reset();
                failing = false;
                // Again on every connection: a broker that lost its state (no persistence)
                // forgot the session. Existing subscriptions are simply replaced.
                let topics = ["params", "events", "status"].map(|l| {
                    rumqttc::v5::mqttbytes::v5::Filter::new(
                        subscription(o.share_group.as_deref(), l),
                        QoS::AtLeastOnce,
                    )
                });
                client.subscribe_many(topics).await?;
            }
            Ok(Event::Incoming(Packet::Publish(p))) => {
                messages += 1;
                // Blocks only when the store thread is this far behind: back-pressure on the
                // broker, whose queue for our session is where the rest waits.
                if store_tx.send(p).await.is_err() {
                    anyhow::bail!("the archive thread ended");
                }
            }
            Ok(_) => {}
            Err(e) => {
                if !failing {
                    tracing::warn!(error = %e, "broker not reachable; retrying");
                    failing = true;
                }
                tokio::select! {
                    _ = &mut *stop => break,
                    _ = tokio::time::sleep(backoff.next_wait()) => {}
                }
            }
        }
    }
    Ok(messages)
}

/// The archive's thread: takes what has queued up (at most [`BATCH_MAX`]), commits it in one
/// transaction — retried until it lands or the collector stops — then hands the messages to
/// the acknowledger, in arrival order. On a stop, what is not committed is not acknowledged:
/// the broker delivers it again to the next run.
fn store_loop(
    mut archive: Archive,
    mut rx: mpsc::Receiver<Publish>,
    acks: mpsc::UnboundedSender<Publish>,
    stopping: Arc<AtomicBool>,
    retry_max: Duration,
) -> Counts {
    let mut counts = Counts::default();
    let mut online: HashMap<String, bool> = HashMap::new();
    let mut backoff = Backoff::new(STORE_RETRY_FIRST, retry_max);
    while let Some(first) = rx.blocking_recv() {
        let mut batch = vec![first];
        while batch.len() < BATCH_MAX {
            match rx.try_recv() {
                Ok(p) => batch.push(p),
                Err(_) => break,
            }
        }
        // The rows to commit, and for each the message it came from and its state (for the log).
        let mut rows: Vec<Record> = Vec::new();
        let mut from: Vec<(usize, String)> = Vec::new();
        for (i, p) in batch.iter().enumerate() {
            if let Some((r, state)) = record_of(p, &mut counts, &mut online) {
                rows.push(r);
                from.push((i, state));
            }
        }
        if !rows.is_empty() {
            let mut first_failure = true;
            loop {
                match archive.upsert_batch(&rows) {
                    Ok(()) => {
                        if !first_failure {
                            tracing::info!(rows = rows.len(), "archive: stored after retrying");
                        }
                        backoff.reset();
                        break;
                    }
                    Err(err) => {
                        if first_failure {
                            tracing::error!(error = %err, rows = rows.len(), "archive: not stored; retrying, not acknowledged meanwhile");
                            first_failure = false;
                        }
                        if stopping.load(Ordering::Relaxed) {
                            return counts;
                        }
                        std::thread::sleep(backoff.next_wait());
                    }
                }
            }
            counts.commits += 1;
            for ((i, state), r) in from.iter().zip(&rows) {
                counts.archived += 1;
                tracing::info!(
                    site = %site_of(&batch[*i]),
                    rig = %r.rig,
                    device = %r.device,
                    state = %state,
                    poses = r.poses,
                    dup = batch[*i].dup,
                    "archived"
                );
            }
        }
        for p in batch {
            if acks.send(p).is_err() {
                return counts;
            }
        }
    }
    counts
}

/// The filter for `leaf`: every rig's, shared in `group` when there is one.
pub fn subscription(group: Option<&str>, leaf: &str) -> String {
    match group {
        Some(g) => format!("$share/{g}/{}", fleet_filter(leaf)),
        None => fleet_filter(leaf),
    }
}

/// A share group's name: one topic level, no wildcard (MQTT 5, 4.8.2).
pub fn check_share_group(g: &str) -> Result<(), String> {
    if g.is_empty() || g.contains(['/', '+', '#']) || g.chars().any(char::is_control) {
        return Err(format!(
            "`{g}`: a share group is one non-empty name without `/`, `+` or `#` (e.g. `archive`)"
        ));
    }
    Ok(())
}

fn site_of(p: &Publish) -> String {
    let topic = String::from_utf8_lossy(&p.topic);
    split(&topic)
        .map(|(s, _, _)| s.to_string())
        .unwrap_or_default()
}

/// The row a message asks for (a parameters envelope), with its state; `None` for everything
/// else, which is logged here (a rig's status) or counted as rejected (a bad envelope).
fn record_of(
    p: &Publish,
    counts: &mut Counts,
    online: &mut HashMap<String, bool>,
) -> Option<(Record, String)> {
    let topic = String::from_utf8_lossy(&p.topic);
    let (site, rig, leaf) = split(&topic)?;
    match leaf {
        "params" => match ParamsEnvelope::from_slice(&p.payload) {
            Ok(e) => Some((
                Record::from_doc(&e.key, &e.device, &e.rig, &e.started_utc, &e.ts, &e.params),
                e.state,
            )),
            Err(err) => {
                counts.rejected += 1;
                tracing::warn!(topic = %topic, bytes = p.payload.len(), error = %err, "not a parameters envelope; ignored");
                None
            }
        },
        "status" => {
            if let Ok(s) = serde_json::from_slice::<StatusMsg>(&p.payload) {
                let key = format!("{site}/{rig}");
                if online.insert(key.clone(), s.online) != Some(s.online) {
                    tracing::info!(
                        rig = %key,
                        online = s.online,
                        reason = s.reason.as_deref().unwrap_or(""),
                        "rig status"
                    );
                }
            }
            None
        }
        _ => None,
    }
}
