//! Which calibration a published version belongs to: the unit, the archive key that names the
//! calibration in every sink (outbox, archive row, MQTT envelope) and when it started. The rig
//! starts one per unit and keeps it across restarts; the sinks only read it.

use serde::{Deserialize, Serialize};
use std::time::SystemTime;

/// The calibration in progress, as saved in `<state>.rig.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    pub device: String,
    /// The archive key: the device, the start and a nonce, unique per calibration.
    pub key: String,
    pub started_utc: String,
    /// Where the identity came from, in words (`usb serial, /dev/serial/by-id/…`).
    #[serde(default)]
    pub context: String,
    /// Units the core told apart on this link without an identity, this one included: names
    /// them (`<link>#<start>.<n>`).
    #[serde(default)]
    pub unnamed: u32,
}

impl Calibration {
    /// A new calibration of `device`, started now, with a fresh archive key.
    pub fn new(device: &str, context: &str) -> Calibration {
        let now = SystemTime::now();
        let started_utc = crate::timestamp::utc(now);
        let nonce = now
            .duration_since(SystemTime::UNIX_EPOCH)
            .map(|d| d.subsec_nanos())
            .unwrap_or(0)
            ^ std::process::id().rotate_left(16);
        Calibration {
            device: device.into(),
            key: format!("{device}@{started_utc}#{nonce:08x}"),
            started_utc,
            context: context.into(),
            unnamed: 0,
        }
    }
}
