//! accelcal: calibrate a MEMS accelerometer from a stream of still poses.
//!
//! The work is done by the I/O-free core, the `accelcal-core` crate: [`decode`] (bytes →
//! [`frame::Frame`]s), [`still`] (frames → still intervals → [`pose::Pose`]s), [`poses`] (the
//! well-spread set), [`fit`] (poses → [`model::Params`] with σ), [`pipeline`] (all of it as
//! one synchronous state machine: bytes in, events out). This crate holds the shells — the
//! daemon, the guided session, `fit` on a log, replay, the report — which only move bytes and
//! format what the core computed, and [`simulate`] is the simulated device (`accelcal-sim`).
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

/// The core's modules at the paths they have inside the core (`accelcal::still`,
/// `accelcal::pipeline::Core`, …): the shells here (`crate::still`), the binary's tests,
/// benches and examples, and the fuzz targets that need a shell name them so, and one path per
/// module keeps the two crates' code reading alike.
pub use accelcal_core::{
    accept, allan, decode, fit, frame, magnitude, model, noise, params_doc, pipeline, pose, poses,
    quantisation, still, thermal, timeline,
};
/// The simulated device under the name the shells and tests use for it.
pub use accelcal_sim as simulate;

pub mod accept_file;
pub mod archive;
pub mod atomic_file;
pub mod backoff;
pub mod cmd;
pub mod compare;
pub mod config;
pub mod daemon;
pub mod export;
pub mod identity;
pub mod io;
pub mod key_error;
pub mod log_format;
pub mod metrics;
pub mod mqtt;
pub mod noise_report;
pub mod params_file;
pub mod ports;
pub mod publish;
pub mod report;
pub mod rig;
pub mod session;
pub mod stderr_log;
#[doc(hidden)]
pub mod testdata;
pub mod timestamp;
