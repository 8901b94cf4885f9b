//! WitMotion 11-byte serial frames (`0x55 TYPE d0..d7 SUM`), wire-formats.md §1.2.
//!
//! `0x51` is the acceleration (`D/32768·16` g, `D3/100` °C); `0x52` the angular rate,
//! `D/32768·2000` °/s, as WitMotion's SDK scales it (`WITMOTION/WitStandardProtocol_JY901`
//! @ 01efb69b, `Linux_C/normal/main.c`: `fGyro[i] = sReg[GX+i] / 32768.0f * 2000.0f`). One
//! output period is a burst of the enabled types in ascending order (`RSW`: `0x51`, then `0x52`,
//! then `0x53` …), so the rate of a `0x52` goes with the `0x51` just before it: an acceleration
//! is held until the next frame says whether its rate follows (at most one output period, or
//! until the stream ends). A lost `0x52` leaves its acceleration without a rate rather than
//! with another period's — a pose's gyro is over exactly its accelerometer's samples.
//!
//! Resynchronisation follows the vendor SDK (`WitSerialDataIn`): a byte that is not `0x55` at
//! the head is dropped, and a complete frame with a wrong checksum loses only its first byte, so
//! a real frame starting inside a corrupted one is still found. Matching the SDK means the daemon
//! accepts exactly the streams the vendor tools accept.

use super::{valid_rate, DecodeStats, Decoder, DEFAULT_RATE_HZ};
use crate::frame::Frame;

const HEADER: u8 = 0x55;
const LEN: usize = 11;
const TYPE_ACC: u8 = 0x51;
const TYPE_GYRO: u8 = 0x52;
/// `0x52` full scale: ±2000 °/s over the int16 range.
const GYRO_FULL_SCALE_DPS: f64 = 2000.0;

/// Incremental decoder for WitMotion streams.
#[derive(Debug, Clone)]
pub struct WitMotionDecoder {
    rate: f64,
    /// Unfinished frame from the previous chunk: starts with `0x55`, at most 10 bytes.
    carry: [u8; LEN - 1],
    carry_len: usize,
    stats: DecodeStats,
    /// The last acceleration, until the frame after it says whether its rate follows.
    pending: Option<Frame>,
}

/// What the bytes at the head of the buffer are.
enum Step {
    Garbage,
    BadSum,
    Frame,
    Incomplete,
}

#[inline]
fn step(s: &[u8]) -> Step {
    match s {
        [HEADER, ..] if s.len() < LEN => Step::Incomplete,
        [HEADER, ..] => {
            let sum = s[..LEN - 1].iter().fold(0u8, |a, &b| a.wrapping_add(b));
            if sum == s[LEN - 1] {
                Step::Frame
            } else {
                Step::BadSum
            }
        }
        _ => Step::Garbage,
    }
}

impl WitMotionDecoder {
    /// `rate_hz` is the device's configured output rate; frames carry no time of their own. An
    /// unusable rate (not finite and positive) falls back to [`DEFAULT_RATE_HZ`].
    pub fn new(rate_hz: f64) -> Self {
        WitMotionDecoder {
            rate: valid_rate(rate_hz).unwrap_or(DEFAULT_RATE_HZ),
            carry: [0; LEN - 1],
            carry_len: 0,
            stats: DecodeStats::default(),
            pending: None,
        }
    }

    /// Consumes one valid frame (`f` has at least 11 bytes and a good checksum).
    #[inline]
    fn frame(&mut self, f: &[u8], out: &mut Vec<Frame>) {
        let d = |k: usize| i16::from_le_bytes([f[2 + 2 * k], f[3 + 2 * k]]) as f64;
        if f[1] != TYPE_ACC {
            // Not a sample of its own (`other_frames`); a rate completes the acceleration
            // before it, and any other type ends its burst.
            self.stats.other_frames += 1;
            if let Some(mut acc) = self.pending.take() {
                if f[1] == TYPE_GYRO {
                    let rad_s = |k: usize| (d(k) / 32768.0 * GYRO_FULL_SCALE_DPS).to_radians();
                    acc.gyro_rad_s = Some([rad_s(0), rad_s(1), rad_s(2)]);
                }
                out.push(acc);
            }
            return;
        }
        out.extend(self.pending.take());
        self.pending = Some(Frame {
            t_s: self.stats.frames as f64 / self.rate,
            raw: [
                d(0) / 32768.0 * 16.0,
                d(1) / 32768.0 * 16.0,
                d(2) / 32768.0 * 16.0,
            ],
            temp_c: Some(d(3) / 100.0),
            gyro_rad_s: None,
        });
        self.stats.frames += 1;
    }

