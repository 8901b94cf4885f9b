//! The wire side of the simulated device: text lines, WitMotion frames and MAVLink v2
//! (wire-formats.md §1, §2, §4). The decoders live elsewhere; these encoders are written from the same document so that
//! a disagreement between the two shows up as a failing round trip rather than as two copies of
//! the same mistake.

use serde::{Deserialize, Serialize};

/// How samples are put on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Format {
    /// `t,x,y,z` per line, `t` in seconds from the stream start.
    Text,
    /// `x,y,z` per line: the decoder has to fall back on the nominal rate for time.
    TextNotime,
    /// WitMotion 11-byte frames: 0x51 acceleration, and now and then 0x52/0x53 as a real
    /// module's output burst has.
    Witmotion,
    /// MAVLink v2 RAW_IMU (#27) frames from system 1, component 1: signed 16-bit counts, the
    /// temperature in the extension, `time_usec` from the stream start; and a HEARTBEAT once a
    /// second, as a flight controller sends one.
    Mavlink,
    /// Xsens MTi MTData2 messages: m/s², rad/s, °C, SampleTimeFine ([`crate::encode_vendor`]).
    Xsens,
    /// VectorNav binary output: TimeStartup, uncompensated m/s², rad/s, °C.
    Vectornav,
    /// MicroStrain MIP IMU packets: g, rad/s, reference time; now and then a filter packet.
    Mip,
}

impl Format {
    /// The unit the format carries, for the formats that fix one.
    pub fn fixed_units(self) -> Option<crate::device::Units> {
        use crate::device::Units;
        match self {
            Format::Witmotion | Format::Mip => Some(Units::G),
            Format::Xsens | Format::Vectornav => Some(Units::Ms2),
            Format::Mavlink => Some(Units::Counts),
            Format::Text | Format::TextNotime => None,
        }
    }

    /// Binary vendor IMU formats: f32 readings, a gyro, the device's own time.
    pub fn is_vendor_imu(self) -> bool {
        matches!(self, Format::Xsens | Format::Vectornav | Format::Mip)
    }
}

/// Arduino's `Serial.println` ends lines with CR LF, so the decoders must cope with it.
pub const LINE_END: &[u8] = b"\r\n";

/// One text line. `decimals` is fixed per unit so that the number printed is exactly the
/// quantised value the generator reports as `raw`.
pub fn text_line(t_s: Option<f64>, raw: [f64; 3], decimals: usize) -> Vec<u8> {
    text_line_with_temp(t_s, raw, decimals, None)
}

/// [`text_line`] with a last `temp` column (°C, two decimals) when `temp_c` is given.
pub fn text_line_with_temp(
    t_s: Option<f64>,
    raw: [f64; 3],
    decimals: usize,
    temp_c: Option<f64>,
) -> Vec<u8> {
    text_line_full(t_s, raw, decimals, temp_c, None)
}

/// [`text_line_with_temp`] followed by `gx,gy,gz` (rad/s, [`crate::GYRO_TEXT_DECIMALS`]
/// decimals) when `gyro_rad_s` is given: `t,x,y,z,temp,gx,gy,gz`, the MPU-6050's order.
pub fn text_line_full(
    t_s: Option<f64>,
    raw: [f64; 3],
    decimals: usize,
    temp_c: Option<f64>,
    gyro_rad_s: Option<[f64; 3]>,
) -> Vec<u8> {
    let mut v = Vec::with_capacity(56);
    if let Some(t) = t_s {
        push_fixed(&mut v, t, 4);
        v.push(b',');
    }
    for (i, x) in raw.iter().enumerate() {
        if i > 0 {
            v.push(b',');
        }
        push_fixed(&mut v, *x, decimals);
    }
    if let Some(t) = temp_c {
        v.push(b',');
        push_fixed(&mut v, t, 2);
    }
    for w in gyro_rad_s.iter().flatten() {
        v.push(b',');
        push_fixed(&mut v, *w, crate::GYRO_TEXT_DECIMALS);
    }
    v.extend_from_slice(LINE_END);
    v
}

