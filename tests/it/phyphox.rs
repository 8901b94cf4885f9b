//! A phone running phyphox as the live input, against a fake phone: a real HTTP server on
//! loopback speaking the documented protocol (`tests/phone/mod.rs`), filled from the
//! simulator. The daemon and the session are the real binary; the poller's failure cases are
//! driven through the library's own loop. Waits are on messages and events, bounded.

use crate::common;
use crate::phone;

use accelcal::compare::compare;
use accelcal::io::phyphox::{self, PhoneMsg, PhoneSpec};
use accelcal::params_doc::ParamsDoc;
use accelcal::params_file::ParamsDocFile;
use accelcal::simulate::script::{HoldSpec, ScriptSpec};
use accelcal::simulate::{SimConfig, Simulator};
use common::{connection, is_event, Client, Daemon, BIN};
use phone::{wire, FakePhone};
use rand::{Rng, SeedableRng};
use std::io::BufRead;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

/// The samples of a simulated session (m/s², 100 Hz) and the truth.
fn simulated(seed: u64, poses: usize) -> (Vec<(f64, [f64; 3])>, ParamsDoc) {
    let mut sim = Simulator::new(SimConfig {
        seed,
        script: ScriptSpec::Spread { poses, hold_s: 3.0 },
        ..SimConfig::default()
    })
    .expect("simulator");
    let t = *sim.truth();
    let mut v = Vec::new();
    while let Some(c) = sim.next_chunk() {
        if let Some(s) = c.sample {
            v.push((s.t_s, s.raw));
        }
    }
    (v, ParamsDoc::from_params(&t.params, t.g, "simulated"))
}

fn daemon_config(dir: &Path, url: &str, extra: &str) -> std::path::PathBuf {
    let text = format!(
        "[input]\nphyphox = \"{url}\"\n{extra}\n\n[fit]\ng = 9.80665\nmin_poses = 12\n\n\
         [output]\nfile = \"params.json\"\nsocket = \"events.sock\"\n\n[state]\npath = \"state.json\"\n"
    );
    let p = dir.join("accelcal.toml");
    std::fs::write(&p, text).expect("config");
    p
}

#[test]
fn phyphox_daemon_calibrates_from_a_phone_within_4_sigma() {
    let (samples, truth) = simulated(21, 18);
    let total = samples.len() as u64;
    let phone = FakePhone::start();
    let dir = common::tempdir();
    let cfg = daemon_config(dir.path(), &phone.url(), "poll_interval_s = 0.05");
    let daemon = Daemon::start(&cfg, &["--fresh"]);
    let mut client = Client::connect(&dir.path().join("events.sock"));
    let stop = Arc::new(AtomicBool::new(false));
    let feeder = phone::feed_paced(phone.state.clone(), samples, 25.0, stop.clone());
    let st = client.wait("connected to the phone", Duration::from_secs(20), |v| {
        is_event(v, "status") && connection(v).starts_with("connected to phyphox at")
    });
    // The identity from /meta reaches the status.
    let c = connection(&st);
    assert!(c.contains("Google Pixel 7") && c.contains("LSM6DSO"), "{c}");
    feeder.join().expect("feeder");
    common::eventually(
        "every sample handed to the daemon",
        Duration::from_secs(30),
        || (phone.with(|s| s.served) >= total).then_some(()),
    );
    // The last hold is finalised on the way out.
    let status = daemon.stop();
    assert!(status.success(), "{status:?}");
    let est = ParamsDoc::load(&dir.path().join("params.json")).expect("parameters");
    let cmp = compare(&truth, &est, 4.0).expect("compare");
    assert!(
        cmp.within,
        "not within 4σ of the truth: {cmp:?} ({} poses)",
        est.poses
    );
    assert!(est.poses >= 12, "{} poses", est.poses);
    // The phone's /meta identity is the device of the calibration (the rig keeps one per unit).
    assert_eq!(est.device.as_deref(), Some("phone-Google-Pixel-7"));
    assert_eq!(
        phone.with(|s| s.keep_alive_requests),
        0,
        "Connection: close on every request"
    );
    assert_eq!(phone.with(|s| s.served), total, "nothing asked for twice");
}

