//! Delimited text lines: Arduino sketches, CSV logs, `%e` matrices.
//!
//! Lines are parsed straight from the input bytes; only an unfinished last line is copied (into a
//! carry buffer bounded by [`MAX_LINE`]), because the pipeline has to sustain millions of lines
//! per second on one core.

use super::{valid_rate, DecodeStats, Decoder, Role, TextSpec, DEFAULT_RATE_HZ, MAX_LINE};
use crate::frame::Frame;

/// Slot of each role in the value array handed from the field parser to the frame builder.
const SLOT_T: u8 = 0;
const SLOT_TEMP: u8 = 4;
/// gx, gy, gz go to slots 5, 6, 7.
const SLOT_GX: u8 = 5;
const SKIP: u8 = 8;
/// Values per line: t, x, y, z, temp, gx, gy, gz.
const SLOTS: usize = SKIP as usize;

/// Why a data-like line produced no frame. One line counts once, field count first: with the
/// wrong number of fields the column map does not apply, so number errors would be misleading.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LineError {
    FieldCount,
    Number,
    NonFinite,
}

/// Incremental decoder for [`TextSpec`] streams.
#[derive(Debug, Clone)]
pub struct TextDecoder {
    slots: Box<[u8]>,
    has_t: bool,
    has_temp: bool,
    has_gyro: bool,
    /// rad/s per unit of the gyro columns ([`super::GyroUnit::rad_s_per_unit`]).
    gyro_scale: f64,
    per_second: f64,
    spec_rate: Option<f64>,
    meta_rate: Option<f64>,
    /// Rate used for frames without a time column, fixed once the first frame is out so that
    /// times never jump backwards.
    rate: f64,
    label: Option<Box<[u8]>>,
    carry: Vec<u8>,
    /// Inside an overlong line: drop everything until the next newline.
    discarding: bool,
    /// The last chunk ended with a CR: a LF starting the next one belongs to it (CR LF).
    skip_lf: bool,
    /// Lines seen so far (1-based number of the line being decoded), for `first_error`.
    line_no: u64,
    stats: DecodeStats,
}

impl TextDecoder {
    /// A decoder for lines laid out as `spec` says.
    pub fn new(spec: &TextSpec) -> Self {
        let slots = spec
            .columns
            .roles()
            .iter()
            .map(|r| match r {
                Role::T => SLOT_T,
                Role::X => 1,
                Role::Y => 2,
                Role::Z => 3,
                Role::Temp => SLOT_TEMP,
                Role::Gx => SLOT_GX,
                Role::Gy => SLOT_GX + 1,
                Role::Gz => SLOT_GX + 2,
                Role::Skip => SKIP,
            })
            .collect();
        let spec_rate = spec.rate_hz.and_then(valid_rate);
        TextDecoder {
            slots,
            has_t: spec.columns.has_time(),
            has_temp: spec.columns.has_temp(),
            has_gyro: spec.columns.has_gyro(),
            gyro_scale: spec.gyro_unit.rad_s_per_unit(),
            per_second: spec.time_unit.per_second(),
            spec_rate,
            meta_rate: None,
            rate: spec_rate.unwrap_or(DEFAULT_RATE_HZ),
            label: spec
                .label
                .as_deref()
                .filter(|l| !l.is_empty())
                .map(|l| l.as_bytes().into()),
            carry: Vec::new(),
            discarding: false,
            skip_lf: false,
            line_no: 0,
            stats: DecodeStats::default(),
        }
    }

    /// Decodes one complete line (without its `\n`).
    fn line(&mut self, line: &[u8], out: &mut Vec<Frame>) {
        self.line_no += 1;
        let mut s = trim_end(line);
        s = trim_blanks(s);
        if s.is_empty() || s[0] == b'#' {
            self.stats.skipped_lines += 1;
            return;
        }
        if let Some(label) = &self.label {
            if let Some(rest) = s.strip_prefix(&label[..]) {
                s = trim_blanks(rest);
            }
        }
        if starts_numeric(s) {
            let r = self.fields(s);
            self.emit(r, out);
            return;
        }
        // Not data-like: maybe a one-token label (`acc:`, `a/g:`) before the right number of
        // fields; otherwise a header, banner or `key,value` metadata line.
        let tok = token_end(s, 0);
        let rest = skip_separator(s, tok);
        if tok < s.len() && starts_numeric(rest) {
            match self.fields(rest) {
                Err(LineError::FieldCount) => {}
                r => {
                    self.emit(r, out);
                    return;
                }
            }
            self.metadata(&s[..tok], rest);
        }
        self.stats.skipped_lines += 1;
    }

