//! A fake phone: a real HTTP server on loopback that speaks phyphox's remote-access protocol
//! as its sources document it (`/config`, `/get` with `full`, empty and `T|REF` thresholds
//! raised by 10^floor(log10(|T|/1e7)), `/meta`, `/control`), numbers written with 8
//! significant digits, `null` for non-finite values, `Connection: close` on every answer.
//!
//! Its buffers are filled by the test (directly or from the simulator, paced by a clock);
//! faults are switches: paused, restarted, the wrong experiment, a slow or failing answer, the
//! phone gone from the network.
#![allow(dead_code)]

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

#[derive(Debug, Clone, Default)]
pub struct PhoneState {
    /// Experiment time (s) and the three axes (m/s²), at full precision; NaN is sent as null.
    pub samples: Vec<(f64, [f64; 3])>,
    pub session: String,
    pub measuring: bool,
    /// Serve "Acceleration (without g)" (a linear_acceleration sensor) instead.
    pub linear: bool,
    /// Every `/get` answer waits this long first.
    pub get_delay: Duration,
    /// Answer `/get` with this HTTP status instead.
    pub fail_get: Option<u16>,
    /// Answer every request (`/config` too) with this status: a phone whose app is gone
    /// while something else answers on its address, so each reconnection fails.
    pub fail_all: Option<u16>,
    /// Answer `/get` with this body (status 200) once: an HTML page, a garbled reply.
    pub garble_next_get: Option<String>,
    /// Answer every `/get` with a reply of this many bytes (the start of a `/get` reply, then
    /// numbers), streamed without being held in memory: a phone far behind, or something
    /// else on its port.
    pub huge_get: Option<u64>,
    /// `/get` requests answered with the `huge_get` reply.
    pub huge_served: u64,
    pub requests: u64,
    pub gets: u64,
    /// Requests that came without `Connection: close`.
    pub keep_alive_requests: u64,
    pub controls: Vec<String>,
    /// Samples handed out by `/get` (including repeats, which a correct client must skip).
    pub served: u64,
}

pub struct FakePhone {
    pub port: u16,
    pub state: Arc<Mutex<PhoneState>>,
    server: Option<Arc<tiny_http::Server>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// What phyphox writes for a number: Java's `0.#######E0` (8 significant digits); JSON
/// accepts it as it is.
pub fn wire_text(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.7E}")
    } else {
        "null".into()
    }
}

/// The double a client reads back from [`wire_text`].
pub fn wire(x: f64) -> f64 {
    wire_text(x).parse().unwrap_or(f64::NAN)
}

impl FakePhone {
    pub fn start() -> FakePhone {
        let state = Arc::new(Mutex::new(PhoneState {
            session: "0a1b2c".into(),
            measuring: true,
            ..PhoneState::default()
        }));
        let mut p = FakePhone {
            port: 0,
            state,
            server: None,
            thread: None,
        };
        p.listen(0);
        p
    }

    pub fn url(&self) -> String {
        format!("http://127.0.0.1:{}", self.port)
    }

    fn listen(&mut self, port: u16) {
        let server =
            Arc::new(tiny_http::Server::http(("127.0.0.1", port)).expect("bind the fake phone"));
        self.port = server
            .server_addr()
            .to_ip()
            .map(|a| a.port())
            .expect("an IP listener");
        let s = server.clone();
        let state = self.state.clone();
        self.thread = Some(std::thread::spawn(move || {
            for req in s.incoming_requests() {
                let state = state.clone();
                // One thread per request, as the app's server does: a slow answer does not
                // hold up the next connection.
                std::thread::spawn(move || answer(req, &state));
            }
        }));
        self.server = Some(server);
    }

    /// The phone leaves the network: the listener closes, connections are refused.
    pub fn go_away(&mut self) {
        if let Some(s) = self.server.take() {
            s.unblock();
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }

    /// Back on the network, same address, buffers kept.
    pub fn come_back(&mut self) {
        let port = self.port;
        self.listen(port);
    }

    pub fn push(&self, t_s: f64, xyz: [f64; 3]) {
        self.state.lock().unwrap().samples.push((t_s, xyz));
    }

    pub fn with<T>(&self, f: impl FnOnce(&mut PhoneState) -> T) -> T {
        f(&mut self.state.lock().unwrap())
    }

    /// The experiment is reloaded: buffers cleared, a new session id, time from zero.
    pub fn restart(&self, session: &str) {
        self.with(|s| {
            s.samples.clear();
            s.session = session.into();
        });
    }
}

impl Drop for FakePhone {
    fn drop(&mut self) {
        self.go_away();
    }
}

fn config_json(linear: bool) -> String {
    let (title, source) = if linear {
        ("Acceleration (without g)", "linear_acceleration")
    } else {
        ("Acceleration with g", "accelerometer")
    };
    format!(
        r#"{{"crc32":305419896,"title":"{title}","localTitle":"{title}","category":"Raw Sensors",
"buffers":[{{"name":"acc_time","size":0}},{{"name":"accX","size":0}},{{"name":"accY","size":0}},{{"name":"accZ","size":0}},{{"name":"acc","size":0}}],
"inputs":[{{"source":"{source}","outputs":[{{"x":"accX"}},{{"y":"accY"}},{{"z":"accZ"}},{{"abs":"acc"}},{{"t":"acc_time"}}]}}],
"export":[{{"set":"Raw Data","sources":[{{"label":"Time (s)","buffer":"acc_time"}},{{"label":"X (m/s^2)","buffer":"accX"}}]}}]}}"#
    )
}

