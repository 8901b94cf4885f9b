//! Which unit is on the link. A rig mounts one unit after another on the same port, so the
//! port's name says nothing: the identity comes from the USB device behind the port (its
//! serial number in sysfs) or from the stream itself (an identity line such as `# id: U-0042`,
//! `[input] id_line`).
//!
//! [`IdScanner`] is pure — bytes in, segments out, independent of how the bytes are chunked —
//! so where in the stream a new unit begins is decided by the bytes alone.

use regex::bytes::Regex;
use std::ops::Range;
use std::path::{Path, PathBuf};

/// Identity lines are short (`# id: U-0042`); a longer line is data, and is not buffered past
/// this. A longer line that still reads as an identity line within its first
/// `MAX_ID_LINE` bytes is reported ([`Segment::Unreadable`]), never taken as data silently.
pub const MAX_ID_LINE: usize = 256;

/// A piece of a chunk: bytes for the core, or a new identity announced at this point.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Segment {
    Bytes(Range<usize>),
    Id(String),
    /// An identity line over [`MAX_ID_LINE`] bytes: the identity cannot be read, so the unit
    /// is named after a hash of the whole line (the same line names the same unit, another
    /// line another unit) rather than pooled with the unit before it.
    Unreadable(Unreadable),
}

/// An identity line too long to read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Unreadable {
    /// `unreadable-id-<16 hex digits>`: FNV-1a of the whole line (without its `\r\n`).
    pub name: String,
    /// The line's length in bytes (without its `\r\n`).
    pub len_bytes: usize,
}

impl Unreadable {
    /// One line: what happened, the limit and what to do.
    pub fn describe(&self) -> String {
        format!(
            "an identity line of {} bytes is over the {MAX_ID_LINE}-byte limit, so its identity \
             cannot be read: this unit is calibrated apart as {}; make the device print an \
             id line of at most {MAX_ID_LINE} bytes",
            self.len_bytes, self.name
        )
    }
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// Finds identity lines in a text stream.
#[derive(Debug, Clone)]
pub struct IdScanner {
    re: Regex,
    /// The current line so far (its first [`MAX_ID_LINE`] bytes).
    line: Vec<u8>,
    /// The current line is longer than [`MAX_ID_LINE`]: only its start is kept.
    long: bool,
    /// The current line's length and FNV-1a hash, whatever its length. A `\r` is hashed only
    /// once a byte other than the line's `\n` follows it (`pending_cr`), so `\r\n` and `\n`
    /// lines hash alike however the chunks are cut.
    len_bytes: usize,
    hash: u64,
    pending_cr: bool,
    /// Identity lines over [`MAX_ID_LINE`] bytes seen so far.
    unreadable: u64,
}

impl IdScanner {
    /// `pattern` must have one capture group: the identity.
    pub fn new(pattern: &str) -> Result<IdScanner, String> {
        let re = Regex::new(pattern).map_err(|e| e.to_string().replace('\n', " "))?;
        if re.captures_len() < 2 {
            return Err(format!(
                "{pattern:?} has no capture group: put the identity in ( ), e.g. \"^# id: (\\\\S+)\""
            ));
        }
        Ok(IdScanner {
            re,
            line: Vec::new(),
            long: false,
            len_bytes: 0,
            hash: FNV_OFFSET,
            pending_cr: false,
            unreadable: 0,
        })
    }

    /// Identity lines over [`MAX_ID_LINE`] bytes seen since the scanner was made.
    pub fn unreadable_count(&self) -> u64 {
        self.unreadable
    }

    /// Split `bytes` at every complete identity line: the bytes up to and including the line,
    /// then the identity. A line split across chunks is recognised when its end arrives.
    pub fn split(&mut self, bytes: &[u8]) -> Vec<Segment> {
        let mut out = Vec::new();
        let mut start = 0;
        let mut line_from = 0;
        for (i, &b) in bytes.iter().enumerate() {
            if b != b'\n' {
                continue;
            }
            let seg = self.take_line(&bytes[line_from..i]);
            line_from = i + 1;
            if let Some(seg) = seg {
                out.push(Segment::Bytes(start..i + 1));
                out.push(seg);
                start = i + 1;
            }
        }
        self.keep(&bytes[line_from..]);
        if start < bytes.len() {
            out.push(Segment::Bytes(start..bytes.len()));
        }
        out
    }