    fn emit(&mut self, r: Result<[f64; SLOTS], LineError>, out: &mut Vec<Frame>) {
        match r {
            Ok(v) => {
                let t_s = if self.has_t {
                    v[0] / self.per_second
                } else {
                    self.stats.frames as f64 / self.rate
                };
                out.push(Frame {
                    t_s,
                    raw: [v[1], v[2], v[3]],
                    temp_c: self.has_temp.then_some(v[SLOT_TEMP as usize]),
                    gyro_rad_s: self.has_gyro.then(|| {
                        let g = SLOT_GX as usize;
                        [v[g], v[g + 1], v[g + 2]].map(|w| w * self.gyro_scale)
                    }),
                });
                self.stats.frames += 1;
            }
            Err(e) => {
                let what = match e {
                    LineError::FieldCount => {
                        self.stats.bad_field_count += 1;
                        "wrong number of fields"
                    }
                    LineError::Number => {
                        self.stats.bad_number += 1;
                        "a field is not a number"
                    }
                    LineError::NonFinite => {
                        self.stats.non_finite += 1;
                        "a field is NaN or infinite"
                    }
                };
                if self.stats.first_error.is_none() {
                    self.stats.first_error = Some(format!("line {}: {what}", self.line_no));
                }
            }
        }
    }

    /// Picks up the nominal rate from logger metadata (`Fs,100`). Only before the first frame:
    /// later it would change the time base mid-stream.
    fn metadata(&mut self, key: &[u8], value: &[u8]) {
        if self.stats.frames > 0 {
            return;
        }
        let key = trim_blanks(key);
        let key = key
            .strip_suffix(b":")
            .or(key.strip_suffix(b"="))
            .unwrap_or(key);
        let known = [&b"fs"[..], b"rate", b"rate_hz", b"sample_rate"]
            .iter()
            .any(|k| key.eq_ignore_ascii_case(k));
        if !known {
            return;
        }
        let Some(r) = std::str::from_utf8(value)
            .ok()
            .and_then(|v| v.trim().parse::<f64>().ok())
            .and_then(valid_rate)
        else {
            return;
        };
        self.meta_rate = Some(r);
        if self.spec_rate.is_none() {
            self.rate = r;
        }
    }

    /// Splits and parses the fields of a data-like line (`s` trimmed at both ends).
    #[inline]
    fn fields(&self, s: &[u8]) -> Result<[f64; SLOTS], LineError> {
        let n = self.slots.len();
        let mut vals = [0.0f64; SLOTS];
        let mut err: Option<LineError> = None;
        let mut k = 0usize;
        let mut i = 0usize;
        loop {
            let Some(&slot) = self.slots.get(k) else {
                return Err(LineError::FieldCount);
            };
            k += 1;
            if slot == SKIP {
                i = token_end(s, i);
            } else {
                let (v, end) = parse_number(s, i);
                i = end;
                match v {
                    Some(v) => {
                        if !v.is_finite() {
                            err = err.or(Some(LineError::NonFinite));
                        }
                        if let Some(dst) = vals.get_mut(slot as usize) {
                            *dst = v;
                        }
                    }
                    None => err = err.or(Some(LineError::Number)),
                }
            }
            if i >= s.len() {
                break;
            }
            // s[i] is a separator: a run of blanks, optionally around one `,` or `;`.
            while i < s.len() && is_blank(s[i]) {
                i += 1;
            }
            if i < s.len() && (s[i] == b',' || s[i] == b';') {
                i += 1;
                while i < s.len() && is_blank(s[i]) {
                    i += 1;
                }
                if i >= s.len() {
                    // Trailing `,`: one more, empty, field.
                    match self.slots.get(k) {
                        None => return Err(LineError::FieldCount),
                        Some(&SKIP) => {}
                        Some(_) => err = err.or(Some(LineError::Number)),
                    }
                    k += 1;
                    break;
                }
            }
        }
        if k != n {
            return Err(LineError::FieldCount);
        }
        match err {
            Some(e) => Err(e),
            None => Ok(vals),
        }
    }
}

