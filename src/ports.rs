//! The serial ports of this machine and what is behind them, from sysfs (no libudev).
//!
//! A rig engineer plugs in an adapter and needs the path that survives a replug
//! (`/dev/serial/by-id/…`) or the USB identity (`vid`/`pid`/`serial`) for `[input]`. The scan
//! follows `serialport`'s own sysfs enumeration (a tty with a `device` whose subsystem is USB,
//! PCI, a platform/SoC UART or serial-base; Bluetooth `rfcomm`), but takes the sysfs and /dev
//! roots as parameters, so that it can be checked on a tree laid out like a real adapter's,
//! and it also reads the by-id links udev made.

use serde::Serialize;
use std::path::{Path, PathBuf};

/// The USB device behind a port, as its descriptors say.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct UsbInfo {
    /// Four hex digits, as `lsusb` and `udevadm` print them.
    pub vid: String,
    pub pid: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub serial: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub manufacturer: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub product: Option<String>,
    /// `bInterfaceNumber` (a dual-port adapter has two).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub interface: Option<String>,
}

/// One serial port.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct PortInfo {
    /// `/dev/ttyUSB0`: the name of the moment (it changes with the order of plugging).
    pub path: PathBuf,
    /// `/dev/serial/by-id/…` links to it: the name that survives a replug.
    pub by_id: Vec<PathBuf>,
    /// `usb`, `pci`, `platform`, `bluetooth`.
    pub kind: String,
    /// The kernel driver (`ftdi_sio`, `cdc_acm`, `cp210x`, `ch341`, `serial8250`, …).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub driver: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub usb: Option<UsbInfo>,
    /// What the USB descriptors say is behind it, when they say (an IMU or a flight
    /// controller whose protocol accelcal reads).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub instrument: Option<Instrument>,
    /// A ready `[input]` table for the daemon's configuration.
    pub snippet: String,
}

/// An instrument recognised from its USB descriptors, and the `format` that reads it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Instrument {
    pub name: &'static str,
    pub format: &'static str,
}

/// The instrument behind a USB port, from its vendor id and descriptor strings. Vendor ids
/// alone are not enough: MicroStrain's GX units enumerate as STMicroelectronics' generic
/// virtual COM port (0483:5740, product "Lord Inertial Sensor"), as do many flight
/// controllers, and VectorNav's and many others sit behind an FTDI bridge; so the strings
/// decide first, and only vendor ids owned by one maker decide alone.
pub fn instrument_of(u: &UsbInfo) -> Option<Instrument> {
    let words = format!(
        "{} {}",
        u.manufacturer.as_deref().unwrap_or(""),
        u.product.as_deref().unwrap_or("")
    )
    .to_lowercase();
    let has = |w: &[&str]| w.iter().any(|w| words.contains(w));
    let is = |name, format| Some(Instrument { name, format });
    if has(&["lord", "microstrain"]) {
        return is("MicroStrain inertial sensor (MIP)", "mip");
    }
    if has(&["xsens"]) || u.vid == "2639" {
        return is("Xsens MTi (MTData2)", "xsens");
    }
    if has(&["vectornav", "vn-100", "vn-200", "vn-300"]) {
        return is("VectorNav (binary output)", "vectornav");
    }
    // ArduPilot's USB ids (1209:5740/5741), 3D Robotics / PX4 (26ac), CubePilot (2dae),
    // Holybro (3162), and what their firmware calls itself.
    let fc_vendor = matches!(u.vid.as_str(), "26ac" | "2dae" | "3162")
        || (u.vid == "1209" && matches!(u.pid.as_str(), "5740" | "5741"));
    if fc_vendor || has(&["ardupilot", "px4", "cubepilot", "holybro", "fmu", "pixhawk"]) {
        return is("flight controller (MAVLink)", "mavlink");
    }
    None
}

