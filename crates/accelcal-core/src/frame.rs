//! One accelerometer sample as it leaves a decoder.

use serde::{Deserialize, Serialize};

/// A decoded sample. `raw` is in the sensor's own units (counts, g or m/s²) — the
/// calibration maps it to m/s²; nothing upstream of the fit rescales it.
///
/// `t_s` is the time in seconds *from the stream itself* (a timestamp field, or the
/// sample index divided by the nominal rate), never the wall clock, so that a replay
/// of recorded bytes is indistinguishable from the live run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// Stream time of the sample (s).
    pub t_s: f64,
    /// The x, y, z readings in sensor units.
    pub raw: [f64; 3],
    /// Sensor temperature where the wire format carries one (WitMotion does).
    pub temp_c: Option<f64>,
    /// Angular rate (rad/s) where the stream carries a gyroscope (IMU protocols, text logs with
    /// `gx,gy,gz` columns): at rest it is the gyro's bias, which every still hold measures for
    /// free.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gyro_rad_s: Option<[f64; 3]>,
}