    /// Scans `s` from `p`; returns where the unresolved tail starts.
    #[inline]
    fn scan(&mut self, s: &[u8], mut p: usize, out: &mut Vec<Frame>) -> usize {
        while p < s.len() {
            match step(&s[p..]) {
                Step::Garbage => {
                    self.stats.garbage_bytes += 1;
                    p += 1;
                }
                Step::BadSum => {
                    self.stats.bad_checksum += 1;
                    p += 1;
                }
                Step::Frame => {
                    self.frame(&s[p..p + LEN], out);
                    p += LEN;
                }
                Step::Incomplete => break,
            }
        }
        p
    }
}

impl Decoder for WitMotionDecoder {
    fn feed(&mut self, bytes: &[u8], out: &mut Vec<Frame>) {
        let mut start = 0;
        if self.carry_len > 0 {
            // Resolve the positions inside the carry with the first bytes of this chunk; every
            // frame starting there ends within 10 bytes of the chunk.
            let c = self.carry_len;
            let take = bytes.len().min(LEN - 1);
            let mut tmp = [0u8; 2 * (LEN - 1)];
            tmp[..c].copy_from_slice(&self.carry[..c]);
            tmp[c..c + take].copy_from_slice(&bytes[..take]);
            let n = c + take;
            let mut p = 0;
            while p < c {
                match step(&tmp[p..n]) {
                    Step::Garbage => {
                        self.stats.garbage_bytes += 1;
                        p += 1;
                    }
                    Step::BadSum => {
                        self.stats.bad_checksum += 1;
                        p += 1;
                    }
                    Step::Frame => {
                        let f: [u8; LEN] = {
                            let mut f = [0u8; LEN];
                            f.copy_from_slice(&tmp[p..p + LEN]);
                            f
                        };
                        self.frame(&f, out);
                        p += LEN;
                    }
                    Step::Incomplete => {
                        // Only possible when the whole chunk fit into `tmp`.
                        self.carry_len = n - p;
                        self.carry[..n - p].copy_from_slice(&tmp[p..n]);
                        return;
                    }
                }
            }
            self.carry_len = 0;
            start = p - c;
        }
        let tail = self.scan(bytes, start, out);
        let rest = &bytes[tail.min(bytes.len())..];
        self.carry_len = rest.len();
        self.carry[..rest.len()].copy_from_slice(rest);
    }

    fn finish(&mut self, out: &mut Vec<Frame>) {
        out.extend(self.pending.take());
        // A truncated last frame can never complete.
        self.stats.garbage_bytes += self.carry_len as u64;
        self.carry_len = 0;
    }

