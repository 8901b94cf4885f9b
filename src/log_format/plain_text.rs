//! Plain numeric text: its complete lines, which of them hold data, and the column map, time
//! unit and units a header or the numbers themselves say.

use super::{Detected, Units};
use crate::decode::{Columns, FormatSpec, GyroUnit, TextSpec, TimeUnit};

/// The complete lines of `head`, trimmed (a cut last line is dropped when others exist).
pub(super) fn text_lines(head: &[u8]) -> Vec<String> {
    let text = String::from_utf8_lossy(head);
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    // A lone CR ends a line too, as in the core's text decoder (old Mac and some serial
    // terminals' logs, and the daemon's own recording of such a device).
    let mut lines: Vec<&str> = text.split(['\n', '\r']).collect();
    if lines.len() > 1 && !text.ends_with(['\n', '\r']) {
        lines.pop();
    }
    lines
        .into_iter()
        .map(|l| l.trim().to_string())
        .filter(|l| !l.is_empty())
        .collect()
}

fn split_fields(s: &str) -> Vec<&str> {
    s.split([',', ';', ' ', '\t'])
        .filter(|f| !f.is_empty())
        .collect()
}

fn is_number(f: &str) -> bool {
    f.parse::<f64>().is_ok()
}

/// The numeric fields of a data line, after one leading label token (`a/g:`) if there is one.
fn data_fields(line: &str) -> Option<Vec<&str>> {
    if line.starts_with('#') {
        return None;
    }
    let mut f = split_fields(line);
    if f.first().is_some_and(|t| !is_number(t)) {
        f.remove(0);
    }
    (f.len() >= 3 && f.iter().all(|t| is_number(t))).then_some(f)
}

pub(super) fn is_data_line(line: &str) -> bool {
    data_fields(line).is_some()
}

/// What a header name says a column is.
pub(super) fn role_of(name: &str) -> Option<char> {
    let n: String = name
        .to_ascii_lowercase()
        .chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .collect();
    let n = n.as_str();
    for (axis, c) in [("x", 'x'), ("y", 'y'), ("z", 'z')] {
        let hit = [
            "",
            "a",
            "acc",
            "accel",
            "acceleration",
            "accelerometer",
            "raw",
            "rawacc",
            "gf",
        ]
        .iter()
        .any(|p| n == format!("{p}{axis}"));
        if hit {
            return Some(c);
        }
    }
    if let Some(c) = gyro_role(n) {
        return Some(c);
    }
    if [
        "temp",
        "temperature",
        "tempc",
        "temperaturec",
        "tempdegc",
        "celsius",
    ]
    .contains(&n)
    {
        return Some('T');
    }
    if [
        "t",
        "time",
        "timestamp",
        "ts",
        "seconds",
        "elapsed",
        "tms",
        "timems",
        "timeus",
        "millis",
        "micros",
        "ms",
        "us",
    ]
    .contains(&n)
    {
        return Some('t');
    }
    None
}

/// Gyro roles: `u`, `v`, `w` for the x, y, z rate (`gx`, `gyro_x`, `wx`, `rotation_rate_x`,
/// with or without a unit after the axis: `gx_rad_s`, `gyroX (deg/s)`).
fn gyro_role(n: &str) -> Option<char> {
    let base = ["rads", "degs", "dps", "deg", "rad"]
        .iter()
        .find_map(|u| n.strip_suffix(u))
        .unwrap_or(n);
    for (axis, c) in [("x", 'u'), ("y", 'v'), ("z", 'w')] {
        let hit = [
            "g",
            "gyr",
            "gyro",
            "gyroscope",
            "w",
            "omega",
            "rot",
            "rotationrate",
            "angvel",
            "angularvelocity",
        ]
        .iter()
        .any(|p| base == format!("{p}{axis}"));
        if hit {
            return Some(c);
        }
    }
    None
}