#[test]
fn phyphox_daemon_says_phone_not_reachable_and_is_never_stalled_by_a_slow_phone() {
    let mut phone = FakePhone::start();
    for k in 0..50 {
        phone.push(k as f64 / 100.0, [0.0, 0.0, 9.8]);
    }
    let dir = common::tempdir();
    let cfg = daemon_config(
        dir.path(),
        &phone.url(),
        "poll_interval_s = 0.05\nphyphox_timeout_s = 0.5\nreconnect_max_s = 0.2",
    );
    let daemon = Daemon::start(&cfg, &["--fresh"]);
    let sock = dir.path().join("events.sock");
    let mut client = Client::connect(&sock);
    client.wait("connected", Duration::from_secs(20), |v| {
        is_event(v, "status") && connection(v).starts_with("connected to phyphox")
    });
    // A phone that answers, but slowly (within the timeout): the daemon's socket answers a
    // new client at once, while a poll is outstanding.
    phone.with(|s| s.get_delay = Duration::from_millis(400));
    std::thread::sleep(Duration::from_millis(100));
    for _ in 0..3 {
        let t0 = Instant::now();
        let mut c = Client::connect(&sock);
        c.wait("the latest status", Duration::from_secs(5), |v| {
            is_event(v, "status")
        });
        assert!(
            t0.elapsed() < Duration::from_millis(300),
            "a new client waited {:?} for the status",
            t0.elapsed()
        );
    }
    // Too slow (past the timeout), then gone from the network.
    phone.with(|s| s.get_delay = Duration::from_secs(2));
    let st = client.wait("a timeout", Duration::from_secs(10), |v| {
        is_event(v, "status") && connection(v).contains("phone not reachable")
    });
    assert!(connection(&st).starts_with("disconnected since"), "{st}");
    phone.with(|s| s.get_delay = Duration::ZERO);
    phone.go_away();
    client.wait("refused connections", Duration::from_secs(10), |v| {
        is_event(v, "status") && connection(v).contains("phone not reachable")
    });
    std::thread::sleep(Duration::from_millis(300));
    for k in 50..100 {
        phone.push(k as f64 / 100.0, [0.0, 0.0, 9.8]);
    }
    phone.come_back();
    client.wait("reconnected", Duration::from_secs(10), |v| {
        is_event(v, "status") && connection(v).starts_with("connected to phyphox")
    });
    // An HTTP error is "not reachable" too.
    phone.with(|s| s.fail_get = Some(503));
    let st = client.wait("HTTP 503", Duration::from_secs(10), |v| {
        is_event(v, "status") && connection(v).contains("HTTP 503")
    });
    assert!(connection(&st).contains("phone not reachable"), "{st}");
    assert_eq!(phone.with(|s| s.keep_alive_requests), 0);
    drop(daemon);
}

/// The library's poller on its thread, its messages on a channel.
struct Poller {
    rx: mpsc::Receiver<PhoneMsg>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<phyphox::PollStats>>,
    frames: Vec<(f64, [f64; 3])>,
    seen: Vec<PhoneMsg>,
}

impl Poller {
    fn start(spec: PhoneSpec) -> Poller {
        let (tx, rx) = mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let thread = phyphox::spawn_thread(
            spec,
            move || !s.load(Ordering::Relaxed),
            move |m| tx.send(m).is_ok(),
        )
        .expect("poller thread");
        Poller {
            rx,
            stop,
            thread: Some(thread),
            frames: Vec::new(),
            seen: Vec::new(),
        }
    }

    /// Messages until `pred` holds for one (frames are collected on the way).
    fn wait(&mut self, what: &str, pred: impl Fn(&PhoneMsg, usize) -> bool) -> PhoneMsg {
        let end = Instant::now() + Duration::from_secs(15);
        loop {
            let left = end.saturating_duration_since(Instant::now());
            let m = self
                .rx
                .recv_timeout(left)
                .unwrap_or_else(|_| panic!("timed out waiting for {what}; saw {:?}", self.seen));
            if let PhoneMsg::Frames(f) = &m {
                self.frames.extend(f.iter().map(|f| (f.t_s, f.raw)));
            } else {
                self.seen.push(m.clone());
            }
            if pred(&m, self.frames.len()) {
                return m;
            }
        }
    }

    /// Until `n` samples have arrived in all.
    fn wait_frames(&mut self, what: &str, n: usize) {
        if self.frames.len() < n {
            self.wait(what, |_, got| got >= n);
        }
    }

    fn stop(mut self) -> phyphox::PollStats {
        self.stop.store(true, Ordering::Relaxed);
        self.thread
            .take()
            .map(|t| t.join().expect("poller"))
            .unwrap_or_default()
    }
}

