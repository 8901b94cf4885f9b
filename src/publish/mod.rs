//! Everything after the core, one way out: every line any shell emits is built here
//! ([`envelope`]), every parameters document is stamped and saved here ([`document`]), and
//! every finished calibration waits in the [`outbox`] until each durable sink (the archive,
//! the broker) has confirmed it.
//!
//! ```text
//! Core events ─► envelope::Stamper (one seq per process) ─► socket hub, MQTT, stdout (--json)
//!            └─► document::stamp/save ─► output.file, units/<device>.json, session, fit, simulate
//!            └─► outbox (fsynced, survives kill -9) ─► archive thread (SQLite), MQTT (PUBACK)
//! ```

pub mod archive_task;
pub mod document;
pub mod envelope;
pub mod outbox;
