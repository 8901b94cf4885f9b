//! Xsens MTi (Xbus) `MTData2` messages: `FA FF 36 LEN data CS`.
//!
//! Layout, from the Xsens MT Low-Level Communication Protocol as implemented by two independent
//! open-source readers that agree on every point used here: `einride/xsens-go` (`message.go`,
//! `mtdata2.go`, `fixedpoint.go`, `dataidentifier.go`; its `testdata/` are recordings of a real
//! MTi with the values its decoder produced, and our tests decode them) and the `xsens-mti`
//! crate 0.7.0 (`src/message/frame.rs`, `src/wire/data_id.rs`); the checksum rule as ArduPilot's
//! `AP_ExternalAHRS_Xsens_Parser.cpp` has it (rust-ecosystem.md §5), wire-formats.md §6.2.
//!
//! - Frame: preamble `FA`, bus id `FF`, message id (`36` = MTData2), length; a length of `FF`
//!   means a 2-byte big-endian extended length follows (at most 2048). Then the data and one
//!   checksum byte chosen so that the sum of every byte after the preamble, checksum included,
//!   is 0 mod 256.
//! - Data: items `XDI (u16 BE) size (u8) value (BE)`. The XDI's low nibble is the precision
//!   (bits 0–1: 0 float32, 1 fp12.20 in an i32, 2 fp16.32 in 6 bytes — fraction u32 then integer
//!   i16 —, 3 float64) and the frame (bits 2–3: ENU, NED, NWU).
//! - Items used: `0x4020` Acceleration (m/s², the device's calibrated output), `0x8020`
//!   RateOfTurn (rad/s), `0x0810` Temperature (°C), `0x1060` SampleTimeFine (u32, 10 kHz ticks),
//!   `0x1020` PacketCounter (u16), and `0xA010` RawAccGyrMagTemp (u16 ADC counts, 20 bytes).
//!
//! Which acceleration: `0x4020` when the frame has it, else the raw ADC counts of `0xA010` (the
//! only truly uncalibrated accelerometer output; its gyro and temperature words are left alone,
//! their scales are not published). A device sends the same items in every frame, so a stream
//! does not switch between the two. `raw` is whatever the device sent, in its frame (ENU, NED or
//! NWU — the fit is indifferent to the sign convention); all four precisions are read.
//!
//! Time: SampleTimeFine when present, else PacketCounter at `rate_hz`, else `rate_hz` alone;
//! see [`super::vendor::DeviceClock`] for wraps and resets.
//!
//! Why not the `xsens-mti` crate (0.7.0, no_std, byte-slice API): its byte decoder resets to
//! the preamble search after a checksum failure and so loses a frame that starts inside a
//! corrupted one, counts every failure as one "invalid" (no garbage/checksum distinction), reads
//! fp16.32 values as 8 bytes where the protocol (and the recorded frames) have 6, and has no
//! RawAccGyrMagTemp. What we need from it is ~150 lines.
//!
//! Counters: a checksum-valid message that is not MTData2, or MTData2 without acceleration, is
//! an `other_frame`; an MTData2 whose item list overruns its data, or whose acceleration item
//! has the wrong size for its precision, is a `bad_field_count`; NaN/∞ values are `non_finite`.

use super::vendor::framed_decoder;
use super::vendor::{self, be_u16, be_u32, DeviceClock, DeviceTime, Framer, Protocol, Step};
use super::DecodeStats;
use crate::frame::Frame;

const PREAMBLE: u8 = 0xFA;
const BUS_MASTER: u8 = 0xFF;
const MID_MTDATA2: u8 = 0x36;
/// Longest extended data length the protocol allows.
const MAX_EXT_LEN: usize = 2048;

// Item identifiers, precision and frame bits cleared.
/// Acceleration, 3 values, m/s².
pub const XDI_ACCELERATION: u16 = 0x4020;
/// RateOfTurn, 3 values, rad/s.
pub const XDI_RATE_OF_TURN: u16 = 0x8020;
/// Temperature, 1 value, °C.
pub const XDI_TEMPERATURE: u16 = 0x0810;
/// SampleTimeFine, u32, 10 kHz ticks.
pub const XDI_SAMPLE_TIME_FINE: u16 = 0x1060;
/// PacketCounter, u16.
pub const XDI_PACKET_COUNTER: u16 = 0x1020;
/// RawAccGyrMagTemp: 9 × u16 ADC counts (acc, gyr, mag) and a raw temperature word.
pub const XDI_RAW_ACC_GYR_MAG_TEMP: u16 = 0xA010;

/// SampleTimeFine counts 10 kHz ticks.
pub const SAMPLE_TIME_FINE_HZ: f64 = 10_000.0;

