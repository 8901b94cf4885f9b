//! Every command's `--json` output carries a `schema` and matches its file in `docs/schema/`:
//! `bound`, `compare`, `fit` (the parameters document). Over the real binary.

use crate::common;

use common::BIN;
use serde_json::Value;
use std::path::Path;
use std::process::Command;

fn schema(name: &str) -> jsonschema::Validator {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("docs/schema")
        .join(name);
    let s: Value =
        serde_json::from_slice(&std::fs::read(&p).expect("schema file")).expect("schema is JSON");
    jsonschema::validator_for(&s).expect("the schema compiles")
}

fn json_of(args: &[&str], cwd: &Path) -> Value {
    let o = Command::new(BIN)
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("run");
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("{args:?} prints one JSON document ({e})"))
}

fn valid(v: &Value, s: &jsonschema::Validator, what: &str) {
    let errors: Vec<String> = s
        .iter_errors(v)
        .map(|e| format!("{e} at {}", e.instance_path()))
        .collect();
    assert!(errors.is_empty(), "{what}: {errors:?}\n{v}");
}

#[test]
fn bound_and_compare_json_carry_their_schema() {
    let d = common::tempdir();
    let b = json_of(
        &["bound", "--max-skew-deg", "1.8", "--g", "9.8", "--json"],
        d.path(),
    );
    assert_eq!(b["schema"], "accelcal.bound/1");
    valid(&b, &schema("bound.json"), "bound --json");
    // A wrong document fails the schema: the check can fail.
    let mut broken = b.clone();
    broken["max_error"] = Value::from(-1.0);
    assert!(!schema("bound.json").is_valid(&broken));

    let ok = Command::new(BIN)
        .args([
            "simulate",
            "--fast",
            "--seed",
            "5",
            "--poses",
            "20",
            "--output",
            "u.log",
            "--truth",
            "truth.json",
        ])
        .current_dir(d.path())
        .status()
        .expect("simulate");
    assert!(ok.success());
    let fit = json_of(&["fit", "u.log", "--json"], d.path());
    assert_eq!(fit["schema"], "accelcal.params/2");
    std::fs::write(d.path().join("cal.json"), fit.to_string()).unwrap();
    let c = json_of(&["compare", "truth.json", "cal.json", "--json"], d.path());
    assert_eq!(c["schema"], "accelcal.compare/1");
    valid(&c, &schema("compare.json"), "compare --json");
    valid(&fit, &schema("params.json"), "fit --json");
}

#[test]
fn demo_json_is_json_lines_only() {
    let d = common::tempdir();
    let o = Command::new(BIN)
        .args(["demo", "--json", "--speed", "20"])
        .current_dir(d.path())
        .output()
        .expect("demo");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    let lines: Vec<Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}")))
        .collect();
    assert!(lines.len() > 20, "{out}");
    let last = lines.last().unwrap();
    assert_eq!(last["schema"], "accelcal.compare/1", "{last}");
    assert_eq!(last["passed"], true, "{last}");
    valid(last, &schema("compare.json"), "demo's verdict");
    // The narration went to stderr.
    assert!(String::from_utf8_lossy(&o.stderr).contains("PASS: every parameter within 4 σ"));
}

#[test]
fn run_logs_json_lines_with_log_format_json() {
    let d = common::tempdir();
    let link = d.path().join("tty");
    let _dev = common::Device::plug(&link);
    let cfg = common::config(d.path(), &link, "", "");
    let daemon = common::Daemon::start(&cfg, &["--log-format", "json"]);
    common::eventually(
        "the connected line",
        std::time::Duration::from_secs(20),
        || daemon.log_text().contains("connected").then_some(()),
    );
    let log = daemon.log_text();
    let st = daemon.stop();
    assert!(st.success(), "{log}");
    let mut n = 0;
    for l in log.lines().filter(|l| !l.trim().is_empty()) {
        let v: Value = serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}"));
        assert!(v["timestamp"].is_string() && v["level"].is_string(), "{v}");
        assert!(v["fields"]["message"].is_string(), "{v}");
        n += 1;
    }
    assert!(n >= 2, "{log}");
    assert!(log.contains(r#""message":"connected""#), "{log}");
}
