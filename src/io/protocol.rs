//! The event protocol's envelope: what the shell adds around the core's events.
//!
//! The core's events carry stream time (`t_s`), which restarts with the stream and is not
//! ordered across event kinds; a consumer that logs or joins the stream needs an order and a
//! clock that do not depend on the device. So every line a daemon sends gets `seq` (one counter
//! per daemon process, +1 per line, never reset) and `ts` (UTC wall clock, RFC 3339 with
//! milliseconds) here, in the shell: the core stays clock-free, and the same bytes still give
//! the same events. Every connection starts with a `hello` line naming the protocol version
//! (as gpsd's `VERSION`), so a consumer can refuse a stream it does not understand before it
//! misreads one. The schemas are in `docs/schema/`.

use std::time::SystemTime;

/// The protocol's name and major version: a consumer accepts `accelcal.events/1` and ignores
/// keys it does not know; a change that breaks consumers becomes `/2`.
pub const SCHEMA: &str = "accelcal.events/1";

use crate::timestamp::utc_ms;

/// Adds `seq` and `ts` to event lines, one counter per daemon.
#[derive(Debug)]
pub struct Stamper {
    next: u64,
}

impl Default for Stamper {
    fn default() -> Self {
        Stamper::new()
    }
}

impl Stamper {
    /// The first line gets `seq` 1.
    pub fn new() -> Stamper {
        Stamper { next: 1 }
    }

    /// `{…}` → `{…,"seq":N,"ts":"…"}` (a line that is not an object is returned as it is).
    pub fn stamp(&mut self, mut line: String, now: SystemTime) -> String {
        if !line.ends_with('}') {
            return line;
        }
        line.pop();
        line.push_str(&format!(
            ",\"seq\":{},\"ts\":\"{}\"}}",
            self.next,
            utc_ms(now)
        ));
        self.next += 1;
        line
    }

    /// The `seq` the next line will get.
    pub fn next_seq(&self) -> u64 {
        self.next
    }
}

/// What a `hello` says about the daemon, the same for every connection until the unit changes.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct HelloInfo {
    /// The unit on the link (`usb:0403:6001:A10K3XYZ`, an identity line's id, `file:…`).
    pub device: String,
    /// The rig's name (`[archive] rig`, else the host name).
    pub rig: String,
}

/// The first line on every connection:
/// `{"event":"hello","schema":"accelcal.events/1","version":"0.1.0","device":…,"rig":…,
/// "clients":N,"next_seq":…,"ts":…}`. `next_seq` is the `seq` the next event will carry (the latest
/// `status` and `fit` that follow at once keep the numbers they were sent with); `clients`
/// counts the connections served, this one included.
pub fn hello_line(info: &HelloInfo, clients: usize, next_seq: u64, now: SystemTime) -> String {
    serde_json::json!({
        "event": "hello",
        "schema": SCHEMA,
        "version": env!("CARGO_PKG_VERSION"),
        "device": info.device,
        "rig": info.rig,
        "clients": clients,
        "next_seq": next_seq,
        "ts": utc_ms(now),
    })
    .to_string()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn protocol_stamps_count_up_and_carry_utc_milliseconds() {
        let t = SystemTime::UNIX_EPOCH + Duration::from_millis(1_797_165_836_042);
        assert_eq!(utc_ms(t), "2026-12-13T12:43:56.042Z");
        let mut s = Stamper::new();
        assert_eq!(
            s.stamp("{\"event\":\"still\",\"t_s\":1.5}".into(), t),
            "{\"event\":\"still\",\"t_s\":1.5,\"seq\":1,\"ts\":\"2026-12-13T12:43:56.042Z\"}"
        );
        let second: serde_json::Value =
            serde_json::from_str(&s.stamp("{\"event\":\"moving\"}".into(), t)).expect("JSON");
        assert_eq!(second["seq"], 2);
        assert_eq!(s.next_seq(), 3);
        assert_eq!(s.stamp("not json".into(), t), "not json");
        let h: serde_json::Value = serde_json::from_str(&hello_line(
            &HelloInfo {
                device: "U-1".into(),
                rig: "rig1".into(),
            },
            2,
            3,
            t,
        ))
        .expect("JSON");
        assert_eq!(h["event"], "hello");
        assert_eq!(h["schema"], SCHEMA);
        assert_eq!(h["device"], "U-1");
        assert_eq!(h["clients"], 2);
    }
}
