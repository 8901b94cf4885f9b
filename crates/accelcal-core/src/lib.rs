//! The calibration core of accelcal: a synchronous, deterministic state machine with no I/O,
//! no clock and no threads — bytes in, events and parameters out. The same bytes give the same
//! parameters whether they come live from a serial port or from a log replayed later, because
//! everything that decides (decoding, stillness, pose selection, the fit) lives here and the
//! shells in the `accelcal` binary only move bytes and format what this crate computed.
//!
//! In dependency order: [`decode`] (bytes → [`frame::Frame`]s), [`still`] (frames → still
//! intervals → [`pose::Pose`]s), [`poses`] (the well-spread set), [`fit`] (poses →
//! [`model::Params`] with σ), [`params_doc`] (the published parameters document) and
//! [`pipeline`] (all of it as one state machine, [`pipeline::Core`]). Facts the shells show
//! beside the calibration are computed here too: [`magnitude`] (`|a| − g` before and after),
//! [`noise`] (noise density and random walk from the holds), [`allan`] (the same figures
//! from the Allan deviation of one long still record), [`timeline`] (what became of each
//! hold, and a bounded `|raw|` trace), [`gyro`] (a gyroscope's bias from the same holds, where
//! the stream carries one).
//!
//! The crate depends on nalgebra, serde, serde_json, thiserror, statrs (quantiles) and
//! mavlink (without its default features: the common.xml message definitions and CRC, no
//! serial port or sockets) only; the workspace test `tests/it/core_boundary.rs` fails if anything
//! that does I/O, time or threads enters its dependency tree or its source.
#![deny(missing_docs)]
// `!(x > lim)` is how this crate says "fails unless a real number above the limit": NaN must
// fail every check, and `x <= lim` would let it through.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Numeric code indexes parallel arrays (parameter k of value, σ, name); iterator chains over
// three zipped arrays read worse than `for k in 0..9`.
#![allow(clippy::needless_range_loop)]
// No product function over 80 lines (`clippy.toml`): a longer one is a few steps that want
// names. Tests are exempt: a scenario reads best as one function.
#![warn(clippy::too_many_lines)]
#![cfg_attr(test, allow(clippy::too_many_lines))]

pub mod accept;
pub mod allan;
pub mod decode;
pub mod fit;
pub mod frame;
pub mod gyro;
pub mod magnitude;
pub mod model;
pub mod noise;
pub mod params_doc;
pub mod pipeline;
pub mod pose;
pub mod poses;
pub mod quantisation;
pub mod sensor;
pub mod still;
pub mod stream_clock;
pub mod thermal;
pub mod timeline;
