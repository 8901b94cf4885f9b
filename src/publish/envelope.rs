//! The event protocol's envelope, the only place a wire line is built.
//!
//! The core's events carry stream time (`t_s`), which restarts with the stream; a consumer
//! that logs or joins the stream needs an order and a clock that do not depend on the device.
//! So every line gets, here and nowhere else, `seq` (one counter per process, +1 per line,
//! never reset, shared by every sink: the socket and the broker see the same number for the
//! same event), `ts` (UTC wall clock, RFC 3339 with milliseconds), the unit it is about
//! (`device`, and `unit_key`, the calibration's archive key, where one exists) and the rig.
//! The line is a serde value ([`Published`]), never a patched string. Every connection starts
//! with a `hello` naming the protocol version (as gpsd's `VERSION`). The schema is
//! `docs/schema/events.json`; a test validates every kind of line against it.

use crate::pipeline::Event;
use crate::pipeline::Suggestion;
use crate::timestamp::utc_ms;
use serde::Serialize;
use std::time::SystemTime;

/// The protocol's name and major version: a consumer accepts `accelcal.events/1` and ignores
/// keys it does not know; a change that breaks consumers becomes `/2`.
pub const SCHEMA: &str = "accelcal.events/1";

/// Lines the shells add to the core's events (the guided session's request and its end).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum ShellEvent {
    /// The guided session's current request: where the person should turn the device.
    Next {
        /// Up-direction in the sensor frame (unit vector).
        dir: [f64; 3],
        /// In words ("+X up").
        name: String,
        /// Expected information gain (nats).
        gain: f64,
    },
    /// The guided session ended.
    End {
        /// Converged and the parameters saved and verified.
        ok: bool,
        /// `converged`, or why it ended early.
        reason: String,
        /// The parameters file, when saved.
        saved: Option<String>,
        /// Poses in the set at the end.
        poses: usize,
        /// Targets not met.
        unmet: Vec<String>,
        /// Orientations still missing, in words.
        missing_directions: Vec<String>,
    },
}

impl ShellEvent {
    /// The request for a suggestion.
    pub fn next(s: &Suggestion) -> ShellEvent {
        ShellEvent::Next {
            dir: s.dir,
            name: s.name.clone(),
            gain: s.gain,
        }
    }
}

/// What a line carries: a core event or a shell's own.
#[derive(Debug, Clone, Copy, Serialize)]
#[serde(untagged)]
pub enum Line<'a> {
    Core(&'a Event),
    Shell(&'a ShellEvent),
}

/// The broker link as a status shows it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MqttLink {
    pub connected: bool,
    pub dropped_events: u64,
}

/// What the daemon adds to a `status` beyond the core's facts (the core knows nothing of
/// disks, brokers or archives).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct StatusExtras {
    /// Poses in the last state write that reached the disk.
    pub saved_poses: usize,
    /// What is probably wrong (a state file set aside, a state that cannot be written).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub problems: Vec<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mqtt: Option<MqttLink>,
    /// Finished calibrations per durable sink: pending, delivered, last error.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub outbox: Option<crate::publish::outbox::OutboxStatus>,
}

/// One line on the wire: the event with its envelope.
#[derive(Debug, Serialize)]
pub struct Published<'a> {
    #[serde(flatten)]
    pub line: Line<'a>,
    #[serde(flatten)]
    pub extras: Option<&'a StatusExtras>,
    /// The unit the event is about.
    pub device: &'a str,
    /// `[archive] rig`, else the host name.
    pub rig: &'a str,
    /// The calibration's archive key, on a rig.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unit_key: Option<&'a str>,
    pub seq: u64,
    pub ts: String,
}

/// A line built by the [`Stamper`]: its number and its text (no newline).
#[derive(Debug, Clone, PartialEq)]
pub struct Stamped {
    pub seq: u64,
    pub text: String,
}

/// Who an event is about.
#[derive(Debug, Clone, Copy)]
pub struct About<'a> {
    pub device: &'a str,
    pub unit_key: Option<&'a str>,
}

/// Numbers, times and wraps every line of one process.
#[derive(Debug)]
pub struct Stamper {
    next: u64,
    rig: String,
}

impl Stamper {
    /// The first line gets `seq` 1.
    pub fn new(rig: &str) -> Stamper {
        Stamper {
            next: 1,
            rig: rig.to_string(),
        }
    }

    pub fn rig(&self) -> &str {
        &self.rig
    }

