//! accelcal: calibrate a MEMS accelerometer from a stream of still poses.
//!
//! The pipeline, in dependency order: [`decode`] (bytes → [`frame::Frame`]s), `still`
//! (frames → still intervals → [`pose::Pose`]s), `poses` (the well-spread set), [`fit`]
//! (poses → [`model::Params`] with σ), `core` (all of it as one synchronous state machine:
//! bytes in, events out). The shells — the daemon, the guided session, `fit` on a log, the
//! simulator — only move bytes and events.
pub mod cmd;
pub mod decode;
pub mod detect;
pub mod export;
pub mod fit;
pub mod frame;
pub mod model;
pub mod params_doc;
pub mod pose;
pub mod report;