    fn stats(&self) -> &DecodeStats {
        &self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decode::testing::fed;

    /// wire-formats.md §9: Ax=28, Ay=-45, Az=2049, T=2534.
    const VECTOR: [u8; 11] = [
        0x55, 0x51, 0x1C, 0x00, 0xD3, 0xFF, 0x01, 0x08, 0xE6, 0x09, 0x8C,
    ];

    fn frame(ty: u8, d: [i16; 4]) -> [u8; 11] {
        let mut f = [0u8; 11];
        f[0] = 0x55;
        f[1] = ty;
        for (k, v) in d.iter().enumerate() {
            f[2 + 2 * k..4 + 2 * k].copy_from_slice(&v.to_le_bytes());
        }
        f[10] = f[..10].iter().fold(0u8, |a, &b| a.wrapping_add(b));
        f
    }

    fn run(bytes: &[u8]) -> (Vec<Frame>, DecodeStats) {
        let mut d = WitMotionDecoder::new(100.0);
        let mut out = Vec::new();
        d.feed(bytes, &mut out);
        d.finish(&mut out);
        (out, d.stats().clone())
    }

    #[test]
    fn decode_witmotion_test_vector() {
        assert_eq!(frame(0x51, [28, -45, 2049, 2534]), VECTOR);
        let (f, st) = run(&VECTOR);
        assert_eq!(st.frames, 1);
        assert_eq!(st.errors(), 0);
        assert_eq!(f[0].raw, [28.0 / 2048.0, -45.0 / 2048.0, 2049.0 / 2048.0]);
        assert!((f[0].raw[0] - 0.01367).abs() < 1e-5);
        assert!((f[0].raw[1] + 0.02197).abs() < 1e-5);
        assert!((f[0].raw[2] - 1.00049).abs() < 1e-5);
        assert_eq!(f[0].temp_c, Some(25.34));
        assert_eq!(f[0].t_s, 0.0);
    }

    #[test]
    fn decode_witmotion_other_types_and_time() {
        let mut s = Vec::new();
        for i in 0..5i16 {
            s.extend_from_slice(&frame(0x51, [i, 0, 2048, 2500]));
            s.extend_from_slice(&frame(0x52, [1, 2, 3, 4]));
            s.extend_from_slice(&frame(0x53, [1, 2, 3, 4]));
        }
        let mut d = WitMotionDecoder::new(200.0);
        let mut out = Vec::new();
        d.feed(&s, &mut out);
        d.finish(&mut out);
        assert_eq!(d.stats().frames, 5);
        assert_eq!(d.stats().other_frames, 10);
        assert_eq!(d.stats().errors(), 0);
        assert_eq!(out[4].t_s, 4.0 / 200.0);
        assert_eq!(out[4].raw[0], 4.0 / 2048.0);
        // Each 0x52 goes with the acceleration of its burst.
        let w = |x: f64| (x / 32768.0 * 2000.0).to_radians();
        assert!(out
            .iter()
            .all(|f| f.gyro_rad_s == Some([w(1.0), w(2.0), w(3.0)])));
    }

    #[test]
    fn decode_witmotion_angular_rate_scale_and_a_damaged_rate_frame() {
        // 0x52: 16384 counts is half of ±2000 °/s; −32768 the full negative scale.
        let gyro = frame(0x52, [16384, -32768, 164, 0]);
        let mut s = Vec::new();
        s.extend_from_slice(&VECTOR);
        s.extend_from_slice(&gyro);
        s.extend_from_slice(&VECTOR);
        let mut bad = gyro;
        bad[10] ^= 0x40; // a bad checksum
        s.extend_from_slice(&bad);
        s.extend_from_slice(&VECTOR);
        s.extend_from_slice(&gyro[..6]); // torn: cut by the next frame
        s.extend_from_slice(&VECTOR);
        s.extend_from_slice(&gyro);
        // A rate with no acceleration before it (its own was lost) goes with none.
        s.extend_from_slice(&gyro);
        let (f, st) = run(&s);
        assert_eq!(f.len(), 4);
        let g = f[0].gyro_rad_s.expect("a rate");
        assert!((g[0] - 1000f64.to_radians()).abs() < 1e-12, "{g:?}");
        assert!((g[1] + 2000f64.to_radians()).abs() < 1e-12, "{g:?}");
        assert!((g[2] - (164.0 / 32768.0 * 2000.0f64).to_radians()).abs() < 1e-12);
        // The damaged rate frames are counted and give their acceleration no rate.
        assert_eq!(st.bad_checksum, 2, "{st:?}");
        assert_eq!((f[1].gyro_rad_s, f[2].gyro_rad_s), (None, None));
        assert_eq!(f[3].gyro_rad_s, Some(g));
        assert_eq!((st.frames, st.other_frames), (4, 3));
        // Byte by byte gives the same.
        let bytes: Vec<&[u8]> = s.chunks(1).collect();
        assert_eq!(fed(WitMotionDecoder::new(100.0), &bytes), (f, st));
    }

    #[test]
    fn decode_witmotion_garbage_and_bad_checksum_resync() {
        let mut s = vec![0x00, 0xFF, 0x12]; // 3 garbage bytes
        s.extend_from_slice(&VECTOR);
        let mut bad = VECTOR;
        bad[10] ^= 0x01; // wrong checksum: header dropped, then 10 bytes of non-0x55 garbage
        s.extend_from_slice(&bad);
        s.extend_from_slice(&VECTOR);
        s.extend_from_slice(&VECTOR[..4]); // truncated at the end
        let (f, st) = run(&s);
        assert_eq!(f.len(), 2);
        assert_eq!(st.bad_checksum, 1);
        assert_eq!(st.garbage_bytes, 3 + 10 + 4);
        assert_eq!(f[1].t_s, 0.01);
        // Byte by byte gives the same.
        let bytes: Vec<&[u8]> = s.chunks(1).collect();
        assert_eq!(fed(WitMotionDecoder::new(100.0), &bytes), (f, st));
    }

    #[test]
    fn decode_witmotion_frame_inside_corrupt_frame_found() {
        // A 0x55 header whose frame is cut short by a real frame: the SDK drops only one byte
        // per checksum failure, so the real frame is still decoded.
        let mut s = vec![0x55, 0x51, 0x00];
        s.extend_from_slice(&VECTOR);
        s.extend_from_slice(&VECTOR);
        let (f, st) = run(&s);
        assert_eq!(f.len(), 2);
        assert_eq!(st.bad_checksum, 1);
        assert_eq!(st.garbage_bytes, 2);
    }

    #[test]
    fn decode_witmotion_all_splits_of_small_stream() {
        let mut s = vec![0x55, 0x01];
        s.extend_from_slice(&VECTOR);
        s.extend_from_slice(&[0x55; 5]);
        s.extend_from_slice(&frame(0x53, [9, 9, 9, 9]));
        s.extend_from_slice(&VECTOR);
        let whole = run(&s);
        for a in 0..=s.len() {
            for b in a..=s.len() {
                let mut d = WitMotionDecoder::new(100.0);
                let mut out = Vec::new();
                d.feed(&s[..a], &mut out);
                d.feed(&s[a..b], &mut out);
                d.feed(&s[b..], &mut out);
                d.finish(&mut out);
                assert_eq!((&out, d.stats()), (&whole.0, &whole.1), "split {a} {b}");
            }
        }
    }
}
