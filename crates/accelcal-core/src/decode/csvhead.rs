//! CSV files whose header line names the columns: phone exports (phyphox, Sensor Logger,
//! Physics Toolbox) and any log with named columns (wire-formats.md §3).
//!
//! The apps reorder columns between versions and platforms (Sensor Logger stores `z,y,x`), so
//! the mapping comes from the header *names*, never from positions. Until a header is seen no
//! line can become a frame: a number row of unknown meaning is worse than no row.
//!
//! Locale variants: phyphox offers `,`, TAB and `;` separators, the last two also with a decimal
//! comma. A `,` inside a cell can only be a decimal mark when the separator is not `,`, so cells
//! are normalised per cell and no global "decimal mode" has to be guessed.

use serde::{Deserialize, Serialize};

use super::{valid_rate, DecodeStats, Decoder, TimeUnit, DEFAULT_RATE_HZ, MAX_LINE};
use crate::frame::Frame;

/// Why a file is not calibration data although it decodes. `|a| = g` needs gravity in the
/// signal; derived "linear"/"user" acceleration has it subtracted, so a fit would be garbage
/// rather than merely poor — it must be refused, with the file the user should use instead.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// phyphox's "Acceleration (without g)" export.
    #[error("this is phyphox's Acceleration (without g): gravity is removed, so |a| = g cannot calibrate it; record 'Acceleration with g' and use its Raw Data.csv")]
    PhyphoxLinear,
    /// Sensor Logger's gravity-free `Accelerometer.csv`, with the median |a| seen when known.
    #[allow(missing_docs)] // `median_abs`: the median |a| seen, named in the variant's doc
    #[error("this is Sensor Logger's Accelerometer.csv: gravity is removed{}, so |a| = g cannot calibrate it; use TotalAcceleration.csv or AccelerometerUncalibrated.csv", median_note(*.median_abs))]
    SensorLoggerUserAcceleration { median_abs: Option<f64> },
    /// Sensor Logger's filtered `Gravity.csv`.
    #[error("this is Sensor Logger's Gravity.csv: a filtered gravity estimate, not sensor readings; use TotalAcceleration.csv or AccelerometerUncalibrated.csv")]
    SensorLoggerGravity,
}

fn median_note(m: Option<f64>) -> String {
    match m {
        Some(m) => format!(" (median |a| = {m:.2} m/s², not ≈ 9.8)"),
        None => String::new(),
    }
}

/// Header names of a generic named-column CSV. Matching ignores case, blanks and quotes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CsvHeaderSpec {
    /// Header of the x column.
    pub x: String,
    /// Header of the y column.
    pub y: String,
    /// Header of the z column.
    pub z: String,
    /// Time column; `None`: time = row index / rate.
    #[serde(default)]
    pub t: Option<String>,
    /// Unit of the time column.
    #[serde(default)]
    pub time_unit: TimeUnit,
    /// Rate for files without a time column; [`DEFAULT_RATE_HZ`] when unset or unusable.
    #[serde(default)]
    pub rate_hz: Option<f64>,
}

/// Which header vocabulary to look for.
#[derive(Debug, Clone, PartialEq)]
pub enum Profile {
    /// phyphox's `Raw Data.csv` / `Accelerometer.csv` headers.
    Phyphox,
    /// Sensor Logger's `TotalAcceleration.csv` / `AccelerometerUncalibrated.csv` headers.
    SensorLogger,
    /// Physics Toolbox Sensor Suite's `time,gFx,gFy,gFz` headers.
    PhysicsToolbox,
    /// Columns named by the user.
    Named(CsvHeaderSpec),
}

/// How a time cell is read.
#[derive(Debug, Clone, Copy, PartialEq)]
enum TimeKind {
    /// A number divided by this many per second.
    Number(f64),
    /// A number, or a `YYYY-MM-DD hh:mm:ss.frac` date-time (Physics Toolbox on iOS).
    NumberOrDateTime,
}

/// Column indices found in the header.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Mapping {
    xyz: [usize; 3],
    t: Option<(usize, TimeKind)>,
    sep: u8,
}