/// `x` with `decimals` decimals, from the integer `round(x·10^d)`. The values are already
/// quantised to that step, so `{:.4}` would sit on a rounding tie for most of them and fall back
/// to the slow exact float formatter; the integer route is exact and parses back to
/// `round(x·10^d)/10^d`, the value the generator reports.
fn push_fixed(v: &mut Vec<u8>, x: f64, decimals: usize) {
    use std::io::Write;
    let k = 10i64.pow(decimals.min(9) as u32);
    let m = (x * k as f64).round();
    if !m.is_finite() || m.abs() > 9.0e15 {
        let _ = write!(v, "{x:.decimals$}");
        return;
    }
    let m = m as i64;
    let a = m.unsigned_abs();
    let sign = if m < 0 { "-" } else { "" };
    let k = k as u64;
    // Writing to a Vec cannot fail.
    let _ = if decimals == 0 {
        write!(v, "{sign}{a}")
    } else {
        write!(v, "{sign}{}.{:0w$}", a / k, a % k, w = decimals.min(9))
    };
}

/// `SUM = low byte of the sum of bytes 0..9` (§1.2).
pub fn witmotion_checksum(bytes: &[u8]) -> u8 {
    bytes.iter().fold(0u8, |acc, b| acc.wrapping_add(*b))
}

/// A generic 11-byte frame of the given type with four int16 LE words.
pub fn witmotion_frame(kind: u8, d: [i16; 4]) -> [u8; 11] {
    let mut f = [0u8; 11];
    f[0] = 0x55;
    f[1] = kind;
    for (i, w) in d.iter().enumerate() {
        let [lo, hi] = w.to_le_bytes();
        f[2 + 2 * i] = lo;
        f[3 + 2 * i] = hi;
    }
    f[10] = witmotion_checksum(&f[..10]);
    f
}

/// Full scale of the acceleration words, `a[g] = D/32768·16`.
pub const WITMOTION_FULL_SCALE_G: f64 = 16.0;

/// The int16 word for a reading in g: rounded, and saturated as the ADC would rather than
/// wrapped.
pub fn witmotion_word(g: f64) -> i16 {
    let d = (g / WITMOTION_FULL_SCALE_G * 32768.0).round();
    d.clamp(i16::MIN as f64, i16::MAX as f64) as i16
}

/// What a decoder reads back from a word, in g.
pub fn witmotion_value_g(d: i16) -> f64 {
    d as f64 / 32768.0 * WITMOTION_FULL_SCALE_G
}

/// The 0x51 acceleration frame; temperature in °C is sent as `D/100`.
pub fn witmotion_accel(raw_g: [f64; 3], temp_c: f64) -> [u8; 11] {
    let t = (temp_c * 100.0)
        .round()
        .clamp(i16::MIN as f64, i16::MAX as f64) as i16;
    witmotion_frame(
        0x51,
        [
            witmotion_word(raw_g[0]),
            witmotion_word(raw_g[1]),
            witmotion_word(raw_g[2]),
            t,
        ],
    )
}

/// 0x52 angular rate, `D/32768·2000` °/s; D3 carries a voltage on some modules.
pub fn witmotion_gyro(rate_dps: [f64; 3]) -> [u8; 11] {
    let w = |v: f64| witmotion_gyro_word(v.to_radians());
    witmotion_frame(0x52, [w(rate_dps[0]), w(rate_dps[1]), w(rate_dps[2]), 0])
}

/// ±2000 °/s over the int16 range: the 0x52 scale.
pub const WITMOTION_GYRO_FULL_SCALE_DPS: f64 = 2000.0;

/// The 0x52 word of a rate (rad/s), rounded, saturating at the full scale.
pub fn witmotion_gyro_word(rate_rad_s: f64) -> i16 {
    (rate_rad_s.to_degrees() / WITMOTION_GYRO_FULL_SCALE_DPS * 32768.0)
        .round()
        .clamp(i16::MIN as f64, i16::MAX as f64) as i16
}

/// The rate (rad/s) a decoder reads from a 0x52 word.
pub fn witmotion_gyro_value_rad_s(d: i16) -> f64 {
    (d as f64 / 32768.0 * WITMOTION_GYRO_FULL_SCALE_DPS).to_radians()
}

/// 0x53 Euler angles, `D/32768·180` °; D3 is the firmware version in the SDK.
pub fn witmotion_angle(roll_deg: f64, pitch_deg: f64, yaw_deg: f64) -> [u8; 11] {
    let w = |v: f64| {
        (v / 180.0 * 32768.0)
            .round()
            .clamp(i16::MIN as f64, i16::MAX as f64) as i16
    };
    witmotion_frame(0x53, [w(roll_deg), w(pitch_deg), w(yaw_deg), 0x3f])
}