fn spec(phone: &FakePhone) -> PhoneSpec {
    let mut s = PhoneSpec::new(&phone.url());
    s.poll_interval = Duration::from_millis(10);
    s.timeout = Duration::from_millis(500);
    s.reconnect_max = Duration::from_millis(100);
    s
}

fn waiting_with(m: &PhoneMsg, text: &str) -> bool {
    matches!(m, PhoneMsg::Waiting(w) if w.contains(text))
}

fn expected(phone: &FakePhone) -> Vec<(f64, [f64; 3])> {
    phone.with(|s| {
        s.samples
            .iter()
            .map(|(t, a)| (wire(*t), a.map(wire)))
            .collect()
    })
}

#[test]
fn phyphox_refuses_linear_acceleration_naming_the_experiment_to_open() {
    let phone = FakePhone::start();
    phone.with(|s| s.linear = true);
    let mut p = Poller::start(spec(&phone));
    let m = p.wait("the refusal", |m, _| matches!(m, PhoneMsg::Waiting(_)));
    let PhoneMsg::Waiting(why) = m else {
        unreachable!()
    };
    assert!(why.contains("\"Acceleration (without g)\""), "{why}");
    assert!(why.contains("removes gravity"), "{why}");
    assert!(
        why.contains("open the \"Acceleration with g\" experiment"),
        "{why}"
    );
    // Once the right experiment is opened, it goes on by itself.
    phone.push(0.01, [0.1, 0.2, 9.8]);
    phone.with(|s| s.linear = false);
    p.wait_frames("samples", 1);
    p.stop();
}

#[test]
fn phyphox_paused_phone_is_reported_or_started() {
    let phone = FakePhone::start();
    phone.with(|s| s.measuring = false);
    let mut p = Poller::start(spec(&phone));
    p.wait("the pause", |m, _| waiting_with(m, "press ▶ in the app"));
    phone.with(|s| {
        s.measuring = true;
        s.samples.push((0.01, [0.0, 0.0, 9.8]));
    });
    p.wait("connected once measuring", |m, _| {
        matches!(m, PhoneMsg::Connected(_))
    });
    p.stop();
    assert!(
        phone.with(|s| s.controls.is_empty()),
        "no autostart asked for"
    );

    let phone = FakePhone::start();
    phone.with(|s| s.measuring = false);
    let mut sp = spec(&phone);
    sp.autostart = true;
    let mut p = Poller::start(sp);
    p.wait("autostart", |m, _| {
        waiting_with(m, "starting it (autostart)")
    });
    p.wait("connected once started", |m, _| {
        matches!(m, PhoneMsg::Connected(_))
    });
    assert_eq!(
        phone.with(|s| s.controls.clone()),
        vec!["start".to_string()]
    );
    p.stop();
}

#[test]
fn phyphox_restarted_experiment_resets_t_and_breaks_the_stream() {
    let phone = FakePhone::start();
    for k in 1..=100 {
        phone.push(k as f64 / 100.0, [0.0, 0.0, 9.8]);
    }
    let mut p = Poller::start(spec(&phone));
    p.wait_frames("the first second", 100);
    phone.restart("second-run");
    for k in 1..=30 {
        phone.push(k as f64 / 100.0, [1.0, 0.0, 9.8]);
    }
    p.wait("the restart", |m, _| matches!(m, PhoneMsg::Restarted(_)));
    p.wait_frames("the new run from its start", 130);
    assert_eq!(p.frames[100].0, 0.01);
    assert_eq!(p.frames[100].1[0], 1.0);
    p.stop();
}

#[test]
fn phyphox_null_values_are_skipped_and_counted() {
    let phone = FakePhone::start();
    for k in 1..=20 {
        let x = if k % 5 == 0 { f64::NAN } else { 0.5 };
        phone.push(k as f64 / 100.0, [x, 0.0, 9.8]);
    }
    let mut p = Poller::start(spec(&phone));
    p.wait_frames("the finite samples", 16);
    phone.push(0.21, [0.5, 0.0, 9.8]);
    p.wait_frames("the next one", 17);
    assert!(p.frames.iter().all(|f| f.1.iter().all(|x| x.is_finite())));
    let stats = p.stop();
    assert_eq!(stats.nulls, 4);
}