impl TextDecoder {
    /// What follows the line terminator at `rest[k]`. A CR ends a line as a LF does (old Mac
    /// and some terminal-style firmware send CR only; without this the whole stream would be
    /// one overlong line); the LF of a CR LF pair is then skipped, even across chunks.
    fn past_terminator<'a>(&mut self, rest: &'a [u8], k: usize) -> &'a [u8] {
        if rest[k] != b'\r' {
            return &rest[k + 1..];
        }
        match rest.get(k + 1) {
            Some(b'\n') => &rest[k + 2..],
            Some(_) => &rest[k + 1..],
            None => {
                self.skip_lf = true;
                &rest[k + 1..]
            }
        }
    }
}

impl Decoder for TextDecoder {
    fn feed(&mut self, bytes: &[u8], out: &mut Vec<Frame>) {
        let mut rest = bytes;
        if self.skip_lf && !rest.is_empty() {
            self.skip_lf = false;
            if rest[0] == b'\n' {
                rest = &rest[1..];
            }
        }
        loop {
            if self.discarding {
                match find_newline(rest) {
                    Some(k) => {
                        self.discarding = false;
                        self.line_no += 1;
                        rest = self.past_terminator(rest, k);
                    }
                    None => return,
                }
            }
            if !self.carry.is_empty() {
                let room = MAX_LINE - self.carry.len().min(MAX_LINE);
                let window = &rest[..rest.len().min(room + 1)];
                match find_newline(window) {
                    Some(k) => {
                        let mut line = std::mem::take(&mut self.carry);
                        line.extend_from_slice(&rest[..k]);
                        self.line(&line, out);
                        line.clear();
                        self.carry = line;
                        rest = self.past_terminator(rest, k);
                    }
                    None if window.len() > room => {
                        self.stats.overlong_line += 1;
                        self.carry.clear();
                        self.discarding = true;
                        rest = &rest[window.len()..];
                        continue;
                    }
                    None => {
                        self.carry.extend_from_slice(rest);
                        return;
                    }
                }
            }
            loop {
                let window = &rest[..rest.len().min(MAX_LINE + 1)];
                match find_newline(window) {
                    Some(k) => {
                        self.line(&rest[..k], out);
                        rest = self.past_terminator(rest, k);
                    }
                    None if window.len() > MAX_LINE => {
                        self.stats.overlong_line += 1;
                        self.discarding = true;
                        rest = &rest[window.len()..];
                        break;
                    }
                    None => {
                        self.carry.extend_from_slice(rest);
                        return;
                    }
                }
            }
        }
    }

    fn finish(&mut self, out: &mut Vec<Frame>) {
        self.skip_lf = false;
        if !self.carry.is_empty() {
            let line = std::mem::take(&mut self.carry);
            self.line(&line, out);
        }
        self.discarding = false;
    }

    fn stats(&self) -> &DecodeStats {
        &self.stats
    }

    fn metadata_rate_hz(&self) -> Option<f64> {
        self.meta_rate
    }
}

#[inline]
fn is_blank(b: u8) -> bool {
    b == b' ' || b == b'\t'
}

#[inline]
fn is_sep(b: u8) -> bool {
    matches!(b, b',' | b';' | b' ' | b'\t')
}

#[inline]
fn trim_blanks(s: &[u8]) -> &[u8] {
    let start = s.iter().position(|&b| !is_blank(b)).unwrap_or(s.len());
    &s[start..]
}