/// The gyro unit a header states in its gyro columns' names (`rad`, `deg`, `dps`, `°`), or
/// why the columns are left out: a number's unit is not guessed from values at rest, where a
/// gyro in °/s and one in rad/s both read near zero.
fn gyro_unit_of_header(header: &[&str], roles: &[char]) -> Result<GyroUnit, String> {
    let names: Vec<String> = header
        .iter()
        .zip(roles)
        .filter(|(_, r)| matches!(r, 'u' | 'v' | 'w'))
        .map(|(h, _)| h.to_ascii_lowercase())
        .collect();
    let deg = names
        .iter()
        .all(|n| n.contains("deg") || n.contains("dps") || n.contains('°'));
    let rad = names.iter().all(|n| n.contains("rad"));
    match (deg, rad) {
        (true, false) => Ok(GyroUnit::DegS),
        (false, true) => Ok(GyroUnit::RadS),
        _ => Err(format!(
            "gyro columns {} name no unit: left out (name it, e.g. gx_rad_s or gx_dps, or pass \
             --columns with gx,gy,gz for rad/s)",
            names.join(",")
        )),
    }
}

fn time_unit_of_name(name: &str) -> Option<TimeUnit> {
    let n: String = name
        .to_ascii_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric())
        .collect();
    let ends = |s: &[&str]| s.iter().any(|x| n.ends_with(x));
    if ends(&["ms", "millis", "milliseconds"]) {
        Some(TimeUnit::Ms)
    } else if ends(&["us", "µs", "micros", "microseconds"]) {
        Some(TimeUnit::Us)
    } else if ends(&["ns", "nanos", "nanoseconds"]) {
        Some(TimeUnit::Ns)
    } else {
        None
    }
}

/// Seconds, ms, µs or ns from the median time step: sample rates between 2 Hz and 2 kHz give
/// disjoint step ranges in each unit.
fn time_unit_of_steps(ts: &[f64]) -> TimeUnit {
    let mut d: Vec<f64> = ts
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| *d > 0.0 && d.is_finite())
        .collect();
    d.sort_by(f64::total_cmp);
    match d.get(d.len() / 2) {
        Some(&m) if m >= 5e5 => TimeUnit::Ns,
        Some(&m) if m >= 500.0 => TimeUnit::Us,
        Some(&m) if m >= 0.5 => TimeUnit::Ms,
        _ => TimeUnit::S,
    }
}

/// The numeric lines of a head: every data line's fields, the rows of the field count most
/// lines share, and the lines before the first data line (metadata and a header).
struct DataLines<'a> {
    /// The fields of every data line, whatever its count.
    fields: Vec<Vec<&'a str>>,
    /// The field count most data lines have (the larger count on a tie).
    n: usize,
    /// The values of the lines with `n` fields.
    rows: Vec<Vec<f64>>,
    /// The lines before the first data line.
    pre: &'a [String],
}

impl<'a> DataLines<'a> {
    /// `None` when no line holds 3 or more numbers.
    fn of(lines: &'a [String]) -> Option<Self> {
        let fields: Vec<Vec<&str>> = lines.iter().filter_map(|l| data_fields(l)).collect();
        if fields.is_empty() {
            return None;
        }
        let mut counts = std::collections::BTreeMap::<usize, usize>::new();
        for d in &fields {
            *counts.entry(d.len()).or_default() += 1;
        }
        let (&n, _) = counts.iter().max_by_key(|(k, c)| (**c, **k))?;
        let rows: Vec<Vec<f64>> = fields
            .iter()
            .filter(|d| d.len() == n)
            .map(|d| d.iter().filter_map(|t| t.parse().ok()).collect())
            .collect();
        let first_data = lines.iter().position(|l| is_data_line(l)).unwrap_or(0);
        Some(DataLines {
            fields,
            n,
            rows,
            pre: &lines[..first_data],
        })
    }

    /// Column `k` of the rows.
    fn column(&self, k: usize) -> Vec<f64> {
        self.rows
            .iter()
            .filter_map(|r| r.get(k).copied())
            .collect::<Vec<f64>>()
    }
}