#[test]
fn phyphox_each_reply_over_the_cap_is_counted_too_large() {
    let phone = FakePhone::start();
    for k in 1..=20 {
        phone.push(k as f64 / 100.0, [0.0, 0.0, 9.8]);
    }
    let mut p = Poller::start(spec(&phone));
    p.wait_frames("the first samples", 20);
    // 8 MiB replies: each read up to the 4 MiB cap and refused, then retried.
    phone.with(|s| s.huge_get = Some(8 << 20));
    p.wait("the refusal", |m, _| waiting_with(m, "MiB cap"));
    common::eventually("three huge replies", Duration::from_secs(15), || {
        (phone.with(|s| s.huge_served) >= 3).then_some(())
    });
    let normal = phone.with(|s| {
        s.huge_get = None;
        s.gets - s.huge_served
    });
    // Two ordinary replies: the poller is past the skip and polling from its latest sample.
    common::eventually("ordinary replies again", Duration::from_secs(15), || {
        (phone.with(|s| s.gets - s.huge_served) >= normal + 2).then_some(())
    });
    phone.push(0.5, [0.0, 0.0, 9.8]);
    p.wait_frames("a sample after the recovery", 21);
    let stats = p.stop();
    let huge = phone.with(|s| s.huge_served);
    assert!(huge >= 3);
    assert_eq!(stats.too_large, huge, "{stats:?}");
    assert!(stats.failures >= stats.too_large, "{stats:?}");
}

#[test]
fn phyphox_dropped_connection_and_slow_answers_lose_nothing() {
    let mut phone = FakePhone::start();
    for k in 1..=50 {
        phone.push(k as f64 / 100.0, [0.0, 0.0, 9.8]);
    }
    let mut p = Poller::start(spec(&phone));
    p.wait_frames("the first samples", 50);
    phone.go_away();
    p.wait("not reachable", |m, _| {
        waiting_with(m, "phone not reachable")
    });
    for k in 51..=80 {
        phone.push(k as f64 / 100.0, [0.0, 0.0, 9.8]);
    }
    phone.come_back();
    p.wait("back", |m, _| matches!(m, PhoneMsg::Connected(_)));
    p.wait_frames("what was recorded meanwhile", 80);
    // Past the timeout: reported, retried, nothing lost or repeated.
    phone.with(|s| s.get_delay = Duration::from_millis(800));
    p.wait("the timeout", |m, _| waiting_with(m, "phone not reachable"));
    for k in 81..=100 {
        phone.push(k as f64 / 100.0, [0.0, 0.0, 9.8]);
    }
    phone.with(|s| s.get_delay = Duration::ZERO);
    p.wait_frames("after the slow answers", 100);
    let want = expected(&phone);
    let frames = p.frames.clone();
    p.stop();
    assert_eq!(frames, want);
}

/// 1000 polls of a phone filling its buffers at 100 Hz in bursts of random size (an app
/// flushes the sensor queue irregularly): every sample arrives exactly once, in order.
#[test]
fn phyphox_1000_polls_lose_and_repeat_no_sample() {
    let phone = FakePhone::start();
    let mut sp = spec(&phone);
    sp.poll_interval = Duration::from_millis(1);
    let mut p = Poller::start(sp);
    let state = phone.state.clone();
    let stop = Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    let pusher = std::thread::spawn(move || {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(18);
        let mut k: u64 = 0;
        while !s2.load(Ordering::Relaxed) {
            let n = rng.random_range(0..25);
            {
                let mut s = state.lock().unwrap();
                for _ in 0..n {
                    k += 1;
                    let t = k as f64 / 100.0;
                    let a = [
                        rng.random_range(-9.9..9.9),
                        rng.random_range(-9.9..9.9),
                        rng.random_range(-9.9..9.9),
                    ];
                    s.samples.push((t, a));
                }
            }
            std::thread::sleep(Duration::from_millis(rng.random_range(0..3)));
        }
    });
    common::eventually("1000 polls", Duration::from_secs(60), || {
        (phone.with(|s| s.gets) >= 1000).then_some(())
    });
    stop.store(true, Ordering::Relaxed);
    pusher.join().expect("pusher");
    let want = expected(&phone);
    p.wait_frames("every sample", want.len());
    let got = p.frames.clone();
    let stats = p.stop();
    assert!(stats.polls >= 1000, "{stats:?}");
    let lost = want.iter().filter(|w| !got.contains(w)).count();
    let mut times: Vec<f64> = got.iter().map(|g| g.0).collect();
    times.dedup();
    let duplicated = got.len() - times.len();
    eprintln!(
        "1000 polls: {} samples pushed, {} received, {lost} lost, {duplicated} duplicated, {} polls",
        want.len(),
        got.len(),
        stats.polls
    );
    assert_eq!((lost, duplicated), (0, 0));
    assert_eq!(got, want);
    assert_eq!(phone.with(|s| s.keep_alive_requests), 0);
}

