//! What the three vendor IMU protocols (Xsens MTData2, VectorNav binary, MicroStrain MIP) share:
//! a framer that carries the torn tail of a chunk, and a clock that turns a device's own time
//! field into a monotone `t_s`.
//!
//! The framer follows the rule the WitMotion decoder takes from its vendor SDK, for the same
//! reason: a frame whose checksum fails loses only its first byte, so a real frame that starts
//! inside a corrupted one is still found. Every decision about the bytes at a position depends on
//! those bytes alone, never on how many more happen to be buffered, which is what makes the
//! frames and counters independent of how the stream is split into chunks.

use super::{DecodeStats, DEFAULT_RATE_HZ};
use crate::frame::Frame;

/// What the bytes at the head of the buffer are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Step {
    /// Not the start of a frame: drop one byte.
    Garbage,
    /// A complete frame whose checksum fails: drop one byte.
    BadSum,
    /// A valid frame of this many bytes.
    Frame(usize),
    /// More bytes are needed to decide.
    Incomplete,
}

/// One protocol: how to recognise a frame, and what to do with a valid one.
pub(crate) trait Protocol {
    /// Classifies the bytes at the head of `s`. Must return [`Step::Incomplete`] only when
    /// `s` is shorter than the frame it would need to decide, and never a frame longer than
    /// [`Protocol::MAX_FRAME`]: that bounds the carried tail.
    fn step(&self, s: &[u8]) -> Step;
    /// Consumes one frame that [`Protocol::step`] accepted.
    fn frame(&mut self, f: &[u8], out: &mut Vec<Frame>);
    /// The counters.
    fn stats_mut(&mut self) -> &mut DecodeStats;
    /// Longest frame `step` accepts or waits for.
    const MAX_FRAME: usize;
}

/// `impl Decoder` for a vendor protocol's decoder: a struct holding its [`Framer`] as `framer`
/// and its [`Protocol`] state as `p` (with the counters in `p.stats`). The three decoders
/// differ only in the protocol.
macro_rules! framed_decoder {
    ($decoder:ty) => {
        impl $crate::decode::Decoder for $decoder {
            fn feed(&mut self, bytes: &[u8], out: &mut Vec<$crate::frame::Frame>) {
                self.framer.feed(&mut self.p, bytes, out);
            }

            fn finish(&mut self, out: &mut Vec<$crate::frame::Frame>) {
                self.framer.finish(&mut self.p, out);
            }

            fn stats(&self) -> &$crate::decode::DecodeStats {
                &self.p.stats
            }
        }
    };
}
pub(crate) use framed_decoder;

/// The unresolved tail of the stream: always shorter than the protocol's longest frame.
#[derive(Debug, Clone, Default)]
pub(crate) struct Framer {
    carry: Vec<u8>,
}

impl Framer {
    /// Scans `s` from the start; returns where the unresolved tail begins. With `at_end`, a
    /// frame that cannot complete is dropped byte by byte, so frames inside a truncated one are
    /// still found.
    fn scan<P: Protocol>(p: &mut P, s: &[u8], at_end: bool, out: &mut Vec<Frame>) -> usize {
        let mut i = 0;
        while i < s.len() {
            match p.step(&s[i..]) {
                Step::Garbage => {
                    p.stats_mut().garbage_bytes += 1;
                    i += 1;
                }
                Step::Incomplete if at_end => {
                    p.stats_mut().garbage_bytes += 1;
                    i += 1;
                }
                Step::BadSum => {
                    p.stats_mut().bad_checksum += 1;
                    i += 1;
                }
                Step::Frame(n) => {
                    let n = n.clamp(1, s.len() - i);
                    p.frame(&s[i..i + n], out);
                    i += n;
                }
                Step::Incomplete => break,
            }
        }
        i
    }