/// The processes that hold `device` open, as `pid 4242 (accelcal)`: what a "busy port" error
/// should name. Reads `/proc/*/fd`; processes of other users are invisible without root and
/// are left out (an empty list then means "unknown", not "nobody").
pub fn holders_of(device: &Path) -> Vec<String> {
    let Ok(target) = std::fs::canonicalize(device) else {
        return Vec::new();
    };
    let me = std::process::id();
    let Ok(procs) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for p in procs.flatten() {
        let Some(pid) = p.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        if pid == me {
            continue;
        }
        let Ok(fds) = std::fs::read_dir(p.path().join("fd")) else {
            continue;
        };
        if fds
            .flatten()
            .any(|fd| std::fs::read_link(fd.path()).is_ok_and(|l| l == target))
        {
            let comm = read_trimmed(&p.path(), "comm").unwrap_or_else(|| "?".into());
            out.push(format!("pid {pid} ({comm})"));
        }
    }
    out
}

fn read_trimmed(dir: &Path, file: &str) -> Option<String> {
    std::fs::read_to_string(dir.join(file))
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
}

fn link_name(p: &Path) -> Option<String> {
    std::fs::canonicalize(p)
        .ok()?
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
}

/// The USB device directory above a tty's device: the first ancestor with `idVendor`, not
/// above the sysfs root.
fn usb_device_dir(device: &Path, sys_root: &Path) -> Option<PathBuf> {
    let mut d = device.to_path_buf();
    loop {
        if d.join("idVendor").is_file() {
            return Some(d);
        }
        if !d.pop() || !d.starts_with(sys_root) || d == sys_root {
            return None;
        }
    }
}

fn usb_info(device: &Path, sys_root: &Path) -> Option<UsbInfo> {
    let dev = usb_device_dir(device, sys_root)?;
    // The interface is the directory just below the device on the way down to the tty.
    let interface = device
        .ancestors()
        .find(|a| a.parent() == Some(dev.as_path()))
        .and_then(|i| read_trimmed(i, "bInterfaceNumber"));
    Some(UsbInfo {
        vid: read_trimmed(&dev, "idVendor")?.to_ascii_lowercase(),
        pid: read_trimmed(&dev, "idProduct")?.to_ascii_lowercase(),
        serial: read_trimmed(&dev, "serial"),
        manufacturer: read_trimmed(&dev, "manufacturer"),
        product: read_trimmed(&dev, "product"),
        interface,
    })
}

/// Every serial port under `sys` (normally `/sys`) that has a node under `dev` (`/dev`),
/// sorted by path. Virtual terminals, ptys and 8250 slots with no UART behind them are left
/// out, as `serialport::available_ports` leaves them out.
pub fn scan(sys: &Path, dev: &Path) -> Vec<PortInfo> {
    let Ok(entries) = std::fs::read_dir(sys.join("class/tty")) else {
        return Vec::new();
    };
    let sys_root = std::fs::canonicalize(sys).unwrap_or_else(|_| sys.to_path_buf());
    let by_id_dir = dev.join("serial/by-id");
    let by_id: Vec<(PathBuf, PathBuf)> = std::fs::read_dir(&by_id_dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .map(|e| e.path())
                .filter_map(|p| Some((std::fs::canonicalize(&p).ok()?, p)))
                .collect()
        })
        .unwrap_or_default();
    let mut out = Vec::new();
    for e in entries.filter_map(|e| e.ok()) {
        let name = e.file_name().to_string_lossy().into_owned();
        let class_dir = e.path();
        let node = dev.join(&name);
        if !node.exists() {
            continue;
        }
        let (kind, driver, usb) = if name.starts_with("rfcomm") {
            ("bluetooth".to_string(), None, None)
        } else {
            let Ok(device) = std::fs::canonicalize(class_dir.join("device")) else {
                continue;
            };
            let driver = link_name(&device.join("driver"));
            let subsystem = link_name(&device.join("subsystem")).unwrap_or_default();
            match subsystem.as_str() {
                "usb" | "usb-serial" => {
                    let Some(u) = usb_info(&device, &sys_root) else {
                        continue;
                    };
                    ("usb".to_string(), driver, Some(u))
                }
                "pci" => ("pci".to_string(), driver, None),
                "amba" | "pnp" | "serial-base" | "platform" => {
                    // An 8250 slot without a UART reports type 0 (PORT_UNKNOWN).
                    if read_trimmed(&class_dir, "type").as_deref() == Some("0") {
                        continue;
                    }
                    ("platform".to_string(), driver, None)
                }
                _ => continue,
            }
        };
        let node_real = std::fs::canonicalize(&node).unwrap_or_else(|_| node.clone());
        let mut links: Vec<PathBuf> = by_id
            .iter()
            .filter(|(target, _)| *target == node_real)
            .map(|(_, link)| link.clone())
            .collect();
        links.sort();
        let mut p = PortInfo {
            path: node,
            by_id: links,
            kind,
            driver,
            instrument: usb.as_ref().and_then(instrument_of),
            usb,
            snippet: String::new(),
        };
        p.snippet = input_snippet(&p);
        out.push(p);
    }
    out.sort_by(|a, b| a.path.cmp(&b.path));
    out
}

