//! The soak: one orientation held still while the unit warms (or cools), binned by
//! temperature, and per axis a polynomial of the bins' mean readings in `T − T_ref`.
//!
//! In one orientation the specific force on each axis is constant, so whatever the reading
//! does with temperature is the offset's drift (plus, on an axis that sees gravity, the scale
//! drift times that axis's share of `g`: see [`super`]). The bins replace the samples: ArduPilot
//! averages every 0.5 °C of rise and PX4 low-passes its samples, for the same reason — the
//! samples of one temperature are many and their noise is white, so a bin's mean and its
//! variance of the mean (`var/n`) carry all the fit needs, in constant memory. A bin whose
//! variance is far above the others' is a bin where the unit moved, and is left out.

use super::{poly, ThermalModel, ThermalOptions, ThermalRefusal, ThermalSource, CRITERION};
use crate::frame::Frame;
use crate::pose::Pose;
use std::collections::BTreeMap;

/// Running sums of one bin (Welford's update: no cancellation over hours of samples).
#[derive(Debug, Clone, Copy, Default)]
struct Acc {
    n: u64,
    mean: [f64; 4],
    m2: [f64; 4],
    t_start_s: f64,
    t_end_s: f64,
}

impl Acc {
    fn push(&mut self, v: [f64; 4], t_s: f64) {
        if self.n == 0 {
            self.t_start_s = t_s;
        }
        self.t_end_s = t_s;
        self.n += 1;
        let n = self.n as f64;
        for k in 0..4 {
            let d = v[k] - self.mean[k];
            self.mean[k] += d / n;
            self.m2[k] += d * (v[k] - self.mean[k]);
        }
    }
}

/// One temperature bin of a soak.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SoakBin {
    /// Mean temperature of its samples (°C).
    pub temp_c: f64,
    /// Mean reading per axis (raw units).
    pub mean: [f64; 3],
    /// Sample variance per axis (raw units²).
    pub var: [f64; 3],
    /// Samples.
    pub n: u64,
    /// Stream time of its first sample (s).
    pub t_start_s: f64,
    /// Stream time of its last sample (s).
    pub t_end_s: f64,
}

impl SoakBin {
    /// The bin as a still pose at its temperature: the joint fit of [`super::rig`] takes a
    /// soak's bins beside a rig's poses.
    pub fn to_pose(&self) -> Pose {
        Pose {
            t_start_s: self.t_start_s,
            t_end_s: self.t_end_s,
            temp_c: Some(self.temp_c),
            ..Pose::from_mean(self.mean, self.var, self.n)
        }
    }
}

/// A soak's frames, binned by temperature as they arrive (constant memory per bin).
#[derive(Debug, Clone)]
pub struct SoakBins {
    width_c: f64,
    bins: BTreeMap<i64, Acc>,
    /// Frames that carried no temperature (not binned).
    pub without_temp: u64,
}

impl SoakBins {
    /// Empty bins `width_c` wide (a width that is not a positive number is taken as 0.5 °C).
    pub fn new(width_c: f64) -> Self {
        SoakBins {
            width_c: if width_c > 0.0 && width_c.is_finite() {
                width_c
            } else {
                0.5
            },
            bins: BTreeMap::new(),
            without_temp: 0,
        }
    }

    /// Adds one frame to the bin of its temperature.
    pub fn push(&mut self, f: &Frame) {
        let Some(t) = f.temp_c.filter(|t| t.is_finite()) else {
            self.without_temp += 1;
            return;
        };
        if !f.raw.iter().all(|v| v.is_finite()) {
            return;
        }
        let key = (t / self.width_c).floor() as i64;
        let v = [f.raw[0], f.raw[1], f.raw[2], t];
        self.bins.entry(key).or_default().push(v, f.t_s);
    }

    /// The bins of at least `min_samples` samples, coldest first, without those where the
    /// unit moved (a variance on any axis above 10× the median bin's).
    pub fn bins(&self, min_samples: u64) -> Vec<SoakBin> {
        let all: Vec<SoakBin> = self
            .bins
            .values()
            .filter(|a| a.n >= min_samples.max(2))
            .map(|a| {
                let d = (a.n - 1) as f64;
                SoakBin {
                    temp_c: a.mean[3],
                    mean: [a.mean[0], a.mean[1], a.mean[2]],
                    var: [a.m2[0] / d, a.m2[1] / d, a.m2[2] / d],
                    n: a.n,
                    t_start_s: a.t_start_s,
                    t_end_s: a.t_end_s,
                }
            })
            .collect();
        let median: [f64; 3] = std::array::from_fn(|i| {
            let mut v: Vec<f64> = all.iter().map(|b| b.var[i]).collect();
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(0.0)
        });
        all.into_iter()
            .filter(|b| (0..3).all(|i| !(b.var[i] > 10.0 * median[i])))
            .collect()
    }
}