    fn keep(&mut self, part: &[u8]) {
        for &b in part {
            if self.pending_cr {
                self.hash_byte(b'\r');
                self.pending_cr = false;
            }
            if b == b'\r' {
                self.pending_cr = true;
            } else {
                self.hash_byte(b);
            }
        }
        let room = MAX_ID_LINE.saturating_sub(self.line.len());
        if part.len() > room {
            self.long = true;
        }
        self.line.extend_from_slice(&part[..part.len().min(room)]);
    }

    fn hash_byte(&mut self, b: u8) {
        self.hash = (self.hash ^ u64::from(b)).wrapping_mul(FNV_PRIME);
        self.len_bytes += 1;
    }

    /// What the line that ends with `tail` announces, if it is an identity line.
    fn take_line(&mut self, tail: &[u8]) -> Option<Segment> {
        self.keep(tail);
        let long = std::mem::take(&mut self.long);
        let mut line = std::mem::take(&mut self.line);
        let (len_bytes, hash) = (self.len_bytes, self.hash);
        self.len_bytes = 0;
        self.hash = FNV_OFFSET;
        self.pending_cr = false;
        if line.last() == Some(&b'\r') {
            line.pop();
        }
        let caps = self.re.captures(&line)?;
        if long {
            // Its start reads as an identity line: an identity that cannot be read whole.
            self.unreadable += 1;
            return Some(Segment::Unreadable(Unreadable {
                name: format!("unreadable-id-{hash:016x}"),
                len_bytes,
            }));
        }
        let id = std::str::from_utf8(caps.get(1)?.as_bytes()).ok()?.trim();
        (!id.is_empty()).then(|| Segment::Id(id.to_string()))
    }

    /// Forget a partial line (the link broke: the next bytes start a new line).
    pub fn reset(&mut self) {
        self.line.clear();
        self.long = false;
        self.len_bytes = 0;
        self.hash = FNV_OFFSET;
        self.pending_cr = false;
    }
}

/// The USB device behind a serial port, from sysfs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UsbIdentity {
    pub serial: String,
    pub vid: String,
    pub pid: String,
    /// `/dev/serial/by-id/…` pointing at the same tty, when there is one.
    pub by_id: Option<PathBuf>,
}

impl UsbIdentity {
    /// `usb:0403:6001:A10K3XYZ`: the serial is what tells two units apart; vid:pid keeps two
    /// vendors' serial numbers from colliding.
    pub fn id(&self) -> String {
        format!("usb:{}:{}:{}", self.vid, self.pid, self.serial)
    }
}

/// The USB serial number of the device behind `port` (a `/dev/ttyUSB0`, `/dev/ttyACM0` or a
/// symlink to one), if it is a USB device with one. `sys` is the sysfs root (`/sys`).
pub fn usb_identity(port: &Path, sys: &Path, dev: &Path) -> Option<UsbIdentity> {
    let tty = std::fs::canonicalize(port).ok()?;
    let name = tty.file_name()?.to_str()?.to_string();
    let mut d = std::fs::canonicalize(sys.join("class/tty").join(&name).join("device")).ok()?;
    // Walk up from the interface to the USB device: the first directory with idVendor.
    let sys_root = std::fs::canonicalize(sys).ok()?;
    loop {
        if d.join("idVendor").is_file() {
            break;
        }
        if !d.pop() || !d.starts_with(&sys_root) || d == sys_root {
            return None;
        }
    }
    let read = |f: &str| {
        std::fs::read_to_string(d.join(f))
            .ok()
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
    };
    let serial = read("serial")?;
    let by_id = std::fs::read_dir(dev.join("serial/by-id"))
        .ok()
        .and_then(|entries| {
            entries
                .filter_map(|e| e.ok())
                .map(|e| e.path())
                .find(|p| std::fs::canonicalize(p).ok().as_deref() == Some(tty.as_path()))
        });
    Some(UsbIdentity {
        serial,
        vid: read("idVendor")?,
        pid: read("idProduct")?,
        by_id,
    })
}