/// Incremental decoder for Xsens MTData2 streams.
#[derive(Debug, Clone)]
pub struct XsensDecoder {
    framer: Framer,
    p: Xsens,
}

#[derive(Debug, Clone)]
struct Xsens {
    clock: DeviceClock,
    stats: DecodeStats,
}

/// Byte width of one value at an XDI's precision.
fn width(xdi: u16) -> usize {
    match xdi & 0x3 {
        0 | 1 => 4,
        2 => 6,
        _ => 8,
    }
}

/// One value at `i` in the XDI's precision.
fn value(xdi: u16, s: &[u8], i: usize) -> Option<f64> {
    match xdi & 0x3 {
        0 => vendor::be_f32(s, i),
        1 => be_u32(s, i).map(|b| b as i32 as f64 / 1_048_576.0),
        2 => {
            let frac = be_u32(s, i)? as i64;
            let int = be_u16(s, i + 4)? as i16 as i64;
            Some(((int << 32) | frac) as f64 / 4_294_967_296.0)
        }
        _ => vendor::be_f64(s, i),
    }
}

/// What one MTData2 message carries that we use.
#[derive(Default)]
struct Items {
    acc: Option<[f64; 3]>,
    raw_acc: Option<[f64; 3]>,
    gyro: Option<[f64; 3]>,
    temp_c: Option<f64>,
    sample_time_fine: Option<u32>,
    packet_counter: Option<u16>,
}

/// Why an MTData2 message was not used.
enum Bad {
    Overrun,
    Size(u16),
}

fn items(data: &[u8]) -> Result<Items, Bad> {
    let mut it = Items::default();
    let mut i = 0;
    while i < data.len() {
        let (Some(xdi), Some(&size)) = (be_u16(data, i), data.get(i + 2)) else {
            return Err(Bad::Overrun);
        };
        let v = i + 3;
        let size = size as usize;
        let Some(val) = data.get(v..v + size) else {
            return Err(Bad::Overrun);
        };
        let vec3 = || {
            (size == 3 * width(xdi))
                .then(|| {
                    Some([
                        value(xdi, val, 0)?,
                        value(xdi, val, width(xdi))?,
                        value(xdi, val, 2 * width(xdi))?,
                    ])
                })
                .flatten()
        };
        match xdi & 0xFFF0 {
            XDI_ACCELERATION => it.acc = Some(vec3().ok_or(Bad::Size(xdi))?),
            XDI_RATE_OF_TURN => it.gyro = vec3(),
            XDI_TEMPERATURE if size == width(xdi) => it.temp_c = value(xdi, val, 0),
            XDI_SAMPLE_TIME_FINE if size == 4 => it.sample_time_fine = be_u32(val, 0),
            XDI_PACKET_COUNTER if size == 2 => it.packet_counter = be_u16(val, 0),
            XDI_RAW_ACC_GYR_MAG_TEMP if size == 20 => {
                let w = |k: usize| be_u16(val, 2 * k).map(f64::from);
                it.raw_acc = Some([w(0), w(1), w(2)]).and_then(|[a, b, c]| Some([a?, b?, c?]));
            }
            _ => {}
        }
        i = v + size;
    }
    Ok(it)
}

impl Protocol for Xsens {
    const MAX_FRAME: usize = 6 + MAX_EXT_LEN + 1;

    fn step(&self, s: &[u8]) -> Step {
        match s {
            [PREAMBLE] | [PREAMBLE, BUS_MASTER] | [PREAMBLE, BUS_MASTER, _] => Step::Incomplete,
            [PREAMBLE, BUS_MASTER, _, len, ..] => {
                let total = if *len == 0xFF {
                    match be_u16(s, 4) {
                        None => return Step::Incomplete,
                        Some(ext) if ext as usize > MAX_EXT_LEN => return Step::Garbage,
                        Some(ext) => 6 + ext as usize + 1,
                    }
                } else {
                    4 + *len as usize + 1
                };
                match s.get(1..total) {
                    None => Step::Incomplete,
                    Some(f) if f.iter().fold(0u8, |a, &b| a.wrapping_add(b)) == 0 => {
                        Step::Frame(total)
                    }
                    Some(_) => Step::BadSum,
                }
            }
            _ => Step::Garbage,
        }
    }

