//! The simulated sensor itself: its true nine parameters, its noise and its quantisation.
//!
//! The presets are chosen to look like the sources users actually have (wire-formats.md): a
//! phone or driver that already reports m/s², an ADC that reports unsigned 16-bit counts around
//! mid-scale, and a WitMotion module that reports g. A fit that only works on m/s² near the
//! identity would pass every test and fail on the first real device.

use super::encode::{mavlink_count, witmotion_value_g, witmotion_word, Format};
use crate::model::Params;
use crate::params_doc::{GyroBiasRadS, ParamsDoc};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// The unit the simulated device's raw readings are in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Units {
    /// Already m/s² (Android, Adafruit unified sensor), near the identity calibration.
    Ms2,
    /// Unsigned 16-bit ADC counts around mid-scale.
    Counts,
    /// g, as a WitMotion module sends them.
    G,
}

impl Units {
    /// Decimals printed on a text line; the generator quantises to the same step so that
    /// `SimSample::raw` is bit-for-bit what a decoder reads.
    pub fn text_decimals(self) -> usize {
        match self {
            Units::Ms2 => 4,
            Units::Counts => 0,
            Units::G => 6,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Units::Ms2 => "m/s²",
            Units::Counts => "counts",
            Units::G => "g",
        }
    }
}

/// Maximum deviation of each axis angle from 90° for a random truth: a few times what the seed
/// calls significant (±1.8°), so that the skew terms are visible in a fit.
pub const MAX_SKEW_DEG: f64 = 2.0;

/// The true parameters and everything else needed to turn a specific force into a reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    pub params: Params,
    pub units: Units,
    /// The `g` of the simulated world (m/s²).
    pub g: f64,
    /// White-noise σ per sample, per axis, in raw units (the m/s² figure times the scale).
    pub noise_raw: [f64; 3],
    /// The gyroscope's true bias (rad/s), when the simulated unit sends a gyro.
    pub gyro_bias_rad_s: Option<[f64; 3]>,
    /// The thermal truth and the temperature range (°C) of the stream, for the truth file,
    /// when the readings depend on temperature.
    pub thermal: Option<(crate::thermal::ThermalTruth, (f64, f64))>,
}

impl Truth {
    /// A random but realistic sensor for the unit preset.
    pub fn random<R: Rng>(rng: &mut R, units: Units, g: f64, noise_ms2: f64) -> Truth {
        let u = |rng: &mut R, half: f64| rng.random_range(-half..=half);
        let (offset, scale) = match units {
            Units::Ms2 => (
                [u(rng, 0.5), u(rng, 0.5), u(rng, 0.5)],
                [1.0 + u(rng, 0.03), 1.0 + u(rng, 0.03), 1.0 + u(rng, 0.03)],
            ),
            Units::Counts => (
                [
                    30000.0 + u(rng, 2000.0),
                    30000.0 + u(rng, 2000.0),
                    30000.0 + u(rng, 2000.0),
                ],
                [
                    414.0 * (1.0 + u(rng, 0.03)),
                    414.0 * (1.0 + u(rng, 0.03)),
                    414.0 * (1.0 + u(rng, 0.03)),
                ],
            ),
            Units::G => {
                let nominal = 1.0 / crate::model::STANDARD_GRAVITY;
                (
                    [u(rng, 0.02), u(rng, 0.02), u(rng, 0.02)],
                    [
                        nominal * (1.0 + u(rng, 0.02)),
                        nominal * (1.0 + u(rng, 0.02)),
                        nominal * (1.0 + u(rng, 0.02)),
                    ],
                )
            }
        };
        let skew = MAX_SKEW_DEG.to_radians();
        let right = std::f64::consts::FRAC_PI_2;
        let params = Params {
            offset,
            scale,
            phi_rad: right + u(rng, skew),
            psi_rad: right + u(rng, skew),
            theta_rad: right + u(rng, skew),
        };
        Truth::new(params, units, g, noise_ms2)
    }

    pub fn new(params: Params, units: Units, g: f64, noise_ms2: f64) -> Truth {
        Truth {
            params,
            units,
            g,
            noise_raw: params.scale.map(|b| (b * noise_ms2).abs()),
            gyro_bias_rad_s: None,
            thermal: None,
        }
    }

