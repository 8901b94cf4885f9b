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
    let neg = take_sign(s, &mut i);
    // Digits are counted by position, not per digit: at most 19 digits (leading zeros
    // included) cannot overflow u64, anything longer takes the slow path.
    let mut m: u64 = 0;
    let mut ndig = take_digits(s, &mut i, &mut m);
    let mut exp: i64 = 0;
    if s.get(i) == Some(&b'.') {
        i += 1;
        let frac = take_digits(s, &mut i, &mut m);
        ndig += frac;
        exp = -(frac as i64);
    }
    let mut ok = ndig > 0;
    if ok && i < len && (s[i] == b'e' || s[i] == b'E') {
        i += 1;
        match take_exponent(s, &mut i) {
            Some(e) => exp += e,
            None => ok = false,
        }
    }
    let at_end = i >= len || is_sep(s[i]);
    if ok && at_end && ndig <= 19 && m <= (1u64 << 53) {
        if let Some(v) = exact_value(m, exp) {
            return (Some(if neg { -v } else { v }), i);
        }
    }
    let end = token_end(s, i);
    let v = std::str::from_utf8(&s[start..end])
        .ok()
        .and_then(|t| t.parse::<f64>().ok());
    (v, end)
}

/// The optional sign at `s[*i]`, consumed: whether it is a minus.
#[inline(always)]
fn take_sign(s: &[u8], i: &mut usize) -> bool {
    match s.get(*i) {
        Some(b'-') => {
            *i += 1;
            true
        }
        Some(b'+') => {
            *i += 1;
            false
        }
        _ => false,
    }
}

/// The decimal digits from `s[*i]`, consumed and appended to `m` (wrapping: the caller
/// bounds the count); how many there were.
#[inline(always)]
fn take_digits(s: &[u8], i: &mut usize, m: &mut u64) -> usize {
    let start = *i;
    while let Some(&c) = s.get(*i) {
        let d = c.wrapping_sub(b'0');
        if d > 9 {
            break;
        }
        *m = m.wrapping_mul(10).wrapping_add(d as u64);
        *i += 1;
    }
    *i - start
}

/// The exponent after an `e` at `s[*i]`: sign and digits, consumed, its size bounded
/// (anything that large takes the slow path anyway); `None` without a digit.
#[inline(always)]
fn take_exponent(s: &[u8], i: &mut usize) -> Option<i64> {
    let neg = take_sign(s, i);
    let mut e: i64 = 0;
    let mut digits = false;
    while *i < s.len() && s[*i].is_ascii_digit() {
        e = (e * 10 + (s[*i] - b'0') as i64).min(1_000_000);
        digits = true;
        *i += 1;
    }
    digits.then_some(if neg { -e } else { e })
}

/// `m · 10^exp` where both are exact in f64, so that one multiplication or division rounds
/// correctly; `None` beyond ±22.
#[inline(always)]
fn exact_value(m: u64, exp: i64) -> Option<f64> {
    if m == 0 {
        Some(0.0)
    } else if (0..=22).contains(&exp) {
        Some(m as f64 * POW10[exp as usize])
    } else if (-22..0).contains(&exp) {
        Some(m as f64 / POW10[(-exp) as usize])
    } else {
        None
    }
}

#[cfg(test)]
mod tests;
