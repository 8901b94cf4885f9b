//! `accelcal collect`: every rig's calibrations from the broker into one archive.
//!
//! A persistent session (`clean_session = false`, a fixed client id) with QoS 1: while the
//! collector is down — a restart, an upgrade — the broker keeps what the rigs publish for it,
//! and delivers it when it is back. Each message is acknowledged only after its row is
//! committed, so a crash in between means a redelivery, never a loss. A redelivery (or the
//! retained copy every new subscription gets) is harmless: rows are keyed by the
//! calibration's key, and writing one again updates that row.

use super::message::{ParamsEnvelope, StatusMsg};
use super::topic::{fleet_filter, split};
use crate::archive::{Archive, Record};
use rumqttc::{AsyncClient, Event, MqttOptions, Packet, QoS};
use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, Clone)]
pub struct Options {
    pub broker: super::config::BrokerUrl,
    pub archive: PathBuf,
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
}

pub async fn run(
    o: Options,
    mut stop: impl std::future::Future<Output = ()> + Unpin,
) -> anyhow::Result<Counts> {
    let mut archive = Archive::open(&o.archive)?;
    let mut mo = MqttOptions::new(&o.client_id, &o.broker.host, o.broker.port);
    mo.set_clean_session(false);
    mo.set_manual_acks(true);
    mo.set_keep_alive(Duration::from_secs(30));
    mo.set_max_packet_size(256 * 1024, 256 * 1024);
    if let Some((u, p)) = &o.credentials {
        mo.set_credentials(u, p);
    }
    #[cfg(feature = "mqtt-tls")]
    if o.broker.tls {
        mo.set_transport(rumqttc::Transport::tls_with_default_config());
    }
    let (client, mut el) = AsyncClient::new(mo, 256);
    // Acknowledgements go through the client's request channel, which only the event loop
    // drains: awaited in the loop below, a burst that fills the channel would deadlock it. A
    // task of their own sends them in order while the loop keeps polling.
    let (ack_tx, mut ack_rx) = tokio::sync::mpsc::unbounded_channel::<rumqttc::Publish>();
    let acker = {
        let client = client.clone();
        tokio::spawn(async move {
            while let Some(p) = ack_rx.recv().await {
                if client.ack(&p).await.is_err() {
                    return;
                }
            }
        })
    };
    tracing::info!(
        broker = %format!("{}:{}", o.broker.host, o.broker.port),
        client_id = %o.client_id,
        archive = %o.archive.display(),
        "collecting"
    );
    let mut counts = Counts::default();
    let mut online: HashMap<String, bool> = HashMap::new();
    let mut backoff = super::publisher::RECONNECT_FIRST;
    let mut failing = false;
    loop {
        let ev = tokio::select! {
            _ = &mut stop => break,
            ev = el.poll() => ev,
        };
        match ev {
            Ok(Event::Incoming(Packet::ConnAck(c))) => {
                tracing::info!(session_present = c.session_present, "connected");
                backoff = super::publisher::RECONNECT_FIRST;
                failing = false;
                // Again on every connection: a broker that lost its state (no persistence)
                // forgot the session. Existing subscriptions are simply replaced.
                let topics = ["params", "events", "status"]
                    .map(|l| rumqttc::SubscribeFilter::new(fleet_filter(l), QoS::AtLeastOnce));
                client.subscribe_many(topics).await?;
            }
            Ok(Event::Incoming(Packet::Publish(p))) => {
                counts.messages += 1;
                handle(&p, &mut archive, &mut counts, &mut online);
                // Only now: the row is committed.
                let _ = ack_tx.send(p);
            }
            Ok(_) => {}
            Err(e) => {
                if !failing {
                    tracing::warn!(error = %e, "broker not reachable; retrying");
                    failing = true;
                }
                tokio::select! {
                    _ = &mut stop => break,
                    _ = tokio::time::sleep(backoff) => {}
                }
                backoff = (backoff * 2).min(o.reconnect_max);
            }
        }
    }
    drop(ack_tx);
    let _ = tokio::time::timeout(Duration::from_secs(1), acker).await;
    // A clean disconnect keeps the session (clean_session = false): the broker queues for us.
    let _ = client.disconnect().await;
    let _ = tokio::time::timeout(Duration::from_secs(2), async {
        while let Ok(ev) = el.poll().await {
            if matches!(ev, Event::Outgoing(rumqttc::Outgoing::Disconnect)) {
                break;
            }
        }
    })
    .await;
    tracing::info!(
        messages = counts.messages,
        archived = counts.archived,
        rejected = counts.rejected,
        "stopped"
    );
    Ok(counts)
}

fn handle(
    p: &rumqttc::Publish,
    archive: &mut Archive,
    counts: &mut Counts,
    online: &mut HashMap<String, bool>,
) {
    let Some((site, rig, leaf)) = split(&p.topic) else {
        return;
    };
    match leaf {
        "params" => match ParamsEnvelope::from_slice(&p.payload) {
            Ok(e) => {
                let r =
                    Record::from_doc(&e.key, &e.device, &e.rig, &e.started_utc, &e.ts, &e.params);
                match archive.upsert(&r) {
                    Ok(id) => {
                        counts.archived += 1;
                        tracing::info!(
                            id,
                            site = %site,
                            rig = %e.rig,
                            device = %e.device,
                            state = %e.state,
                            poses = e.params.poses,
                            dup = p.dup,
                            "archived"
                        );
                    }
                    Err(err) => {
                        // Not acknowledged would loop forever on a full disk; log loudly.
                        counts.rejected += 1;
                        tracing::error!(error = %err, topic = %p.topic, "archive: calibration not recorded");
                    }
                }
            }
            Err(err) => {
                counts.rejected += 1;
                tracing::warn!(topic = %p.topic, error = %err, "not a parameters envelope; ignored");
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
        }
        _ => {}
    }
}