fn toml_str(s: &str) -> String {
    serde_json::to_string(s).unwrap_or_else(|_| "\"\"".into())
}

/// The `[input]` table for this port: the by-id path when there is one (it survives
/// re-enumeration), with the USB identity as the alternative that also survives moving the
/// adapter to another socket.
pub fn input_snippet(p: &PortInfo) -> String {
    let port = p.by_id.first().unwrap_or(&p.path);
    let mut s = format!(
        "[input]\nport = {}\n",
        toml_str(&port.display().to_string())
    );
    if let Some(u) = &p.usb {
        let serial = u
            .serial
            .as_ref()
            .map(|s| format!(", serial = {}", toml_str(s)))
            .unwrap_or_default();
        s.push_str(&format!(
            "# or, on whichever port it enumerates: vid = 0x{}, pid = 0x{}{serial}\n",
            u.vid, u.pid
        ));
    }
    match p.instrument {
        Some(i) if i.format == "mavlink" => s.push_str(&format!(
            "baud = 115200\nformat = \"mavlink\"\nmessage = \"raw_imu\"   # {}\n",
            i.name
        )),
        Some(i) => s.push_str(&format!(
            "baud = 115200\nformat = {}   # {}; check the unit's baud rate\n",
            toml_str(i.format),
            i.name
        )),
        None => s.push_str("baud = 115200\nformat = \"text\"\ncolumns = \"t,x,y,z\"\n"),
    }
    s
}