const META: &str = r#"{"version":"1.1.16","build":"1011601","fileFormat":"1.16","deviceModel":"Pixel 7","deviceBrand":"google","deviceBoard":"panther","deviceManufacturer":"Google","deviceBaseOS":"","deviceCodename":"REL","deviceRelease":"14","depthFrontSensor":0,"depthFrontResolution":"","depthFrontRate":"","depthBackSensor":0,"depthBackResolution":"","depthBackRate":"","sensors":{"accelerometer":{"Name":"LSM6DSO Accelerometer","Vendor":"STMicro","Range":78.4532,"Resolution":0.0023928226,"MinDelay":2404,"MaxDelay":1000000,"Power":0.17,"Version":15}}}"#;

fn decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'%' if i + 2 < b.len() => {
                let h = std::str::from_utf8(&b[i + 1..i + 3]).unwrap_or("");
                match u8::from_str_radix(h, 16) {
                    Ok(v) => {
                        out.push(v);
                        i += 3;
                        continue;
                    }
                    Err(_) => out.push(b'%'),
                }
            }
            b'+' => out.push(b' '),
            c => out.push(c),
        }
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

fn query(url: &str) -> Vec<(String, String)> {
    let q = url.split_once('?').map(|(_, q)| q).unwrap_or("");
    q.split('&')
        .filter(|p| !p.is_empty())
        .map(|p| {
            let (k, v) = p.split_once('=').unwrap_or((p, ""));
            (decode(k), decode(v))
        })
        .collect()
}

/// `RemoteServer.java`: the threshold is raised a little so that the last value sent, which
/// the client echoes back rounded to 8 digits, is not sent again.
fn raised(t: f64) -> f64 {
    if t == 0.0 {
        return 0.0;
    }
    t + 10f64.powf((t.abs() / 1e7).log10().floor())
}

fn get_reply(s: &PhoneState, q: &[(String, String)]) -> Result<(String, u64), String> {
    let column = |name: &str| -> Option<Vec<f64>> {
        let k = match name {
            "acc_time" => 0,
            "accX" => 1,
            "accY" => 2,
            "accZ" => 3,
            _ => return None,
        };
        Some(
            s.samples
                .iter()
                .map(|(t, a)| if k == 0 { *t } else { a[k - 1] })
                .collect(),
        )
    };
    let mut bufs = Vec::new();
    let mut served = 0;
    for (name, v) in q {
        let Some(col) = column(name) else { continue };
        let (mode, picked): (&str, Vec<f64>) = if v == "full" {
            ("full", col.clone())
        } else if v.is_empty() {
            ("single", col.last().copied().into_iter().collect())
        } else {
            let (t, reference) = v.split_once('|').unwrap_or((v.as_str(), name.as_str()));
            let t: f64 = t.parse().map_err(|_| "Invalid threshold.".to_string())?;
            let th = raised(t);
            let reference = column(reference).ok_or("Invalid threshold.")?;
            let picked = col
                .iter()
                .zip(&reference)
                .filter(|(_, r)| **r > th)
                .map(|(x, _)| *x)
                .collect();
            ("partial", picked)
        };
        if name == "acc_time" {
            served = picked.len() as u64;
        }
        let nums: Vec<String> = picked.iter().map(|x| wire_text(*x)).collect();
        bufs.push(format!(
            r#""{name}":{{"size":0,"updateMode":"{mode}","buffer":[{}]}}"#,
            nums.join(",")
        ));
    }
    Ok((
        format!(
            r#"{{"buffer":{{{}}},"status":{{"session":"{}","measuring":{},"timedRun":false,"countDown":0}}}}"#,
            bufs.join(","),
            s.session,
            s.measuring
        ),
        served,
    ))
}