#[test]
fn phyphox_config_keys_are_checked() {
    let dir = common::tempdir();
    let cases = [
        (
            "phyphox = \"https://10.0.0.2:8080\"",
            "`input.phyphox`: phyphox serves plain http",
        ),
        (
            "phyphox = \"10.0.0.2:8080\"",
            "`input.phyphox`: expected the address phyphox shows",
        ),
        (
            "port = \"/dev/ttyUSB0\"\ncolumns = \"t,x,y,z\"\nautostart = true",
            "`input.autostart`: only with `phyphox`",
        ),
        (
            "phyphox = \"http://10.0.0.2:8080\"\npoll_interval_s = 0",
            "`input.poll_interval_s`: must be > 0",
        ),
        (
            "phyphox = \"http://10.0.0.2:8080\"\nport = \"/dev/ttyUSB0\"",
            "give only one of",
        ),
    ];
    for (i, (input, want)) in cases.iter().enumerate() {
        let p = dir.path().join(format!("c{i}.toml"));
        std::fs::write(
            &p,
            format!(
                "[input]\n{input}\n\n[output]\nfile = \"p.json\"\n\n[state]\npath = \"s.json\"\n"
            ),
        )
        .unwrap();
        let out = std::process::Command::new(BIN)
            .arg("check-config")
            .arg(&p)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{input}: {err}");
        assert!(err.contains(want), "{input}: {err}");
    }
    let p = dir.path().join("ok.toml");
    std::fs::write(
        &p,
        "[input]\nphyphox = \"http://10.0.0.2:8080\"\nautostart = true\n\n[output]\nfile = \"p.json\"\n\n[state]\npath = \"s.json\"\n",
    )
    .unwrap();
    let out = std::process::Command::new(BIN)
        .arg("check-config")
        .arg(&p)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The closed loop over the real binary: `session --phyphox` asks for an orientation, the
/// simulated phone (following the requests on the session's socket, as `simulate --follow`
/// does) turns there, the fake phone serves its samples, until the targets are met.
#[test]
fn phyphox_session_follows_the_phone_and_converges_within_4_sigma() {
    let dir = common::tempdir();
    let phone = FakePhone::start();
    let sock = dir.path().join("session.sock");
    let out_path = dir.path().join("cal.json");
    let screen = dir.path().join("screen.txt");
    let mut child = std::process::Command::new(BIN)
        .args([
            "session",
            "--phyphox",
            &phone.url(),
            "--poll-interval-s",
            "0.05",
        ])
        .arg("--socket")
        .arg(&sock)
        .arg("--output")
        .arg(&out_path)
        .stdin(std::process::Stdio::null())
        .stdout(std::fs::File::create(&screen).unwrap())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("session");
    let stream = common::eventually("the session socket", Duration::from_secs(10), || {
        std::os::unix::net::UnixStream::connect(&sock).ok()
    });
    let (req_tx, req_rx) = mpsc::channel::<[f64; 3]>();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stream).lines() {
            let Ok(line) = line else { return };
            let v: serde_json::Value = serde_json::from_str(&line).expect("JSON line");
            if v["event"] == "next" {
                let d: Vec<f64> = v["dir"]
                    .as_array()
                    .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
                    .unwrap_or_default();
                if d.len() == 3 && req_tx.send([d[0], d[1], d[2]]).is_err() {
                    return;
                }
            }
        }
    });
    let mut sim = Simulator::new(SimConfig {
        seed: 11,
        script: ScriptSpec::Follow {
            hold_s: 3.0,
            idle_s: 5.0,
        },
        ..SimConfig::default()
    })
    .unwrap();
    let truth = *sim.truth();
    let speed = 8.0;
    let start = Instant::now();
    let mut request: Option<[f64; 3]> = None;
    let code = loop {
        if let Ok(Some(st)) = child.try_wait() {
            break st;
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "no convergence in 120 s"
        );
        while let Ok(r) = req_rx.try_recv() {
            request = Some(r);
        }
        let due_s = start.elapsed().as_secs_f64() * speed;
        let mut batch = Vec::new();
        while let Some(c) = sim.next_chunk() {
            if sim.is_idle() {
                if let Some(up) = request.take() {
                    sim.push_hold(HoldSpec { up, hold_s: 3.0 });
                }
            }
            if let Some(s) = c.sample {
                batch.push((s.t_s, s.raw));
            }
            if c.t_s >= due_s {
                break;
            }
        }
        phone.with(|s| s.samples.extend(batch));
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(code.success(), "session exit {code:?}");
    let est = ParamsDoc::load(&out_path).expect("saved calibration");
    let truth = ParamsDoc::from_params(&truth.params, truth.g, "simulated");
    let cmp = compare(&truth, &est, 4.0).unwrap();
    assert!(cmp.within, "{cmp:?}");
    let text = std::fs::read_to_string(&screen).unwrap();
    assert!(text.contains("NEXT ▶ hold the phone"), "{text}");
    assert!(text.contains("saved:"), "{text}");
    eprintln!(
        "session with a phone: {} poses in {:.1} s",
        est.poses,
        start.elapsed().as_secs_f64()
    );
}