/// Drops the CR of CR LF and trailing blanks (ADXL345 sketches end lines with a space).
#[inline]
fn trim_end(mut s: &[u8]) -> &[u8] {
    while let [rest @ .., last] = s {
        if *last == b'\r' || is_blank(*last) {
            s = rest;
        } else {
            break;
        }
    }
    s
}

/// Index of the first separator at or after `i` (or `s.len()`).
#[inline]
fn token_end(s: &[u8], mut i: usize) -> usize {
    while i < s.len() && !is_sep(s[i]) {
        i += 1;
    }
    i
}

/// Skips the separator run starting at `i`.
fn skip_separator(s: &[u8], mut i: usize) -> &[u8] {
    while i < s.len() && is_blank(s[i]) {
        i += 1;
    }
    if i < s.len() && (s[i] == b',' || s[i] == b';') {
        i += 1;
    }
    trim_blanks(s.get(i..).unwrap_or(&[]))
}

/// A line is data-like when it starts with a number; NaN and infinity count, so a row of
/// missing values is reported as non-finite data rather than silently skipped.
#[inline]
fn starts_numeric(s: &[u8]) -> bool {
    let body = match s.first() {
        Some(b'+' | b'-') => &s[1..],
        _ => s,
    };
    match body {
        [d, ..] if d.is_ascii_digit() => true,
        [b'.', d, ..] if d.is_ascii_digit() => true,
        _ => {
            let tok = &body[..token_end(body, 0)];
            [&b"nan"[..], b"inf", b"infinity"]
                .iter()
                .any(|w| tok.eq_ignore_ascii_case(w))
        }
    }
}

/// Finds the first line terminator (`\n` or `\r`), eight bytes at a time (the carry and
/// overlong logic needs bounded searches, and this is the only pass over most of the input).
/// The zero-byte test can flag a byte above a true match in the same word, never below it, so
/// the lowest flag of either test is the first terminator.
#[inline]
fn find_newline(s: &[u8]) -> Option<usize> {
    const LO: u64 = 0x0101_0101_0101_0101;
    const HI: u64 = 0x8080_8080_8080_8080;
    const NL: u64 = LO * b'\n' as u64;
    const CR: u64 = LO * b'\r' as u64;
    let mut i = 0;
    while i + 8 <= s.len() {
        let mut w = [0u8; 8];
        w.copy_from_slice(&s[i..i + 8]);
        let w = u64::from_le_bytes(w);
        let (a, b) = (w ^ NL, w ^ CR);
        let z = (a.wrapping_sub(LO) & !a | b.wrapping_sub(LO) & !b) & HI;
        if z != 0 {
            return Some(i + (z.trailing_zeros() / 8) as usize);
        }
        i += 8;
    }
    s[i..]
        .iter()
        .position(|&b| b == b'\n' || b == b'\r')
        .map(|k| i + k)
}

/// Exact powers of ten: every one up to 1e22 is representable, which is what makes the fast
/// path below correctly rounded.
const POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

