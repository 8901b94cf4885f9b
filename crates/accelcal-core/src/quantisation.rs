//! Readings printed with few decimals. A sketch that prints `Serial.print(ax)` (Arduino's
//! default: two decimals) puts every reading on a 0.01 grid. Rounding adds noise of
//! `step/√12` per reading; while that is small beside the sensor's own noise the noise dithers
//! the rounding and a hold's mean keeps its resolution, but once it is comparable the readings
//! of a hold take only a few grid values and the mean is biased by up to half a step — a
//! calibration error no fit can see. [`DecimalGrid`] finds the grid from the decoded values
//! alone; [`quantisation`] compares it with the holds' noise.

use crate::pose::Pose;

/// Grids looked for: 1 (integer counts) down to 10⁻⁴ (four decimals). Finer grids are far below
/// any accelerometer's noise in the units it is printed in.
pub const MAX_DECIMALS: usize = 4;
/// Values needed before a grid is believed: a few readings can sit on a coarse grid by chance.
pub const MIN_VALUES: u64 = 100;
/// The rounding's noise (`step/√12`) at or above this fraction of the holds' noise is said: the
/// rounding then adds at least a quarter to the readings' variance, and the holds' readings
/// spread over only a few grid values.
pub const WARN_RATIO: f64 = 0.5;

/// Which decimal grids every reading so far lies on: O(1) memory, a countdown per frame.
#[derive(Debug, Clone, PartialEq)]
pub struct DecimalGrid {
    /// `on[k]`: every value checked is a multiple of 10⁻ᵏ.
    on: [bool; MAX_DECIMALS + 1],
    /// Readings checked (finite ones).
    values: u64,
    /// Frames passed over before the next is looked at: none for the first [`DENSE_VALUES`]
    /// readings, then [`SPARSE_EVERY`]` − 1` after each; once no grid holds, all of them.
    skip: u64,
}

impl Default for DecimalGrid {
    fn default() -> Self {
        DecimalGrid {
            on: [true; MAX_DECIMALS + 1],
            values: 0,
            skip: 0,
        }
    }
}

/// 10ᵏ for the grids looked for.
const POW10: [f64; MAX_DECIMALS + 1] = [1.0, 10.0, 100.0, 1e3, 1e4];
/// Readings checked one by one; after them one frame in [`SPARSE_EVERY`]. A stream printed
/// with a fixed number of decimals stays on its grid, and one printed at full precision leaves
/// every grid within a few readings, so checking a sample of a long stream decides the same
/// while costing an eighth (the check was 12 % of `fit`'s time on a 10-million-line log). The
/// frames in between cost a countdown, not a look at the reading.
const DENSE_VALUES: u64 = 4096;
const SPARSE_EVERY: u64 = 8;

/// Whether `v` is a multiple of 10⁻ᵏ, as a decimal printed with `k` decimals reads back: the
/// parsed double differs from the exact decimal by far less than the tolerance. The nearest
/// integer comes from a truncating cast (one instruction) rather than `round` (a libm call);
/// beyond 2⁵³ every double is an integer anyway.
fn on_grid(v: f64, k: usize) -> bool {
    let scaled = v * POW10[k];
    if scaled.abs() >= 9.0e15 {
        return true;
    }
    let frac = (scaled - (scaled as i64) as f64).abs();
    frac.min(1.0 - frac) <= 1e-6 * scaled.abs().max(1.0)
}

impl DecimalGrid {
    /// One frame's reading (non-finite values are not readings and are skipped).
    #[inline]
    pub fn frame(&mut self, raw: [f64; 3]) {
        if self.skip > 0 {
            self.skip -= 1;
            return;
        }
        self.check(raw);
    }

    /// The reading against every grid still held.
    fn check(&mut self, raw: [f64; 3]) {
        if !raw.iter().all(|v| v.is_finite()) {
            return;
        }
        self.values += 1;
        for v in raw {
            for k in 0..=MAX_DECIMALS {
                if self.on[k] && !on_grid(v, k) {
                    self.on[k] = false;
                }
            }
        }
        // Once no grid holds (any stream of full-precision doubles, after a few frames) there
        // is nothing left to look for.
        if !self.on.iter().any(|&o| o) {
            self.skip = u64::MAX;
        } else if self.values >= DENSE_VALUES {
            self.skip = SPARSE_EVERY - 1;
        }
    }

    /// The coarsest grid every reading lies on (`1`, `0.1`, … `0.0001`), once there are
    /// [`MIN_VALUES`] readings; `None` for readings finer than four decimals.
    pub fn step(&self) -> Option<f64> {
        if self.values < MIN_VALUES {
            return None;
        }
        let k = (0..=MAX_DECIMALS).find(|&k| self.on[k])?;
        Some(10f64.powi(-(k as i32)))
    }
}

/// The rounding of the readings beside the holds' noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quantisation {
    /// The grid (sensor units): `0.01` for two decimals.
    pub step: f64,
    /// Decimals of the grid (`2` for 0.01; `0` for integer counts).
    pub decimals: usize,
    /// The rounding's noise, `step/√12`.
    pub rounding_noise: f64,
    /// The axis with the least noise (0, 1, 2 for x, y, z): the one the rounding hurts most.
    pub axis: usize,
    /// The median over the holds of that axis's standard deviation (sensor units).
    pub hold_noise: f64,
}