/// One line per port for a person: path, by-id, what it is.
pub fn describe(p: &PortInfo) -> String {
    let mut s = p.path.display().to_string();
    match &p.usb {
        Some(u) => {
            s.push_str(&format!("  usb {}:{}", u.vid, u.pid));
            for v in [&u.manufacturer, &u.product].into_iter().flatten() {
                s.push_str(&format!(" {v}"));
            }
            if let Some(sn) = &u.serial {
                s.push_str(&format!("  serial {sn}"));
            }
        }
        None => s.push_str(&format!("  {}", p.kind)),
    }
    if let Some(d) = &p.driver {
        s.push_str(&format!("  ({d})"));
    }
    if let Some(i) = &p.instrument {
        s.push_str(&format!("  — {}: format = \"{}\"", i.name, i.format));
    }
    s
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::os::unix::fs::symlink;

    fn write(dir: &Path, f: &str, v: &str) {
        std::fs::create_dir_all(dir).expect("mkdir");
        std::fs::write(dir.join(f), v).expect("write");
    }

    /// A sysfs and /dev laid out as on a machine with an FTDI adapter (usb-serial, by-id
    /// link), an Arduino (cdc_acm, no serial number), a 16550 UART and an empty 8250 slot,
    /// and a pty. Returns (sys, dev).
    pub fn fake_machine(root: &Path) -> (PathBuf, PathBuf) {
        let sys = root.join("sys");
        let dev = root.join("dev");
        let bus = sys.join("bus");
        std::fs::create_dir_all(bus.join("usb")).expect("mkdir");
        std::fs::create_dir_all(bus.join("usb-serial")).expect("mkdir");
        std::fs::create_dir_all(bus.join("pnp")).expect("mkdir");
        let drivers = sys.join("drivers");
        for d in ["ftdi_sio", "cdc_acm", "serial8250"] {
            std::fs::create_dir_all(drivers.join(d)).expect("mkdir");
        }
        std::fs::create_dir_all(dev.join("serial/by-id")).expect("mkdir");
        let class = sys.join("class/tty");
        let tty = |name: &str, device: Option<&Path>| {
            std::fs::create_dir_all(class.join(name)).expect("mkdir");
            if let Some(d) = device {
                symlink(d, class.join(name).join("device")).expect("link");
            }
            std::fs::write(dev.join(name), b"").expect("node");
        };
        // FTDI: usb1/1-2 (device) / 1-2:1.0 (interface) / ttyUSB0 (usb-serial port).
        let ftdi = sys.join("devices/pci0000:00/usb1/1-2");
        for (f, v) in [
            ("idVendor", "0403\n"),
            ("idProduct", "6001\n"),
            ("serial", "A10K3XYZ\n"),
            ("manufacturer", "FTDI\n"),
            ("product", "FT232R USB UART\n"),
        ] {
            write(&ftdi, f, v);
        }
        write(&ftdi.join("1-2:1.0"), "bInterfaceNumber", "00\n");
        let port = ftdi.join("1-2:1.0/ttyUSB0");
        std::fs::create_dir_all(&port).expect("mkdir");
        symlink(bus.join("usb-serial"), port.join("subsystem")).expect("link");
        symlink(drivers.join("ftdi_sio"), port.join("driver")).expect("link");
        tty("ttyUSB0", Some(&port));
        symlink(
            dev.join("ttyUSB0"),
            dev.join("serial/by-id/usb-FTDI_FT232R_USB_UART_A10K3XYZ-if00-port0"),
        )
        .expect("by-id");
        // Arduino Uno: the tty's device is the CDC interface itself (subsystem usb).
        let uno = sys.join("devices/pci0000:00/usb1/1-3");
        for (f, v) in [
            ("idVendor", "2341\n"),
            ("idProduct", "0043\n"),
            ("manufacturer", "Arduino (www.arduino.cc)\n"),
        ] {
            write(&uno, f, v);
        }
        let intf = uno.join("1-3:1.0");
        write(&intf, "bInterfaceNumber", "00\n");
        symlink(bus.join("usb"), intf.join("subsystem")).expect("link");
        symlink(drivers.join("cdc_acm"), intf.join("driver")).expect("link");
        tty("ttyACM0", Some(&intf));
        // A 16550 on the motherboard, and an 8250 slot with nothing behind it.
        let uart = sys.join("devices/pnp0/00:05");
        std::fs::create_dir_all(&uart).expect("mkdir");
        symlink(bus.join("pnp"), uart.join("subsystem")).expect("link");
        symlink(drivers.join("serial8250"), uart.join("driver")).expect("link");
        tty("ttyS0", Some(&uart));
        write(&class.join("ttyS0"), "type", "4\n");
        let slot = sys.join("devices/platform/serial8250");
        std::fs::create_dir_all(&slot).expect("mkdir");
        symlink(bus.join("pnp"), slot.join("subsystem")).expect("link");
        tty("ttyS1", Some(&slot));
        write(&class.join("ttyS1"), "type", "0\n");
        // A virtual console: no device.
        tty("tty1", None);
        (sys, dev)
    }

    #[test]
    fn ports_from_a_fake_sysfs_tree() {
        let root = tempfile::tempdir().expect("tempdir");
        let (sys, dev) = fake_machine(root.path());
        let ports = scan(&sys, &dev);
        let names: Vec<String> = ports
            .iter()
            .map(|p| p.path.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["ttyACM0", "ttyS0", "ttyUSB0"]);
        let ftdi = &ports[2];
        let u = ftdi.usb.as_ref().expect("usb");
        assert_eq!(
            (u.vid.as_str(), u.pid.as_str(), u.serial.as_deref()),
            ("0403", "6001", Some("A10K3XYZ"))
        );
        assert_eq!(u.manufacturer.as_deref(), Some("FTDI"));
        assert_eq!(u.product.as_deref(), Some("FT232R USB UART"));
        assert_eq!(u.interface.as_deref(), Some("00"));
        assert_eq!(ftdi.driver.as_deref(), Some("ftdi_sio"));
        assert_eq!(
            ftdi.by_id,
            [dev.join("serial/by-id/usb-FTDI_FT232R_USB_UART_A10K3XYZ-if00-port0")]
        );
        // The snippet is a valid [input] table pointing at the by-id path.
        let t: toml::Table = toml::from_str(&ftdi.snippet).expect("TOML");
        let port = t["input"]["port"].as_str().expect("port");
        assert!(port.ends_with("usb-FTDI_FT232R_USB_UART_A10K3XYZ-if00-port0"));
        assert!(ftdi
            .snippet
            .contains("vid = 0x0403, pid = 0x6001, serial = \"A10K3XYZ\""));
        let uno = &ports[0];
        assert_eq!(uno.kind, "usb");
        assert_eq!(uno.usb.as_ref().map(|u| u.vid.as_str()), Some("2341"));
        assert_eq!(uno.usb.as_ref().and_then(|u| u.serial.clone()), None);
        assert_eq!(uno.driver.as_deref(), Some("cdc_acm"));
        assert!(uno.by_id.is_empty());
        assert_eq!(ports[1].kind, "platform");
        assert!(describe(ftdi).contains("usb 0403:6001 FTDI FT232R USB UART  serial A10K3XYZ"));
        // No sysfs at all: no ports, no panic.
        assert!(scan(&root.path().join("none"), &dev).is_empty());
    }

    #[test]
    fn holders_of_names_another_process_with_the_file_open() {
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("ttyFAKE");
        std::fs::write(&f, b"").unwrap();
        assert!(
            holders_of(&f).is_empty(),
            "nobody yet (and not this process)"
        );
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .stdin(std::fs::File::open(&f).unwrap())
            .spawn()
            .unwrap();
        let want = format!("pid {} (sleep)", child.id());
        let held = holders_of(&f);
        let _ = child.kill();
        let _ = child.wait();
        assert_eq!(held, vec![want]);
        assert!(holders_of(&d.path().join("none")).is_empty());
    }

    #[test]
    fn instruments_are_known_by_their_descriptors() {
        let usb = |vid: &str, pid: &str, m: &str, p: &str| UsbInfo {
            vid: vid.into(),
            pid: pid.into(),
            serial: None,
            manufacturer: Some(m.into()).filter(|s: &String| !s.is_empty()),
            product: Some(p.into()).filter(|s: &String| !s.is_empty()),
            interface: None,
        };
        let f = |u: UsbInfo| instrument_of(&u).map(|i| i.format);
        // MicroStrain on ST's generic VCP ids: the product string decides.
        assert_eq!(
            f(usb("0483", "5740", "", "Lord Inertial Sensor")),
            Some("mip")
        );
        assert_eq!(
            f(usb(
                "0483",
                "5740",
                "STMicroelectronics",
                "STM32 Virtual ComPort"
            )),
            None
        );
        assert_eq!(f(usb("2639", "0301", "", "")), Some("xsens"));
        assert_eq!(f(usb("0403", "6001", "FTDI", "VN-100")), Some("vectornav"));
        assert_eq!(f(usb("0403", "6001", "FTDI", "FT232R USB UART")), None);
        assert_eq!(
            f(usb("1209", "5740", "ArduPilot", "CubeOrange")),
            Some("mavlink")
        );
        assert_eq!(
            f(usb("26ac", "0032", "3D Robotics", "PX4 FMU v5.x")),
            Some("mavlink")
        );
        assert_eq!(f(usb("1209", "0001", "", "")), None, "pid.codes is shared");
    }
}