/// Parses the field starting at `s[i]`; returns the value (`None` if it is not a number) and the
/// index of the separator or end that terminates it.
///
/// Fast path (Clinger): a mantissa of at most 2^53 and a decimal exponent within ±22 are both
/// exact in f64, so one multiplication or division gives the correctly rounded result, which is
/// what `str::parse` returns. Everything else (long mantissas, big exponents, `nan`, `inf`,
/// junk) goes to `str::parse`, so the result is always identical to the standard library's.
#[inline]
pub(crate) fn parse_number(s: &[u8], start: usize) -> (Option<f64>, usize) {
    let mut i = start;
    let len = s.len();
    let neg = match s.get(i) {
        Some(b'-') => {
            i += 1;
            true
        }
        Some(b'+') => {
            i += 1;
            false
        }
        _ => false,
    };
    // Digits are counted by position, not per digit: at most 19 digits (leading zeros
    // included) cannot overflow u64, anything longer takes the slow path.
    let mut m: u64 = 0;
    let int_start = i;
    while let Some(&c) = s.get(i) {
        let d = c.wrapping_sub(b'0');
        if d > 9 {
            break;
        }
        m = m.wrapping_mul(10).wrapping_add(d as u64);
        i += 1;
    }
    let mut ndig = i - int_start;
    let mut exp: i64 = 0;
    if s.get(i) == Some(&b'.') {
        i += 1;
        let frac_start = i;
        while let Some(&c) = s.get(i) {
            let d = c.wrapping_sub(b'0');
            if d > 9 {
                break;
            }
            m = m.wrapping_mul(10).wrapping_add(d as u64);
            i += 1;
        }
        ndig += i - frac_start;
        exp = -((i - frac_start) as i64);
    }
    let any = ndig > 0;
    let mut ok = any;
    if ok && i < len && (s[i] == b'e' || s[i] == b'E') {
        i += 1;
        let eneg = match s.get(i) {
            Some(b'-') => {
                i += 1;
                true
            }
            Some(b'+') => {
                i += 1;
                false
            }
            _ => false,
        };
        let mut e: i64 = 0;
        let mut edigits = false;
        while i < len && s[i].is_ascii_digit() {
            e = (e * 10 + (s[i] - b'0') as i64).min(1_000_000);
            edigits = true;
            i += 1;
        }
        ok = edigits;
        exp += if eneg { -e } else { e };
    }
    let at_end = i >= len || is_sep(s[i]);
    if ok && at_end && ndig <= 19 && m <= (1u64 << 53) {
        let v = if m == 0 {
            Some(0.0)
        } else if (0..=22).contains(&exp) {
            Some(m as f64 * POW10[exp as usize])
        } else if (-22..0).contains(&exp) {
            Some(m as f64 / POW10[(-exp) as usize])
        } else {
            None
        };
        if let Some(v) = v {
            return (Some(if neg { -v } else { v }), i);
        }
    }
    let end = token_end(s, i);
    let v = std::str::from_utf8(&s[start..end])
        .ok()
        .and_then(|t| t.parse::<f64>().ok());
    (v, end)
}

#[cfg(test)]
mod tests {
    use super::super::{Columns, TimeUnit};
    use super::*;
    use proptest::prelude::*;

    fn spec(cols: &str) -> TextSpec {
        TextSpec::new(Columns::parse(cols).expect("valid columns"))
    }

    fn run(spec: &TextSpec, input: &[u8]) -> (Vec<Frame>, DecodeStats, Option<f64>) {
        let mut d = TextDecoder::new(spec);
        let mut out = Vec::new();
        d.feed(input, &mut out);
        d.finish(&mut out);
        (out, d.stats().clone(), d.metadata_rate_hz())
    }

    #[test]
    fn decode_text_lone_cr_ends_a_line_and_crlf_counts_once() {
        let lf = b"0.00,1,2,3\n0.01,4,5,6\n0.02,7,8,9\n";
        let cr = b"0.00,1,2,3\r0.01,4,5,6\r0.02,7,8,9\r";
        let crlf = b"0.00,1,2,3\r\n0.01,4,5,6\r\n0.02,7,8,9\r\n";
        let (want, want_st, _) = run(&spec("t,x,y,z"), lf);
        assert_eq!(want.len(), 3);
        for input in [&cr[..], &crlf[..]] {
            let (f, st, _) = run(&spec("t,x,y,z"), input);
            assert_eq!(f, want, "{:?}", String::from_utf8_lossy(input));
            assert_eq!(st, want_st, "{:?}", String::from_utf8_lossy(input));
            // Split at every byte: a CR LF pair across chunks is still one terminator.
            for cut in 0..input.len() {
                let mut d = TextDecoder::new(&spec("t,x,y,z"));
                let mut out = Vec::new();
                d.feed(&input[..cut], &mut out);
                d.feed(&input[cut..], &mut out);
                d.finish(&mut out);
                assert_eq!(out, want, "cut {cut}");
                assert_eq!(d.stats(), &want_st, "cut {cut}");
            }
        }
    }