fn answer(req: tiny_http::Request, state: &Mutex<PhoneState>) {
    let url = req.url().to_string();
    let path = url.split('?').next().unwrap_or("").to_string();
    let close = req
        .headers()
        .iter()
        .any(|h| h.field.equiv("Connection") && h.value.as_str().eq_ignore_ascii_case("close"));
    let q = query(&url);
    let huge = {
        let mut s = state.lock().unwrap();
        let huge = s.huge_get.filter(|_| path == "/get");
        if huge.is_some() {
            s.requests += 1;
            s.gets += 1;
            s.huge_served += 1;
        }
        huge
    };
    if let Some(n) = huge {
        let _ = req.respond(tiny_http::Response::new(
            tiny_http::StatusCode(200),
            vec![
                tiny_http::Header::from_bytes(&b"Content-Type"[..], &b"application/json"[..])
                    .expect("a valid header"),
            ],
            Numbers { left: n, at: 0 },
            Some(n as usize),
            None,
        ));
        return;
    }
    let (delay, status, body) = {
        let mut s = state.lock().unwrap();
        s.requests += 1;
        if !close {
            s.keep_alive_requests += 1;
        }
        if let Some(code) = s.fail_all {
            (Duration::ZERO, code, "{}".to_string())
        } else if let Some(body) = s.garble_next_get.take().filter(|_| path == "/get") {
            s.gets += 1;
            (Duration::ZERO, 200, body)
        } else {
            match path.as_str() {
                "/config" => (Duration::ZERO, 200, config_json(s.linear)),
                "/meta" => (Duration::ZERO, 200, META.to_string()),
                "/control" => {
                    let map: HashMap<_, _> = q.iter().cloned().collect();
                    let cmd = map.get("cmd").cloned().unwrap_or_default();
                    s.controls.push(cmd.clone());
                    match cmd.as_str() {
                        "start" => s.measuring = true,
                        "stop" => s.measuring = false,
                        "clear" => s.samples.clear(),
                        _ => {}
                    }
                    (Duration::ZERO, 200, r#"{"result":true}"#.to_string())
                }
                "/get" => {
                    s.gets += 1;
                    match s.fail_get {
                        Some(code) => (s.get_delay, code, "{}".into()),
                        None => match get_reply(&s, &q) {
                            Ok((body, n)) => {
                                s.served += n;
                                (s.get_delay, 200, body)
                            }
                            Err(e) => (s.get_delay, 400, format!(r#"{{"error":"{e}"}}"#)),
                        },
                    }
                }
                _ => (Duration::ZERO, 404, "{}".into()),
            }
        }
    };
    if !delay.is_zero() {
        std::thread::sleep(delay);
    }
    let header = |k: &str, v: &str| {
        tiny_http::Header::from_bytes(k.as_bytes(), v.as_bytes()).expect("a valid header")
    };
    let resp = tiny_http::Response::from_string(body)
        .with_status_code(status)
        .with_header(header("Content-Type", "application/json"))
        .with_header(header("Access-Control-Allow-Origin", "*"))
        .with_header(header("Connection", "close"));
    let _ = req.respond(resp);
}

/// Feeds the phone from a clock: every sample whose time is due at `speed` × real time is
/// appended (as the app appends sensor readings), until `samples` run out or `stop` is set.
pub fn feed_paced(
    phone: Arc<Mutex<PhoneState>>,
    samples: Vec<(f64, [f64; 3])>,
    speed: f64,
    stop: Arc<std::sync::atomic::AtomicBool>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let start = std::time::Instant::now();
        let mut i = 0;
        while i < samples.len() && !stop.load(std::sync::atomic::Ordering::Relaxed) {
            let now_s = start.elapsed().as_secs_f64() * speed;
            {
                let mut s = phone.lock().unwrap();
                while i < samples.len() && samples[i].0 <= now_s {
                    s.samples.push(samples[i]);
                    i += 1;
                }
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    })
}

/// `{"buffer":{"acc_time":{"buffer":[1.0000000E0,1.0000000E0,…` for `left` bytes.
struct Numbers {
    left: u64,
    at: usize,
}

impl std::io::Read for Numbers {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        const HEAD: &[u8] = br#"{"buffer":{"acc_time":{"size":0,"updateMode":"partial","buffer":["#;
        const NUMBER: &[u8] = b"1.0000000E0,";
        let mut n = 0;
        while n < buf.len() && self.left > 0 {
            buf[n] = if self.at < HEAD.len() {
                HEAD[self.at]
            } else {
                NUMBER[(self.at - HEAD.len()) % NUMBER.len()]
            };
            self.at += 1;
            self.left -= 1;
            n += 1;
        }
        Ok(n)
    }
}
