//! `accelcal fleet`: the rigs on a broker, from their retained topics and live events.

use super::message::{ParamsEnvelope, StatusMsg};
use super::topic::{fleet_filter, split};
use rumqttc::v5::mqttbytes::v5::{Filter, Packet};
use rumqttc::v5::mqttbytes::QoS;
use rumqttc::v5::{AsyncClient, Event, MqttOptions};
use serde::Serialize;
use std::collections::BTreeMap;
use std::time::Duration;

/// One rig as the broker last told it.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RigRow {
    pub site: String,
    pub rig: String,
    pub device: Option<String>,
    pub online: Option<bool>,
    /// Why it is offline (`shutdown`, `connection lost`).
    pub reason: Option<String>,
    /// The calibration's state from the latest status event.
    pub state: Option<String>,
    pub poses: Option<u64>,
    /// When the latest parameters were published.
    pub last_fit: Option<String>,
    pub rms_ms2: Option<f64>,
    /// `pass` or `fail` when the rig has acceptance limits.
    pub verdict: Option<String>,
    /// The last message on the rig's topics that could not be read (`params: …`): shown,
    /// never fatal, so one bad retained document does not hide the rest of the lab.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub problem: Option<String>,
}

#[derive(Debug, Default)]
pub struct Fleet {
    pub rigs: BTreeMap<(String, String), RigRow>,
}

impl Fleet {
    /// Apply one message; true if the table changed.
    pub fn apply(&mut self, topic: &str, payload: &[u8]) -> bool {
        let Some((site, rig, leaf)) = split(topic) else {
            return false;
        };
        let before = self.rigs.get(&(site.to_string(), rig.to_string())).cloned();
        let row = self
            .rigs
            .entry((site.to_string(), rig.to_string()))
            .or_insert_with(|| RigRow {
                site: site.into(),
                rig: rig.into(),
                ..RigRow::default()
            });
        match leaf {
            "status" => match serde_json::from_slice::<StatusMsg>(payload) {
                Err(e) => row.problem = Some(format!("status: {e}")),
                Ok(s) => {
                    row.problem = None;
                    row.online = Some(s.online);
                    row.reason = s.reason;
                    if let Some(r) = s.rig {
                        row.rig = r;
                    }
                    if s.device.is_some() {
                        row.device = s.device;
                    }
                }
            },
            "params" => match ParamsEnvelope::from_slice(payload) {
                Err(e) => row.problem = Some(format!("params: {e}")),
                Ok(e) => {
                    row.problem = None;
                    row.last_fit = Some(e.ts);
                    row.rms_ms2 = e.params.rms_residual;
                    row.verdict = e
                        .params
                        .verdict
                        .as_ref()
                        .map(|v| if v.passed() { "pass" } else { "fail" }.to_string());
                    row.device = Some(e.device);
                }
            },
            "state" | "events" => {
                if let Ok(v) = serde_json::from_slice::<serde_json::Value>(payload) {
                    if v["event"] == "status" {
                        row.state = v["state"].as_str().map(String::from);
                        row.poses = v["poses"].as_u64();
                    } else if let Some(n) = v["poses"].as_u64() {
                        row.poses = Some(n);
                    }
                    if let Some(d) = v["device"].as_str() {
                        row.device = Some(d.to_string());
                    }
                }
            }
            _ => {}
        }
        before.as_ref() != self.rigs.get(&(site.to_string(), rig.to_string()))
    }

    pub fn table(&self) -> String {
        let mut out = format!(
            "{:<24} {:<28} {:<8} {:<12} {:>5}  {:<24} {:>10}  {}\n",
            "RIG", "DEVICE", "ONLINE", "STATE", "POSES", "LAST FIT", "RMS m/s²", "VERDICT"
        );
        for r in self.rigs.values() {
            let online = match (r.online, r.reason.as_deref()) {
                (Some(true), _) => "yes".to_string(),
                (Some(false), Some(why)) => format!("no ({why})"),
                (Some(false), None) => "no".into(),
                (None, _) => "?".into(),
            };
            out.push_str(&format!(
                "{:<24} {:<28} {:<8} {:<12} {:>5}  {:<24} {:>10}  {}\n",
                format!("{}/{}", r.site, r.rig),
                r.device.as_deref().unwrap_or("-"),
                online,
                r.state.as_deref().unwrap_or("-"),
                r.poses.map_or("-".into(), |n| n.to_string()),
                r.last_fit.as_deref().unwrap_or("-"),
                r.rms_ms2.map_or("-".into(), |x| format!("{x:.4}")),
                r.verdict.as_deref().unwrap_or("-"),
            ));
            if let Some(p) = &r.problem {
                out.push_str(&format!("{:<24} ! {p}\n", ""));
            }
        }
        out
    }
}