    /// The truth file: the shared parameters schema, so `compare` reads it like any fit. A
    /// gyro's bias is exact (σ and scatter 0, no holds).
    pub fn doc(&self) -> ParamsDoc {
        let mut d = ParamsDoc::from_params(
            &self.params,
            self.g,
            &format!(
                "simulator truth (raw unit {}, g = {} m/s²)",
                self.units.name(),
                self.g
            ),
        );
        d.thermal = self
            .thermal
            .map(|(th, range)| th.model(&self.params, range));
        d.gyro_bias_rad_s = self.gyro_bias_rad_s.map(|b| GyroBiasRadS {
            value: b,
            sigma: [0.0; 3],
            between_holds: [0.0; 3],
            holds: 0,
        });
        d
    }

    /// The reading for a true specific force: the model's inverse map, white noise, then the
    /// quantisation of the wire format.
    pub fn reading<R: Rng>(
        &self,
        force_ms2: [f64; 3],
        rng: &mut R,
        format: Format,
    ) -> Result<[f64; 3], crate::model::ModelError> {
        self.reading_at(force_ms2, None, rng, format)
    }

    /// [`Truth::reading`] at a temperature: with a thermal truth, the inverse map of the
    /// parameters as they stand at `T` (offsets drifted, scales sloped); without one, exactly
    /// [`Truth::reading`].
    pub fn reading_at<R: Rng>(
        &self,
        force_ms2: [f64; 3],
        thermal: Option<(crate::thermal::ThermalTruth, f64)>,
        rng: &mut R,
        format: Format,
    ) -> Result<[f64; 3], crate::model::ModelError> {
        let clean = match thermal {
            None => self.params.invert(force_ms2)?,
            Some((th, t_c)) => {
                let d = t_c - th.t_ref_c;
                let p = Params {
                    offset: std::array::from_fn(|i| {
                        let c = &th.offset_ms2_per_c_k[i];
                        let drift_ms2 = ((c[2] * d + c[1]) * d + c[0]) * d;
                        self.params.offset[i] + drift_ms2 * self.params.scale[i].abs()
                    }),
                    scale: std::array::from_fn(|i| {
                        self.params.scale[i] * (1.0 + th.scale_slope_per_c[i] * d)
                    }),
                    ..self.params
                };
                p.invert(force_ms2)?
            }
        };
        let mut raw = [0.0; 3];
        for i in 0..3 {
            let n: f64 = StandardNormal.sample(rng);
            raw[i] = quantise(clean[i] + self.noise_raw[i] * n, self.units, format);
        }
        Ok(raw)
    }
}

/// The value a decoder will read back for `x`. Counts saturate at the 16-bit rails like an
/// ADC (unsigned on text, signed int16 in MAVLink's RAW_IMU); WitMotion words are int16 steps
/// of 16/32768 g; the vendor IMU formats send float32.
pub fn quantise(x: f64, units: Units, format: Format) -> f64 {
    match (units, format) {
        (Units::G, Format::Witmotion) => witmotion_value_g(witmotion_word(x)),
        (Units::Counts, Format::Mavlink) => mavlink_count(x) as f64,
        (_, f) if f.is_vendor_imu() => crate::encode_vendor::f32_value(x),
        (Units::Counts, _) => x.round().clamp(0.0, 65535.0),
        (u, _) => {
            let k = 10f64.powi(u.text_decimals() as i32);
            (x * k).round() / k
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn presets_are_in_their_ranges() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..200 {
            let t = Truth::random(&mut rng, Units::Counts, 9.8, 0.01);
            for i in 0..3 {
                assert!((28000.0..=32000.0).contains(&t.params.offset[i]));
                assert!((401.0..=427.0).contains(&t.params.scale[i]));
            }
            let t = Truth::random(&mut rng, Units::G, 9.8, 0.01);
            assert!(t
                .params
                .scale
                .iter()
                .all(|b| (b * 9.80665 - 1.0).abs() <= 0.02 + 1e-12));
            let d = (t.params.phi_rad - std::f64::consts::FRAC_PI_2).abs();
            assert!(d <= MAX_SKEW_DEG.to_radians() + 1e-12);
            t.params.matrix().unwrap();
        }
    }

    #[test]
    fn quantisation_matches_the_printed_text() {
        let q = quantise(1.234_567_89, Units::Ms2, Format::Text);
        assert_eq!(format!("{q:.4}").parse::<f64>().unwrap(), q);
        assert_eq!(quantise(70000.4, Units::Counts, Format::Text), 65535.0);
        assert_eq!(quantise(1.0, Units::G, Format::Witmotion), 1.0);
    }
}