    #[test]
    fn decode_text_crlf_and_separators() {
        let input = b"1,2,3\r\n4;5;6\r\n 7\t8   9\r\n10 , 11 ,12\r\n13,14,15";
        let (f, st, _) = run(&spec("x,y,z"), input);
        assert_eq!(st.frames, 5, "{st:?}");
        assert_eq!(st.errors(), 0);
        assert_eq!(f[2].raw, [7.0, 8.0, 9.0]);
        assert_eq!(f[3].raw, [10.0, 11.0, 12.0]);
        assert_eq!(f[4].raw, [13.0, 14.0, 15.0]);
        assert_eq!(f[4].t_s, 0.04);
    }

    #[test]
    fn decode_text_i2cdevlib_label() {
        let input = b"Initializing I2C devices...\r\nTesting device connections...\r\n\
MPU6050 connection successful\r\n\
a/g:\t-1204\t312\t16001\t-12\t7\t3\r\n\
a/g:\t-1200\t310\t16010\t-11\t6\t2\r\n";
        let mut s = spec("x,y,z,_,_,_");
        s.label = Some("a/g:".into());
        let (f, st, _) = run(&s, input);
        assert_eq!(st.frames, 2);
        assert_eq!(st.skipped_lines, 3);
        assert_eq!(st.errors(), 0);
        assert_eq!(f[0].raw, [-1204.0, 312.0, 16001.0]);
        // Without the configured label, the one-token auto-strip does the same.
        let (f2, st2, _) = run(&spec("x,y,z,_,_,_"), input);
        assert_eq!(f2, f);
        assert_eq!(st2, st);
    }

    #[test]
    fn decode_text_each_bad_kind_counted() {
        let mut input = Vec::new();
        input.extend_from_slice(b"# comment\n\nax,ay,az\nFs,200\n");
        input.extend_from_slice(b"1,2\n"); // too few
        input.extend_from_slice(b"1,2,3,4\n"); // too many (no `_` in the map)
        input.extend_from_slice(b"1,2,\n"); // trailing comma: empty third field
        input.extend_from_slice(b"1,abc,3\n"); // bad number
        input.extend_from_slice(b"1,2.5.1,3\n"); // bad number
        input.extend_from_slice(b"1,,3\n"); // empty field
        input.extend_from_slice(b"NaN,2,3\n"); // non-finite
        input.extend_from_slice(b"1,inf,3\n"); // non-finite
        input.extend_from_slice(b"1,1e400,3\n"); // overflows to inf
        input.extend_from_slice(&vec![b'7'; MAX_LINE + 10]);
        input.extend_from_slice(b"\n");
        input.extend_from_slice(b"1,2,3\n");
        let (f, st, meta) = run(&spec("x,y,z"), &input);
        assert_eq!(
            st,
            DecodeStats {
                frames: 1,
                skipped_lines: 4,
                bad_field_count: 2,
                bad_number: 4,
                non_finite: 3,
                overlong_line: 1,
                first_error: Some("line 5: wrong number of fields".into()),
                ..DecodeStats::default()
            }
        );
        assert_eq!(meta, Some(200.0));
        assert_eq!(f[0].raw, [1.0, 2.0, 3.0]);
        assert_eq!(f[0].t_s, 0.0);
    }

    #[test]
    fn decode_text_overlong_is_bounded_and_counted_once() {
        let mut d = TextDecoder::new(&spec("x,y,z"));
        let mut out = Vec::new();
        for _ in 0..1000 {
            d.feed(&[b'1'; 1000], &mut out);
            assert!(d.carry.capacity() <= 2 * MAX_LINE + 1024);
        }
        d.feed(b"9\n1,2,3\n", &mut out);
        d.finish(&mut out);
        assert_eq!(d.stats().overlong_line, 1);
        assert_eq!(out.len(), 1);
        // A line of exactly MAX_LINE bytes is still a line (here a bad one).
        let mut l = vec![b' '; MAX_LINE - 5];
        l.extend_from_slice(b"1,2,3\n");
        let (f, st, _) = run(&spec("x,y,z"), &l);
        assert_eq!((f.len(), st.overlong_line), (1, 0));
    }

