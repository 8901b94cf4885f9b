//! Whether the stream's time reads like a sensor's clock: a `t` column in the wrong unit, or
//! columns that put the time into `x`, decode without a single error and give no pose, with
//! no hint why. This watches every frame the detector sees and names the likely fix.
//!
//! - **Rate**: `(n − 1) / (t_last − t_first)`. Milliseconds read as seconds make a 100 Hz
//!   stream 0.1 Hz (a 3 s hold lasts 3000 "s", every stillness window holds one sample);
//!   seconds read as microseconds make it 10⁸ Hz. Below [`SLOWEST_HZ`] or above
//!   [`FASTEST_HZ`] no accelerometer streams.
//! - **A clock in an axis**: an accelerometer axis rises and falls with its noise, about half of
//!   the steps each way; a time column read as x, y or z rises on every step. More than
//!   [`CLOCK_RISING`] of the steps rising is a clock.

use crate::frame::Frame;

/// Frames before anything is said: a short log's first samples prove nothing.
pub const MIN_FRAMES: u64 = 100;
/// No accelerometer log is sampled slower than this (Hz).
pub const SLOWEST_HZ: f64 = 0.5;
/// Nor faster than this (Hz).
pub const FASTEST_HZ: f64 = 200_000.0;
/// Share of rising steps that makes an axis a clock.
pub const CLOCK_RISING: f64 = 0.99;

/// The clock's evidence so far.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StreamClock {
    frames: u64,
    first_t_s: Option<f64>,
    last_t_s: f64,
    prev: Option<[f64; 3]>,
    first: [f64; 3],
    rising: [u64; 3],
}

impl StreamClock {
    /// One frame as the detector sees it.
    pub fn frame(&mut self, f: &Frame) {
        if !f.t_s.is_finite() || !f.raw.iter().all(|v| v.is_finite()) {
            return;
        }
        self.frames += 1;
        if self.first_t_s.is_none() {
            self.first_t_s = Some(f.t_s);
            self.first = f.raw;
        }
        self.last_t_s = f.t_s;
        if let Some(p) = self.prev {
            for i in 0..3 {
                if f.raw[i] > p[i] {
                    self.rising[i] += 1;
                }
            }
        }
        self.prev = Some(f.raw);
    }

    /// Frames per second of stream time, once there are enough frames to say.
    pub fn rate_hz(&self) -> Option<f64> {
        let t0 = self.first_t_s?;
        let span = self.last_t_s - t0;
        (self.frames >= MIN_FRAMES && span > 0.0).then(|| (self.frames - 1) as f64 / span)
    }

    /// What the time or the columns look like when they look wrong, with the fix.
    pub fn hint(&self) -> Option<String> {
        if self.frames < MIN_FRAMES {
            return None;
        }
        let steps = (self.frames - 1) as f64;
        let last = self.prev.unwrap_or(self.first);
        for (i, axis) in ["x", "y", "z"].iter().enumerate() {
            if self.rising[i] as f64 >= CLOCK_RISING * steps && last[i] > self.first[i] {
                return Some(format!(
                    "{axis} rises on {:.1} % of the samples, like a clock, not an accelerometer \
                     axis: is that column the time? (name it `t` in columns, e.g. \
                     columns = \"t,x,y,z\", or `_` to skip it)",
                    100.0 * self.rising[i] as f64 / steps
                ));
            }
        }
        let rate = self.rate_hz()?;
        if rate < SLOWEST_HZ {
            return Some(format!(
                "the samples are {:.3} s apart ({rate:.4} Hz): no accelerometer streams that \
                 slowly; is t in ms or µs? (time_unit = \"ms\" or \"us\"; `fit --time-unit ms`)",
                1.0 / rate
            ));
        }
        if rate > FASTEST_HZ {
            return Some(format!(
                "the samples are {:.3e} s apart ({rate:.3e} Hz): faster than any accelerometer; \
                 is t in seconds read as ms or µs? (time_unit = \"s\")",
                1.0 / rate
            ));
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(n: usize, dt: f64, x: impl Fn(usize) -> f64) -> StreamClock {
        let mut c = StreamClock::default();
        for i in 0..n {
            c.frame(&Frame {
                t_s: i as f64 * dt,
                raw: [x(i), 0.0, 9.8],
                temp_c: None,
                gyro_rad_s: None,
            });
        }
        c
    }

    /// Noise of an axis at rest, deterministic.
    fn noise(i: usize) -> f64 {
        ((i as f64 * 12.9898).sin() * 43758.5453).fract() * 0.01
    }

    #[test]
    fn a_sensors_clock_says_nothing() {
        assert_eq!(frames(1000, 0.01, noise).hint(), None);
        assert_eq!(
            frames(1000, 0.01, noise).rate_hz().map(|r| r.round()),
            Some(100.0)
        );
        assert_eq!(
            frames(50, 10.0, noise).hint(),
            None,
            "too few frames to say"
        );
    }

    #[test]
    fn milliseconds_read_as_seconds_are_named() {
        let h = frames(1000, 10.0, noise).hint().expect("a hint");
        assert!(h.contains("is t in ms or µs?"), "{h}");
        let h = frames(1000, 1e-8, noise).hint().expect("a hint");
        assert!(h.contains("time_unit = \"s\""), "{h}");
    }

    #[test]
    fn a_time_column_read_as_x_is_named() {
        let h = frames(1000, 0.01, |i| i as f64 * 0.01)
            .hint()
            .expect("a hint");
        assert!(h.starts_with("x rises on 100.0 %"), "{h}");
        // In y: the other axes are noise.
        let mut c = StreamClock::default();
        for i in 0..1000 {
            c.frame(&Frame {
                t_s: i as f64 * 0.01,
                raw: [noise(i), i as f64, 9.8 + noise(i + 7)],
                temp_c: None,
                gyro_rad_s: None,
            });
        }
        let h = c.hint().expect("a hint");
        assert!(h.starts_with("y rises"), "{h}");
    }
}