    fn frame(&mut self, f: &[u8], out: &mut Vec<Frame>) {
        let (mid, data) = match f {
            [_, _, mid, 0xFF, _, _, data @ .., _] => (*mid, data),
            [_, _, mid, _, data @ .., _] => (*mid, data),
            _ => (0, &[][..]),
        };
        if mid != MID_MTDATA2 {
            self.stats.other_frames += 1;
            return;
        }
        let it = match items(data) {
            Ok(it) => it,
            Err(e) => {
                self.stats.bad_field_count += 1;
                let n = self.stats.frames;
                vendor::note(&mut self.stats, || match e {
                    Bad::Overrun => format!("after frame {n}: MTData2 items overrun the message"),
                    Bad::Size(x) => {
                        format!("after frame {n}: item 0x{x:04X} has the wrong size")
                    }
                });
                return;
            }
        };
        let Some(raw) = it.acc.or(it.raw_acc) else {
            self.stats.other_frames += 1;
            return;
        };
        if !raw.iter().all(|v| v.is_finite()) {
            self.stats.non_finite += 1;
            let n = self.stats.frames;
            vendor::note(&mut self.stats, || {
                format!("after frame {n}: acceleration is not finite")
            });
            return;
        }
        let time = match (it.sample_time_fine, it.packet_counter) {
            (Some(t), _) => Some(DeviceTime::Ticks {
                value: t as u64,
                modulus: Some(1 << 32),
                per_s: SAMPLE_TIME_FINE_HZ,
            }),
            (None, Some(c)) => Some(DeviceTime::Ticks {
                value: c as u64,
                modulus: Some(1 << 16),
                per_s: self.clock.rate_hz(),
            }),
            (None, None) => None,
        };
        out.push(Frame {
            t_s: self.clock.at(time),
            raw,
            temp_c: it.temp_c.filter(|t| t.is_finite()),
            gyro_rad_s: it.gyro.filter(|g| g.iter().all(|v| v.is_finite())),
        });
        self.stats.frames += 1;
    }

    fn stats_mut(&mut self) -> &mut DecodeStats {
        &mut self.stats
    }
}

impl XsensDecoder {
    /// `rate_hz`: the output rate, used only when frames carry neither SampleTimeFine nor
    /// PacketCounter (and to re-base the clock before a step was seen).
    pub fn new(rate_hz: Option<f64>) -> Self {
        XsensDecoder {
            framer: Framer::default(),
            p: Xsens {
                clock: DeviceClock::new(rate_hz),
                stats: DecodeStats::default(),
            },
        }
    }
}

