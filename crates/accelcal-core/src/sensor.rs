//! Is the stream an accelerometer's? A fact about the samples, decided here so that every
//! shell says the same thing about the same bytes.
//!
//! At rest an accelerometer reads gravity, and its still reading turns with the device: holds
//! in different orientations read differently, by up to twice g. A rate sensor (a gyroscope)
//! reads its zero rate — "near 0", or its bias in raw counts — whatever the orientation, and
//! only moves *while* the device turns. So a stream whose still holds all read the same while
//! the readings between them swing far is a gyroscope's (an IMU log's other triad, a wrong
//! column map), and a fit on it can only be refused for too few orientations — which would send
//! the user to turn the device more, in vain. [`RateSensorEvidence`] carries the numbers.

/// Per-axis extent of every reading the detector saw, and the spread of the still holds' means:
/// O(1) memory, updated per frame and per hold.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SensorSigns {
    min: [f64; 3],
    max: [f64; 3],
    frames: u64,
    first_hold: Option<[f64; 3]>,
    /// Largest distance of a hold's mean from the first hold's.
    hold_spread: f64,
    holds: u64,
}

/// Holds needed before the check says anything: one or two holds in one orientation are just a
/// short log.
pub const MIN_HOLDS: u64 = 3;
/// Holds whose means agree within this fraction of the swing between them "read the same".
/// An accelerometer turned between holds moves its still reading by a good part of the swing
/// (the xsens accelerometer log: about the whole of it); the xsens gyroscope log's holds agree
/// to about a hundredth.
pub const SAME_FRACTION: f64 = 0.05;

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

impl SensorSigns {
    /// A reading that reached the stillness detector.
    pub fn frame(&mut self, raw: [f64; 3]) {
        if !raw.iter().all(|v| v.is_finite()) {
            return;
        }
        if self.frames == 0 {
            self.min = raw;
            self.max = raw;
        } else {
            for i in 0..3 {
                self.min[i] = self.min[i].min(raw[i]);
                self.max[i] = self.max[i].max(raw[i]);
            }
        }
        self.frames += 1;
    }

    /// The mean of a hold that became a pose (added or merged).
    pub fn hold(&mut self, mean: [f64; 3]) {
        self.holds += 1;
        match self.first_hold {
            None => self.first_hold = Some(mean),
            Some(f) => self.hold_spread = self.hold_spread.max(dist(f, mean)),
        }
    }

    /// How far the readings range: the diagonal of their per-axis extent (raw units).
    pub fn swing(&self) -> f64 {
        if self.frames == 0 {
            0.0
        } else {
            dist(self.max, self.min)
        }
    }

    /// The evidence that this is not an accelerometer, if the holds show it.
    pub fn rate_sensor(&self) -> Option<RateSensorEvidence> {
        let swing = self.swing();
        (self.holds >= MIN_HOLDS
            && swing > 0.0
            && self.hold_spread.is_finite()
            && self.hold_spread <= SAME_FRACTION * swing)
            .then_some(RateSensorEvidence {
                holds: self.holds,
                hold_spread: self.hold_spread,
                swing,
            })
    }
}

/// Still holds that all read the same while the readings swing far between them.
#[derive(Debug, Clone, PartialEq)]
pub struct RateSensorEvidence {
    /// Holds seen.
    pub holds: u64,
    /// Largest distance between a hold's mean and the first hold's (raw units).
    pub hold_spread: f64,
    /// Diagonal of the readings' per-axis extent (raw units).
    pub swing: f64,
}

impl std::fmt::Display for RateSensorEvidence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "looks like a gyroscope: near 0 at rest — its {} still holds all read the same \
             (within {}, {:.2} % of the swing of {} between them), where an accelerometer's \
             reading at rest turns with the device; give the accelerometer's log",
            self.holds,
            sig(self.hold_spread),
            100.0 * self.hold_spread / self.swing,
            sig(self.swing)
        )
    }
}

/// Three significant digits, as a plain number.
fn sig(v: f64) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let p = 10f64.powi(2 - v.abs().log10().floor() as i32);
    (v * p).round() / p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensor_a_rate_sensor_holds_one_reading_an_accelerometer_does_not() {
        // A gyroscope in counts: rest at its bias, swings of thousands while turned.
        let mut g = SensorSigns::default();
        for k in 0..5 {
            let bias = [32786.0 + k as f64, 32429.0, 32499.0 - k as f64];
            for _ in 0..100 {
                g.frame(bias);
            }
            g.hold(bias);
            g.frame([32786.0 + 5000.0, 32429.0 - 3000.0, 32499.0]);
            g.frame([32786.0 - 4000.0, 32429.0 + 2000.0, 32499.0 + 6000.0]);
        }
        let e = g.rate_sensor().expect("a rate sensor");
        assert_eq!(e.holds, 5);
        assert!(e.hold_spread < 10.0 && e.swing > 10_000.0, "{e:?}");
        let msg = e.to_string();
        assert!(
            msg.starts_with("looks like a gyroscope: near 0 at rest"),
            "{msg}"
        );
        // An accelerometer turned between the same number of holds.
        let mut a = SensorSigns::default();
        for d in [
            [0.0, 0.0, 9.8],
            [9.8, 0.0, 0.0],
            [0.0, -9.8, 0.0],
            [0.0, 0.0, -9.8],
        ] {
            a.frame(d);
            a.hold(d);
        }
        assert_eq!(a.rate_sensor(), None);
        // Two holds are not enough to say, whatever they read.
        let mut short = SensorSigns::default();
        short.frame([0.0; 3]);
        short.frame([100.0; 3]);
        short.hold([1.0; 3]);
        short.hold([1.0; 3]);
        assert_eq!(short.rate_sensor(), None);
        assert_eq!(sig(31234.5), 31200.0);
        assert_eq!(sig(0.012345), 0.0123);
    }
}