    /// The `seq` the next line will get.
    pub fn next_seq(&self) -> u64 {
        self.next
    }

    /// The line for `line`, about `about`, with the daemon's status fields when given.
    pub fn stamp(
        &mut self,
        line: Line<'_>,
        extras: Option<&StatusExtras>,
        about: About<'_>,
        now: SystemTime,
    ) -> Stamped {
        let seq = self.next;
        self.next += 1;
        let p = Published {
            line,
            extras,
            device: about.device,
            rig: &self.rig,
            unit_key: about.unit_key,
            seq,
            ts: utc_ms(now),
        };
        let text = serde_json::to_string(&p).unwrap_or_else(|e| {
            // Every field is a plain value; an error here is a bug, said on the wire.
            format!(
                "{{\"event\":\"warning\",\"t_s\":0,\"what\":\"internal\",\"reason\":{},\
                 \"device\":\"\",\"rig\":\"\",\"seq\":{seq},\"ts\":\"{}\"}}",
                serde_json::to_string(&e.to_string()).unwrap_or_default(),
                utc_ms(now)
            )
        });
        Stamped { seq, text }
    }

    /// A core event about `about`.
    pub fn event(&mut self, e: &Event, extras: Option<&StatusExtras>, about: About<'_>) -> Stamped {
        self.stamp(Line::Core(e), extras, about, SystemTime::now())
    }

    /// A shell event about `about`.
    pub fn shell(&mut self, e: &ShellEvent, about: About<'_>) -> Stamped {
        self.stamp(Line::Shell(e), None, about, SystemTime::now())
    }
}

/// What a `hello` says about the process, the same for every connection until the unit
/// changes.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct HelloInfo {
    /// The unit on the link (`usb:0403:6001:A10K3XYZ`, an identity line's id, `file:…`).
    pub device: String,
    /// The rig's name (`[archive] rig`, else the host name).
    pub rig: String,
}

#[derive(Serialize)]
struct Hello<'a> {
    event: &'static str,
    schema: &'static str,
    version: &'static str,
    device: &'a str,
    rig: &'a str,
    clients: usize,
    next_seq: u64,
    ts: String,
}

/// The first line on every connection. `next_seq` is the `seq` the next event will carry
/// (the latest `status` and `fit` that follow at once keep the numbers they were sent with);
/// `clients` counts the connections served, this one included.
pub fn hello_line(info: &HelloInfo, clients: usize, next_seq: u64, now: SystemTime) -> String {
    serde_json::to_string(&Hello {
        event: "hello",
        schema: SCHEMA,
        version: env!("CARGO_PKG_VERSION"),
        device: &info.device,
        rig: &info.rig,
        clients,
        next_seq,
        ts: utc_ms(now),
    })
    .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn envelope_numbers_every_line_once_and_wraps_it_as_a_value() {
        let t = SystemTime::UNIX_EPOCH + Duration::from_millis(1_797_165_836_042);
        let mut s = Stamper::new("rig \"1\"");
        let still = Event::Still { t_s: 1.5 };
        let about = About {
            device: "U-1",
            unit_key: Some("U-1@k"),
        };
        let a = s.stamp(Line::Core(&still), None, about, t);
        assert_eq!(
            a.text,
            "{\"event\":\"still\",\"t_s\":1.5,\"device\":\"U-1\",\"rig\":\"rig \\\"1\\\"\",\
             \"unit_key\":\"U-1@k\",\"seq\":1,\"ts\":\"2026-12-13T12:43:56.042Z\"}"
        );
        let extras = StatusExtras {
            saved_poses: 3,
            problems: vec!["p".into()],
            ..Default::default()
        };
        let end = ShellEvent::End {
            ok: false,
            reason: "q".into(),
            saved: None,
            poses: 2,
            unmet: vec![],
            missing_directions: vec![],
        };
        let b: serde_json::Value = serde_json::from_str(
            &s.stamp(
                Line::Shell(&end),
                Some(&extras),
                About {
                    device: "U-1",
                    unit_key: None,
                },
                t,
            )
            .text,
        )
        .expect("JSON");
        assert_eq!(b["event"], "end");
        assert_eq!(b["seq"], 2);
        assert_eq!(b["saved_poses"], 3);
        assert!(b.get("unit_key").is_none());
        assert_eq!(s.next_seq(), 3);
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
        assert_eq!(h["schema"], SCHEMA);
        assert_eq!(h["clients"], 2);
    }
}