framed_decoder!(XsensDecoder);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decode::testing::{assert_every_split_agrees, chunked, fed, hex};
    use proptest::prelude::*;

    fn run(bytes: &[u8]) -> (Vec<Frame>, DecodeStats) {
        fed(XsensDecoder::new(None), &[bytes])
    }

    // Recorded MTi output from `einride/xsens-go` @ cab43081c6079641d7196dcb298e6c5a9fd09689,
    // `testdata/<n>/output.bin` (first message of each), with the values its decoder wrote to
    // `testdata/<n>/output.golden`. Four precisions of the same device.
    /// testdata/1: float32.
    const REC_F32: &str = "faff3662102002a9861060040314ed5310100c07440be007e301140d2f1837e0200401\
        80000740200cbc8e5466c0e82f10bf9ad29e40100cb935269fbd949930bc46234680200cbb425c343b1068df3a\
        e1c7e58030103f800001b778c7f03738d82737107feef7";
    /// testdata/2: fp12.20.
    const REC_FP1220: &str =
        "faff365f102002a9ea106004031518da10100c0e14204007e301140d2f1937e0100105\
        40210c00007d65ff8bb2caffebfc2e40110c00000141fffed645ffffccc580210cfffffb1b000003acffffffa6\
        80311000100001fffffffa00000005000000006a";
    /// testdata/3: fp16.32.
    const REC_FP1632: &str = "faff3679102002aa4e1060040315446e10100c14f80ac007e301140d2f1a37e0100105\
        4022120bd2d9600000bc86a000fff8c82ab000fffe401212001e139f0000ed67c100fffffce1a784ffff802212\
        00479ad20000006d5fbf0000ff0a3905ffff80321800000001000100005ba6000000008c010000fffec569ffff5d";
    /// testdata/4: float64.
    const REC_F64: &str = "faff3693102002aab210600403156ff210100c1bc38b4007e301140d2f1b37e0100105\
        4023183f7132f3a0000000c01d0038a0000000bff3678d800000004013183f05f57a00000000bfb28f80200000\
        00bf88d67f800000008023183f149ade600000013f353d8280000000bf1850fdc00000008033203ff000000000\
        00013e9a5fd4e00000003ebb3002e0000001be9f1ffd00000000cf";
    /// testdata/5, second message: Temperature (0x0810) and no acceleration.
    const REC_TEMP_ONLY: &str =
        "faff3646102002ab1710600403159b861070040000143610100c22a775c007e30114\
        0d2f1c37e020040180000508100442134000c0200c3d85d1ec3e44671a3e1aa06930100400018c1073";

    fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
    }

    #[test]
    fn decode_xsens_recorded_frames_match_their_golden_values() {
        let (f, st) = run(&hex(REC_F32));
        assert_eq!((st.frames, st.errors()), (1, 0), "{st:?}");
        // output.golden: float32 values printed in full, so equality after the f32 → f64 cast.
        assert_eq!(
            f[0].raw,
            [
                -0.017374228686094284,
                -7.255744934082031,
                -1.209552526473999
            ]
        );
        assert_eq!(
            f[0].gyro_rad_s,
            Some([
                -0.002965700812637806,
                0.0022035164292901754,
                0.0017225710907950997
            ])
        );
        // SampleTimeFine 51703123 ticks of 100 µs.
        assert_eq!(f[0].t_s, 51703123.0 / 1e4);
        assert_eq!(f[0].temp_c, None);

        let (f, st) = run(&hex(REC_FP1220));
        assert_eq!((st.frames, st.errors()), (1, 0), "{st:?}");
        assert_eq!(
            f[0].raw,
            [0.03061389923095703, -7.268850326538086, -1.2509326934814453]
        );
        assert_eq!(
            f[0].gyro_rad_s,
            Some([
                -0.0011949539184570312,
                0.000896453857421875,
                -8.58306884765625e-05
            ])
        );
        assert_eq!(f[0].t_s, 51714266.0 / 1e4);

        let (f, st) = run(&hex(REC_FP1632));
        assert_eq!((st.frames, st.errors()), (1, 0), "{st:?}");
        // The golden file prints float64 of the 48-bit value; allow the last digit.
        assert!(
            close(
                f[0].raw,
                [0.04618605226278305, -7.263570785522461, -1.2180986404418945],
                1e-12
            ),
            "{:?}",
            f[0].raw
        );
        assert!(close(
            f[0].gyro_rad_s.expect("gyro"),
            [
                0.0010926020331680775,
                0.0016689149197191,
                -0.0037502634804695845
            ],
            1e-12
        ));
        assert_eq!(f[0].t_s, 51725422.0 / 1e4);

        let (f, st) = run(&hex(REC_F64));
        assert_eq!((st.frames, st.errors()), (1, 0), "{st:?}");
        assert_eq!(
            f[0].raw,
            [
                0.004198981914669275,
                -7.250216007232666,
                -1.2127814292907715
            ]
        );
        assert_eq!(
            f[0].gyro_rad_s,
            Some([
                7.860166806494818e-05,
                0.00032410083804279566,
                -9.27595974644646e-05
            ])
        );

        // Temperature 36.8125 °C is read, but a frame without acceleration is another frame.
        let rec = hex(REC_TEMP_ONLY);
        let (f, st) = run(&rec);
        assert_eq!((f.len(), st.other_frames, st.errors()), (0, 1, 0));
        let data = &rec[4..rec.len() - 1];
        let it = items(data).ok().expect("items");
        assert_eq!(it.temp_c, Some(36.8125));
        assert_eq!(it.sample_time_fine, Some(51747718));
        assert_eq!(it.packet_counter, Some(43799));
    }

    /// An MTData2 message built item by item, with its checksum.
    fn msg(mid: u8, data: &[u8]) -> Vec<u8> {
        let mut m = vec![PREAMBLE, BUS_MASTER, mid];
        if data.len() < 0xFF {
            m.push(data.len() as u8);
        } else {
            m.push(0xFF);
            m.extend_from_slice(&(data.len() as u16).to_be_bytes());
        }
        m.extend_from_slice(data);
        let sum = m[1..].iter().fold(0u8, |a, &b| a.wrapping_add(b));
        m.push(sum.wrapping_neg());
        m
    }

    fn item(xdi: u16, v: &[u8]) -> Vec<u8> {
        let mut i = xdi.to_be_bytes().to_vec();
        i.push(v.len() as u8);
        i.extend_from_slice(v);
        i
    }

    fn acc_f32(a: [f32; 3]) -> Vec<u8> {
        item(
            XDI_ACCELERATION,
            &a.iter().flat_map(|v| v.to_be_bytes()).collect::<Vec<_>>(),
        )
    }

    #[test]
    fn decode_xsens_extended_length_raw_adc_and_other_messages() {
        // Extended length: a long message of padding items (unknown XDI) and one acceleration.
        let mut data = Vec::new();
        for _ in 0..30 {
            data.extend(item(0x7777, &[0xFA; 10]));
        }
        data.extend(acc_f32([1.0, 2.0, 3.0]));
        let m = msg(MID_MTDATA2, &data);
        assert_eq!(m[3], 0xFF);
        // RawAccGyrMagTemp alone: ADC counts.
        let mut raw = Vec::new();
        for w in [32768u16, 30000, 40000, 1, 2, 3, 4, 5, 6, 7] {
            raw.extend_from_slice(&w.to_be_bytes());
        }
        let r = msg(MID_MTDATA2, &item(XDI_RAW_ACC_GYR_MAG_TEMP, &raw));
        let mut s = m.clone();
        s.extend(msg(0x31, &[])); // GoToConfigAck: another message
        s.extend(&r);
        let (f, st) = run(&s);
        assert_eq!(f.len(), 2);
        assert_eq!(f[0].raw, [1.0, 2.0, 3.0]);
        assert_eq!(f[1].raw, [32768.0, 30000.0, 40000.0]);
        assert_eq!(f[1].gyro_rad_s, None);
        assert_eq!(st.other_frames, 1);
        assert_eq!(st.errors(), 0);
        // No time in either: the default rate.
        assert_eq!(f[1].t_s, 0.01);
        // The xsens-go test's empty MTData2 (`client_test.go`): FA FF 36 00 CB.
        let (f, st) = run(&[0xFA, 0xFF, 0x36, 0x00, 0xCB]);
        assert_eq!((f.len(), st.other_frames, st.errors()), (0, 1, 0));
    }

    #[test]
    fn decode_xsens_bad_items_are_counted() {
        let over = msg(MID_MTDATA2, &[0x40, 0x20, 0x0C, 0, 0]);
        let wrong = msg(MID_MTDATA2, &item(XDI_ACCELERATION, &[0; 8]));
        let mut nan = acc_f32([f32::NAN, 0.0, 0.0]);
        nan = msg(MID_MTDATA2, &nan);
        let mut s = over;
        s.extend(wrong);
        s.extend(nan);
        let (f, st) = run(&s);
        assert!(f.is_empty());
        assert_eq!((st.bad_field_count, st.non_finite), (2, 1));
        assert!(st.first_error.as_deref().unwrap_or("").contains("overrun"));
    }

    #[test]
    fn decode_xsens_resync_inside_a_corrupt_frame() {
        let good = hex(REC_F32);
        let mut bad = good.clone();
        bad[20] ^= 0x40; // checksum fails
        let mut s = vec![0x00, 0x12];
        s.extend(&good[..10]); // a frame cut short by the next one
        s.extend(&good);
        s.extend(&bad);
        s.extend(&good);
        s.extend(&good[..30]); // truncated at the end
        let (f, st) = run(&s);
        assert_eq!(f.len(), 2, "{st:?}");
        assert_eq!(st.bad_checksum, 2);
        // The two reset-re-based frames keep the clock moving forwards.
        assert!(f[1].t_s > f[0].t_s);
        assert!(st.garbage_bytes >= 2 + 9 + 29);
    }

    fn stream() -> Vec<u8> {
        let mut s = vec![0xFA, 0xFF, 0x36]; // header of a frame that never completes
        for k in 0..6u32 {
            let mut d = item(XDI_PACKET_COUNTER, &(k as u16).to_be_bytes());
            d.extend(item(XDI_SAMPLE_TIME_FINE, &(100 * k).to_be_bytes()));
            d.extend(acc_f32([k as f32, 0.5, 9.8]));
            s.extend(msg(MID_MTDATA2, &d));
            if k == 2 {
                s.extend([0xFA, 0xFA, 0xFF]);
            }
        }
        s
    }

    #[test]
    fn decode_xsens_all_two_splits_agree() {
        let s = stream();
        let whole = run(&s);
        assert_eq!(whole.0.len(), 6, "{:?}", whole.1);
        assert_eq!(whole.0[5].t_s, 0.05);
        assert_every_split_agrees(|| XsensDecoder::new(None), &s, &whole);
    }

    proptest! {
        #[test]
        fn decode_xsens_any_chunking_same_result(
            noise in proptest::collection::vec(any::<u8>(), 0..64),
            at in 0usize..400,
            cuts in proptest::collection::vec(1usize..40, 1..20),
        ) {
            let mut s = stream();
            let at = at.min(s.len());
            s.splice(at..at, noise);
            let whole = run(&s);
            let (frames, stats) = fed(XsensDecoder::new(None), &chunked(&s, &cuts));
            prop_assert_eq!(&frames, &whole.0);
            prop_assert_eq!(&stats, &whole.1);
        }
    }
}