/// MAVLink 2 start byte (mavlink.io/en/guide/serialization.html).
pub const MAVLINK_STX_V2: u8 = 0xFD;
/// The simulated flight controller's system and component ids (the usual single autopilot).
pub const MAVLINK_SYSID: u8 = 1;
pub const MAVLINK_COMPID: u8 = 1;
/// RAW_IMU message id and CRC_EXTRA (common.xml; wire-formats.md §4.2).
pub const MAVLINK_RAW_IMU: (u32, u8) = (27, 144);
/// HEARTBEAT message id and CRC_EXTRA (common.xml).
pub const MAVLINK_HEARTBEAT: (u32, u8) = (0, 50);

/// CRC-16/MCRF4XX as the serialization guide's `crc_accumulate`: init 0xFFFF, over everything
/// after the start byte through the payload, then the message's CRC_EXTRA.
pub fn mavlink_crc(data: &[u8], crc_extra: u8) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in data.iter().chain(std::iter::once(&crc_extra)) {
        let mut t = b ^ (crc & 0xFF) as u8;
        t ^= t << 4;
        crc = (crc >> 8) ^ ((t as u16) << 8) ^ ((t as u16) << 3) ^ ((t as u16) >> 4);
    }
    crc
}

/// An unsigned v2 frame: `FD len 0 0 seq sysid compid msgid(3) payload crc`. The payload's
/// trailing zero bytes are cut (v2 payload truncation; at least one byte stays).
pub fn mavlink_v2_frame(seq: u8, (msgid, crc_extra): (u32, u8), payload: &[u8]) -> Vec<u8> {
    let mut len = payload.len().min(255);
    while len > 1 && payload[len - 1] == 0 {
        len -= 1;
    }
    let id = msgid.to_le_bytes();
    let mut f = Vec::with_capacity(12 + len);
    f.extend_from_slice(&[
        MAVLINK_STX_V2,
        len as u8,
        0,
        0,
        seq,
        MAVLINK_SYSID,
        MAVLINK_COMPID,
        id[0],
        id[1],
        id[2],
    ]);
    f.extend_from_slice(&payload[..len]);
    let crc = mavlink_crc(&f[1..], crc_extra);
    f.extend_from_slice(&crc.to_le_bytes());
    f
}

/// RAW_IMU, wire order (fields by type size, extensions last): time_usec u64; x/y/z acc, gyro,
/// mag i16; ext id u8, temperature i16 (cdegC, 0 = not available).
pub fn mavlink_raw_imu(
    seq: u8,
    time_us: u64,
    acc: [i16; 3],
    gyro: [i16; 3],
    imu_id: u8,
    temp_cdeg: i16,
) -> Vec<u8> {
    let mut p = Vec::with_capacity(29);
    p.extend_from_slice(&time_us.to_le_bytes());
    for v in acc.iter().chain(&gyro).chain(&[0i16; 3]) {
        p.extend_from_slice(&v.to_le_bytes());
    }
    p.push(imu_id);
    p.extend_from_slice(&temp_cdeg.to_le_bytes());
    mavlink_v2_frame(seq, MAVLINK_RAW_IMU, &p)
}

/// A flight controller's HEARTBEAT: custom_mode u32, type (2, quadrotor), autopilot
/// (3, ArduPilot), base_mode (0x51: custom mode, stabilize, manual input), system_status
/// (4, active), mavlink_version 3.
pub fn mavlink_heartbeat(seq: u8) -> Vec<u8> {
    mavlink_v2_frame(seq, MAVLINK_HEARTBEAT, &[0, 0, 0, 0, 2, 3, 0x51, 4, 3])
}

/// The RAW_IMU count for a reading: rounded, saturated at the int16 rails as an IMU's register.
pub fn mavlink_count(x: f64) -> i16 {
    x.round().clamp(i16::MIN as f64, i16::MAX as f64) as i16
}