/// Outcome of reading a line as a header.
enum Header {
    Map(Mapping),
    Refused(Refusal),
    No,
}

/// Incremental decoder for header-named CSV files.
#[derive(Debug, Clone)]
pub struct CsvHeaderDecoder {
    profile: Profile,
    map: Option<Mapping>,
    refusal: Option<Refusal>,
    rate: f64,
    carry: Vec<u8>,
    discarding: bool,
    stats: DecodeStats,
}

impl CsvHeaderDecoder {
    /// A decoder for `profile`; nothing is read until the header line arrives.
    pub fn new(profile: Profile) -> Self {
        let rate = match &profile {
            Profile::Named(s) => s.rate_hz.and_then(valid_rate),
            _ => None,
        }
        .unwrap_or(DEFAULT_RATE_HZ);
        CsvHeaderDecoder {
            profile,
            map: None,
            refusal: None,
            rate,
            carry: Vec::new(),
            discarding: false,
            stats: DecodeStats::default(),
        }
    }

    fn line(&mut self, raw: &[u8], out: &mut Vec<Frame>) {
        let line = trim(raw);
        if line.is_empty() || line[0] == b'#' {
            self.stats.skipped_lines += 1;
            return;
        }
        let Some(map) = self.map else {
            // Before the header: metadata, banners, or a refused header.
            match read_header(&self.profile, line) {
                Header::Map(m) => self.map = Some(m),
                Header::Refused(r) => self.refusal = Some(r),
                Header::No => {}
            }
            self.stats.skipped_lines += 1;
            return;
        };
        if self.refusal.is_some() {
            self.stats.skipped_lines += 1;
            return;
        }
        self.data(&map, line, out);
    }

    fn data(&mut self, map: &Mapping, line: &[u8], out: &mut Vec<Frame>) {
        let mut cells: [&[u8]; 64] = [&[]; 64];
        let mut n = 0usize;
        for c in split_cells(line, map.sep) {
            if n < cells.len() {
                cells[n] = c;
            }
            n += 1;
        }
        let need = map.xyz.iter().copied().chain(map.t.map(|(i, _)| i)).max();
        if need.is_some_and(|k| k >= n.min(cells.len())) {
            self.stats.bad_field_count += 1;
            return;
        }
        let mut raw = [0.0; 3];
        let mut bad = false;
        let mut non_finite = false;
        for (k, &col) in map.xyz.iter().enumerate() {
            match number(cells[col], map.sep) {
                Some(v) if v.is_finite() => raw[k] = v,
                Some(_) => non_finite = true,
                None => bad = true,
            }
        }
        let t_s = match map.t {
            Some((col, kind)) => match time(cells[col], map.sep, kind) {
                Some(t) if t.is_finite() => Some(t),
                Some(_) => {
                    non_finite = true;
                    None
                }
                None => {
                    bad = true;
                    None
                }
            },
            None => Some(self.stats.frames as f64 / self.rate),
        };
        if bad {
            // A repeated header (concatenated exports) is expected, not an error.
            if matches!(read_header(&self.profile, line), Header::Map(_)) {
                self.stats.skipped_lines += 1;
            } else {
                self.stats.bad_number += 1;
            }
            return;
        }
        match t_s {
            Some(t_s) if !non_finite => {
                out.push(Frame {
                    t_s,
                    raw,
                    temp_c: None,
                    gyro_rad_s: None,
                });
                self.stats.frames += 1;
            }
            _ => self.stats.non_finite += 1,
        }
    }

    /// Whether the header has been seen: a file that never shows one decodes to nothing, and
    /// the caller should say "no header" rather than "no poses".
    pub fn header_found(&self) -> bool {
        self.map.is_some()
    }
}

