//! The lab's view of its rigs on an MQTT 3.1.1 broker (mosquitto, EMQX, RabbitMQ, NATS):
//! each daemon publishes under `accelcal/v1/<site>/<rig>/` (see [`topic`]), a collector
//! (`accelcal collect`) writes every calibration into one archive, `accelcal fleet` shows the
//! rigs live. The broker is never in the pipeline's way: see [`publisher`].

pub mod collect;
pub mod fleet;
pub mod message;
pub mod publisher;
pub mod topic;

/// The largest message a rig publishes or a collector or `fleet` accepts. A parameters
/// envelope is about 2 KiB (a 40-pose document is 1.5 KiB; the README gives the command), so
/// this leaves two orders of magnitude of room while bounding what one message can cost a
/// reader. The collector and
/// `fleet` announce it as their MQTT 5 Maximum Packet Size, so the broker drops anything
/// larger for them instead of sending it.
pub const MAX_MESSAGE_BYTES: usize = 256 * 1024;
pub use publisher::{Publisher, Settings};