/// Subscribe (clean session: `fleet` is a viewer, the broker keeps nothing for it) and feed
/// `on_change` the table after every change. Ends when `on_change` returns false or `stop`
/// completes. `quiet`: called with `true` once no message came for that long after the
/// subscription (the retained topics have all arrived).
pub async fn watch(
    broker: &crate::config::mqtt::BrokerUrl,
    credentials: Option<(String, String)>,
    quiet: Duration,
    mut on_change: impl FnMut(&Fleet, bool) -> bool,
    mut stop: impl std::future::Future<Output = ()> + Unpin,
) -> anyhow::Result<Fleet> {
    let id = format!("accelcal-fleet-{}", std::process::id());
    let mut mo = MqttOptions::new(id, &broker.host, broker.port);
    // MQTT 5: the broker drops anything larger for us instead of sending it (see
    // [`super::collect`]); one bad message on a rig's topic cannot stop the view.
    mo.set_max_packet_size(Some(super::MAX_MESSAGE_BYTES as u32));
    if let Some((u, p)) = credentials {
        mo.set_credentials(u, p);
    }
    #[cfg(feature = "mqtt-tls")]
    if broker.tls {
        mo.set_transport(rumqttc::Transport::tls_with_default_config());
    }
    let (client, mut el) = AsyncClient::new(mo, 16);
    let mut fleet = Fleet::default();
    let mut subscribed = false;
    let mut quiet_at: Option<tokio::time::Instant> = None;
    loop {
        let until = quiet_at;
        let ev = tokio::select! {
            _ = &mut stop => break,
            _ = async { match until { Some(t) => tokio::time::sleep_until(t).await, None => std::future::pending().await } } => {
                quiet_at = None;
                if !on_change(&fleet, true) { break; }
                continue;
            }
            ev = el.poll() => ev,
        };
        match ev {
            Ok(Event::Incoming(Packet::ConnAck(_))) => {
                let topics = ["status", "params", "state", "events"]
                    .map(|l| Filter::new(fleet_filter(l), QoS::AtMostOnce));
                client.subscribe_many(topics).await?;
            }
            Ok(Event::Incoming(Packet::SubAck(_))) => {
                subscribed = true;
                quiet_at = Some(tokio::time::Instant::now() + quiet);
            }
            Ok(Event::Incoming(Packet::Publish(p))) => {
                let topic = String::from_utf8_lossy(&p.topic);
                if fleet.apply(&topic, &p.payload) && !on_change(&fleet, false) {
                    break;
                }
                if subscribed && quiet_at.is_some() {
                    quiet_at = Some(tokio::time::Instant::now() + quiet);
                }
            }
            Ok(_) => {}
            Err(e) => {
                anyhow::bail!("{}:{}: {e}", broker.host, broker.port);
            }
        }
    }
    let _ = client.disconnect().await;
    Ok(fleet)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mqtt_fleet_table_follows_messages() {
        let mut f = Fleet::default();
        let s = StatusMsg::online("lab", "r1", "U-1").to_json();
        assert!(f.apply("accelcal/v1/lab/r1/status", s.as_bytes()));
        assert!(
            !f.apply("accelcal/v1/lab/r1/status", s.as_bytes()),
            "no change"
        );
        let st = r#"{"event":"status","state":"calibrating","poses":14,"device":"U-1"}"#;
        assert!(f.apply("accelcal/v1/lab/r1/state", st.as_bytes()));
        let w = StatusMsg::offline("lab", "r1", "connection lost", false).to_json();
        f.apply("accelcal/v1/lab/r1/status", w.as_bytes());
        let r = &f.rigs[&("lab".to_string(), "r1".to_string())];
        assert_eq!(r.online, Some(false));
        assert_eq!(r.device.as_deref(), Some("U-1"));
        assert_eq!(
            (r.state.as_deref(), r.poses),
            (Some("calibrating"), Some(14))
        );
        assert!(f.table().contains("no (connection lost)"));
        assert!(!f.apply("other/topic", b"{}"));
        assert!(f.apply("accelcal/v1/lab/r1/params", b"{not json"));
        let r = &f.rigs[&("lab".to_string(), "r1".to_string())];
        assert!(r
            .problem
            .as_deref()
            .is_some_and(|p| p.starts_with("params: ")));
        assert_eq!(r.device.as_deref(), Some("U-1"), "the rest of the row kept");
        assert!(f.table().contains("! params: "));
    }
}