    #[test]
    fn decode_text_partial_line_waits_for_newline() {
        let mut d = TextDecoder::new(&spec("t,x,y,z"));
        let mut out = Vec::new();
        d.feed(b"0.5,1,2,3\n1.0,4,5", &mut out);
        assert_eq!(out.len(), 1);
        d.feed(b",6", &mut out);
        assert_eq!(out.len(), 1);
        // A CR ends the line (a CR-only stream is not one endless line); the LF of the
        // CR LF pair, arriving in the next chunk, is not a second (empty) line.
        d.feed(b"\r", &mut out);
        assert_eq!(out.len(), 2);
        d.feed(b"\n", &mut out);
        assert_eq!(out.len(), 2);
        assert_eq!(d.stats().skipped_lines, 0);
        assert_eq!(out[1].raw, [4.0, 5.0, 6.0]);
        assert_eq!(out[1].t_s, 1.0);
        d.feed(b"1.5,7,8,9", &mut out);
        d.finish(&mut out);
        assert_eq!(out.len(), 3);
        assert_eq!(out[2].t_s, 1.5);
    }

    /// `gx,gy,gz` become the frame's angular rate in rad/s, whatever the column order and unit;
    /// without them a frame has none.
    #[test]
    fn decode_text_gyro_columns() {
        use super::super::GyroUnit;
        let (f, st, _) = run(
            &spec("t,x,y,z,temp,gx,gy,gz"),
            b"0.01,1,2,3,24.5,0.01,-0.02,0.5\r\n0.02,1,2,3,24.5,0,0,-1e-3\r\n",
        );
        assert_eq!(st.errors(), 0);
        assert_eq!(f[0].raw, [1.0, 2.0, 3.0]);
        assert_eq!(f[0].temp_c, Some(24.5));
        assert_eq!(f[0].gyro_rad_s, Some([0.01, -0.02, 0.5]));
        assert_eq!(f[1].gyro_rad_s, Some([0.0, 0.0, -1e-3]));
        // Any order, skipped fields between.
        let (f, _, _) = run(&spec("gz,_,gx,x,y,z,gy"), b"3 9 1 10 20 30 2\n");
        assert_eq!(f[0].raw, [10.0, 20.0, 30.0]);
        assert_eq!(f[0].gyro_rad_s, Some([1.0, 2.0, 3.0]));
        assert_eq!(f[0].temp_c, None);
        // deg/s and MPU-6050 counts (131 per °/s at ±250 °/s).
        let mut s = spec("x,y,z,gx,gy,gz");
        s.gyro_unit = GyroUnit::DegS;
        let (f, _, _) = run(&s, b"0,0,1,90,-180,0\n");
        assert_eq!(
            f[0].gyro_rad_s,
            Some([std::f64::consts::FRAC_PI_2, -std::f64::consts::PI, 0.0])
        );
        s.gyro_unit = GyroUnit::CountsPerDegS(131.0);
        s.label = Some("a/g:".into());
        let (f, st, _) = run(&s, b"a/g:\t-1204\t312\t16001\t131\t-262\t0\r\n");
        assert_eq!(st.frames, 1);
        let g = f[0].gyro_rad_s.expect("gyro");
        assert!((g[0] - 1f64.to_radians()).abs() < 1e-15, "{g:?}");
        assert!((g[1] + 2f64.to_radians()).abs() < 1e-15, "{g:?}");
        assert_eq!(g[2], 0.0);
        // The same lines with the gyro fields skipped: same readings, no rate.
        let (f, _, _) = run(&spec("x,y,z,_,_,_"), b"0,0,1,90,-180,0\n");
        assert_eq!((f[0].raw, f[0].gyro_rad_s), ([0.0, 0.0, 1.0], None));
    }

