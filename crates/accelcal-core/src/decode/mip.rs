//! MicroStrain (LORD / HBK) MIP packets: `75 65 desc_set len fields… ck1 ck2`.
//!
//! Layout, from LORD-MicroStrain `mip_sdk` (`src/c/mip/definitions/data_sensor.h`,
//! `data_shared.h`; `test/data/packet_example_cpp_check.txt` is a real 0x80 packet with the
//! values the SDK decodes from it, and our tests decode it too) and ArduPilot
//! (`libraries/AP_ExternalAHRS/MicroStrain_common.cpp`: `handle_byte`, `valid_packet`,
//! `handle_imu`), which agree:
//!
//! - sync `75 65`, descriptor set, payload length (u8), payload, then a Fletcher-16 checksum of
//!   two running 8-bit sums (mod 256) over the header and payload, sent `sum1 sum2`.
//! - The payload is a list of fields `flen fdesc data`, `flen` counting itself and `fdesc`.
//! - IMU data set `0x80`: `0x04` scaled accel (3×f32 BE, **g**), `0x05` scaled gyro (3×f32 BE,
//!   rad/s), `0x12` GPS timestamp (f64 TOW s, u16 week, u16 flags), `0xD5` shared reference
//!   timestamp (u64 ns since power-on, the time field of current firmware).
//!
//! `raw` is the scaled accel in g, in the sensor's vehicle frame; the device's own temperature
//! compensation is already applied ("This quantity is temperature compensated"). Time: `0xD5`
//! when present, else `0x12` (week·604800 + TOW), else `rate_hz`; the deprecated `0x0E`
//! internal timestamp is not used because mip_sdk gives no tick length for it.
//!
//! Temperature: the 0x80 set has no instantaneous temperature. `0x14` "Temperature Abs" carries
//! the min, max and *mean since power-on* (°C), which lags the sensor by as long as the device
//! has been running, so `temp_c` is left `None` rather than filled with a number that looks like
//! a reading and is not one.
//!
//! Counters: packets of other descriptor sets (filter 0x82, GNSS 0x81/0x91…, command replies
//! 0x01/0x0C…) and 0x80 packets without scaled accel are `other_frames`; a 0x80 packet whose
//! fields overrun its payload, or whose accel field has the wrong length, is a
//! `bad_field_count`.

use super::vendor::framed_decoder;
use super::vendor::{self, be_f32, be_f64, be_u16, be_u64, DeviceClock, DeviceTime, Framer};
use super::vendor::{Protocol, Step};
use super::DecodeStats;
use crate::frame::Frame;

const SYNC1: u8 = 0x75;
const SYNC2: u8 = 0x65;
/// IMU (sensor) data descriptor set.
pub const DESC_SET_IMU: u8 = 0x80;
/// Scaled accel, 3×f32, g.
pub const FIELD_SCALED_ACCEL: u8 = 0x04;
/// Scaled gyro, 3×f32, rad/s.
pub const FIELD_SCALED_GYRO: u8 = 0x05;
/// GPS timestamp: f64 time of week (s), u16 week, u16 valid flags.
pub const FIELD_GPS_TIMESTAMP: u8 = 0x12;
/// Shared reference timestamp: u64 ns since power-on.
pub const FIELD_REFERENCE_TIME: u8 = 0xD5;

/// Seconds in a GPS week.
const WEEK_S: f64 = 604_800.0;

/// Fletcher-16 as MIP has it: `(sum1, sum2)` over `bytes`, both mod 256.
pub fn fletcher(bytes: &[u8]) -> (u8, u8) {
    bytes.iter().fold((0u8, 0u8), |(a, b), &x| {
        let a = a.wrapping_add(x);
        (a, b.wrapping_add(a))
    })
}

#[derive(Debug, Clone)]
struct Mip {
    clock: DeviceClock,
    stats: DecodeStats,
}

/// Incremental decoder for MIP streams.
#[derive(Debug, Clone)]
pub struct MipDecoder {
    framer: Framer,
    p: Mip,
}

/// What a 0x80 packet carries that we use.
#[derive(Default)]
struct Fields {
    acc_g: Option<[f64; 3]>,
    gyro: Option<[f64; 3]>,
    ref_ns: Option<u64>,
    gps_s: Option<f64>,
}

fn fields(payload: &[u8]) -> Option<Fields> {
    let mut f = Fields::default();
    let mut i = 0;
    while i < payload.len() {
        let len = *payload.get(i)? as usize;
        let desc = *payload.get(i + 1)?;
        let data = payload.get(i + 2..i + len.max(2))?;
        if len < 2 {
            return None;
        }
        let v3 = || vendor::vec3(data, 0, 4, be_f32);
        match (desc, data.len()) {
            (FIELD_SCALED_ACCEL, 12) => f.acc_g = v3(),
            (FIELD_SCALED_ACCEL, _) => return None,
            (FIELD_SCALED_GYRO, 12) => f.gyro = v3(),
            (FIELD_REFERENCE_TIME, 8) => f.ref_ns = be_u64(data, 0),
            (FIELD_GPS_TIMESTAMP, 12) => {
                let tow = be_f64(data, 0)?;
                let week = be_u16(data, 8)? as f64;
                f.gps_s = Some(week * WEEK_S + tow);
            }
            _ => {}
        }
        i += len;
    }
    Some(f)
}