    /// Feeds a chunk: frames completed so far go to `out`, the torn tail is kept.
    pub(crate) fn feed<P: Protocol>(&mut self, p: &mut P, bytes: &[u8], out: &mut Vec<Frame>) {
        if self.carry.is_empty() {
            let used = Self::scan(p, bytes, false, out);
            self.carry.extend_from_slice(&bytes[used..]);
        } else {
            // The carry is shorter than one frame, so copying it with the new chunk costs at
            // most one frame per chunk.
            self.carry.extend_from_slice(bytes);
            let buf = std::mem::take(&mut self.carry);
            let used = Self::scan(p, &buf, false, out);
            self.carry = buf;
            self.carry.drain(..used);
        }
        debug_assert!(self.carry.len() < P::MAX_FRAME.max(1));
    }

    /// End of stream: whatever is left cannot complete.
    pub(crate) fn finish<P: Protocol>(&mut self, p: &mut P, out: &mut Vec<Frame>) {
        let buf = std::mem::take(&mut self.carry);
        Self::scan(p, &buf, true, out);
    }
}

/// A device time reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum DeviceTime {
    /// A counter of `per_s` ticks a second that wraps at `modulus` (`None`: never in practice,
    /// e.g. 64-bit nanoseconds).
    Ticks {
        value: u64,
        modulus: Option<u64>,
        per_s: f64,
    },
    /// Seconds on a scale that does not wrap (GPS time of week plus weeks).
    Seconds(f64),
}

impl DeviceTime {
    fn seconds(self) -> f64 {
        match self {
            DeviceTime::Ticks { value, per_s, .. } => value as f64 / per_s,
            DeviceTime::Seconds(s) => s,
        }
    }

    fn same_scale(self, other: DeviceTime) -> bool {
        match (self, other) {
            (
                DeviceTime::Ticks { modulus, per_s, .. },
                DeviceTime::Ticks {
                    modulus: m2,
                    per_s: p2,
                    ..
                },
            ) => modulus == m2 && per_s == p2,
            (DeviceTime::Seconds(_), DeviceTime::Seconds(_)) => true,
            _ => false,
        }
    }
}

/// Largest device time in seconds taken as a time.
const MAX_SECONDS: f64 = 1e12;

/// Turns the device's own time field into a `t_s` that never goes backwards.
///
/// The rule, the same for all three protocols:
/// - the first frame gets the device's time as is (seconds since the device started, for the
///   fields we read), so a log and the device's own tools agree;
/// - a counter that wraps (Xsens SampleTimeFine, 32 bits at 10 kHz, every 4.97 days; an Xsens
///   PacketCounter) is unwrapped: a forward step of less than half the counter's range is time
///   passing, gaps (dropped frames, an unplug) included;
/// - a step backwards (a reset of the device, or more than half the range forward), a repeated
///   time, a change of time field, or a frame without a time field re-bases the clock: that
///   frame gets the previous `t_s` plus the last forward step seen (else `1/rate_hz`), and time
///   runs on from there.
///
/// So `t_s` is strictly increasing whatever the device does, and exact where the device is
/// regular: ticks are accumulated as integers and divided once.
#[derive(Debug, Clone)]
pub(crate) struct DeviceClock {
    fallback_step_s: f64,
    last_step_s: Option<f64>,
    last_t_s: Option<f64>,
    prev: Option<DeviceTime>,
    /// `t_s` at the base, the reading at the base, and ticks since the base.
    base_t_s: f64,
    base: Option<DeviceTime>,
    ticks_since_base: u64,
}

impl DeviceClock {
    /// `rate_hz`: only for frames without time and for re-basing before any step was seen; an
    /// unusable rate falls back to [`DEFAULT_RATE_HZ`].
    pub(crate) fn new(rate_hz: Option<f64>) -> Self {
        let rate = rate_hz
            .and_then(super::valid_rate)
            .unwrap_or(DEFAULT_RATE_HZ);
        DeviceClock {
            fallback_step_s: 1.0 / rate,
            last_step_s: None,
            last_t_s: None,
            prev: None,
            base_t_s: 0.0,
            base: None,
            ticks_since_base: 0,
        }
    }

    /// The nominal rate, for protocols whose only time is a sample counter.
    pub(crate) fn rate_hz(&self) -> f64 {
        1.0 / self.fallback_step_s
    }

