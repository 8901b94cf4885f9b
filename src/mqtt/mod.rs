//! The lab's view of its rigs on an MQTT 3.1.1 broker (mosquitto, EMQX, RabbitMQ, NATS):
//! each daemon publishes under `accelcal/v1/<site>/<rig>/` (see [`topic`]), a collector
//! (`accelcal collect`) writes every calibration into one archive, `accelcal fleet` shows the
//! rigs live. The broker is never in the pipeline's way: see [`publisher`].

pub mod collect;
pub mod config;
pub mod fleet;
pub mod message;
pub mod publisher;
pub mod topic;

pub use config::MqttConfig;
pub use publisher::{Publisher, Settings};
