//! The payloads on the broker: the rig's status (with its Last Will) and the parameters
//! envelope. The state and event lines are the socket's own ([`crate::publish::envelope`]). JSON, like the socket's lines;
//! readers ignore keys they do not know.

use crate::params_doc::ParamsDoc;
use serde::{Deserialize, Serialize};
use std::time::SystemTime;

pub const STATUS_SCHEMA: &str = "accelcal.fleet.status/1";
pub const PARAMS_SCHEMA: &str = "accelcal.fleet.params/1";

/// `<prefix>/status`, retained: is the rig's daemon there, and with which unit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusMsg {
    #[serde(default)]
    pub schema: Option<String>,
    pub online: bool,
    /// Why it is offline: `shutdown`, or the will's `connection lost`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub site: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rig: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub device: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub version: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ts: Option<String>,
    /// The publishing daemon's MQTT client id, unique per rig instance
    /// ([`crate::mqtt::publisher::Settings`]): a second daemon whose names clean up to the
    /// same topics sees a live status with another owner and refuses to publish there.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub owner: Option<String>,
    /// The host the owner runs on, for the refusal's message.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub host: Option<String>,
}

impl StatusMsg {
    /// The same message, naming the daemon that publishes it.
    pub fn owned_by(mut self, client_id: &str, host: &str) -> StatusMsg {
        self.owner = Some(client_id.into());
        self.host = Some(host.into());
        self
    }

    pub fn online(site: &str, rig: &str, device: &str) -> StatusMsg {
        StatusMsg {
            schema: Some(STATUS_SCHEMA.into()),
            online: true,
            reason: None,
            site: Some(site.into()),
            rig: Some(rig.into()),
            device: Some(device.into()),
            version: Some(env!("CARGO_PKG_VERSION").into()),
            ts: Some(utc_ms(SystemTime::now())),
            owner: None,
            host: None,
        }
    }

    /// Offline with a reason. The will is fixed at connect time, so it has no time stamp.
    pub fn offline(site: &str, rig: &str, reason: &str, ts: bool) -> StatusMsg {
        StatusMsg {
            schema: Some(STATUS_SCHEMA.into()),
            online: false,
            reason: Some(reason.into()),
            site: Some(site.into()),
            rig: Some(rig.into()),
            device: None,
            version: None,
            ts: ts.then(|| utc_ms(SystemTime::now())),
            owner: None,
            host: None,
        }
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }
}

/// `<prefix>/params`, retained: one calibration's latest document and which calibration it
/// is. `key` is the archive's key, so a collector writing it twice updates one row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParamsEnvelope {
    pub schema: String,
    pub site: String,
    pub rig: String,
    pub device: String,
    /// `<device>@<started_utc>#<nonce>`: unique per calibration.
    pub key: String,
    pub started_utc: String,
    /// The publisher's message number (per run).
    pub seq: u64,
    /// When it was published (UTC, milliseconds).
    pub ts: String,
    /// `calibrating` or `converged`.
    pub state: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reduced_chi2: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub worst_sigma_ratio: Option<f64>,
    pub params: ParamsDoc,
}

impl ParamsEnvelope {
    /// Parse and check (`schema`, the document's model); the error is one line.
    pub fn from_slice(b: &[u8]) -> Result<ParamsEnvelope, String> {
        let e: ParamsEnvelope = serde_json::from_slice(b).map_err(|e| e.to_string())?;
        if e.schema != PARAMS_SCHEMA {
            return Err(format!("schema `{}`, expected {PARAMS_SCHEMA}", e.schema));
        }
        if e.key.is_empty() || e.device.is_empty() {
            return Err("empty key or device".into());
        }
        let params = e.params.checked("params").map_err(|e| e.to_string())?;
        Ok(ParamsEnvelope { params, ..e })
    }
}

use crate::timestamp::utc_ms;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mqtt_params_envelope_round_trips() {
        let e = ParamsEnvelope {
            schema: PARAMS_SCHEMA.into(),
            site: "lab".into(),
            rig: "r1".into(),
            device: "U-1".into(),
            key: "U-1@t#1".into(),
            started_utc: "2026-12-15T09:00:00Z".into(),
            seq: 1,
            ts: utc_ms(SystemTime::now()),
            state: "converged".into(),
            reduced_chi2: Some(1.1),
            worst_sigma_ratio: None,
            params: ParamsDoc::default(),
        };
        let j = serde_json::to_vec(&e).expect("ser");
        assert_eq!(ParamsEnvelope::from_slice(&j).expect("parse"), e);
        assert!(ParamsEnvelope::from_slice(b"{}").is_err());
        let mut bad = e.clone();
        bad.schema = "x".into();
        let j = serde_json::to_vec(&bad).expect("ser");
        assert!(ParamsEnvelope::from_slice(&j)
            .unwrap_err()
            .contains("schema"));
    }
}
