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

// The real recordings and the seed bound: tests/it/figures.rs, against the README's figures.

/// An Arduino sketch that prints m/s² with `Serial.print(float)` (two decimals) from a quiet
/// sensor: `fit` says the readings lie on a 0.01 grid whose rounding is comparable to the
/// holds' noise, and what to do; the same log with four decimals says nothing of the kind.
#[test]
fn fit_warns_when_two_decimals_are_comparable_to_the_noise() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("quiet.csv");
    let (code, _, err) = accelcal(&[
        "simulate",
        "--units",
        "ms2",
        "--noise-ms2",
        "0.002",
        "--poses",
        "26",
        "--seed",
        "8",
        "--fast",
        "--output",
        full.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    // `Serial.print(ax)` rounds to two decimals.
    let text = std::fs::read_to_string(&full).unwrap();
    let two: String = text
        .lines()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            match f
                .iter()
                .map(|v| v.parse::<f64>())
                .collect::<Result<Vec<_>, _>>()
            {
                Ok(v) if v.len() == 4 => {
                    format!("{},{:.2},{:.2},{:.2}\n", f[0], v[1], v[2], v[3])
                }
                _ => format!("{l}\n"),
            }
        })
        .collect();
    let arduino = dir.path().join("arduino.csv");
    std::fs::write(&arduino, two).unwrap();
    let fit = |p: &std::path::Path| accelcal(&["fit", p.to_str().unwrap(), "--columns", "t,x,y,z"]);
    let (code, _, err) = fit(&arduino);
    assert_ne!(code, 2, "{err}");
    let warning = err
        .lines()
        .find(|l| l.contains("grid"))
        .unwrap_or_else(|| panic!("no quantisation warning: {err}"));
    assert!(
        warning.starts_with("warning: ")
            && warning.contains("0.01 grid (2 decimals)")
            && warning.contains("print more decimals"),
        "{warning}"
    );
    let (code, _, err) = fit(&full);
    assert_eq!(code, 0, "{err}");
    assert!(!err.contains("grid"), "{err}");
    // The core says it, so the daemon on the same bytes logs the same warning, once.
    let daemon = |log: &std::path::Path, name: &str| {
        let cfg = dir.path().join(format!("{name}.toml"));
        std::fs::write(
            &cfg,
            format!(
                "[input]\nfile = \"{}\"\nformat = \"text\"\ncolumns = \"t,x,y,z\"\n\n\
                 [state]\npath = \"{name}-state.json\"\n",
                log.display()
            ),
        )
        .unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_accelcal"))
            .args(["run", "--config", cfg.to_str().unwrap()])
            .current_dir(dir.path())
            .output()
            .expect("run the daemon");
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(out.status.success(), "{err}");
        err
    };
    let err = daemon(&arduino, "two");
    assert_eq!(err.matches("0.01 grid (2 decimals)").count(), 1, "{err}");
    assert!(!daemon(&full, "four").contains("grid"));
}

/// `fit` and `noise` share their log-reading flags; each `--help` still lists them in its own
/// order and words: `fit` with `--time-unit` between `--columns` and `--rate`, `noise` with
/// its gyro columns example and no `--time-unit`.
#[test]
fn shared_log_flags_keep_each_commands_help() {
    let (code, fit, _) = accelcal(&["fit", "--help"]);
    assert_eq!(code, 0);
    let at = |help: &str, flag: &str| help.find(flag).unwrap_or(usize::MAX);
    let order = ["--format", "--columns", "--time-unit", "--rate"].map(|f| at(&fit, f));
    assert!(order.windows(2).all(|w| w[0] < w[1]), "{order:?}\n{fit}");
    assert!(fit.contains("auto (by name and content)"), "{fit}");
    assert!(
        fit.contains("Default: the log's `Fs,` line, else 100"),
        "{fit}"
    );

    let (code, noise, _) = accelcal(&["noise", "--help"]);
    assert_eq!(code, 0);
    assert!(!noise.contains("--time-unit"), "{noise}");
    assert!(
        noise.contains("e.g. `t,x,y,z` or `t,x,y,z,gx,gy,gz`"),
        "{noise}"
    );
    assert!(!noise.contains("auto (by name and content)"), "{noise}");
    let order = ["--format", "--columns", "--rate"].map(|f| at(&noise, f));
    assert!(order.windows(2).all(|w| w[0] < w[1]), "{order:?}\n{noise}");
}