/// An outage of `retries` failed reconnections (each `/config` refused), then the phone is
/// back: every sample arrives once, in order, the ones recorded meanwhile included.
fn outage_of(retries: u64) {
    let phone = FakePhone::start();
    for k in 1..=50 {
        phone.push(k as f64 / 100.0, [0.0, 0.0, 9.8]);
    }
    let mut p = Poller::start(spec(&phone));
    p.wait_frames("the first samples", 50);
    let before = phone.with(|s| {
        s.fail_all = Some(503);
        s.requests
    });
    p.wait("not reachable", |m, _| {
        waiting_with(m, "phone not reachable")
    });
    // Waits on the phone's own count of refused requests, not on a clock.
    let end = Instant::now() + Duration::from_secs(30);
    while phone.with(|s| s.requests) < before + retries {
        assert!(Instant::now() < end, "the poller stopped retrying");
        std::thread::sleep(Duration::from_millis(5));
    }
    for k in 51..=80 {
        phone.push(k as f64 / 100.0, [0.0, 0.0, 9.8]);
    }
    phone.with(|s| s.fail_all = None);
    p.wait_frames("what was recorded meanwhile", 80);
    // One garbled reply (a captive portal's page): asked again in full, nothing repeated.
    phone.with(|s| s.garble_next_get = Some("<html>login</html>".into()));
    for k in 81..=100 {
        phone.push(k as f64 / 100.0, [0.0, 0.0, 9.8]);
    }
    p.wait_frames("after the garbled reply", 100);
    let want = expected(&phone);
    let frames = p.frames.clone();
    let stats = p.stop();
    assert_eq!(frames.len(), want.len(), "{retries} retries: {stats:?}");
    assert_eq!(frames, want, "{retries} retries");
}

#[test]
fn phyphox_an_outage_of_2_and_10_retries_loses_and_repeats_nothing() {
    // The poller's retry waits double from 50 ms to its 100 ms ceiling here: 2 and 10
    // refused reconnections are about 2× and 10× the retry interval.
    outage_of(2);
    outage_of(10);
}

#[test]
fn phyphox_a_redirect_is_not_followed_and_is_named() {
    // The other host a redirect points at, counting what reaches it.
    let other = tiny_http::Server::http("127.0.0.1:0").expect("other host");
    let other_port = other.server_addr().to_ip().expect("ip").port();
    let reached = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let r = reached.clone();
    std::thread::spawn(move || {
        for req in other.incoming_requests() {
            r.fetch_add(1, Ordering::Relaxed);
            let _ = req.respond(tiny_http::Response::from_string("{}"));
        }
    });
    // Something on the phone's address that redirects every request.
    let portal = tiny_http::Server::http("127.0.0.1:0").expect("portal");
    let url = format!("http://{}", portal.server_addr().to_ip().expect("ip"));
    std::thread::spawn(move || {
        for req in portal.incoming_requests() {
            let to = format!("http://127.0.0.1:{other_port}{}", req.url());
            let h = tiny_http::Header::from_bytes(&b"Location"[..], to.as_bytes()).expect("header");
            let _ = req.respond(tiny_http::Response::empty(302).with_header(h));
        }
    });
    let mut s = PhoneSpec::new(&url);
    s.poll_interval = Duration::from_millis(10);
    s.timeout = Duration::from_millis(500);
    s.reconnect_max = Duration::from_millis(100);
    let mut p = Poller::start(s);
    let m = p.wait("the redirect named", |m, _| {
        waiting_with(m, "a redirect to")
    });
    let PhoneMsg::Waiting(text) = m else {
        unreachable!()
    };
    assert!(
        text.contains(&format!("127.0.0.1:{other_port}/config")),
        "{text}"
    );
    assert!(text.contains("not the phone"), "{text}");
    p.stop();
    assert_eq!(
        reached.load(Ordering::Relaxed),
        0,
        "the redirect was not followed"
    );
}

