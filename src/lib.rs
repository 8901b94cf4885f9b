//! accelcal: calibrate a MEMS accelerometer from a stream of still poses.
pub mod cmd;
pub mod compare;
pub mod frame;
pub mod model;
pub mod params_doc;
pub mod pose;
pub mod simulate;