/// A metadata rate (`Fs,100`) before the data.
fn metadata_rate(pre: &[String]) -> Option<f64> {
    pre.iter().find_map(|l| {
        let f = split_fields(l);
        match f.as_slice() {
            [k, v]
                if ["fs", "rate", "rate_hz", "sample_rate"]
                    .contains(&k.trim_end_matches([':', '=']).to_ascii_lowercase().as_str()) =>
            {
                v.parse::<f64>().ok().filter(|r| r.is_finite() && *r > 0.0)
            }
            _ => None,
        }
    })
}

/// The roles a header's names give, when they name x, y and z once each and time at most once.
fn roles_from_header(header: &[&str]) -> Option<Vec<char>> {
    let r: Vec<char> = header
        .iter()
        .map(|name| role_of(name).unwrap_or('_'))
        .collect();
    let once = |r: &[char], c| r.iter().filter(|&&x| x == c).count() == 1;
    let mut r = r;
    // The rate is read only as a whole (x, y and z once each), a temperature only once.
    if !(once(&r, 'u') && once(&r, 'v') && once(&r, 'w')) {
        r.iter_mut()
            .filter(|c| matches!(c, 'u' | 'v' | 'w'))
            .for_each(|c| *c = '_');
    }
    if !once(&r, 'T') {
        r.iter_mut().filter(|c| **c == 'T').for_each(|c| *c = '_');
    }
    (once(&r, 'x')
        && once(&r, 'y')
        && once(&r, 'z')
        && r.iter().filter(|&&x| x == 't').count() <= 1)
        .then_some(r)
}

/// A role's name in a column map.
fn column_name(role: char) -> String {
    match role {
        'u' => "gx".into(),
        'v' => "gy".into(),
        'w' => "gz".into(),
        'T' => "temp".into(),
        c => c.to_string(),
    }
}

/// The roles from the field count alone: 3 → x,y,z; a first column that increases → t,x,y,z;
/// else x,y,z; the rest ignored.
fn roles_from_count(data: &DataLines) -> Vec<char> {
    let increasing =
        |v: &[f64]| v.len() >= 2 && v.windows(2).all(|w| w[1] >= w[0]) && v.last() > v.first();
    let mut r = if data.n == 3 {
        vec!['x', 'y', 'z']
    } else if increasing(&data.column(0)) {
        vec!['t', 'x', 'y', 'z']
    } else {
        vec!['x', 'y', 'z']
    };
    r.resize(data.n, '_');
    r
}

/// The unit of the readings from the median `|(x, y, z)|`: ≈ 1 is g, ≈ 9.8 is m/s², integers
/// are counts; with the raw magnitude of 1 g where the unit fixes it.
fn units_of_rows(rows: &[Vec<f64>], roles: &[char]) -> (Units, Option<f64>) {
    let xyz: Vec<usize> = ['x', 'y', 'z']
        .iter()
        .filter_map(|c| roles.iter().position(|r| r == c))
        .collect();
    let mut norms: Vec<f64> = rows
        .iter()
        .map(|r| {
            xyz.iter()
                .map(|&k| r.get(k).map_or(0.0, |v| v * v))
                .sum::<f64>()
                .sqrt()
        })
        .collect();
    norms.sort_by(f64::total_cmp);
    let median = norms.get(norms.len() / 2).copied().unwrap_or(0.0);
    let integral = rows.iter().all(|r| {
        xyz.iter()
            .all(|&k| r.get(k).is_some_and(|v| v.fract() == 0.0))
    });
    if (0.7..1.3).contains(&median) {
        (Units::G, Some(1.0))
    } else if (7.0..13.0).contains(&median) {
        (
            Units::MetresPerSecond2,
            Some(crate::model::STANDARD_GRAVITY),
        )
    } else if integral {
        (Units::Counts, None)
    } else {
        (Units::Unknown, None)
    }
}

/// What was found in plain text, for its description.
struct TextFindings<'a> {
    cols: &'a Columns,
    /// The time column, if any.
    t_idx: Option<usize>,
    /// The roles came from a header, not from the field count.
    from_header: bool,
    time_unit: TimeUnit,
    units: Units,
    /// A metadata rate before the data.
    rate: Option<f64>,
}

