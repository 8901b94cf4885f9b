//! A lightweight rig for the lab's test and load run: its own MQTT connection (`rumqttc`, a
//! fixed client id, a Last Will), publishing what a real rig publishes on every
//! (re)connection — its retained status and its latest parameters envelope, QoS 1 — and
//! staying connected until told to stop, as a daemon does. A broker that dies and comes back
//! gets the envelope again, as from a real rig: nothing acknowledged by a broker that then
//! lost it is lost for the lab.

use accelcal::mqtt::message::{ParamsEnvelope, StatusMsg, PARAMS_SCHEMA};
use accelcal::params_doc::ParamsDoc;
use accelcal::timestamp::utc_ms;
use rumqttc::{AsyncClient, Event, LastWill, MqttOptions, Packet, QoS};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime};

/// One rig: where it publishes and what.
#[derive(Clone)]
pub struct LabRig {
    pub site: String,
    pub rig: String,
    pub port: u16,
    /// The calibration's key (unique per calibration, as a real rig's).
    pub key: String,
    pub doc: ParamsDoc,
    /// Before the first connection.
    pub delay: Duration,
}

/// When each key was first published.
pub type Published = Arc<Mutex<HashMap<String, Instant>>>;

impl LabRig {
    pub fn new(site: &str, i: usize, port: u16, doc: &ParamsDoc, delay: Duration) -> LabRig {
        let rig = format!("rig-{i:04}");
        let device = format!("U-{site}-{i:04}");
        LabRig {
            site: site.into(),
            key: format!("{device}@2026-12-20T10:00:00Z#{site}{i:04}"),
            rig,
            port,
            doc: ParamsDoc {
                device: Some(device),
                ..doc.clone()
            },
            delay,
        }
    }

    fn device(&self) -> String {
        self.doc.device.clone().unwrap_or_default()
    }

    /// The parameters envelope it publishes (retained, QoS 1).
    pub fn envelope(&self) -> String {
        let e = ParamsEnvelope {
            schema: PARAMS_SCHEMA.into(),
            site: self.site.clone(),
            rig: self.rig.clone(),
            device: self.device(),
            key: self.key.clone(),
            started_utc: "2026-12-20T10:00:00Z".into(),
            seq: 1,
            ts: utc_ms(SystemTime::now()),
            state: "converged".into(),
            reduced_chi2: Some(1.0),
            worst_sigma_ratio: Some(0.4),
            params: self.doc.clone(),
        };
        serde_json::to_string(&e).unwrap_or_default()
    }

    /// Connect after `delay`, publish on every connection, until `stop` says so.
    pub async fn run(self, published: Published, mut stop: tokio::sync::watch::Receiver<bool>) {
        tokio::select! {
            _ = tokio::time::sleep(self.delay) => {}
            _ = stop.wait_for(|s| *s) => return,
        }
        let prefix = format!("accelcal/v1/{}/{}", self.site, self.rig);
        let mut o = MqttOptions::new(
            format!("lab-{}-{}", self.site, self.rig),
            "127.0.0.1",
            self.port,
        );
        o.set_max_packet_size(256 * 1024, 256 * 1024);
        o.set_keep_alive(Duration::from_secs(30));
        o.set_last_will(LastWill::new(
            format!("{prefix}/status"),
            StatusMsg::offline(&self.site, &self.rig, "connection lost", false).to_json(),
            QoS::AtLeastOnce,
            true,
        ));
        let (client, mut el) = AsyncClient::new(o, 16);
        loop {
            let ev = tokio::select! {
                ev = el.poll() => ev,
                _ = stop.wait_for(|s| *s) => break,
            };
            match ev {
                Ok(Event::Incoming(Packet::ConnAck(_))) => {
                    let status = StatusMsg::online(&self.site, &self.rig, &self.device());
                    let c = client.clone();
                    let (st, env) = (status.to_json(), self.envelope());
                    let (params_topic, status_topic) =
                        (format!("{prefix}/params"), format!("{prefix}/status"));
                    published
                        .lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .entry(self.key.clone())
                        .or_insert_with(Instant::now);
                    // From a task: the request channel is drained by this loop's poll.
                    tokio::spawn(async move {
                        let _ = c.publish(status_topic, QoS::AtLeastOnce, true, st).await;
                        let _ = c.publish(params_topic, QoS::AtLeastOnce, true, env).await;
                    });
                }
                Ok(_) => {}
                // The broker is away: rumqttc connects again on the next poll.
                Err(_) => tokio::time::sleep(Duration::from_millis(200)).await,
            }
        }
        let _ = client.disconnect().await;
        let _ = tokio::time::timeout(Duration::from_secs(2), async {
            while let Ok(ev) = el.poll().await {
                if matches!(ev, Event::Outgoing(rumqttc::Outgoing::Disconnect)) {
                    break;
                }
            }
        })
        .await;
    }
}
