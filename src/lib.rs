//! accelcal: calibrate a MEMS accelerometer from a stream of still poses.
pub mod frame;