/// The description of plain text: imu_tk's and an MPU-6050 sketch's shapes by name, else how
/// the columns were found; then the units, the time unit and a metadata rate.
fn describe_text(lines: &[String], data: &DataLines, f: &TextFindings) -> String {
    let (n, cols) = (data.n, f.cols);
    let ws_exp = data
        .fields
        .iter()
        .all(|d| d.iter().all(|t| t.contains(['e', 'E'])))
        && lines
            .iter()
            .filter(|l| is_data_line(l))
            .all(|l| !l.contains([',', ';']));
    let tokens_int = data
        .fields
        .iter()
        .all(|d| d.iter().all(|t| t.parse::<i64>().is_ok()));
    let mut description = if ws_exp && n == 4 && f.t_idx == Some(0) && !f.from_header {
        "imu_tk t x y z text".to_string()
    } else if n == 6 && tokens_int && !f.from_header && f.t_idx.is_none() {
        format!("text {cols} (6 integers: an MPU-6050 sketch's ax,ay,az,gx,gy,gz)")
    } else if f.from_header {
        format!("text {cols} (from the header)")
    } else {
        format!("text {cols} ({n} fields)")
    };
    description.push_str(&format!(" ({})", f.units.words()));
    let time_unit = f.time_unit;
    if f.t_idx.is_some() && time_unit != TimeUnit::S {
        description.push_str(&format!(", time in {time_unit:?}").to_lowercase());
    }
    if let (None, Some(r)) = (f.t_idx, f.rate) {
        description.push_str(&format!(", rate {r} Hz from metadata"));
    }
    description
}

/// Plain numeric text: the column map from a header when its names say it, else from the
/// field count (3 → x,y,z; first column increasing → t,x,y,z,…; else x,y,z,_,…).
pub(super) fn guess_text(lines: &[String]) -> Option<Detected> {
    let data = DataLines::of(lines)?;
    let rate = metadata_rate(data.pre);
    // A header right before the data, with names we understand.
    let header = data
        .pre
        .last()
        .map(|h| split_fields(h))
        .filter(|h| h.len() == data.n);
    let header_roles = header.as_deref().and_then(roles_from_header);
    let from_header = header_roles.is_some();
    let mut roles = header_roles.unwrap_or_else(|| roles_from_count(&data));
    let mut gyro_unit = GyroUnit::RadS;
    let mut gyro_note = None;
    if let (Some(h), true) = (&header, roles.contains(&'u')) {
        match gyro_unit_of_header(h, &roles) {
            Ok(u) => gyro_unit = u,
            Err(note) => {
                gyro_note = Some(note);
                roles
                    .iter_mut()
                    .filter(|c| matches!(c, 'u' | 'v' | 'w'))
                    .for_each(|c| *c = '_');
            }
        }
    }
    let col_str: Vec<String> = roles.iter().map(|&c| column_name(c)).collect();
    let cols = Columns::parse(&col_str.join(",")).ok()?;

    let t_idx = roles.iter().position(|&c| c == 't');
    let time_unit = t_idx
        .map(|k| {
            header
                .as_ref()
                .and_then(|h| h.get(k))
                .and_then(|name| time_unit_of_name(name))
                .unwrap_or_else(|| time_unit_of_steps(&data.column(k)))
        })
        .unwrap_or_default();
    let (units, gravity_hint) = units_of_rows(&data.rows, &roles);
    let findings = TextFindings {
        cols: &cols,
        t_idx,
        from_header,
        time_unit,
        units,
        rate,
    };
    let mut description = describe_text(lines, &data, &findings);
    if roles.contains(&'u') {
        description.push_str(&format!(", gyro in {}", gyro_unit_words(gyro_unit)));
    }
    if let Some(note) = gyro_note {
        description.push_str(&format!("; {note}"));
    }
    let mut spec = TextSpec::new(cols);
    spec.time_unit = time_unit;
    spec.gyro_unit = gyro_unit;
    spec.rate_hz = if t_idx.is_none() { rate } else { None };
    Some(Detected {
        spec: FormatSpec::Text(spec),
        description,
        units,
        gravity_hint,
    })
}

fn gyro_unit_words(u: GyroUnit) -> &'static str {
    match u {
        GyroUnit::DegS => "°/s",
        _ => "rad/s",
    }
}