/// The poses of a state file: (mean, n) each.
fn saved_poses(state: &Path) -> Vec<[f64; 3]> {
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(state).expect("state file")).expect("state JSON");
    v["poses"]
        .as_array()
        .expect("poses")
        .iter()
        .map(|p| std::array::from_fn(|k| p["mean"][k].as_f64().expect("mean")))
        .collect()
}

fn log_has(d: &Daemon, what: &str) -> Option<()> {
    d.log_text().contains(what).then_some(())
}

/// The phone leaves the network and the daemon says so: every sample it fetched before is
/// through the core by then (the input's messages arrive in order).
fn drained(phone: &mut FakePhone, client: &mut Client) {
    phone.go_away();
    client.wait("the phone gone", Duration::from_secs(30), |v| {
        is_event(v, "status") && connection(v).contains("phone not reachable")
    });
}

#[test]
fn phyphox_daemon_restart_resumes_after_its_saved_point_and_a_restarted_phone_from_zero() {
    let (samples, _) = simulated(23, 14);
    let total = samples.len() as u64;
    let wait = Duration::from_secs(60);
    // One run over every sample: the poses a restart must reproduce.
    let single = {
        let mut phone = FakePhone::start();
        phone.with(|s| s.samples = samples.clone());
        let dir = common::tempdir();
        let cfg = daemon_config(dir.path(), &phone.url(), "poll_interval_s = 0.05");
        let daemon = Daemon::start(&cfg, &["--fresh"]);
        let mut client = Client::connect(&dir.path().join("events.sock"));
        common::eventually("every sample served", wait, || {
            (phone.with(|s| s.served) >= total).then_some(())
        });
        drained(&mut phone, &mut client);
        assert!(daemon.stop().success());
        saved_poses(&dir.path().join("state.json"))
    };
    assert!(single.len() >= 12, "{} poses in one run", single.len());

    let mut phone = FakePhone::start();
    let dir = common::tempdir();
    let state = dir.path().join("state.json");
    let cfg = daemon_config(dir.path(), &phone.url(), "poll_interval_s = 0.05");
    let mut first = Daemon::start(&cfg, &["--fresh"]);
    let stop = Arc::new(AtomicBool::new(false));
    let feeder = phone::feed_paced(phone.state.clone(), samples.clone(), 10.0, stop.clone());
    common::eventually("five poses saved", wait, || {
        (common::state_poses(&state)? >= 5).then_some(())
    });
    first.signal(libc::SIGKILL);
    common::wait_timeout(&mut first.child, Duration::from_secs(5)).expect("killed");
    let served_before = phone.with(|s| s.served);
    let saved: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&state).expect("state")).expect("state JSON");
    let after_t_s = saved["phone"]["after_t_s"]
        .as_f64()
        .expect("a resume point");
    assert_eq!(saved["phone"]["session"], "0a1b2c", "{}", saved["phone"]);
    let second = Daemon::start(&cfg, &[]);
    let mut client = Client::connect(&dir.path().join("events.sock"));
    feeder.join().expect("feeder");
    // The restart asks for the samples after the saved point only (and the phone's last time
    // once, to check its buffers are the same).
    let after = samples
        .iter()
        .filter(|(t, _)| phone::wire(*t) > after_t_s)
        .count() as u64;
    common::eventually("the samples after the saved point", wait, || {
        (phone.with(|s| s.served) - served_before > after).then_some(())
    });
    common::eventually("the resume in the log", wait, || {
        log_has(&second, &format!("resuming after t = {after_t_s} s"))
    });
    drained(&mut phone, &mut client);
    assert!(second.stop().success());
    assert_eq!(phone.with(|s| s.served) - served_before, after + 1);
    let resumed = saved_poses(&state);
    eprintln!(
        "{} poses in one run, {} after a kill -9 and a restart resumed after t = {after_t_s} s \
         ({after} samples asked for again of {total})",
        single.len(),
        resumed.len()
    );
    // No pose twice: every pose is one of the single run's (the hold cut by the kill may be
    // missing: the restarted detector learns its noise floor again).
    assert!(
        resumed.len() == single.len() || resumed.len() + 1 == single.len(),
        "{} poses after the restart, {} in one run",
        resumed.len(),
        single.len()
    );
    for p in &resumed {
        let near = single
            .iter()
            .map(|s| (0..3).map(|k| (s[k] - p[k]).abs()).fold(0.0, f64::max))
            .fold(f64::INFINITY, f64::min);
        assert!(
            near < 0.05,
            "pose {p:?} is {near} m/s² from any of one run's"
        );
    }

    // The phone's experiment restarted while the daemon was down: read from zero, said.
    let (again, _) = simulated(24, 4);
    phone.come_back();
    phone.restart("9f8e7d");
    phone.with(|s| s.samples = again.clone());
    let served_before = phone.with(|s| s.served);
    let third = Daemon::start(&cfg, &[]);
    common::eventually("the restarted buffers read from zero", wait, || {
        (phone.with(|s| s.served) - served_before > again.len() as u64).then_some(())
    });
    common::eventually("the restart in the log", wait, || {
        log_has(&third, "reading them from the start")
    });
    assert!(third.log_text().contains("session is 9f8e7d, not 0a1b2c"));
    assert!(third.stop().success());
}

