//! The README's recipes run as written: the first ```sh block of "Calibrate a log", "A guided
//! session" and "A lab", each in a fresh directory with the binary under test first on
//! `PATH`, and what the README says the user should see is in what they print. ("On a rig"
//! has its own test, `tests/it/on_a_rig.rs`.) The lab's broker port is the one substitution: a
//! free loopback port for the README's 1883.

use crate::common;

use std::path::Path;
use std::process::Command;

fn readme() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md"))
        .expect("README.md")
}

/// The first ```sh block of the README section headed `## {title}`, and the section's text.
fn recipe(title: &str) -> (String, String) {
    let readme = readme();
    let section = readme
        .split(&format!("\n## {title}\n"))
        .nth(1)
        .unwrap_or_else(|| panic!("README has a section `## {title}`"));
    let section = section.split("\n## ").next().unwrap_or(section).to_string();
    let block = section
        .split("```sh\n")
        .nth(1)
        .and_then(|b| b.split("\n```").next())
        .unwrap_or_else(|| panic!("`## {title}` has a ```sh block"))
        .to_string();
    (block, section)
}

/// Runs `script` with bash in `dir`, the binary under test as `accelcal`; all its output.
fn run(script: &str, dir: &Path) -> String {
    let bin_dir = Path::new(common::BIN)
        .parent()
        .expect("the binary's directory");
    let path = format!(
        "{}:{}",
        bin_dir.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let o = Command::new("timeout")
        .args(["300", "bash", "-c"])
        .arg(format!("set -euo pipefail\n{script}\n"))
        .current_dir(dir)
        .env("PATH", path)
        .output()
        .expect("bash");
    let out = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.status.success(), "the recipe failed:\n{script}\n{out}");
    out
}

/// `line` is quoted in the README section and printed by its recipe.
fn shown(line: &str, section: &str, out: &str) {
    assert!(section.contains(line), "the README says {line:?}");
    assert!(out.contains(line), "the recipe prints {line:?}:\n{out}");
}

#[test]
fn recipe_calibrate_a_log_runs_as_written() {
    let d = common::tempdir();
    let (script, section) = recipe("Calibrate a log");
    let out = run(&script, d.path());
    shown(
        "# verdict: good: every target met on 24 poses",
        &section,
        &out,
    );
    shown("verdict: pass: within 4 σ", &section, &out);
    assert!(d.path().join("report/index.html").exists());
    assert!(d.path().join("cal.json").exists());
}

#[test]
fn recipe_guided_session_on_the_simulator_runs_as_written() {
    let d = common::tempdir();
    let (script, section) = recipe("A guided session");
    // The recipe's own scratch directory, emptied so that a run before does not answer.
    let _ = std::fs::remove_dir_all("/tmp/accelcal-try");
    let out = run(&script, d.path());
    shown("DONE ✓ calibration converged with", &section, &out);
    shown(
        "saved: cal.json (written, re-read and checked)",
        &section,
        &out,
    );
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("cal.json")).unwrap()).unwrap();
    assert_eq!(doc["state"], "converged", "{doc}");
}

#[test]
fn recipe_lab_runs_as_written() {
    if common::broker::tools().is_none() {
        return;
    }
    let d = common::tempdir();
    let (script, section) = recipe("A lab");
    let port = common::broker::free_port();
    // mosquitto as root drops to its own user; `-d` daemonises, so the test stops it by port.
    let script = script
        .replace(":1883", &format!(":{port}"))
        .replace("mosquitto -p 1883 -d", &format!("mosquitto -p {port} -d"));
    /// Stops what the recipe left running: the broker (by its port) and every process
    /// working in the recipe's directory (collector, daemon, simulator).
    struct Stop(u16, std::path::PathBuf);
    impl Drop for Stop {
        fn drop(&mut self) {
            let _ = Command::new("pkill")
                .args(["-f", &format!("mosquitto -p {} -d", self.0)])
                .status();
            for p in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
                if std::fs::read_link(p.path().join("cwd")).is_ok_and(|c| c == self.1) {
                    if let Some(pid) = p.file_name().to_str().and_then(|s| s.parse::<i32>().ok()) {
                        unsafe { libc::kill(pid, libc::SIGKILL) };
                    }
                }
            }
        }
    }
    let _stop = Stop(port, d.path().canonicalize().unwrap());
    let out = run(&format!("export PATH=/usr/sbin:$PATH\n{script}"), d.path());
    assert!(section.contains("`fleet` lists rig `rig1`, online, `converged`, 16 poses"));
    // `fleet --json` prints one array, pretty: from a line `[` to a line `]`.
    let lines: Vec<&str> = out.lines().collect();
    let from = lines.iter().position(|l| *l == "[");
    let to = lines.iter().rposition(|l| *l == "]");
    let fleet: serde_json::Value = match (from, to) {
        (Some(a), Some(b)) if a < b => serde_json::from_str(&lines[a..=b].join("\n"))
            .unwrap_or_else(|e| panic!("fleet --json ({e}):\n{out}")),
        _ => panic!("no fleet --json array in the output:\n{out}"),
    };
    assert_eq!(fleet[0]["rig"], "rig1", "{fleet}");
    assert_eq!(fleet[0]["online"], true, "{fleet}");
    assert_eq!(fleet[0]["state"], "converged", "{fleet}");
    assert_eq!(fleet[0]["poses"], 16, "{fleet}");
    assert!(
        out.lines()
            .any(|l| l.contains("converged") && l.contains(" 16 ") && l.contains("rig1.tty")),
        "results lists the calibration:\n{out}"
    );
}