impl Protocol for Mip {
    const MAX_FRAME: usize = 4 + 255 + 2;

    fn step(&self, s: &[u8]) -> Step {
        match s {
            [SYNC1] | [SYNC1, SYNC2] | [SYNC1, SYNC2, _] => Step::Incomplete,
            [SYNC1, SYNC2, _, len, ..] => {
                let total = 4 + *len as usize + 2;
                match s.get(..total) {
                    None => Step::Incomplete,
                    Some(f) => {
                        let (a, b) = fletcher(&f[..total - 2]);
                        if [a, b] == f[total - 2..] {
                            Step::Frame(total)
                        } else {
                            Step::BadSum
                        }
                    }
                }
            }
            _ => Step::Garbage,
        }
    }

    fn frame(&mut self, f: &[u8], out: &mut Vec<Frame>) {
        let (desc_set, payload) = match f {
            [_, _, d, _, payload @ .., _, _] => (*d, payload),
            _ => (0, &[][..]),
        };
        if desc_set != DESC_SET_IMU {
            self.stats.other_frames += 1;
            return;
        }
        let Some(fl) = fields(payload) else {
            self.stats.bad_field_count += 1;
            let n = self.stats.frames;
            vendor::note(&mut self.stats, || {
                format!(
                    "after frame {n}: 0x80 fields overrun the packet or accel has the wrong length"
                )
            });
            return;
        };
        let Some(raw) = fl.acc_g else {
            self.stats.other_frames += 1;
            return;
        };
        if !raw.iter().all(|v| v.is_finite()) {
            self.stats.non_finite += 1;
            let n = self.stats.frames;
            vendor::note(&mut self.stats, || {
                format!("after frame {n}: scaled accel is not finite")
            });
            return;
        }
        let time = match (fl.ref_ns, fl.gps_s) {
            (Some(ns), _) => Some(DeviceTime::Ticks {
                value: ns,
                modulus: None,
                per_s: 1e9,
            }),
            (None, Some(s)) => Some(DeviceTime::Seconds(s)),
            (None, None) => None,
        };
        out.push(Frame {
            t_s: self.clock.at(time),
            raw,
            temp_c: None,
            gyro_rad_s: fl.gyro.filter(|g| g.iter().all(|v| v.is_finite())),
        });
        self.stats.frames += 1;
    }

    fn stats_mut(&mut self) -> &mut DecodeStats {
        &mut self.stats
    }
}

impl MipDecoder {
    /// `rate_hz`: used only for packets without a timestamp field.
    pub fn new(rate_hz: Option<f64>) -> Self {
        MipDecoder {
            framer: Framer::default(),
            p: Mip {
                clock: DeviceClock::new(rate_hz),
                stats: DecodeStats::default(),
            },
        }
    }
}