impl Decoder for CsvHeaderDecoder {
    fn feed(&mut self, bytes: &[u8], out: &mut Vec<Frame>) {
        let mut rest = bytes;
        while !rest.is_empty() {
            let nl = rest.iter().position(|&b| b == b'\n');
            if self.discarding {
                match nl {
                    Some(k) => {
                        self.discarding = false;
                        rest = &rest[k + 1..];
                        continue;
                    }
                    None => return,
                }
            }
            match nl {
                Some(k) if self.carry.len() + k <= MAX_LINE => {
                    if self.carry.is_empty() {
                        self.line(&rest[..k], out);
                    } else {
                        let mut l = std::mem::take(&mut self.carry);
                        l.extend_from_slice(&rest[..k]);
                        self.line(&l, out);
                        l.clear();
                        self.carry = l;
                    }
                    rest = &rest[k + 1..];
                }
                Some(k) => {
                    self.stats.overlong_line += 1;
                    self.carry.clear();
                    rest = &rest[k + 1..];
                }
                None if self.carry.len() + rest.len() > MAX_LINE => {
                    self.stats.overlong_line += 1;
                    self.carry.clear();
                    self.discarding = true;
                    return;
                }
                None => {
                    self.carry.extend_from_slice(rest);
                    return;
                }
            }
        }
    }

    fn finish(&mut self, out: &mut Vec<Frame>) {
        if !self.carry.is_empty() {
            let l = std::mem::take(&mut self.carry);
            self.line(&l, out);
        }
        self.discarding = false;
    }

    fn stats(&self) -> &DecodeStats {
        &self.stats
    }

    fn refusal(&self) -> Option<Refusal> {
        self.refusal.clone()
    }
}

/// Drops CR, blanks and a UTF-8 byte-order mark (Excel writes one).
fn trim(s: &[u8]) -> &[u8] {
    let s = s.strip_prefix(&[0xEF, 0xBB, 0xBF]).unwrap_or(s);
    let start = s
        .iter()
        .position(|&b| !matches!(b, b' ' | b'\t' | b'\r'))
        .unwrap_or(s.len());
    let end = s
        .iter()
        .rposition(|&b| !matches!(b, b' ' | b'\t' | b'\r'))
        .map_or(start, |e| e + 1);
    s.get(start..end.max(start)).unwrap_or(&[])
}

/// The separator of a header line: TAB or `;` when present (they never occur inside the apps'
/// names), else `,`.
fn separator_of(line: &[u8]) -> u8 {
    if line.contains(&b'\t') {
        b'\t'
    } else if line.contains(&b';') {
        b';'
    } else {
        b','
    }
}

fn split_cells(line: &[u8], sep: u8) -> impl Iterator<Item = &[u8]> {
    line.split(move |&b| b == sep)
}

/// A header cell in comparable form: unquoted, trimmed, lower case.
fn header_name(cell: &[u8]) -> String {
    let s = String::from_utf8_lossy(trim(cell)).to_string();
    let s = s.trim().trim_matches('"').trim();
    s.to_ascii_lowercase()
}