    /// A bad gyro field costs the line, counted like a bad reading: a frame with a made-up
    /// rate would bias the hold's gyro mean.
    #[test]
    fn decode_text_gyro_bad_fields_are_counted() {
        let input = b"1,2,3,0.1,0.2\n1,2,3,0.1,abc,0.3\n1,2,3,nan,0.2,0.3\n1,2,3,0.1,0.2,0.3\n";
        let (f, st, _) = run(&spec("x,y,z,gx,gy,gz"), input);
        assert_eq!(f.len(), 1);
        assert_eq!(f[0].gyro_rad_s, Some([0.1, 0.2, 0.3]));
        assert_eq!(
            (st.bad_field_count, st.bad_number, st.non_finite),
            (1, 1, 1),
            "{st:?}"
        );
        assert_eq!(
            st.first_error.as_deref(),
            Some("line 1: wrong number of fields")
        );
    }

    #[test]
    fn decode_text_time_units() {
        for (u, want) in [
            (TimeUnit::S, 1500.0),
            (TimeUnit::Ms, 1.5),
            (TimeUnit::Us, 1.5e-3),
            (TimeUnit::Ns, 1.5e-6),
        ] {
            let mut s = spec("t,x,y,z");
            s.time_unit = u;
            let (f, _, _) = run(&s, b"1500 1 2 3\n");
            assert_eq!(f[0].t_s, want, "{u:?}");
        }
    }

    #[test]
    fn decode_text_index_counts_valid_frames_only() {
        let (f, _, _) = run(&spec("x,y,z"), b"1,2,3\nbad,line\n1,x,3\n4,5,6\n");
        assert_eq!(f.len(), 2);
        assert_eq!(f[1].t_s, 0.01);
    }

    #[test]
    fn decode_text_metadata_after_first_frame_ignored() {
        let (f, _, meta) = run(&spec("x,y,z"), b"1,2,3\nFs,10\n4,5,6\n");
        assert_eq!(meta, None);
        assert_eq!(f[1].t_s, 0.01);
    }

    #[test]
    fn decode_text_number_forms() {
        for (txt, want) in [
            ("0", 0.0),
            ("-0", -0.0),
            ("+5", 5.0),
            ("5.", 5.0),
            (".5", 0.5),
            ("-.5", -0.5),
            ("9.806650000E0", 9.80665),
            ("-1.234567890E-2", -0.0123456789),
            ("3.3108000e+04", 33108.0),
            ("0.000123", 0.000123),
            ("12345678901234567890123", 12345678901234567890123.0),
            ("1e-300", 1e-300),
            ("0.1", 0.1),
        ] {
            let (v, end) = parse_number(txt.as_bytes(), 0);
            assert_eq!(v, Some(want), "{txt}");
            assert_eq!(end, txt.len());
            assert_eq!(v.map(f64::to_bits), Some(want.to_bits()), "{txt} sign");
        }
        for bad in [
            "", "-", ".", "e5", "1e", "1e+", "1.2.3", "12abc", "--1", "0x10",
        ] {
            assert_eq!(parse_number(bad.as_bytes(), 0).0, None, "{bad}");
        }
        assert!(parse_number(b"nan", 0).0.is_some_and(f64::is_nan));
        assert_eq!(parse_number(b"-inf", 0).0, Some(f64::NEG_INFINITY));
    }

    proptest! {
        #[test]
        fn decode_text_parse_number_matches_std(
            s in "[+-]?[0-9]{0,22}(\\.[0-9]{0,22})?([eE][+-]?[0-9]{1,3})?"
        ) {
            let std = s.parse::<f64>().ok();
            let (mine, end) = parse_number(s.as_bytes(), 0);
            prop_assert_eq!(mine.map(f64::to_bits), std.map(f64::to_bits), "{}", s);
            prop_assert_eq!(end, s.len());
        }

        #[test]
        fn decode_text_parse_number_roundtrips_f64(v in any::<f64>().prop_filter("finite", |v| v.is_finite()), p in 0usize..10) {
            for s in [format!("{v}"), format!("{v:e}"), format!("{v:.p$}"), format!("{v:.p$e}")] {
                let (mine, _) = parse_number(s.as_bytes(), 0);
                prop_assert_eq!(mine.map(f64::to_bits), s.parse::<f64>().ok().map(f64::to_bits), "{}", s);
            }
        }
    }
}
