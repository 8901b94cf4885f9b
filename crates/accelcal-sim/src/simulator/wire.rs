//! One sample's bytes in the configured format, each record passed through the byte faults
//! (garbage, drops, flips) on its way out.

use super::step::turn_rate_rad_s;
use super::Simulator;
use crate::encode::{self, Format};
use crate::faults::{self, RecordKind};
use crate::{encode_vendor, SimEvent, SimSample};
use crate::{MAVLINK_HEARTBEAT_S, WITMOTION_EXTRA_EVERY};

impl Simulator {
    /// The bytes of `s`: an identity line first where the stream carries one, then the
    /// format's records. `prev_up`, `up` and `dt` give the turn rate the extra WitMotion
    /// frames carry.
    pub(super) fn encode(
        &mut self,
        s: &SimSample,
        prev_up: Option<[f64; 3]>,
        up: [f64; 3],
        dt: f64,
        events: &[SimEvent],
    ) -> Vec<u8> {
        let mut bytes = Vec::with_capacity(40);
        if let Some(id) = &self.cfg.id {
            let hold_starts = events
                .iter()
                .any(|e| matches!(e, SimEvent::HoldStart { .. }));
            let is_text = matches!(self.cfg.format, Format::Text | Format::TextNotime);
            if is_text && (s.index == 0 || hold_starts) {
                bytes.extend_from_slice(format!("# id: {id}\r\n").as_bytes());
            }
        }
        match self.cfg.format {
            Format::Text | Format::TextNotime => {
                let ts = (self.cfg.format == Format::Text).then_some(s.t_s);
                let decimals = self.cfg.units.text_decimals();
                let line = encode::text_line_full(ts, s.raw, decimals, s.temp_c, s.gyro_rad_s);
                self.damage(line, RecordKind::Line, &mut bytes);
            }
            Format::Mavlink => {
                for r in self.mavlink_records(s) {
                    self.damage(r, RecordKind::Mavlink, &mut bytes);
                }
            }
            Format::Witmotion => {
                for r in witmotion_records(s, prev_up, up, dt) {
                    self.damage(r.to_vec(), RecordKind::Frame, &mut bytes);
                }
            }
            Format::Xsens | Format::Vectornav | Format::Mip => {
                for r in self.vendor_imu_records(s) {
                    self.damage(r, RecordKind::Frame, &mut bytes);
                }
            }
        }
        bytes
    }

    /// A HEARTBEAT once every [`MAVLINK_HEARTBEAT_S`], then RAW_IMU; every frame takes the
    /// next sequence number.
    fn mavlink_records(&mut self, s: &SimSample) -> Vec<Vec<u8>> {
        let mut records = Vec::with_capacity(2);
        let every = (MAVLINK_HEARTBEAT_S * self.cfg.rate_hz).round().max(1.0) as u64;
        if s.index.is_multiple_of(every) {
            records.push(encode::mavlink_heartbeat(self.mav_seq));
            self.mav_seq = self.mav_seq.wrapping_add(1);
        }
        records.push(encode::mavlink_raw_imu(
            self.mav_seq,
            (s.t_s * 1e6).round() as u64,
            s.raw.map(encode::mavlink_count),
            [0; 3],
            0,
            encode::mavlink_temp_cdeg(s.temp_c.unwrap_or(0.0)),
        ));
        self.mav_seq = self.mav_seq.wrapping_add(1);
        records
    }

    /// Xsens MTData2, VectorNav or MIP, with MIP's filter status every
    /// [`WITMOTION_EXTRA_EVERY`] samples.
    fn vendor_imu_records(&self, s: &SimSample) -> Vec<Vec<u8>> {
        let (k, t, raw) = (s.index, s.t_s, s.raw);
        let w = s.gyro_rad_s.unwrap_or([0.0; 3]);
        let temp = s.temp_c.unwrap_or(0.0);
        let mut records = vec![match self.cfg.format {
            Format::Xsens => encode_vendor::xsens_mtdata2(
                k as u16,
                encode_vendor::xsens_sample_time_fine(t),
                raw,
                w,
                temp,
            ),
            Format::Vectornav => {
                encode_vendor::vectornav_imu(encode_vendor::nanoseconds(t), raw, w, temp)
            }
            _ => encode_vendor::mip_imu(encode_vendor::nanoseconds(t), raw, w),
        }];
        if self.cfg.format == Format::Mip && k % WITMOTION_EXTRA_EVERY == WITMOTION_EXTRA_EVERY - 1
        {
            records.push(encode_vendor::mip_filter_status());
        }
        records
    }

    /// `record` through the byte faults into `bytes`.
    fn damage(&mut self, record: Vec<u8>, kind: RecordKind, bytes: &mut Vec<u8>) {
        let fc = self.cfg.faults;
        faults::damage(
            &fc,
            &mut self.rng_faults,
            record,
            kind,
            &mut self.stats,
            bytes,
        );
    }
}

/// WitMotion's burst: the acceleration, the gyro when one is simulated, and every
/// [`WITMOTION_EXTRA_EVERY`] samples the frames a decoder has to skip (a turn-rate gyro frame
/// without a simulated gyro, and the angles).
fn witmotion_records(
    s: &SimSample,
    prev_up: Option<[f64; 3]>,
    up: [f64; 3],
    dt: f64,
) -> Vec<[u8; 11]> {
    let mut records = vec![encode::witmotion_accel(s.raw, s.temp_c.unwrap_or(0.0))];
    if let Some(w) = s.gyro_rad_s {
        // A simulated gyro: the module's burst carries the rate every period.
        records.push(encode::witmotion_gyro(w.map(f64::to_degrees)));
    }
    if s.index % WITMOTION_EXTRA_EVERY == WITMOTION_EXTRA_EVERY - 1 {
        if s.gyro_rad_s.is_none() {
            let w = turn_rate_rad_s(prev_up, up, dt).map(f64::to_degrees);
            records.push(encode::witmotion_gyro(w));
        }
        let roll = up[1].atan2(up[2]).to_degrees();
        let pitch = (-up[0]).atan2(up[1].hypot(up[2])).to_degrees();
        records.push(encode::witmotion_angle(roll, pitch, 0.0));
    }
    records
}
