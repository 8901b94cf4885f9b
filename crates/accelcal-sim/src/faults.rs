//! What goes wrong on real serial links, applied to the encoded bytes: line noise at connect,
//! dropped bytes under load, bit errors inside frames. Knocks and unplugs are timed events and
//! are scheduled by the generator; their settings live here so one struct holds every fault.

use rand::Rng;
use serde::Serialize;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultConfig {
    /// Fraction of the output bytes that are random garbage inserted between genuine bytes
    /// (below 0.5: at most one garbage byte before each genuine one).
    pub garbage_rate: f64,
    /// Probability that a genuine byte is dropped.
    pub drop_rate: f64,
    /// Probability that a record (frame or line) has one byte damaged. For WitMotion the byte
    /// is one of 2..=10, XORed with a non-zero value, so the checksum is certain to fail and
    /// the header and type stay intact (the decoder must reject it by SUM, not by luck).
    pub corrupt_rate: f64,
    /// Number of holds that get one knock (a 0.05 s, 0.5 g half-sine spike).
    pub knocks: usize,
    /// Unplug the device every this many seconds of simulated time.
    pub unplug_every_s: Option<f64>,
    /// How long each unplug lasts.
    pub unplug_s: f64,
    /// Holds that settle or creep (a soft mount, a cable pulling, a hand easing off): every
    /// hold but the first.
    pub settle: Option<Settle>,
}

/// A hold that does not come to rest at once. The device arrives tilted by `tilt_rad` about the
/// hold's settling axis (⊥ up) and eases back to its resting orientation with time constant
/// `tau_s`; on top of that it turns at `creep_rad_per_s` about the same axis for the whole
/// hold, measured from the hold's middle. The hold's `up` (and so the simulator's truth) is the
/// resting orientation, which a settling hold reaches and a creeping one only passes through.
/// The tilt fades in and out over [`SETTLE_EDGE_S`] at the hold's ends, so the motion stays
/// continuous.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settle {
    pub tilt_rad: f64,
    pub tau_s: f64,
    pub creep_rad_per_s: f64,
}

/// How long a settling tilt takes to fade in at the start of a hold and out at its end.
pub const SETTLE_EDGE_S: f64 = 0.05;

impl Settle {
    /// The tilt (rad) `since_s` into a hold of `hold_s`.
    pub fn tilt_at(&self, since_s: f64, hold_s: f64) -> f64 {
        let edge = (since_s / SETTLE_EDGE_S)
            .min((hold_s - since_s) / SETTLE_EDGE_S)
            .clamp(0.0, 1.0);
        edge * (self.tilt_rad * (-since_s / self.tau_s).exp()
            + self.creep_rad_per_s * (since_s - 0.5 * hold_s))
    }
}

impl Default for FaultConfig {
    fn default() -> Self {
        FaultConfig {
            garbage_rate: 0.0,
            drop_rate: 0.0,
            corrupt_rate: 0.0,
            knocks: 0,
            unplug_every_s: None,
            unplug_s: 2.0,
            settle: None,
        }
    }
}

pub const KNOCK_S: f64 = 0.05;
/// Knock peak, in units of g.
pub const KNOCK_G: f64 = 0.5;

impl FaultConfig {
    pub fn validate(&self) -> Result<(), String> {
        let rate = |name: &str, r: f64, max: f64| {
            if r.is_finite() && (0.0..max).contains(&r) {
                Ok(())
            } else {
                Err(format!("{name} must be in [0, {max}), got {r}"))
            }
        };
        rate("garbage rate", self.garbage_rate, 0.5)?;
        rate("drop rate", self.drop_rate, 1.0)?;
        rate("corrupt rate", self.corrupt_rate, 1.000_001)?;
        if let Some(e) = self.unplug_every_s {
            if !(e.is_finite() && e > 0.0) {
                return Err(format!("unplug interval must be positive, got {e}"));
            }
            if !(self.unplug_s.is_finite() && self.unplug_s >= 0.0 && self.unplug_s < e) {
                return Err(format!(
                    "unplug duration must be in [0, {e}) s (the interval), got {}",
                    self.unplug_s
                ));
            }
        }
        if let Some(st) = self.settle {
            if !(st.tilt_rad.is_finite() && st.tau_s.is_finite() && st.tau_s > 0.0) {
                return Err(format!(
                    "settling: tilt must be finite and its time constant > 0 s, got {} rad and {} s",
                    st.tilt_rad, st.tau_s
                ));
            }
            if !st.creep_rad_per_s.is_finite() {
                return Err(format!(
                    "settling: creep must be finite, got {} rad/s",
                    st.creep_rad_per_s
                ));
            }
        }
        Ok(())
    }
}

/// Counts of what was actually done, so tests compare against the truth, not the rates.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct FaultStats {
    pub records: u64,
    pub corrupted_records: u64,
    pub garbage_bytes: u64,
    pub dropped_bytes: u64,
    pub bytes_out: u64,
    pub knocks: u64,
    pub unplugs: u64,
}

/// Whether a record is a WitMotion frame (checksum-protected), a MAVLink frame (CRC-protected)
/// or a text line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecordKind {
    Frame,
    /// A MAVLink frame: a corrupted one has one byte after the start byte XORed with a
    /// non-zero value, which its CRC-16 always detects (a length or id byte hit may instead
    /// make it look like garbage to the decoder).
    Mavlink,
    Line,
}

/// Apply the byte faults to one record, appending the result to `out`.
pub fn damage<R: Rng>(
    cfg: &FaultConfig,
    rng: &mut R,
    mut record: Vec<u8>,
    kind: RecordKind,
    stats: &mut FaultStats,
    out: &mut Vec<u8>,
) {
    stats.records += 1;
    if cfg.corrupt_rate > 0.0 && rng.random_bool(cfg.corrupt_rate.min(1.0)) {
        match kind {
            RecordKind::Frame if record.len() == 11 => {
                let i = rng.random_range(2..11);
                record[i] ^= rng.random_range(1..=255u8);
            }
            RecordKind::Mavlink if record.len() > 1 => {
                let i = rng.random_range(1..record.len());
                record[i] ^= rng.random_range(1..=255u8);
            }
            _ => {
                // Any character but the line end, replaced by one no number contains.
                let body = record
                    .iter()
                    .rposition(|b| *b != b'\r' && *b != b'\n')
                    .map_or(0, |p| p + 1);
                if body > 0 {
                    let i = rng.random_range(0..body);
                    record[i] = b'#';
                }
            }
        }
        stats.corrupted_records += 1;
    }
    // p/(1+p) of the output is garbage when each genuine byte is preceded by one with
    // probability p; solve for the configured fraction.
    let p_garbage = cfg.garbage_rate / (1.0 - cfg.garbage_rate);
    for b in record {
        if cfg.garbage_rate > 0.0 && rng.random_bool(p_garbage.min(1.0)) {
            out.push(rng.random());
            stats.garbage_bytes += 1;
            stats.bytes_out += 1;
        }
        if cfg.drop_rate > 0.0 && rng.random_bool(cfg.drop_rate) {
            stats.dropped_bytes += 1;
            continue;
        }
        out.push(b);
        stats.bytes_out += 1;
    }
}
