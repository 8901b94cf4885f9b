//! `accelcal ports` over the real binary: on this machine (which may have no USB serial port)
//! and on a sysfs tree laid out like one with an FTDI adapter.

use std::os::unix::fs::symlink;
use std::path::Path;
use std::process::Command;

fn ports(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_accelcal"))
        .arg("ports")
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
fn ports_on_this_machine_print_valid_json() {
    let (code, out, err) = ports(&["--json"]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("JSON");
    let list = v["ports"].as_array().expect("a ports array");
    for p in list {
        assert!(
            p["path"].as_str().is_some_and(|s| s.starts_with("/dev/")),
            "{p}"
        );
        let snippet = p["snippet"].as_str().expect("snippet");
        let t: toml::Table = toml::from_str(snippet).expect("the snippet is TOML");
        assert!(t["input"]["port"].is_str(), "{snippet}");
    }
    let (code, _, err) = ports(&[]);
    assert_eq!(code, 0, "{err}");
}

fn write(dir: &Path, f: &str, v: &str) {
    std::fs::create_dir_all(dir).expect("mkdir");
    std::fs::write(dir.join(f), v).expect("write");
}

#[test]
fn ports_on_a_tree_like_an_ftdi_adapter_give_its_identity_and_a_config_that_loads() {
    let root = tempfile::tempdir().expect("tempdir");
    let (sys, dev) = (root.path().join("sys"), root.path().join("dev"));
    let usb = sys.join("devices/pci0000:00/usb1/1-2");
    for (f, v) in [
        ("idVendor", "0403\n"),
        ("idProduct", "6001\n"),
        ("serial", "A10K3XYZ\n"),
        ("manufacturer", "FTDI\n"),
        ("product", "FT232R USB UART\n"),
    ] {
        write(&usb, f, v);
    }
    let port = usb.join("1-2:1.0/ttyUSB0");
    std::fs::create_dir_all(&port).expect("mkdir");
    std::fs::create_dir_all(sys.join("bus/usb-serial")).expect("mkdir");
    std::fs::create_dir_all(sys.join("drivers/ftdi_sio")).expect("mkdir");
    symlink(sys.join("bus/usb-serial"), port.join("subsystem")).expect("link");
    symlink(sys.join("drivers/ftdi_sio"), port.join("driver")).expect("link");
    std::fs::create_dir_all(sys.join("class/tty/ttyUSB0")).expect("mkdir");
    symlink(&port, sys.join("class/tty/ttyUSB0/device")).expect("link");
    std::fs::create_dir_all(dev.join("serial/by-id")).expect("mkdir");
    std::fs::write(dev.join("ttyUSB0"), b"").expect("node");
    let by_id = dev.join("serial/by-id/usb-FTDI_FT232R_USB_UART_A10K3XYZ-if00-port0");
    symlink(dev.join("ttyUSB0"), &by_id).expect("by-id");
    let (s, d) = (sys.to_str().unwrap(), dev.to_str().unwrap());

    let (code, out, err) = ports(&["--json", "--sysfs", s, "--devfs", d]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("JSON");
    let p = &v["ports"][0];
    assert_eq!(v["ports"].as_array().map(Vec::len), Some(1), "{out}");
    assert_eq!(p["usb"]["vid"], "0403");
    assert_eq!(p["usb"]["pid"], "6001");
    assert_eq!(p["usb"]["serial"], "A10K3XYZ");
    assert_eq!(p["usb"]["manufacturer"], "FTDI");
    assert_eq!(p["usb"]["product"], "FT232R USB UART");
    assert_eq!(p["driver"], "ftdi_sio");
    assert_eq!(p["by_id"][0], by_id.to_str().unwrap());

    // The snippet, completed with outputs, is a configuration the daemon accepts.
    let cfg = root.path().join("rig.toml");
    let text = format!(
        "{}\n[output]\nfile = \"params.json\"\n\n[state]\npath = \"state.json\"\n",
        p["snippet"].as_str().unwrap()
    );
    std::fs::write(&cfg, text).expect("write config");
    let out = Command::new(env!("CARGO_BIN_EXE_accelcal"))
        .args(["check-config", cfg.to_str().unwrap()])
        .output()
        .expect("check-config");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // For a person: one line per port with its identity, the by-id link, the table.
    let (code, out, _) = ports(&["--sysfs", s, "--devfs", d]);
    assert_eq!(code, 0);
    assert!(
        out.lines()
            .next()
            .is_some_and(|l| l.contains("usb 0403:6001 FTDI FT232R USB UART")
                && l.contains("serial A10K3XYZ")),
        "{out}"
    );
    assert!(out.contains("by-id "), "{out}");
    assert!(out.contains("[input]"), "{out}");
}