impl Quantisation {
    /// `rounding_noise / hold_noise` (infinite for holds whose readings never changed).
    pub fn ratio(&self) -> f64 {
        self.rounding_noise / self.hold_noise
    }

    /// Whether the rounding is comparable to the noise ([`WARN_RATIO`]).
    pub fn matters(&self) -> bool {
        !(self.ratio() < WARN_RATIO)
    }

    /// One line: the grid, the two noises, and what to do.
    pub fn describe(&self) -> String {
        let axis = ["x", "y", "z"][self.axis];
        format!(
            "the readings lie on a {step} grid ({d} decimals): rounding adds {q:.2e} of noise \
             (step/√12), {r:.2}× the holds' own noise on {axis} ({n:.2e}), so a hold's mean can \
             be off by up to half a step; print more decimals (Arduino: Serial.print(value, 5)) \
             or the raw counts",
            step = self.step,
            d = self.decimals,
            q = self.rounding_noise,
            r = self.ratio(),
            n = self.hold_noise,
        )
    }
}

/// The grid of the readings against the noise of the holds, when there is a grid and poses.
pub fn quantisation(grid: &DecimalGrid, poses: &[Pose]) -> Option<Quantisation> {
    let step = grid.step()?;
    if poses.is_empty() {
        return None;
    }
    let median_sd = |axis: usize| {
        let mut sd: Vec<f64> = poses
            .iter()
            .map(|p| p.var[axis].max(0.0).sqrt())
            .filter(|s| s.is_finite())
            .collect();
        sd.sort_by(f64::total_cmp);
        sd.get(sd.len() / 2).copied()
    };
    let (axis, hold_noise) = (0..3)
        .filter_map(|a| median_sd(a).map(|s| (a, s)))
        .min_by(|a, b| a.1.total_cmp(&b.1))?;
    let decimals = (-step.log10()).round().max(0.0) as usize;
    Some(Quantisation {
        step,
        decimals,
        rounding_noise: step / 12f64.sqrt(),
        axis,
        hold_noise,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(sd: [f64; 3]) -> Pose {
        Pose {
            mean: [0.0, 0.0, 9.8],
            var: sd.map(|s| s * s),
            n: 200,
            t_start_s: 0.0,
            t_end_s: 2.0,
            temp_c: None,
            tilt_cov: [0.0; 6],
            gyro_mean_rad_s: None,
            gyro_var: None,
        }
    }

    fn grid_of(values: impl Iterator<Item = [f64; 3]>) -> DecimalGrid {
        let mut g = DecimalGrid::default();
        values.for_each(|v| g.frame(v));
        g
    }

    #[test]
    fn quantisation_grid_found_from_the_printed_values() {
        // Two decimals as parsed from text ("0.07", "9.81"): the 0.01 grid, not 0.1.
        let two = grid_of((0..200).map(|i| {
            let v = |s: &str| s.parse::<f64>().unwrap_or(0.0);
            [v("0.07"), v(&format!("{:.2}", i as f64 * 0.013)), v("9.81")]
        }));
        assert_eq!(two.step(), Some(0.01));
        // Integer counts, and values with many decimals (no grid looked for).
        let counts = grid_of((0..200).map(|i| [i as f64, -3.0, 16384.0]));
        assert_eq!(counts.step(), Some(1.0));
        let fine = grid_of((0..200).map(|i| [i as f64 * 1.234567e-3, 0.5, 9.8]));
        assert_eq!(fine.step(), None);
        // Too few values to say.
        let few = grid_of((0..10).map(|_| [0.01, 0.02, 9.81]));
        assert_eq!(few.step(), None);
    }

    #[test]
    fn quantisation_said_when_the_rounding_is_comparable_to_the_noise() {
        let two = grid_of((0..200).map(|i| [(i % 7) as f64 * 0.01, 0.0, 9.81]));
        // An ADXL355-like 0.002 m/s² on y: the 0.01 rounding (0.0029) is 1.4× it.
        let q = quantisation(&two, &[pose([0.03, 0.002, 0.03]); 5]).expect("a grid");
        assert_eq!((q.step, q.decimals, q.axis), (0.01, 2, 1));
        assert!((q.ratio() - 0.01 / 12f64.sqrt() / 0.002).abs() < 1e-12);
        assert!(q.matters());
        let said = q.describe();
        assert!(
            said.contains("0.01 grid") && said.contains("print more decimals"),
            "{said}"
        );
        // An MPU-6050's 0.03 m/s²: a tenth; not said.
        let q = quantisation(&two, &[pose([0.03, 0.03, 0.04]); 5]).expect("a grid");
        assert!(!q.matters(), "{}", q.ratio());
        // Holds whose readings never changed: infinitely comparable.
        let q = quantisation(&two, &[pose([0.0, 0.0, 0.0]); 3]).expect("a grid");
        assert!(q.matters());
        assert_eq!(quantisation(&two, &[]), None);
    }
}
