//! `accelcal fit` on bad input as a user runs it: the real binary, real files.

use std::process::Command;

fn accelcal(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_accelcal"))
        .args(args)
        .output()
        .expect("run accelcal");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn missing_file_is_one_line_naming_it() {
    let (code, out, err) = accelcal(&["fit", "/nonexistent/log.csv"]);
    assert_eq!(code, 2);
    assert!(out.is_empty());
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.starts_with("accelcal: /nonexistent/log.csv"), "{err}");
}

#[test]
fn empty_and_header_only_files_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty.csv");
    std::fs::write(&empty, b"").unwrap();
    let (code, _, err) = accelcal(&["fit", empty.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("empty.csv") && err.contains("empty"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");

    let headers = dir.path().join("headers.csv");
    std::fs::write(&headers, b"# a comment\nt,x,y,z\nFs,100\n").unwrap();
    let (code, _, err) = accelcal(&["fit", headers.to_str().unwrap(), "--columns", "t,x,y,z"]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("headers.csv") && err.contains("no samples"),
        "{err}"
    );
}

#[test]
fn non_finite_numbers_are_named_by_line() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("nan.csv");
    std::fs::write(&f, b"t,x,y,z\n0.00,1,2,3\n0.01,NaN,2,3\n0.02,1,inf,3\n").unwrap();
    let (code, _, err) = accelcal(&["fit", f.to_str().unwrap(), "--columns", "t,x,y,z"]);
    assert_ne!(code, 0);
    assert!(err.contains("nan.csv"), "{err}");
    assert!(err.contains("line 3"), "first bad line named: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

// The real recordings and the seed bound: tests/figures.rs, against the README's figures.
