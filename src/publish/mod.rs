//! Everything after the core, one way out: every line any shell emits is built here
//! ([`envelope`]), every parameters document is stamped and saved here ([`document`]), and
//! every finished calibration waits in the [`outbox`] until each durable sink (the archive,
//! the broker) has confirmed it. The event [`socket`] hub, which serves the lines, is here
//! too; the sinks that read the outbox (the archive's task, the MQTT publisher) sit above,
//! and nothing here names them.
//!
//! ```text
//! Core events ─► envelope::Stamper (one seq per process) ─► socket hub, MQTT, stdout (--json)
//!            └─► document::stamp/save ─► output.file, units/<device>.json, session, fit, simulate
//!            └─► outbox (fsynced, survives kill -9) ─► archive::task (SQLite), MQTT (PUBACK)
//! ```

pub mod calibration;
pub mod document;
pub mod envelope;
pub mod outbox;
pub mod socket;
