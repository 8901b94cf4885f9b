//! The wire side of the simulated device: text lines and WitMotion frames (wire-formats.md §1,
//! §2). The decoders live elsewhere; these encoders are written from the same document so that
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
    let w = |v: f64| {
        (v / 2000.0 * 32768.0)
            .round()
            .clamp(i16::MIN as f64, i16::MAX as f64) as i16
    };
    witmotion_frame(0x52, [w(rate_dps[0]), w(rate_dps[1]), w(rate_dps[2]), 0])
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

#[cfg(test)]
mod tests {
    use super::*;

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