/// The temperature in cdegC: rounded, and 1 instead of 0, since 0 means "no temperature"
/// (common.xml: an IMU at 0 °C must send 1).
pub fn mavlink_temp_cdeg(temp_c: f64) -> i16 {
    match (temp_c * 100.0)
        .round()
        .clamp(i16::MIN as f64, i16::MAX as f64) as i16
    {
        0 => 1,
        c => c,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mavlink_crc_check_value_and_section_9_vector() {
        // CRC-16/MCRF4XX check value (wire-formats.md §4.1).
        assert_eq!(mavlink_crc(b"12345678", b'9'), 0x6F91);
        // §9: the v2 SCALED_IMU (#26, CRC_EXTRA 170) with temperature 0, truncated to 22.
        let mut p = 123456u32.to_le_bytes().to_vec();
        for v in [12i16, -8, -1001, 0, 1, -2, 210, -35, 410, 0] {
            p.extend_from_slice(&v.to_le_bytes());
        }
        let f = mavlink_v2_frame(0, (26, 170), &p);
        let want = [
            0xFD, 0x16, 0x00, 0x00, 0x00, 0x01, 0x01, 0x1A, 0x00, 0x00, 0x40, 0xE2, 0x01, 0x00,
            0x0C, 0x00, 0xF8, 0xFF, 0x17, 0xFC, 0x00, 0x00, 0x01, 0x00, 0xFE, 0xFF, 0xD2, 0x00,
            0xDD, 0xFF, 0x9A, 0x01, 0xB7, 0x55,
        ];
        assert_eq!(f, want);
    }

    #[test]
    fn mavlink_raw_imu_layout() {
        let f = mavlink_raw_imu(9, 1_000_000, [1, -2, 3], [0, 0, 0], 0, 2534);
        assert_eq!(f[1], 29);
        assert_eq!(f[4], 9);
        assert_eq!(&f[7..10], &[27, 0, 0]);
        assert_eq!(&f[10..18], &1_000_000u64.to_le_bytes());
        assert_eq!(&f[18..20], &1i16.to_le_bytes());
        assert_eq!(&f[20..22], &(-2i16).to_le_bytes());
        assert_eq!(&f[37..39], &2534i16.to_le_bytes());
        assert_eq!(f.len(), 12 + 29);
        // No temperature and zero mag (the simulator sends none): truncated after the gyro.
        assert_eq!(mavlink_raw_imu(0, 1, [1, 1, 1], [-1; 3], 0, 0)[1], 20);
        assert_eq!(mavlink_raw_imu(0, 1, [1, 1, 1], [1; 3], 0, 0)[1], 19);
        assert_eq!(mavlink_temp_cdeg(0.001), 1);
        assert_eq!(mavlink_temp_cdeg(-12.345), -1235);
        assert_eq!(mavlink_count(40000.0), i16::MAX);
        assert_eq!(mavlink_heartbeat(0).len(), 12 + 9);
    }

    #[test]
    fn reference_vector_of_wire_formats_section_9() {
        let f = witmotion_frame(0x51, [28, -45, 2049, 2534]);
        assert_eq!(
            f,
            [0x55, 0x51, 0x1C, 0x00, 0xD3, 0xFF, 0x01, 0x08, 0xE6, 0x09, 0x8C]
        );
    }

    #[test]
    fn accel_words_round_and_saturate() {
        assert_eq!(witmotion_word(1.0), 2048);
        assert_eq!(witmotion_word(-1.0), -2048);
        assert_eq!(witmotion_word(40.0), i16::MAX);
        assert_eq!(witmotion_value_g(2048), 1.0);
        let f = witmotion_accel([0.01367, -0.02197, 1.00049], 25.34);
        assert_eq!(f, witmotion_frame(0x51, [28, -45, 2049, 2534]));
    }

    #[test]
    fn text_lines_end_with_crlf() {
        assert_eq!(
            text_line(Some(0.01), [1.0, -2.5, 3.25], 2),
            b"0.0100,1.00,-2.50,3.25\r\n".to_vec()
        );
        assert_eq!(
            text_line(None, [30001.0, 29999.0, 34000.0], 0),
            b"30001,29999,34000\r\n".to_vec()
        );
        assert_eq!(
            text_line(None, [-0.00005, -1.23456, 0.000_001], 6),
            b"-0.000050,-1.234560,0.000001\r\n".to_vec()
        );
        assert_eq!(
            text_line_full(
                Some(0.5),
                [1.0, 2.0, 3.0],
                1,
                Some(21.5),
                Some([0.012345, -0.5, 0.0])
            ),
            b"0.5000,1.0,2.0,3.0,21.50,0.012345,-0.500000,0.000000\r\n".to_vec()
        );
        assert_eq!(
            text_line_full(None, [1.0, 2.0, 3.0], 0, None, Some([1e-6, 0.0, 2.0])),
            b"1,2,3,0.000001,0.000000,2.000000\r\n".to_vec()
        );
        // Agrees with the float formatter wherever that one is not on a tie.
        for x in [0.123_44, -7.000_04, 12.5, -0.3] {
            let s = String::from_utf8(text_line(None, [x, x, x], 4)).unwrap();
            assert_eq!(s.split(',').next().unwrap(), format!("{x:.4}"));
        }
    }
}