/// A soak's thermal model and what the fit saw.
#[derive(Debug, Clone, PartialEq)]
pub struct SoakFit {
    /// The model (offsets only: see [`super`] on the scale in one orientation).
    pub model: ThermalModel,
    /// The reading at `T_ref` per axis in the soak's orientation (raw units): `c0`.
    pub reading_at_ref: [f64; 3],
    /// Bins fitted.
    pub bins: usize,
    /// The criterion's value per axis and order (NaN where an order could not be fitted).
    pub bic: [[f64; 4]; 3],
    /// Reduced χ² of each axis's chosen fit against the bins' own noise.
    pub reduced_chi2: [f64; 3],
}

/// The offset polynomial per axis from a soak's bins; `T_ref` is `opts.t_ref_c` or the
/// centre of the soak's span.
pub fn fit_soak(bins: &[SoakBin], opts: &ThermalOptions) -> Result<SoakFit, ThermalRefusal> {
    let (lo, hi) = check_soak_bins(bins, opts)?;
    let max_order = opts.max_order.min(3) as usize;
    let t_ref = opts.t_ref_c.unwrap_or(0.5 * (lo + hi));
    let x: Vec<f64> = bins.iter().map(|b| b.temp_c - t_ref).collect();
    let mut model = ThermalModel {
        t_ref_c: t_ref,
        t_min_c: lo,
        t_max_c: hi,
        source: ThermalSource::Soak,
        order: [0; 3],
        criterion: CRITERION.into(),
        offset_raw_per_c_k: [[0.0; 3]; 3],
        offset_sigma_raw_per_c_k: [[0.0; 3]; 3],
        scale_slope_per_c: None,
        scale_slope_sigma_per_c: None,
        notes: vec![
            "scale slope not fitted: one orientation cannot tell it from the offset's drift \
             (it is in c1 of the axes that see gravity)"
                .into(),
        ],
    };
    let mut reading_at_ref = [0.0; 3];
    let mut bic = [[f64::NAN; 4]; 3];
    let mut reduced_chi2 = [f64::NAN; 3];
    for i in 0..3 {
        let y: Vec<f64> = bins.iter().map(|b| b.mean[i]).collect();
        let v: Vec<f64> = bins
            .iter()
            .map(|b| b.var[i].max(1e-30) / b.n as f64)
            .collect();
        let (f, b) = poly::select_order(&x, &y, &v, max_order).ok_or_else(|| {
            ThermalRefusal::Fit(format!("axis {i}: the bins do not determine a polynomial"))
        })?;
        model.order[i] = f.order as u8;
        for k in 1..=f.order {
            model.offset_raw_per_c_k[i][k - 1] = f.coef[k];
            model.offset_sigma_raw_per_c_k[i][k - 1] = f.sigma(k);
        }
        reading_at_ref[i] = f.coef[0];
        bic[i] = b;
        reduced_chi2[i] = f.reduced_chi2();
    }
    if !(lo..=hi).contains(&t_ref) {
        model.notes.push(format!(
            "the reference {t_ref:.1} °C lies outside the soak's {lo:.1}–{hi:.1} °C: its \
             coefficients extrapolate the drift to it"
        ));
    }
    Ok(SoakFit {
        model,
        reading_at_ref,
        bins: bins.len(),
        bic,
        reduced_chi2,
    })
}

/// The soak's temperature span (lowest, highest bin), refused when it is too small or the
/// bins too few for the highest order asked.
fn check_soak_bins(bins: &[SoakBin], opts: &ThermalOptions) -> Result<(f64, f64), ThermalRefusal> {
    if bins.is_empty() {
        return Err(ThermalRefusal::NoTemperature { what: "sample" });
    }
    let lo = bins.iter().map(|b| b.temp_c).fold(f64::INFINITY, f64::min);
    let hi = bins
        .iter()
        .map(|b| b.temp_c)
        .fold(f64::NEG_INFINITY, f64::max);
    if !(hi - lo >= opts.min_span_soak_c) {
        return Err(ThermalRefusal::SpanTooSmall {
            what: "soak's samples",
            span_c: hi - lo,
            lo_c: lo,
            hi_c: hi,
            need_c: opts.min_span_soak_c,
            todo: "start colder or warm the unit longer, in the same orientation, until the \
                   temperature stops rising"
                .into(),
        });
    }
    let max_order = opts.max_order.min(3) as usize;
    let need = max_order + 2;
    if bins.len() < need {
        return Err(ThermalRefusal::TooFew {
            what: "temperature bins",
            have: bins.len(),
            need,
            todo: format!(
                "hold the orientation for longer (a bin needs ≥ {} samples in {} °C)",
                opts.min_bin_samples, opts.bin_c
            ),
        });
    }
    Ok((lo, hi))
}

/// The soak's frames at once: bins them with `opts` and fits. A stream with no temperature is
/// refused as such rather than as a span of nothing.
pub fn fit_frames(frames: &[Frame], opts: &ThermalOptions) -> Result<SoakFit, ThermalRefusal> {
    let mut b = SoakBins::new(opts.bin_c);
    frames.iter().for_each(|f| b.push(f));
    let bins = b.bins(opts.min_bin_samples);
    if bins.is_empty() && b.without_temp > 0 {
        return Err(ThermalRefusal::NoTemperature { what: "sample" });
    }
    fit_soak(&bins, opts)
}
