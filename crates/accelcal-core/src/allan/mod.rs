//! The overlapping Allan deviation of a still record, and the noise figures read from it:
//! white-noise density, rate random walk and bias instability, each with its uncertainty.
//!
//! [`noise`](crate::noise) estimates the same figures from the calibration's holds (a few
//! seconds each): a shortcut that is only an upper bound. This module needs one long record of
//! a device at rest, and is what the Kalibr export uses when such a record exists.
//!
//! - [`adev`]: the estimator in two passes over a record held in memory (θ-cumsum form of NIST
//!   SP 1065 eq. 11), on octave-spaced or finer averaging times: the reference the streaming
//!   one is checked against.
//! - [`edf`]: the equivalent degrees of freedom of each point and its χ² confidence interval.
//! - [`figures`]: the three figures read from the curve's −½, +½ and flat parts.
//! - [`stream`]: the same estimate sample by sample, in memory that does not grow with the
//!   record (exact below `2K` samples of averaging, strided above).
//! - [`points`]: raw deviations made into points with their degrees of freedom and intervals.
//! - [`record`]: a record from decoded frames, refused when too short, with gaps, or moving.
//! - [`summary`]: the worst-axis figures another tool's file takes (the Kalibr export).

pub mod adev;
pub mod edf;
pub mod figures;
pub mod points;
pub mod record;
pub mod stream;
pub mod summary;

pub use adev::{octave_factors, overlapping_adev, AdevPoint, MAX_FACTOR_DIVISOR};
pub use edf::{NoiseType, ONE_SIGMA};
pub use figures::{read_figures, Figure, FigureKind, NoiseFigures};
pub use points::{annotate, curve};
pub use record::{
    AccelUnits, AxisNoise, NoiseError, NoiseRecorder, NoiseReport, RecorderConfig, SensorNoise,
};
pub use stream::{AdevStream, MIN_LAG, RING};
pub use summary::{NoiseSummary, SensorSummary};

#[cfg(test)]
mod tests;
