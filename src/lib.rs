//! accelcal: calibrate a MEMS accelerometer from a stream of still poses.
pub mod decode;
pub mod frame;
