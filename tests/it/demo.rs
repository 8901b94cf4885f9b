//! The README's first command works: `accelcal demo` recovers the truth and says so.

use std::process::Command;

#[test]
fn demo_recovers_the_truth_within_4_sigma() {
    for format in ["text", "witmotion"] {
        let out = Command::new(env!("CARGO_BIN_EXE_accelcal"))
            .args(["demo", "--speed", "40", "--format", format, "--seed", "3"])
            .output()
            .expect("run accelcal demo");
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{format}: {stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(stdout.contains("pose captured"), "{stdout}");
        assert!(
            stdout.contains("PASS: every parameter within 4 σ"),
            "{stdout}"
        );
    }
}