/// The daemon's peak resident memory (kB), from `/proc`.
fn peak_rss_kb(d: &Daemon) -> u64 {
    let s = std::fs::read_to_string(format!("/proc/{}/status", d.pid())).unwrap_or_default();
    s.lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

#[test]
fn phyphox_daemon_refuses_a_reply_over_the_cap_and_recovers() {
    let phone = FakePhone::start();
    for k in 1..=50 {
        phone.push(k as f64 / 100.0, [0.0, 0.0, 9.8]);
    }
    let dir = common::tempdir();
    let cfg = daemon_config(
        dir.path(),
        &phone.url(),
        "poll_interval_s = 0.05\nreconnect_max_s = 0.2",
    );
    let daemon = Daemon::start(&cfg, &["--fresh"]);
    let mut client = Client::connect(&dir.path().join("events.sock"));
    let wait = Duration::from_secs(20);
    client.wait("connected", wait, |v| {
        is_event(v, "status") && connection(v).starts_with("connected to phyphox")
    });
    common::eventually("the first samples", wait, || {
        (phone.with(|s| s.served) >= 50).then_some(())
    });
    // A reply of 512 MiB: read up to the cap, refused, retried; memory stays small.
    phone.with(|s| s.huge_get = Some(512 << 20));
    let st = client.wait("the refusal", wait, |v| {
        is_event(v, "status") && connection(v).contains("MiB cap")
    });
    let said = connection(&st);
    assert!(
        said.contains("phone not reachable") && said.contains("over the 4 MiB cap"),
        "{said}"
    );
    let gets = phone.with(|s| s.gets);
    common::eventually("retries", wait, || {
        (phone.with(|s| s.gets) >= gets + 3).then_some(())
    });
    let peak = peak_rss_kb(&daemon);
    assert!(peak < 128 * 1024, "peak resident memory {peak} kB");
    // The phone behaves again: the daemon goes on from its latest sample.
    for k in 51..=80 {
        phone.push(k as f64 / 100.0, [0.0, 0.0, 9.8]);
    }
    phone.with(|s| s.huge_get = None);
    client.wait("reconnected", wait, |v| {
        is_event(v, "status") && connection(v).starts_with("connected to phyphox")
    });
    let served = phone.with(|s| s.served);
    for k in 81..=100 {
        phone.push(k as f64 / 100.0, [0.0, 0.0, 9.8]);
    }
    common::eventually("the samples after the recovery", wait, || {
        (phone.with(|s| s.served) >= served + 20).then_some(())
    });
    assert!(
        daemon.log_text().contains("were skipped"),
        "{}",
        daemon.log_text()
    );
    assert!(daemon.stop().success());
}
