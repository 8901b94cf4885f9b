//! accelcal: calibrate a MEMS accelerometer from a stream of still poses.
//!
//! The pipeline, in dependency order: [`decode`] (bytes → [`frame::Frame`]s), `still`
//! (frames → still intervals → [`pose::Pose`]s), `poses` (the well-spread set), [`fit`]
//! (poses → [`model::Params`] with σ), `core` (all of it as one synchronous state machine:
//! bytes in, events out). The shells — the daemon, the guided session, `fit` on a log, the
//! simulator — only move bytes and events.
// `!(x > lim)` is how this crate says "fails unless a real number above the limit": NaN must
// fail every check, and `x <= lim` would let it through.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Numeric code indexes parallel arrays (parameter k of value, σ, name); iterator chains over
// three zipped arrays read worse than `for k in 0..9`.
#![allow(clippy::needless_range_loop)]

pub mod cmd;
pub mod compare;
pub mod config;
pub mod daemon;
pub mod decode;
pub mod detect;
pub mod export;
pub mod fit;
pub mod frame;
pub mod io;
pub mod model;
pub mod params_doc;
pub mod pipeline;
pub mod pose;
pub mod poses;
pub mod report;
pub mod session;
pub mod simulate;
pub mod still;
