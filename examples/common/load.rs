//! What the load examples (`fleet_load`, `lab_load`) share: a free loopback port, a real
//! calibration document to publish, a process's CPU time and peak RSS, percentiles.

use accelcal::params_doc::ParamsDoc;
use std::path::Path;
use std::process::{Command, Stdio};

pub fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    l.local_addr().expect("addr").port()
}

/// A real calibration document: the simulator's 26 poses through `accelcal fit`.
pub fn real_doc(bin: &Path, dir: &Path) -> ParamsDoc {
    let log = dir.join("unit.csv");
    let st = Command::new(bin)
        .args([
            "simulate", "--poses", "26", "--seed", "3", "--fast", "--output",
        ])
        .arg(&log)
        .stdout(Stdio::null())
        .status()
        .expect("simulate");
    assert!(st.success(), "simulate failed");
    let o = Command::new(bin)
        .arg("fit")
        .arg(&log)
        .args(["--columns", "t,x,y,z", "--json"])
        .output()
        .expect("fit");
    assert!(
        o.status.success(),
        "fit: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    ParamsDoc::from_json(&String::from_utf8_lossy(&o.stdout), "fit").expect("document")
}

/// utime + stime (s) and peak RSS (kB) of a process.
pub fn usage(pid: u32) -> (f64, u64) {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let after = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    // Fields 14 and 15 of stat(5); `after` starts at field 3.
    let ticks: u64 = f.get(11).and_then(|s| s.parse().ok()).unwrap_or(0)
        + f.get(12).and_then(|s| s.parse().ok()).unwrap_or(0);
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let hwm = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .unwrap_or(0);
    (ticks as f64 / hz, hwm)
}

pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}