/// The per-unit file name for an identity, reversibly: ASCII letters, digits, `-` and `.` stay,
/// every other byte (`_` included) becomes `_XX` in hex, and a leading `.` too. So `U/1`,
/// `U:1` and `U_1` name three files (`U_2F1`, `U_3A1`, `U_5F1`), never one, and
/// [`unit_of_file_stem`] gives the identity back.
pub fn file_stem(device: &str) -> String {
    let mut out = String::with_capacity(device.len());
    for (i, b) in device.bytes().enumerate() {
        let keep = b.is_ascii_alphanumeric() || b == b'-' || (b == b'.' && i > 0);
        if keep {
            out.push(b as char);
        } else {
            out.push_str(&format!("_{b:02X}"));
        }
    }
    if out.is_empty() {
        out.push('_');
    }
    out
}

/// The identity a [`file_stem`] was made from (`None` for a name it cannot have made).
pub fn unit_of_file_stem(stem: &str) -> Option<String> {
    if stem == "_" {
        return Some(String::new());
    }
    let b = stem.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'_' {
            let hex = stem.get(i + 1..i + 3)?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

/// This machine's name (`/proc/sys/kernel/hostname`), empty where it cannot be read: the
/// default rig name, and the host a fleet status names.
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids(s: &mut IdScanner, chunks: &[&[u8]]) -> (Vec<String>, Vec<u8>) {
        let mut ids = Vec::new();
        let mut bytes = Vec::new();
        for c in chunks {
            for seg in s.split(c) {
                match seg {
                    Segment::Bytes(r) => bytes.extend_from_slice(&c[r]),
                    Segment::Id(id) => {
                        ids.push(id);
                        bytes.extend_from_slice(b"|");
                    }
                    Segment::Unreadable(u) => {
                        ids.push(u.name);
                        bytes.extend_from_slice(b"?");
                    }
                }
            }
        }
        (ids, bytes)
    }

    #[test]
    fn identity_lines_found_however_the_stream_is_chunked() {
        let stream: &[u8] = b"0.1,1,2,3\r\n# id: U-1\r\n0.2,1,2,3\n# id: U-2\n0.3,1,2,3\n";
        let mut whole = IdScanner::new(r"^# id: (\S+)").expect("pattern");
        let (a, bytes) = ids(&mut whole, &[stream]);
        assert_eq!(a, ["U-1", "U-2"]);
        assert_eq!(
            bytes,
            b"0.1,1,2,3\r\n# id: U-1\r\n|0.2,1,2,3\n# id: U-2\n|0.3,1,2,3\n"
        );
        for cut in 1..stream.len() {
            let mut s = IdScanner::new(r"^# id: (\S+)").expect("pattern");
            let (b, split_bytes) = ids(&mut s, &[&stream[..cut], &stream[cut..]]);
            assert_eq!(b, a, "cut at {cut}");
            assert_eq!(split_bytes, bytes, "cut at {cut}");
        }
        // A data line longer than any identity line is not buffered whole.
        let mut s = IdScanner::new(r"^# id: (\S+)").expect("pattern");
        let long = vec![b'7'; 10_000];
        assert!(ids(&mut s, &[&long, b"\n# id: X\n"]).0 == ["X"]);
        assert!(s.line.capacity() <= 4 * MAX_ID_LINE);
    }

    #[test]
    fn an_identity_line_over_the_limit_is_reported_however_the_stream_is_chunked() {
        let long_id = "U-".to_string() + &"9".repeat(MAX_ID_LINE);
        let other_id = "U-".to_string() + &"8".repeat(MAX_ID_LINE);
        let data = "7,".repeat(MAX_ID_LINE);
        let stream = format!(
            "0.1,1,2,3\n# id: {long_id}\r\n0.2,1,2,3\n{data}\n# id: {other_id}\n# id: {long_id}\n"
        );
        let stream = stream.as_bytes();
        let segments = |chunks: &[&[u8]]| {
            let mut s = IdScanner::new(r"^# id: (\S+)").expect("pattern");
            let mut got = Vec::new();
            for c in chunks {
                got.extend(s.split(c).into_iter().filter_map(|seg| match seg {
                    Segment::Unreadable(u) => Some(u),
                    _ => None,
                }));
            }
            (got, s.unreadable_count())
        };
        let (whole, n) = segments(&[stream]);
        // The long data line is not an identity line; the three long id lines are reported.
        assert_eq!(n, 3);
        assert_eq!(whole.len(), 3, "{whole:?}");
        assert_eq!(whole[0].len_bytes, "# id: ".len() + long_id.len());
        // The same line names the same unit (`\r\n` or `\n`), another line another one.
        assert_eq!(whole[0].name, whole[2].name);
        assert_ne!(whole[0].name, whole[1].name);
        assert!(
            whole[0].name.starts_with("unreadable-id-"),
            "{}",
            whole[0].name
        );
        let said = whole[0].describe();
        assert!(
            said.contains("256-byte limit") && said.contains("at most 256"),
            "{said}"
        );
        for cut in (1..stream.len()).step_by(7) {
            let (split, _) = segments(&[&stream[..cut], &stream[cut..]]);
            assert_eq!(split, whole, "cut at {cut}");
        }
    }

    #[test]
    fn identity_pattern_needs_a_capture_group() {
        let e = IdScanner::new(r"^# id: \S+").expect_err("no group");
        assert!(e.contains("capture group"), "{e}");
        assert!(IdScanner::new(r"^# id: (").is_err());
    }

    #[test]
    fn identity_from_a_sysfs_tree() {
        // The layout of a real FTDI adapter: tty → interface → USB device with the serial.
        let root = tempfile::tempdir().expect("tempdir");
        let sys = root.path().join("sys");
        let dev = root.path().join("dev");
        let usb = sys.join("devices/pci0000:00/usb1/1-2");
        let intf = usb.join("1-2:1.0");
        std::fs::create_dir_all(intf.join("ttyUSB0")).expect("mkdir");
        for (f, v) in [
            ("idVendor", "0403\n"),
            ("idProduct", "6001\n"),
            ("serial", "A10K3XYZ\n"),
        ] {
            std::fs::write(usb.join(f), v).expect("write");
        }
        std::fs::create_dir_all(sys.join("class/tty/ttyUSB0")).expect("mkdir");
        std::os::unix::fs::symlink(intf.join("ttyUSB0"), sys.join("class/tty/ttyUSB0/device"))
            .expect("link");
        std::fs::create_dir_all(dev.join("serial/by-id")).expect("mkdir");
        std::fs::write(dev.join("ttyUSB0"), b"").expect("tty");
        let by_id = dev.join("serial/by-id/usb-FTDI_FT232R_A10K3XYZ-if00-port0");
        std::os::unix::fs::symlink(dev.join("ttyUSB0"), &by_id).expect("by-id");
        let u = usb_identity(&by_id, &sys, &dev).expect("usb identity");
        assert_eq!(u.id(), "usb:0403:6001:A10K3XYZ");
        assert_eq!(u.by_id.as_deref(), Some(by_id.as_path()));
        // A pty has no USB device behind it.
        std::fs::write(dev.join("pts0"), b"").expect("pty");
        assert_eq!(usb_identity(&dev.join("pts0"), &sys, &dev), None);
        assert_eq!(
            file_stem("usb:0403:6001:A1/x"),
            "usb_3A0403_3A6001_3AA1_2Fx"
        );
        assert_eq!(file_stem("../.."), "_2E._2F..");
        let names = ["U/1", "U:1", "U_1", "", ".hidden", "ü", "a b"];
        let stems: std::collections::BTreeSet<String> =
            names.iter().map(|n| file_stem(n)).collect();
        assert_eq!(stems.len(), names.len(), "{stems:?}");
        for n in names {
            let st = file_stem(n);
            assert!(!st.contains('/') && !st.starts_with('.'), "{st}");
            assert_eq!(unit_of_file_stem(&st).as_deref(), Some(n));
        }
    }
}