    /// `t_s` of a frame with this time reading (or none).
    pub(crate) fn at(&mut self, now: Option<DeviceTime>) -> f64 {
        // Seconds beyond any real clock (GPS weeks end near 4e10 s) are no time at all: they
        // would make `t_s` overflow.
        let now = now.filter(|n| match n {
            DeviceTime::Seconds(s) => s.abs() <= MAX_SECONDS,
            DeviceTime::Ticks { per_s, .. } => per_s.is_finite() && *per_s > 0.0,
        });
        let cont = match (self.prev, now, self.base) {
            (Some(a), Some(b), Some(base)) if a.same_scale(b) && base.same_scale(b) => {
                match (a, b, base) {
                    (
                        DeviceTime::Ticks {
                            value: va, modulus, ..
                        },
                        DeviceTime::Ticks {
                            value: vb, per_s, ..
                        },
                        _,
                    ) => {
                        let d = match modulus {
                            Some(m) if m > 0 => {
                                let (va, vb) = (va % m, vb % m);
                                let d = if vb >= va { vb - va } else { m - va + vb };
                                (d <= m / 2).then_some(d)
                            }
                            _ => vb.checked_sub(va),
                        };
                        d.filter(|&d| d > 0).and_then(|d| {
                            let total = self.ticks_since_base.checked_add(d)?;
                            Some((total, self.base_t_s + total as f64 / per_s))
                        })
                    }
                    (DeviceTime::Seconds(sa), DeviceTime::Seconds(sb), DeviceTime::Seconds(s0)) => {
                        (sb > sa && (sb - s0).is_finite()).then_some((0, self.base_t_s + (sb - s0)))
                    }
                    _ => None,
                }
            }
            _ => None,
        };
        let t = match (cont, self.last_t_s) {
            (Some((ticks, t)), Some(last)) if t > last => {
                self.ticks_since_base = ticks;
                self.last_step_s = Some(t - last);
                t
            }
            (_, None) => {
                let t = now.map_or(0.0, |n| n.seconds());
                let t = if t.is_finite() { t } else { 0.0 };
                self.rebase(t, now);
                t
            }
            (_, Some(last)) => {
                // `next_up`: a step below the resolution of a large `t_s` still moves it.
                let t =
                    (last + self.last_step_s.unwrap_or(self.fallback_step_s)).max(last.next_up());
                self.rebase(t, now);
                t
            }
        };
        self.prev = now;
        self.last_t_s = Some(t);
        t
    }

    fn rebase(&mut self, t: f64, now: Option<DeviceTime>) {
        self.base_t_s = t;
        self.base = now;
        self.ticks_since_base = 0;
    }
}

/// Big-endian and little-endian readers that cannot panic: `None` past the end.
pub(crate) fn be_u16(s: &[u8], i: usize) -> Option<u16> {
    Some(u16::from_be_bytes(s.get(i..i + 2)?.try_into().ok()?))
}

pub(crate) fn be_u32(s: &[u8], i: usize) -> Option<u32> {
    Some(u32::from_be_bytes(s.get(i..i + 4)?.try_into().ok()?))
}

pub(crate) fn be_u64(s: &[u8], i: usize) -> Option<u64> {
    Some(u64::from_be_bytes(s.get(i..i + 8)?.try_into().ok()?))
}

pub(crate) fn be_f32(s: &[u8], i: usize) -> Option<f64> {
    be_u32(s, i).map(|b| f32::from_bits(b) as f64)
}

pub(crate) fn be_f64(s: &[u8], i: usize) -> Option<f64> {
    be_u64(s, i).map(f64::from_bits)
}

pub(crate) fn le_u16(s: &[u8], i: usize) -> Option<u16> {
    Some(u16::from_le_bytes(s.get(i..i + 2)?.try_into().ok()?))
}

pub(crate) fn le_u64(s: &[u8], i: usize) -> Option<u64> {
    Some(u64::from_le_bytes(s.get(i..i + 8)?.try_into().ok()?))
}

pub(crate) fn le_f32(s: &[u8], i: usize) -> Option<f64> {
    Some(f32::from_le_bytes(s.get(i..i + 4)?.try_into().ok()?) as f64)
}

