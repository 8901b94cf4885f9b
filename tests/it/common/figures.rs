//! The figures table of `tests/README.md`, read by the tests that assert it: each row is
//! `| `key` | what the README says | value | tolerance | test |`, so changing a figure is a
//! one-line edit there and the list of what is asserted cannot drift from what is tested.

use std::collections::BTreeMap;

pub const TABLE: &str = include_str!("../../README.md");

#[derive(Debug, Clone, PartialEq)]
pub enum Expected {
    Number(f64),
    Bool(bool),
    Text(String),
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Tolerance {
    Exact,
    /// Relative half-width: `±5 %` is 0.05.
    Relative(f64),
    Absolute(f64),
    /// The output contains the text.
    Contains,
}

#[derive(Debug, Clone)]
pub struct Figure {
    pub key: String,
    pub expected: Expected,
    pub tolerance: Tolerance,
    /// The test that asserts it, `file::name`.
    pub test: String,
}

/// The rows of `tests/README.md` whose first cell is a backticked key:
/// `| `key` | what the README says | value | tolerance | test |`.
/// The cells of a table row, split at every `|` not escaped as `\|`.
fn cells(line: &str) -> Vec<&str> {
    let mut out = Vec::new();
    let mut start = 0;
    let mut prev = 0u8;
    for (i, &c) in line.as_bytes().iter().enumerate() {
        if c == b'|' && prev != b'\\' {
            out.push(line[start..i].trim());
            start = i + 1;
        }
        prev = c;
    }
    out.push(line[start..].trim());
    out
}

pub fn figures() -> BTreeMap<String, Figure> {
    let mut out = BTreeMap::new();
    for (n, line) in TABLE.lines().enumerate() {
        let cells = cells(line);
        if cells.len() < 7 || !cells[1].starts_with('`') || cells[1].contains(' ') {
            continue;
        }
        let key = cells[1].trim_matches('`').to_string();
        let at = || format!("tests/README.md:{}: {key}", n + 1);
        let value = cells[3].trim_matches('`');
        let expected = if let Some(t) = value.strip_prefix('"').and_then(|v| v.strip_suffix('"')) {
            Expected::Text(t.to_string())
        } else if let Ok(b) = value.parse::<bool>() {
            Expected::Bool(b)
        } else {
            Expected::Number(
                value
                    .parse()
                    .unwrap_or_else(|e| panic!("{}: value {value:?}: {e}", at())),
            )
        };
        let tol = cells[4];
        let tolerance = if tol == "exact" {
            Tolerance::Exact
        } else if tol == "contains" {
            Tolerance::Contains
        } else if let Some(p) = tol.strip_prefix('±').and_then(|t| t.strip_suffix('%')) {
            let p: f64 = p
                .trim()
                .parse()
                .unwrap_or_else(|e| panic!("{}: tolerance {tol:?}: {e}", at()));
            Tolerance::Relative(p / 100.0)
        } else if let Some(a) = tol.strip_prefix('±') {
            Tolerance::Absolute(
                a.trim()
                    .parse()
                    .unwrap_or_else(|e| panic!("{}: tolerance {tol:?}: {e}", at())),
            )
        } else {
            panic!(
                "{}: tolerance {tol:?} is not exact, contains, ±N % or ±X",
                at()
            );
        };
        let f = Figure {
            key: key.clone(),
            expected,
            tolerance,
            test: cells[5].trim_matches('`').to_string(),
        };
        let twice = format!("{}: key listed twice", at());
        assert!(out.insert(key, f).is_none(), "{twice}");
    }
    out
}

pub fn figure(key: &str) -> Figure {
    figures()
        .remove(key)
        .unwrap_or_else(|| panic!("no row `{key}` in the table of tests/README.md"))
}

/// `ACCELCAL_FIGURES_REPORT=1`: print every measured figure beside its row and fail none, so
/// one run shows all the figures a deliberate change moved (the rows are then edited by hand).
fn reporting() -> bool {
    std::env::var_os("ACCELCAL_FIGURES_REPORT").is_some_and(|v| !v.is_empty() && v != "0")
}

/// Asserts a measured number against its row.
pub fn check(key: &str, measured: f64) {
    let f = figure(key);
    let Expected::Number(want) = f.expected else {
        panic!("{key}: the table holds {:?}, not a number", f.expected)
    };
    let ok = match f.tolerance {
        Tolerance::Exact => measured == want,
        Tolerance::Relative(r) => (measured - want).abs() <= r * want.abs(),
        Tolerance::Absolute(a) => (measured - want).abs() <= a,
        Tolerance::Contains => panic!("{key}: `contains` is for text"),
    };
    eprintln!(
        "{}{key}: measured {measured}, README {want} ({:?})",
        if ok { "" } else { "MISMATCH " },
        f.tolerance
    );
    assert!(
        ok || reporting(),
        "{key}: measured {measured}, the README says {want} ({:?}); a real change of the \
         figure means updating the README and its row in tests/README.md",
        f.tolerance
    );
}

pub fn check_bool(key: &str, measured: bool) {
    let f = figure(key);
    let ok = f.expected == Expected::Bool(measured);
    if !ok {
        eprintln!(
            "MISMATCH {key}: measured {measured}, README {:?}",
            f.expected
        );
    }
    assert!(ok || reporting(), "{key}: measured {measured}");
}

pub fn check_text(key: &str, output: &str) {
    let f = figure(key);
    let Expected::Text(t) = &f.expected else {
        panic!("{key}: the table holds {:?}, not text", f.expected)
    };
    let ok = output.contains(t.as_str());
    if !ok {
        eprintln!("MISMATCH {key}: expected {t:?} in:\n{output}");
    }
    assert!(ok || reporting(), "{key}: expected {t:?} in:\n{output}");
}
