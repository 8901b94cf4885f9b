//! A real mosquitto for the fleet tests: its own port on loopback, config and persistence in
//! a temp dir, stopped (SIGKILL) when dropped. `mosquitto_sub` / `mosquitto_pub` are the
//! test's own clients.

use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub struct Broker {
    child: Option<Child>,
    pub port: u16,
    pub dir: PathBuf,
    exe: PathBuf,
}

/// mosquitto, mosquitto_sub and mosquitto_pub, or a skip (a failure under CI).
pub fn tools() -> Option<PathBuf> {
    accelcal::testdata::tool("mosquitto_sub", &["mosquitto_sub"])?;
    accelcal::testdata::tool("mosquitto_pub", &["mosquitto_pub"])?;
    // Debian installs the broker in /usr/sbin, often not on a user's PATH.
    if Path::new("/usr/sbin/mosquitto").exists() {
        return Some(PathBuf::from("/usr/sbin/mosquitto"));
    }
    accelcal::testdata::tool("mosquitto", &["mosquitto"])
}

pub fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    l.local_addr().expect("addr").port()
}

impl Broker {
    /// Not started yet: a port and a directory (for a daemon that starts first).
    pub fn reserve(dir: &Path) -> Option<Broker> {
        let exe = tools()?;
        let dir = dir.join("mosquitto");
        std::fs::create_dir_all(&dir).expect("broker dir");
        let port = free_port();
        // As root, mosquitto drops to the `mosquitto` user, which cannot write in the test's
        // private temp dir: no persistence file, and a restarted broker would forget every
        // session. Stay root here (the option does nothing for other users).
        // SAFETY: geteuid(2) has no preconditions.
        let user = if unsafe { libc::geteuid() } == 0 {
            "user root\n"
        } else {
            ""
        };
        let conf = format!(
            "listener {port} 127.0.0.1\nallow_anonymous true\npersistence true\n\
             persistence_location {}/\nautosave_interval 1\nlog_dest file {}/mosquitto.log\n\
             log_type all\n{user}",
            dir.display(),
            dir.display()
        );
        std::fs::write(dir.join("mosquitto.conf"), conf).expect("broker conf");
        Some(Broker {
            child: None,
            port,
            dir,
            exe,
        })
    }

    pub fn start(dir: &Path) -> Option<Broker> {
        let mut b = Self::reserve(dir)?;
        b.up();
        Some(b)
    }

    pub fn url(&self) -> String {
        format!("mqtt://127.0.0.1:{}", self.port)
    }

    /// Start (again) and wait until it accepts connections.
    pub fn up(&mut self) {
        assert!(self.child.is_none(), "already running");
        let c = Command::new(&self.exe)
            .arg("-c")
            .arg(self.dir.join("mosquitto.conf"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn mosquitto");
        self.child = Some(c);
        let end = Instant::now() + Duration::from_secs(10);
        while TcpStream::connect(("127.0.0.1", self.port)).is_err() {
            assert!(
                Instant::now() < end,
                "mosquitto did not listen on {}",
                self.port
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// SIGTERM and wait: mosquitto saves its persistence file on the way out.
    pub fn down(&mut self) {
        if let Some(mut c) = self.child.take() {
            self.signal_child(&c, libc::SIGTERM);
            if super::wait_timeout(&mut c, Duration::from_secs(10)).is_none() {
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }

    /// `kill -9` and reap: whatever mosquitto had not saved is gone, as in a power cut.
    pub fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    pub fn signal(&self, sig: i32) {
        if let Some(c) = &self.child {
            self.signal_child(c, sig);
        }
    }

    fn signal_child(&self, c: &Child, sig: i32) {
        // SAFETY: kill(2) on our own child's pid.
        unsafe {
            libc::kill(c.id() as i32, sig);
        }
    }

    /// The first message on `topic` (retained ones arrive at once), within `t`.
    pub fn sub_one(&self, topic: &str, t: Duration) -> Option<String> {
        let o = Command::new("mosquitto_sub")
            .args(["-h", "127.0.0.1", "-p", &self.port.to_string(), "-q", "1"])
            .args(["-t", topic, "-C", "1", "-W"])
            .arg(t.as_secs().max(1).to_string())
            .output()
            .expect("mosquitto_sub");
        let s = String::from_utf8_lossy(&o.stdout).trim().to_string();
        (o.status.success() && !s.is_empty()).then_some(s)
    }

    /// The retained message on `topic`, parsed, once `pred` holds (polled within `t`).
    pub fn retained_until(
        &self,
        topic: &str,
        t: Duration,
        pred: impl Fn(&serde_json::Value) -> bool,
    ) -> serde_json::Value {
        let end = Instant::now() + t;
        loop {
            if let Some(s) = self.sub_one(topic, Duration::from_secs(1)) {
                if let Ok(v) = serde_json::from_str::<serde_json::Value>(&s) {
                    if pred(&v) {
                        return v;
                    }
                }
            }
            assert!(
                Instant::now() < end,
                "timed out waiting on retained {topic}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// `mosquitto_pub -q 1` (retained if asked).
    pub fn publish(&self, topic: &str, payload: &str, retain: bool) {
        let mut c = Command::new("mosquitto_pub");
        c.args(["-h", "127.0.0.1", "-p", &self.port.to_string(), "-q", "1"])
            .args(["-t", topic, "-m", payload]);
        if retain {
            c.arg("-r");
        }
        let st = c.status().expect("mosquitto_pub");
        assert!(st.success(), "mosquitto_pub failed");
    }

    /// `mosquitto_pub -q QOS -f FILE`: a payload too large for a command-line argument.
    pub fn publish_file(&self, topic: &str, file: &Path, qos: u8, retain: bool) {
        let mut c = Command::new("mosquitto_pub");
        c.args(["-h", "127.0.0.1", "-p", &self.port.to_string()])
            .args(["-q", &qos.to_string(), "-t", topic, "-f"])
            .arg(file);
        if retain {
            c.arg("-r");
        }
        let st = c.status().expect("mosquitto_pub");
        assert!(st.success(), "mosquitto_pub -f failed");
    }

    pub fn log_text(&self) -> String {
        std::fs::read_to_string(self.dir.join("mosquitto.log")).unwrap_or_default()
    }
}

impl Drop for Broker {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            self.signal_child(&c, libc::SIGCONT);
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
