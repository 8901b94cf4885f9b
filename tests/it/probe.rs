//! `accelcal probe` over a real pty (a text device and a WitMotion module behind a
//! `/dev/serial/by-id`-like link), on a file, and on bytes nothing can read.

use crate::common;

use common::*;
use serde_json::Value;
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

fn probe(args: &[&str]) -> (i32, Value) {
    let o = Command::new(BIN)
        .arg("probe")
        .args(args)
        .arg("--json")
        .output()
        .expect("run probe");
    let v: Value = serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
        panic!(
            "probe --json is JSON ({e}): {}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        )
    });
    (o.status.code().unwrap_or(-1), v)
}

/// A device streaming `bytes` over and over (paced like a serial link) until the probe ends.
fn streaming(
    link: &std::path::Path,
    bytes: Vec<u8>,
) -> (Arc<AtomicBool>, std::thread::JoinHandle<()>) {
    let stop = Arc::new(AtomicBool::new(false));
    let mut dev = Device::plug(link);
    let s = stop.clone();
    let h = std::thread::spawn(move || {
        while !s.load(Ordering::Relaxed) {
            for chunk in bytes.chunks(256) {
                if s.load(Ordering::Relaxed) {
                    return;
                }
                dev.write(chunk);
                // 256 bytes at 115200 baud take ~22 ms on the wire.
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    });
    (stop, h)
}

#[test]
fn probe_reads_a_text_device_and_prints_its_input_table() {
    let d = tempdir();
    let link = d.path().join("usb-Arduino_Nano-if00");
    let mut bytes = b"# booting\n".to_vec();
    // Longer than the probe listens: the stream's time never starts over.
    let mut g = Gen::new(3, 100.0);
    g.hold(10.0, &mut bytes);
    let (stop, h) = streaming(&link, bytes);
    let (code, v) = probe(&[link.to_str().unwrap(), "--seconds", "1.5"]);
    stop.store(true, Ordering::Relaxed);
    h.join().unwrap();
    assert_eq!(code, 0, "{v:#}");
    assert!(v["frames"].as_u64().unwrap() > 20, "{v:#}");
    assert!(
        v["format"].as_str().unwrap().contains("text"),
        "read as text: {v:#}"
    );
    let toml = v["input_toml"].as_str().expect("an [input] table");
    assert!(toml.contains("columns = \"t,x,y,z\""), "{toml}");
    assert!(
        toml.contains(&format!("port = {:?}", link.to_str().unwrap())),
        "{toml}"
    );
    // The table is a valid `[input]` for the daemon's configuration.
    let parsed: toml::Value = toml::from_str(toml).expect("valid TOML");
    assert_eq!(parsed["input"]["format"].as_str(), Some("text"));
    // |raw| at rest is the simulated part's 1 g in counts, ~16 000.
    let m = v["magnitude_raw"]["mean"].as_f64().unwrap();
    assert!((10_000.0..25_000.0).contains(&m), "{m}");
}

#[test]
fn probe_recognises_witmotion_frames_on_a_port() {
    let d = tempdir();
    let link = d.path().join("usb-WitMotion-if00");
    let mut bytes = Vec::new();
    for k in 0..400 {
        let wobble = 0.001 * (k as f64 * 0.7).sin();
        bytes.extend_from_slice(&accelcal::simulate::encode::witmotion_accel(
            [0.01 + wobble, -0.02, 0.998],
            24.5,
        ));
        bytes.extend_from_slice(&accelcal::simulate::encode::witmotion_gyro([
            0.1, 0.0, -0.1,
        ]));
    }
    let (stop, h) = streaming(&link, bytes);
    let (code, v) = probe(&[link.to_str().unwrap(), "--seconds", "1.5"]);
    stop.store(true, Ordering::Relaxed);
    h.join().unwrap();
    assert_eq!(code, 0, "{v:#}");
    assert!(
        v["format"]
            .as_str()
            .unwrap()
            .to_lowercase()
            .contains("witmotion"),
        "{v:#}"
    );
    assert!(v["decode"]["other_frames"].as_u64().unwrap() > 0, "{v:#}");
    let toml = v["input_toml"].as_str().expect("an [input] table");
    assert!(toml.contains("format = \"witmotion\""), "{toml}");
    let m = v["magnitude_raw"]["mean"].as_f64().unwrap();
    assert!((0.9..1.1).contains(&m), "WitMotion reads in g: {m}");
}

#[test]
fn probe_on_a_file_and_on_bytes_nothing_reads() {
    let d = tempdir();
    let log = d.path().join("bench.csv");
    let mut bytes = Vec::new();
    Gen::new(4, 200.0).hold(1.0, &mut bytes);
    std::fs::write(&log, &bytes).unwrap();
    let (code, v) = probe(&[log.to_str().unwrap()]);
    assert_eq!(code, 0, "{v:#}");
    assert_eq!(
        v["listened_s"],
        Value::Null,
        "a file is read, not listened to"
    );
    let rate = v["rate_hz"].as_f64().unwrap();
    assert!((rate - 200.0).abs() < 1.0, "rate from the t column: {rate}");
    assert!(
        v["input_toml"].as_str().unwrap().contains("file = "),
        "{v:#}"
    );

    let junk = d.path().join("junk.bin");
    let noise: Vec<u8> = (0..4096u32)
        .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
        .collect();
    std::fs::write(&junk, noise).unwrap();
    let (code, v) = probe(&[junk.to_str().unwrap()]);
    assert_eq!(code, 1, "{v:#}");
    assert_eq!(v["frames"], 0);
    assert!(v["refused"].as_str().is_some(), "says why: {v:#}");
    assert!(v["input_toml"].is_null());
}
