//! The few numbers of a noise report that another tool's file takes (Kalibr's `imu.yaml`: one
//! noise density and one random walk per sensor), from a [`NoiseReport`] or from the
//! `accelcal noise --json` text it was printed as.

use super::figures::FigureKind;
use super::record::{NoiseReport, SensorNoise};

/// One sensor's figures, worst axis.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorSummary {
    /// The largest white-noise density over the axes (unit/√Hz); `None` if an axis has none.
    pub density: Option<f64>,
    /// The largest random walk over the axes (unit/s/√Hz): the read value, or an axis' bound.
    pub random_walk: f64,
    /// True when some axis gave only an upper bound.
    pub random_walk_is_bound: bool,
}

/// What an export needs of a noise record.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseSummary {
    /// Sample rate of the record (Hz).
    pub rate_hz: f64,
    /// Its length (s).
    pub duration_s: f64,
    /// The accelerometer (m/s²).
    pub accel: SensorSummary,
    /// The gyroscope (rad/s), where the record had one.
    pub gyro: Option<SensorSummary>,
}

/// One axis' figures as the summary needs them: density, random walk (value or bound), bound?
type AxisFigures = (Option<f64>, f64, bool);

fn sensor(axes: &[AxisFigures]) -> Option<SensorSummary> {
    if axes.is_empty() {
        return None;
    }
    let density = axes
        .iter()
        .map(|a| a.0)
        .collect::<Option<Vec<f64>>>()
        .map(|v| v.into_iter().fold(0.0, f64::max));
    let random_walk = axes.iter().map(|a| a.1).fold(0.0, f64::max);
    let ok = |v: f64| v.is_finite() && v > 0.0;
    (ok(random_walk) && density.is_none_or(ok)).then(|| SensorSummary {
        density,
        random_walk,
        random_walk_is_bound: axes.iter().any(|a| a.2),
    })
}

fn from_sensor(s: &SensorNoise) -> Option<SensorSummary> {
    let axes: Option<Vec<AxisFigures>> = s
        .axes
        .iter()
        .map(|a| {
            let f = a.figures.as_ref()?;
            let rw = &f.random_walk;
            let bound = rw.kind == FigureKind::UpperBound;
            Some((
                f.noise_density.as_ref().map(|n| n.value),
                if bound { rw.high } else { rw.value },
                bound,
            ))
        })
        .collect();
    sensor(&axes?)
}

impl NoiseSummary {
    /// From the report. `None` when an axis has no figures at all.
    pub fn from_report(r: &NoiseReport) -> Option<NoiseSummary> {
        Some(NoiseSummary {
            rate_hz: r.rate_hz,
            duration_s: r.t_to_s - r.t_from_s,
            accel: from_sensor(&r.accel)?,
            gyro: r.gyro.as_ref().and_then(from_sensor),
        })
    }

    /// From `accelcal noise --json` (schema `accelcal.noise/1`); why not, in words.
    pub fn from_json(text: &str) -> Result<NoiseSummary, String> {
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| format!("not JSON: {e}"))?;
        if v["schema"] != "accelcal.noise/1" {
            return Err(format!(
                "schema {} is not accelcal.noise/1 (the output of `accelcal noise --json`)",
                v["schema"]
            ));
        }
        if v.get("refusal").is_some() {
            return Err(format!(
                "the noise record was refused: {}",
                v["reason"].as_str().unwrap_or("?")
            ));
        }
        let num = |x: &serde_json::Value, what: &str| {
            x.as_f64()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("{what} is missing or not a number"))
        };
        let sensor_of = |name: &str| -> Result<Option<SensorSummary>, String> {
            let Some(axes) = v[name]["axes"].as_array() else {
                return Ok(None);
            };
            let mut out = Vec::new();
            for a in axes {
                let f = &a["figures"];
                let nd = &f["noise_density"];
                let density = if nd.is_null() {
                    None
                } else {
                    Some(num(&nd["value"], "noise_density.value")?)
                };
                let rw = &f["random_walk"];
                let bound = rw["kind"] == "upper_bound";
                let k = num(&rw[if bound { "high" } else { "value" }], "random_walk")?;
                out.push((density, k, bound));
            }
            sensor(&out)
                .map(Some)
                .ok_or_else(|| format!("{name}: figures not positive"))
        };
        let accel = sensor_of("accel")?.ok_or("no accel figures")?;
        Ok(NoiseSummary {
            rate_hz: num(&v["rate_hz"], "rate_hz")?,
            duration_s: num(&v["t_to_s"], "t_to_s")? - num(&v["t_from_s"], "t_from_s")?,
            accel,
            gyro: sensor_of("gyro")?,
        })
    }
}
