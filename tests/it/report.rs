//! `fit --report` over the real binary, opened in real headless Chromium: a screenshot into
//! `target/test-artifacts/` and a check of the DOM Chromium built that every section rendered,
//! for a calibrated log and for a refused one.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_accelcal");

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn artifacts() -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("target"));
    let d = target.join("test-artifacts");
    std::fs::create_dir_all(&d).expect("artifacts dir");
    d
}

fn simulate(dir: &Path, poses: &str) -> PathBuf {
    let log = dir.join(format!("sim{poses}.txt"));
    let o = Command::new(BIN)
        .args([
            "simulate", "--seed", "5", "--units", "counts", "--poses", poses,
        ])
        .args(["--hold-s", "3", "--fast"])
        .arg("--output")
        .arg(&log)
        .output()
        .expect("simulate");
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    log
}

/// Runs Chromium with the project's headless flags and a fresh profile, killed if it has not
/// finished within a minute.
fn chromium(bin: &Path, extra: &[String], page: &Path) -> Output {
    let profile = tempfile::tempdir().expect("profile");
    let mut child = Command::new(bin)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            "--hide-scrollbars",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .args(extra)
        .arg(format!("file://{}", page.display()))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start chromium");
    let deadline = Instant::now() + Duration::from_secs(60);
    // Read stdout on a thread so a large DOM cannot fill the pipe while we wait.
    let mut out = child.stdout.take().expect("stdout");
    let reader = std::thread::spawn(move || {
        let mut v = Vec::new();
        let _ = std::io::Read::read_to_end(&mut out, &mut v);
        v
    });
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("chromium did not finish within 60 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let stdout = reader.join().expect("reader");
    let mut stderr = Vec::new();
    if let Some(mut e) = child.stderr.take() {
        let _ = std::io::Read::read_to_end(&mut e, &mut stderr);
    }
    Output {
        status,
        stdout,
        stderr,
    }
}

/// Width and height from a PNG's IHDR chunk.
fn png_size(bytes: &[u8]) -> (u32, u32) {
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "a PNG");
    assert_eq!(&bytes[12..16], b"IHDR");
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    (be(&bytes[16..20]), be(&bytes[20..24]))
}

/// Screenshot and DOM of `page`; asserts every id in `sections` is in the DOM Chromium built
/// and every plot holds drawn SVG.
fn check_in_chromium(page: &Path, shot_name: &str, sections: &[&str], plots: &[&str]) -> String {
    let Some(bin) = accelcal::testdata::tool("Chromium", &["chromium", "chromium-browser"]) else {
        return String::new();
    };
    let shot = artifacts().join(shot_name);
    let _ = std::fs::remove_file(&shot);
    let o = chromium(
        &bin,
        &[
            format!("--screenshot={}", shot.display()),
            "--window-size=1000,2400".into(),
        ],
        page,
    );
    assert!(o.status.success(), "{}", text(&o));
    let png = std::fs::read(&shot).expect("screenshot written");
    assert_eq!(png_size(&png), (1000, 2400));
    assert!(
        png.len() > 20_000,
        "a screenshot with content: {} bytes",
        png.len()
    );

    let o = chromium(&bin, &["--dump-dom".into()], page);
    assert!(o.status.success(), "{}", text(&o));
    let dom = String::from_utf8_lossy(&o.stdout).into_owned();
    for id in sections {
        assert!(
            dom.contains(&format!("id=\"{id}\"")),
            "section {id} missing from the DOM"
        );
    }
    for id in plots {
        let at = dom
            .find(&format!("id=\"{id}\""))
            .unwrap_or_else(|| panic!("plot {id}"));
        let rest = &dom[at..];
        let end = rest
            .find("</svg>")
            .unwrap_or_else(|| panic!("plot {id} has an svg"));
        let svg = &rest[..end];
        let drawn = svg.matches("<circle").count()
            + svg.matches("<polyline").count()
            + svg.matches("<rect").count()
            + svg.matches("<line").count();
        assert!(drawn > 10, "plot {id} draws {drawn} elements");
        assert!(svg.contains("<text"), "plot {id} has labels");
    }
    dom
}

/// `fit LOG --report DIR` on a simulated log of `poses` holds; the exit code must be `code`.
/// Returns the page and its text.
fn fit_report(dir: &Path, poses: &str, code: i32) -> (PathBuf, String) {
    let log = simulate(dir, poses);
    let rep = dir.join("rep");
    let o = Command::new(BIN)
        .arg("fit")
        .arg(&log)
        .arg("--report")
        .arg(&rep)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(code), "{}", text(&o));
    let page = rep.join("index.html");
    let html = std::fs::read_to_string(&page).expect("the report is written");
    (page, html)
}

#[test]
fn report_of_a_calibration_renders_every_section_in_chromium() {
    let dir = tempfile::tempdir().unwrap();
    let (page, html) = fit_report(dir.path(), "20", 0);
    // The verdict comes first, before any table.
    let v = html.find("id=\"verdict\"").expect("verdict");
    assert!(v < html.find("<table").unwrap());
    assert!(html.contains("acceptance: no limits given"));
    assert!(html.contains(" mg)"), "offsets in mg");
    let dom = check_in_chromium(
        &page,
        "report-fitted.png",
        &[
            "verdict",
            "summary",
            "parameters",
            "poses",
            "pose-table",
            "timeline",
            "coverage",
            "before-after",
            "held-out",
        ],
        &["timeline-plot", "sphere", "residuals", "holdout"],
    );
    if !dom.is_empty() {
        // One row per pose in the pose table, as Chromium parsed it.
        let table = &dom[dom.find("id=\"pose-table\"").unwrap()..];
        let table = &table[..table.find("</table>").unwrap()];
        assert!(table.matches("<tr>").count() >= 21, "20 poses + header");
    }
}

#[test]
fn report_of_a_refused_log_shows_the_coverage() {
    let dir = tempfile::tempdir().unwrap();
    let (page, html) = fit_report(dir.path(), "4", 1);
    assert!(html.contains("Refused: no calibration."), "verdict");
    assert!(html.contains("A pose would help at"));
    assert!(!html.contains("id=\"parameters\""));
    check_in_chromium(
        &page,
        "report-refused.png",
        &["verdict", "poses", "timeline", "coverage"],
        &["timeline-plot", "sphere"],
    );
}