/// Three consecutive values read by `f` at `i`, `i + w`, `i + 2w`.
pub(crate) fn vec3(
    s: &[u8],
    i: usize,
    w: usize,
    f: fn(&[u8], usize) -> Option<f64>,
) -> Option<[f64; 3]> {
    Some([f(s, i)?, f(s, i + w)?, f(s, i + 2 * w)?])
}

/// Records the first problem, as the text decoder does, so a user can look.
pub(crate) fn note(stats: &mut DecodeStats, what: impl FnOnce() -> String) {
    if stats.first_error.is_none() {
        stats.first_error = Some(what());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ticks(value: u64, modulus: Option<u64>, per_s: f64) -> Option<DeviceTime> {
        Some(DeviceTime::Ticks {
            value,
            modulus,
            per_s,
        })
    }

    #[test]
    fn clock_unwraps_a_32_bit_counter() {
        let mut c = DeviceClock::new(None);
        let m = Some(1u64 << 32);
        let start = (1u64 << 32) - 200;
        assert_eq!(c.at(ticks(start, m, 1e4)), start as f64 / 1e4);
        // Across the wrap: 100 ticks per frame.
        let t1 = c.at(ticks(start + 100, m, 1e4));
        let t2 = c.at(ticks(0, m, 1e4));
        let t3 = c.at(ticks(100, m, 1e4));
        assert_eq!(t1, start as f64 / 1e4 + 0.01);
        assert!((t2 - t1 - 0.01).abs() < 1e-9, "{t1} {t2}");
        assert!((t3 - t2 - 0.01).abs() < 1e-9, "{t2} {t3}");
    }

    #[test]
    fn clock_survives_a_reset_and_missing_times() {
        let mut c = DeviceClock::new(Some(50.0));
        let ns = |v: u64| ticks(v, None, 1e9);
        assert_eq!(c.at(ns(5_000_000_000)), 5.0);
        assert_eq!(c.at(ns(5_010_000_000)), 5.01);
        // A reset: the device's time starts again near zero; ours goes on by the last step.
        let t = c.at(ns(1_000_000));
        assert!((t - 5.02).abs() < 1e-12, "{t}");
        let t2 = c.at(ns(11_000_000));
        assert!((t2 - 5.03).abs() < 1e-12, "{t2}");
        // A repeated time is not allowed to stall the clock.
        let t3 = c.at(ns(11_000_000));
        assert!(t3 > t2);
        // No time at all: the last step again.
        let t4 = c.at(None);
        assert!((t4 - t3 - 0.01).abs() < 1e-12);
        // Without any step seen, the configured rate.
        let mut c = DeviceClock::new(Some(50.0));
        assert_eq!(c.at(None), 0.0);
        assert_eq!(c.at(None), 0.02);
    }

    #[test]
    fn clock_seconds_scale_and_unusable_rates() {
        let mut c = DeviceClock::new(Some(f64::NAN));
        assert_eq!(c.rate_hz(), DEFAULT_RATE_HZ);
        assert_eq!(c.at(Some(DeviceTime::Seconds(100.0))), 100.0);
        assert_eq!(c.at(Some(DeviceTime::Seconds(100.5))), 100.5);
        let t = c.at(Some(DeviceTime::Seconds(f64::NAN)));
        assert!(t > 100.5 && t.is_finite());
        let mut c = DeviceClock::new(None);
        assert_eq!(c.at(Some(DeviceTime::Seconds(f64::INFINITY))), 0.0);
        assert_eq!(c.at(Some(DeviceTime::Seconds(1e300))), 0.01);
        // Near the top of a u64 nanosecond count a 1 ns step is below f64 resolution; the
        // clock still moves forwards.
        let mut c = DeviceClock::new(None);
        let a = c.at(ticks(u64::MAX - 10, None, 1e9));
        let b = c.at(ticks(u64::MAX - 9, None, 1e9));
        let d = c.at(ticks(u64::MAX - 8, None, 1e9));
        assert!(a < b && b < d, "{a} {b} {d}");
    }
}