fn read_header(profile: &Profile, line: &[u8]) -> Header {
    let sep = separator_of(line);
    let names: Vec<String> = split_cells(line, sep).map(header_name).collect();
    let find = |pred: &dyn Fn(&str) -> bool| names.iter().position(|n| pred(n));
    let mapping = |x: Option<usize>, y: Option<usize>, z: Option<usize>, t| match (x, y, z) {
        (Some(x), Some(y), Some(z)) => Header::Map(Mapping {
            xyz: [x, y, z],
            t,
            sep,
        }),
        _ => Header::No,
    };
    match profile {
        Profile::Phyphox => {
            if names.iter().any(|n| n.starts_with("linear acceleration")) {
                return Header::Refused(Refusal::PhyphoxLinear);
            }
            let axis = |a: &'static str| {
                move |n: &str| {
                    n.strip_prefix("acceleration ")
                        .is_some_and(|r| r == a || r.starts_with(&format!("{a} ")))
                }
            };
            let t = find(&|n| n == "time" || n.starts_with("time ("))
                .map(|i| (i, TimeKind::Number(1.0)));
            mapping(find(&axis("x")), find(&axis("y")), find(&axis("z")), t)
        }
        Profile::SensorLogger => {
            // `seconds_elapsed` is relative and in seconds; `time` (ns since the epoch) only
            // when the former is missing.
            let t = find(&|n| n == "seconds_elapsed")
                .map(|i| (i, TimeKind::Number(1.0)))
                .or_else(|| find(&|n| n == "time").map(|i| (i, TimeKind::Number(1e9))));
            mapping(
                find(&|n| n == "x"),
                find(&|n| n == "y"),
                find(&|n| n == "z"),
                t,
            )
        }
        Profile::PhysicsToolbox => {
            let t = find(&|n| n == "time" || n.starts_with("time ("))
                .map(|i| (i, TimeKind::NumberOrDateTime));
            mapping(
                find(&|n| n == "gfx"),
                find(&|n| n == "gfy"),
                find(&|n| n == "gfz"),
                t,
            )
        }
        Profile::Named(spec) => {
            let eq = |want: &str| {
                let w = want.trim().trim_matches('"').trim().to_ascii_lowercase();
                names.iter().position(|n| *n == w)
            };
            let t = match &spec.t {
                Some(name) => match eq(name) {
                    Some(i) => Some((i, TimeKind::Number(spec.time_unit.per_second()))),
                    None => return Header::No,
                },
                None => None,
            };
            mapping(eq(&spec.x), eq(&spec.y), eq(&spec.z), t)
        }
    }
}

/// Parses a data cell: quotes and blanks stripped; a decimal comma accepted when `,` is not
/// the separator. `NaN` parses (to NaN), so missing cells are counted as non-finite.
fn number(cell: &[u8], sep: u8) -> Option<f64> {
    let c = trim(cell);
    let c = c
        .strip_prefix(b"\"")
        .and_then(|c| c.strip_suffix(b"\""))
        .unwrap_or(c);
    if c.is_empty() || c.len() > 64 {
        return None;
    }
    let mut buf = [0u8; 64];
    for (d, &s) in buf.iter_mut().zip(c) {
        *d = if s == b',' && sep != b',' { b'.' } else { s };
    }
    std::str::from_utf8(&buf[..c.len()]).ok()?.parse().ok()
}

fn time(cell: &[u8], sep: u8, kind: TimeKind) -> Option<f64> {
    match kind {
        TimeKind::Number(per_s) => number(cell, sep).map(|v| v / per_s),
        TimeKind::NumberOrDateTime => {
            number(cell, sep).or_else(|| date_time(trim(cell)).filter(|v| v.is_finite()))
        }
    }
}

/// Seconds since 1970 of `YYYY-MM-DD hh:mm:ss[.frac]` (or only `hh:mm:ss[.frac]`, then seconds
/// of the day): the only clock the Physics Toolbox iOS export gives.
fn date_time(s: &[u8]) -> Option<f64> {
    let s = std::str::from_utf8(s).ok()?.trim().trim_matches('"');
    let (date, clock) = match s.rsplit_once([' ', 'T']) {
        Some((d, c)) => (Some(d.trim()), c),
        None => (None, s),
    };
    let mut hms = clock.split(':');
    let h: f64 = hms.next()?.parse().ok()?;
    let m: f64 = hms.next()?.parse().ok()?;
    let sec: f64 = hms.next()?.replace(',', ".").parse().ok()?;
    if hms.next().is_some() {
        return None;
    }
    let days = match date {
        Some(d) => {
            let mut p = d.split('-');
            let y: i64 = p.next()?.parse().ok()?;
            let mo: i64 = p.next()?.parse().ok()?;
            let da: i64 = p.next()?.parse().ok()?;
            if !(1..=12).contains(&mo) || !(1..=31).contains(&da) {
                return None;
            }
            days_from_civil(y, mo, da)
        }
        None => 0,
    };
    Some(days as f64 * 86400.0 + h * 3600.0 + m * 60.0 + sec)
}

