//! The daemon's I/O: everything the pure [`crate::pipeline::Core`] must not do.
//!
//! - [`phyphox`]: a phone running phyphox, polled over HTTP;
//! - [`serial`]: the input (port by path or USB identity, a replayed file, stdin) with
//!   disconnect detection and capped-backoff reconnection;
//! - [`atomic`]: replace a file so that a reader or a crash sees the old or the new content;
//! - [`socket`]: the event stream to Unix-socket and TCP clients, never blocked by a slow one;
//! - [`state`]: the persisted pose set;
//! - [`record`]: raw byte recording, rotated by size, on its own thread;
//! - [`limit`]: rate limits for log lines a failure would repeat;
//! - [`link_health`]: a silent port or bytes that never decode, told apart from a still device.
//!
//! The lines the socket carries are built in [`crate::publish::envelope`].

pub mod atomic;
pub mod limit;
pub mod link_health;
pub mod phyphox;
pub mod record;
pub mod serial;
pub mod socket;
pub mod state;
pub mod systemd;