framed_decoder!(MipDecoder);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decode::testing::{assert_every_split_agrees, chunked, fed, hex};
    use proptest::prelude::*;

    fn run(bytes: &[u8]) -> (Vec<Frame>, DecodeStats) {
        fed(MipDecoder::new(None), &[bytes])
    }

    /// LORD-MicroStrain/mip_sdk @ 7aa15f415ee7b3d6d4e0f1be6340bb907f24b799,
    /// `test/data/packet_example_cpp_check.txt`, "Packet from buffer": a 0x80 packet with
    /// reference time (D5), reference time delta (D6), scaled accel, scaled gyro, delta theta,
    /// delta velocity. The SDK prints: Ref Time = 23067000000, Scaled Accel = (0.077592,
    /// 0.000061, -0.979233), Scaled Gyro = (-0.002138, -0.003283, -0.005192).
    const SDK_PACKET: &str = "7565804C0AD5000000055EE67CC00AD6000000014E434A000E043D9EE88D387FDB00\
        BF7AAF030E05BB0C1E30BB572E68BBAA24AE0E07BC8AAC80BC72C50EBCC4E2C10E083EEE3D9FBD66DADDC0AFDE\
        F59196";

    #[test]
    fn decode_mip_sdk_example_packet() {
        let (f, st) = run(&hex(SDK_PACKET));
        assert_eq!((st.frames, st.errors()), (1, 0), "{st:?}");
        let near = |a: [f64; 3], b: [f64; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 5e-7);
        assert!(
            near(f[0].raw, [0.077592, 0.000061, -0.979233]),
            "{:?}",
            f[0].raw
        );
        let g = f[0].gyro_rad_s.expect("gyro");
        assert!(near(g, [-0.002138, -0.003283, -0.005192]), "{g:?}");
        assert_eq!(f[0].t_s, 23.067);
        assert_eq!(f[0].temp_c, None);
    }

    #[test]
    fn decode_mip_sdk_command_packets_are_other_frames() {
        // Same file: an empty 0x01 packet with its checksum, and a 0x0C command.
        let mut s = hex("75650100DB05");
        s.extend(hex("75650C0E0E0F018003D5000A04000A05000A91CE"));
        s.extend(hex(
            "7565011A0201080901010001C200080901010001C200080901010001C2007A91",
        ));
        let (f, st) = run(&s);
        assert_eq!((f.len(), st.other_frames, st.errors()), (0, 3, 0), "{st:?}");
        // And the "unfinished" packet of the file (checksum 0000) is a bad checksum.
        let (_, st) = run(&hex("7565010A0201080901010001C2000000"));
        assert_eq!(st.bad_checksum, 1);
    }

    fn packet(set: u8, payload: &[u8]) -> Vec<u8> {
        let mut p = vec![SYNC1, SYNC2, set, payload.len() as u8];
        p.extend_from_slice(payload);
        let (a, b) = fletcher(&p);
        p.extend([a, b]);
        p
    }

    fn field(desc: u8, data: &[u8]) -> Vec<u8> {
        let mut f = vec![data.len() as u8 + 2, desc];
        f.extend_from_slice(data);
        f
    }

    fn accel(a: [f32; 3]) -> Vec<u8> {
        field(
            FIELD_SCALED_ACCEL,
            &a.iter().flat_map(|v| v.to_be_bytes()).collect::<Vec<_>>(),
        )
    }

    #[test]
    fn decode_mip_gps_time_bad_fields_and_no_accel() {
        let mut gps = accel([0.0, 0.0, -1.0]);
        let mut t = 1234.5f64.to_be_bytes().to_vec();
        t.extend(2300u16.to_be_bytes());
        t.extend(0x1Fu16.to_be_bytes());
        gps.extend(field(FIELD_GPS_TIMESTAMP, &t));
        let overrun = [accel([1.0; 3]), vec![0x10, 0x05, 0x00]].concat();
        let short = field(FIELD_SCALED_ACCEL, &[0; 8]);
        let no_acc = field(FIELD_SCALED_GYRO, &[0; 12]);
        let mut s = packet(DESC_SET_IMU, &gps);
        s.extend(packet(DESC_SET_IMU, &overrun));
        s.extend(packet(DESC_SET_IMU, &short));
        s.extend(packet(DESC_SET_IMU, &no_acc));
        s.extend(packet(0x82, &[0x04, 0x10, 0, 0])); // filter data
        let (f, st) = run(&s);
        assert_eq!(f.len(), 1);
        assert_eq!(f[0].t_s, 2300.0 * 604_800.0 + 1234.5);
        assert_eq!(f[0].raw, [0.0, 0.0, -1.0]);
        assert_eq!((st.bad_field_count, st.other_frames), (2, 2));
    }

    fn stream() -> Vec<u8> {
        let mut s = vec![SYNC1, SYNC2, DESC_SET_IMU]; // a packet cut short
        for k in 0..5u64 {
            let mut p = accel([k as f32, 0.01, -1.0]);
            p.extend(field(FIELD_REFERENCE_TIME, &(k * 5_000_000).to_be_bytes()));
            s.extend(packet(DESC_SET_IMU, &p));
            if k == 2 {
                s.extend([SYNC1, SYNC1, SYNC2, 0x80, 0xFF]);
            }
        }
        s
    }

    #[test]
    fn decode_mip_resync_and_all_two_splits_agree() {
        let s = stream();
        let whole = run(&s);
        assert_eq!(whole.0.len(), 5, "{:?}", whole.1);
        assert_eq!(whole.0[4].t_s, 0.02);
        // The cut-short head fails its checksum over the bytes of the next packet, which is
        // then found; the 0x75 0x65 0x80 0xFF header cannot complete before the end, and the
        // packets it would swallow are found at `finish`.
        assert_eq!(whole.1.bad_checksum, 1, "{:?}", whole.1);
        assert_every_split_agrees(|| MipDecoder::new(None), &s, &whole);
    }

    proptest! {
        #[test]
        fn decode_mip_any_chunking_same_result(
            noise in proptest::collection::vec(any::<u8>(), 0..64),
            at in 0usize..250,
            cuts in proptest::collection::vec(1usize..40, 1..20),
        ) {
            let mut s = stream();
            let at = at.min(s.len());
            s.splice(at..at, noise);
            let whole = run(&s);
            let (frames, stats) = fed(MipDecoder::new(None), &chunked(&s, &cuts));
            prop_assert_eq!(&frames, &whole.0);
            prop_assert_eq!(&stats, &whole.1);
        }
    }
}