/// Days since 1970-01-01 of a proleptic Gregorian date (H. Hinnant's algorithm).
fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// Whether `line` is a header of `profile`'s vocabulary: what detection needs without
/// building a decoder.
pub fn header_matches(profile: &Profile, line: &[u8]) -> Result<bool, Refusal> {
    match read_header(profile, trim(line)) {
        Header::Map(_) => Ok(true),
        Header::Refused(r) => Err(r),
        Header::No => Ok(false),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::super::{decoder_for, FormatSpec};
    use super::*;
    use proptest::prelude::*;

    fn run(spec: &FormatSpec, input: &[u8]) -> (Vec<Frame>, DecodeStats, Option<Refusal>) {
        let mut d = decoder_for(spec);
        let mut out = Vec::new();
        d.feed(input, &mut out);
        d.finish(&mut out);
        (out, d.stats().clone(), d.refusal())
    }

    /// A phyphox "Acceleration with g" export in one of the five CSV variants (the file is
    /// the comma-separated, dot-decimal one; `src/log_format.rs`'s tests read it too).
    pub(crate) fn phyphox_sample(sep: char, comma_decimal: bool) -> String {
        include_str!("phyphox_sample.csv")
            .lines()
            .map(|line| {
                let cells: Vec<String> = line
                    .split(',')
                    .map(|c| {
                        if comma_decimal {
                            c.replace('.', ",")
                        } else {
                            c.to_string()
                        }
                    })
                    .collect();
                cells.join(&sep.to_string()) + "\n"
            })
            .collect()
    }

    #[test]
    fn decode_csvhead_phyphox_all_five_variants() {
        for (sep, comma) in [
            (',', false),
            ('\t', false),
            (';', false),
            ('\t', true),
            (';', true),
        ] {
            let input = phyphox_sample(sep, comma);
            let (f, st, r) = run(&FormatSpec::Phyphox, input.as_bytes());
            assert_eq!(r, None);
            assert_eq!(f.len(), 2, "{sep:?} {comma}: {st:?}");
            assert_eq!(f[0].t_s, 0.01);
            assert_eq!(f[0].raw, [0.0123456789, -0.2, 9.80665]);
            assert_eq!(f[1].raw, [-1.5, 0.25, 9.7]);
            assert_eq!(st.non_finite, 1, "NaN row is a counted bad frame");
            assert_eq!(st.skipped_lines, 1);
        }
    }

    #[test]
    fn decode_csvhead_phyphox_linear_refused() {
        let input = "\"Time (s)\",\"Linear Acceleration x (m/s^2)\",\"Linear Acceleration y (m/s^2)\",\"Linear Acceleration z (m/s^2)\"\n0.01,0.1,0.2,0.3\n";
        let (f, _, r) = run(&FormatSpec::Phyphox, input.as_bytes());
        assert!(f.is_empty());
        let msg = r.expect("refused").to_string();
        assert!(
            msg.contains("gravity is removed") && msg.contains("Raw Data.csv"),
            "{msg}"
        );
    }

    #[test]
    fn decode_csvhead_sensor_logger_by_name() {
        let input = "time,seconds_elapsed,z,y,x\n1700000000000000000,0.5,9.8,0.1,-0.2\n1700000000010000000,0.51,9.7,0.2,-0.3\n";
        let (f, st, _) = run(&FormatSpec::SensorLogger, input.as_bytes());
        assert_eq!(st.frames, 2);
        assert_eq!(f[0].raw, [-0.2, 0.1, 9.8]);
        assert_eq!(f[1].t_s, 0.51);
        // Without seconds_elapsed: ns since the epoch.
        let input = "z,time,x,y\n9.8,1700000000000000000,1,2\n";
        let (f, _, _) = run(&FormatSpec::SensorLogger, input.as_bytes());
        assert_eq!(f[0].raw, [1.0, 2.0, 9.8]);
        assert!((f[0].t_s - 1.7e9).abs() < 1e-6);
    }

    #[test]
    fn decode_csvhead_physics_toolbox_both_time_styles() {
        let input =
            "time,gFx,gFy,gFz,TgF\n0.010,0.01,-0.02,1.001,1.0\n0.020,0.02,-0.01,0.999,1.0\n";
        let (f, _, _) = run(&FormatSpec::PhysicsToolbox, input.as_bytes());
        assert_eq!(f.len(), 2);
        assert_eq!(f[1].raw, [0.02, -0.01, 0.999]);
        let input = "time,gFx,gFy,gFz,gFTotal\n2018-10-03 17:23:55.4640,0.01,0.02,0.98,0.98\n2018-10-03 17:23:55.4740,0.01,0.02,0.98,0.98\n";
        let (f, st, _) = run(&FormatSpec::PhysicsToolbox, input.as_bytes());
        assert_eq!(f.len(), 2, "{st:?}");
        assert!((f[1].t_s - f[0].t_s - 0.01).abs() < 1e-6);
        // 2018-10-03 is day 17807 since the epoch.
        assert!(
            (f[0].t_s - (17807.0 * 86400.0 + 17.0 * 3600.0 + 23.0 * 60.0 + 55.464)).abs() < 1e-6
        );
    }

    #[test]
    fn decode_csvhead_named_generic_and_errors_counted() {
        let spec = FormatSpec::CsvHeader(CsvHeaderSpec {
            x: "AccX".into(),
            y: "AccY".into(),
            z: "AccZ".into(),
            t: Some("t_ms".into()),
            time_unit: TimeUnit::Ms,
            rate_hz: None,
        });
        let input = "Fs,100\n1,2,3\nt_ms,AccZ,AccY,AccX\n10,3,2,1\n20,abc,2,1\n30,3\n40,3,2,1\nt_ms,AccZ,AccY,AccX\n";
        let (f, st, _) = run(&spec, input.as_bytes());
        assert_eq!(f.len(), 2);
        assert_eq!(f[0].raw, [1.0, 2.0, 3.0]);
        assert_eq!(f[1].t_s, 0.04);
        assert_eq!(st.bad_number, 1);
        assert_eq!(st.bad_field_count, 1);
        // metadata, the number row before the header, header, repeated header
        assert_eq!(st.skipped_lines, 4);
    }

    #[test]
    fn decode_csvhead_spec_serde_tags() {
        for (toml_s, want) in [
            ("format = \"phyphox\"\n", FormatSpec::Phyphox),
            ("format = \"sensor-logger\"\n", FormatSpec::SensorLogger),
            ("format = \"physics-toolbox\"\n", FormatSpec::PhysicsToolbox),
        ] {
            let spec: FormatSpec = toml::from_str(toml_s).expect("toml");
            assert_eq!(spec, want);
            assert_eq!(toml::to_string(&spec).expect("ser"), toml_s);
        }
        let spec: FormatSpec =
            toml::from_str("format = \"csv-header\"\nx = \"ax\"\ny = \"ay\"\nz = \"az\"\n")
                .expect("toml");
        let FormatSpec::CsvHeader(c) = spec else {
            panic!("not csv-header")
        };
        assert_eq!((c.x.as_str(), c.t), ("ax", None));
    }

    proptest! {
        #[test]
        fn decode_csvhead_split_invariant_and_panic_free(
            junk in proptest::collection::vec(any::<u8>(), 0..300),
            cut in 0usize..400,
            v in 0usize..5,
        ) {
            let variants = [(',', false), ('\t', false), (';', false), ('\t', true), (';', true)];
            let (sep, comma) = variants[v];
            let mut input = phyphox_sample(sep, comma).into_bytes();
            input.extend_from_slice(&junk);
            input.extend_from_slice(phyphox_sample(sep, comma).as_bytes());
            for spec in [FormatSpec::Phyphox, FormatSpec::SensorLogger, FormatSpec::PhysicsToolbox] {
                let whole = run(&spec, &input);
                let mut d = decoder_for(&spec);
                let mut out = Vec::new();
                let c = cut.min(input.len());
                d.feed(&input[..c], &mut out);
                d.feed(&input[c..], &mut out);
                d.finish(&mut out);
                prop_assert_eq!(&whole.0, &out);
                prop_assert_eq!(&whole.1, d.stats());
            }
        }
    }
}
