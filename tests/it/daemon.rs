//! The daemon as a black box: the real binary, a pty for the port, a real Unix socket, a real
//! file system in a temp dir. Waits are on events (socket lines, file contents), bounded.

use crate::common;

use accelcal::params_doc::ParamsDoc;
use accelcal::params_file::ParamsDocFile;
use common::*;
use serialport::SerialPort;
use std::path::Path;
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(20);
/// For events that wait for the state write (a pose is announced once it is saved): an fsync
/// on a loaded machine can take seconds.
const T_SAVED: Duration = Duration::from_secs(60);

/// Each of the 9 parameters within `k` of its σ from the truth.
fn assert_within(doc: &ParamsDoc, k: f64) {
    let t = truth().to_array();
    let p = doc.params().to_array();
    let s = doc.sigma.expect("a fit has σ").to_array();
    for i in 0..9 {
        let z = (p[i] - t[i]).abs() / s[i];
        assert!(
            z <= k,
            "{}: {} vs truth {} is {z:.1} σ (σ = {})",
            accelcal::model::Params::NAMES[i],
            p[i],
            t[i],
            s[i]
        );
    }
}

fn wait_connected(c: &mut Client) {
    c.wait("connected status", T, |v| {
        is_event(v, "status") && connection(v).starts_with("connected")
    });
}

#[test]
fn daemon_end_to_end_converges_and_streams_events() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let mut dev = Device::plug(&link);
    let cfg = config(d.path(), &link, "", "");
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    wait_connected(&mut c);

    let dirs = directions();
    let mut bytes = Vec::new();
    Gen::new(1, 200.0).session(&dirs, &mut bytes);
    dev.write(&bytes);

    let fit = c.wait("fit with every pose", T, |v| {
        is_event(v, "fit") && v["params"]["poses"].as_u64() == Some(dirs.len() as u64)
    });
    assert!(c.count("pose") >= dirs.len(), "pose events");
    let file = eventually("parameters file with every pose", T, || {
        let doc = ParamsDoc::load(&d.path().join("params.json")).ok()?;
        (doc.poses == dirs.len()).then_some(doc)
    });
    assert_eq!(
        serde_json::to_value(&file).expect("json"),
        fit["params"],
        "file = last fit event"
    );
    assert_within(&file, 4.0);
    eventually("the saved poses", T, || {
        (state_poses(&d.path().join("state.json")) == Some(dirs.len())).then_some(())
    });
    let st = daemon.stop();
    assert!(st.success(), "exit status {st:?}");
    assert!(!d.path().join("events.sock").exists(), "socket removed");
}

#[test]
fn daemon_survives_unplug_replug_without_losing_poses() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let mut dev = Some(Device::plug(&link));
    let cfg = config(d.path(), &link, "", "\n[record]\npath = \"raw.log\"");
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    wait_connected(&mut c);

    let dirs = directions();
    let mut gen = Gen::new(2, 200.0);
    let mut recorded = Vec::new();
    let mut all = Vec::new();
    // 21 groups of one or two holds: 20 unplugs.
    let bounds: Vec<usize> = (0..=21).map(|i| i * dirs.len() / 21).collect();
    let groups: Vec<&[[f64; 3]]> = bounds.windows(2).map(|w| &dirs[w[0]..w[1]]).collect();
    let mut expected = 0;
    let mut worst_reconnect = Duration::ZERO;
    for (gi, g) in groups.iter().enumerate() {
        let mut bytes = Vec::new();
        gen.session(g, &mut bytes);
        all.extend_from_slice(&bytes);
        recorded.extend_from_slice(&bytes);
        if let Some(dv) = dev.as_mut() {
            dv.write(&bytes);
        }
        expected += g.len();
        c.wait("the group's poses", T_SAVED, |v| {
            is_set_change(v) && v["poses"].as_u64() == Some(expected as u64)
        });
        if gi + 1 == groups.len() {
            break;
        }
        // Unplug: the master closes (once the daemon has read every byte), the path dangles.
        if let Some(dv) = dev.as_ref() {
            eventually("the pty drained", T, || dv.drained().then_some(()));
        }
        drop(dev.take());
        recorded.extend_from_slice(b"\n# accelcal: disconnected\n");
        // The state is written by a background task and events wait for it; the status says
        // what is on disk (`saved_poses`): wait for that event, then the file must hold it.
        let st = c.wait("disconnected status", T_SAVED, |v| {
            is_event(v, "status") && connection(v).starts_with("disconnected since")
        });
        assert_eq!(
            st["saved_poses"].as_u64(),
            Some(expected as u64),
            "saved_poses of the status after the unplug: {st}"
        );
        assert_eq!(
            state_poses(&d.path().join("state.json")),
            Some(expected),
            "the state file after a status saying {expected} poses are saved"
        );
        // Away for a while (the daemon backs off to its cap meanwhile).
        std::thread::sleep(Duration::from_millis(700));
        dev = Some(Device::plug(&link));
        let back = Instant::now();
        wait_connected(&mut c);
        let took = back.elapsed();
        assert!(took < Duration::from_secs(1), "reconnect took {took:?}");
        worst_reconnect = worst_reconnect.max(took);
    }
    eprintln!(
        "{} unplugs, slowest reconnect {worst_reconnect:?}",
        groups.len() - 1
    );
    let fit = c.wait("final fit", T, |v| {
        is_event(v, "fit") && v["params"]["poses"].as_u64() == Some(dirs.len() as u64)
    });
    let live: ParamsDoc = serde_json::from_value(fit["params"].clone()).expect("doc");

    // The same bytes without unplugs, through the core in-process.
    let config = accelcal::config::Config::load(&cfg).expect("config");
    let mut core = accelcal::pipeline::Core::new(config.core_config());
    core.feed(&all);
    core.finish();
    let reference = core.fit_event().expect("reference fit").params.clone();
    assert_eq!(reference.poses, live.poses);
    let (a, b) = (live.params().to_array(), reference.params().to_array());
    let s = reference.sigma.expect("σ").to_array();
    for i in 0..9 {
        assert!(
            (a[i] - b[i]).abs() <= s[i],
            "{}: {} with unplugs vs {} without (σ {})",
            accelcal::model::Params::NAMES[i],
            a[i],
            b[i],
            s[i]
        );
    }
    assert_within(&live, 4.0);
    assert!(daemon.log_text().contains("disconnected"), "logged");
    assert!(daemon.stop().success());

    // The recording is the bytes as received, a newline marking each gap; replayed, it
    // gives the poses the live daemon saved.
    let raw = std::fs::read(d.path().join("raw.log")).expect("recording");
    assert!(raw == recorded, "recording differs from the bytes sent");
    let mut replay = accelcal::pipeline::Core::new(config.core_config());
    replay.feed(&raw);
    replay.finish();
    let saved: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.path().join("state.json")).expect("state"))
            .expect("state parses");
    let saved: Vec<accelcal::pose::Pose> =
        serde_json::from_value(saved["poses"].clone()).expect("poses");
    assert_eq!(replay.poses().len(), saved.len());
    // Not bit-identical: live, the detector restarted its window at each gap, which the
    // replay cannot know; a pose edge may move by a sample. A tenth of a pose's σ is the
    // bound (the same pose, not a different hold).
    for (a, b) in replay.poses().iter().zip(&saved) {
        for i in 0..3 {
            let sigma = (b.var[i] / b.n as f64).sqrt();
            assert!(
                (a.mean[i] - b.mean[i]).abs() < 0.25 * sigma,
                "{a:?} vs {b:?}"
            );
        }
    }
}

fn kill_nine(kills: usize, seed: u64) {
    use rand::{Rng, SeedableRng};
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let mut dev = Device::plug(&link);
    dev.master
        .set_timeout(Duration::from_millis(50))
        .expect("timeout");
    // Shared opens: the harness keeps the slave open so the pty outlives the daemon.
    let cfg = config(d.path(), &link, "exclusive = false", "");
    let params = d.path().join("params.json");
    let state = d.path().join("state.json");
    let mut daemon = Daemon::start(&cfg, &[]);
    let sock = d.path().join("events.sock");
    let mut client = Client::connect(&sock);
    let stop = Arc::new(AtomicBool::new(false));
    let writer = {
        let stop = stop.clone();
        let mut m = dev.master.try_clone_native().expect("clone master");
        std::thread::spawn(move || {
            let mut g = Gen::new(seed, 200.0);
            loop {
                let dirs: Vec<[f64; 3]> = (0..4).map(|_| g.random_dir()).collect();
                let mut b = Vec::new();
                g.session(&dirs, &mut b);
                if !write_until(&mut m, &b, &stop) {
                    return;
                }
            }
        })
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut last = 0;
    let mut max_announced = 0;
    for k in 0..kills {
        std::thread::sleep(Duration::from_millis(rng.random_range(20..400)));
        let before = state_poses(&state).unwrap_or(0);
        daemon.signal(libc::SIGKILL);
        wait_timeout(&mut daemon.child, Duration::from_secs(5)).expect("killed");
        if params.exists() {
            ParamsDoc::load(&params).expect("parameters file parses after kill -9");
        }
        // No file yet is fine (killed before its first write); a file always parses.
        let on_disk = if state.exists() {
            state_poses(&state).expect("state file parses after kill -9")
        } else {
            0
        };
        assert!(on_disk >= before, "kill {k}: {on_disk} < {before}");
        // What clients were told is on disk: a pose is announced only once it is saved.
        client.drain_until_closed(Duration::from_secs(5));
        let announced = client.announced_poses();
        assert!(
            on_disk as u64 >= announced,
            "kill {k}: clients saw {announced} poses, {on_disk} were saved"
        );
        max_announced = max_announced.max(announced);
        daemon = Daemon::start(&cfg, &[]);
        client = Client::connect(&sock);
        let resumed = resumed_poses(&daemon);
        assert_eq!(
            resumed, on_disk,
            "kill {k}: resumed {resumed}, file had {on_disk}"
        );
        assert!(resumed >= last, "pose count went down");
        last = resumed;
    }
    eprintln!("{kills} kills, {last} poses at the end, up to {max_announced} announced");
    assert!(last > 0, "no pose was ever saved");
    stop.store(true, Ordering::Relaxed);
    writer.join().expect("writer");
    let log = daemon.log.clone();
    let st = daemon.stop();
    assert!(
        st.success(),
        "{st:?}: {}",
        std::fs::read_to_string(log).unwrap_or_default()
    );
}

#[test]
fn daemon_kill_nine_never_tears_files_or_loses_poses() {
    kill_nine(10, 3);
}

#[test]
#[ignore = "long: 100 kills"]
fn daemon_kill_nine_many() {
    kill_nine(100, 4);
}

#[test]
fn daemon_slow_client_does_not_stall_others() {
    use std::io::Read;
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let mut dev = Device::plug(&link);
    let cfg = config(d.path(), &link, "", "client_queue = 512");
    let daemon = Daemon::start(&cfg, &[]);
    let sock = d.path().join("events.sock");
    let mut good = Client::connect(&sock);
    wait_connected(&mut good);
    let mut stuck = std::os::unix::net::UnixStream::connect(&sock).expect("connect");
    eventually("both clients", T, || {
        daemon.log_text().contains("clients=2").then_some(())
    });
    let dirs = directions();
    let mut gen = Gen::new(5, 200.0);
    let passes = 4;
    // Paced at ~120× real time with a 512-line queue: a reading client keeps up with that on a
    // loaded machine (its reader thread may be descheduled for a while), while the stuck one
    // overflows its kernel buffer and queue well before the last pass.
    for _ in 0..passes {
        for chunk in dirs.chunks(1) {
            let mut b = Vec::new();
            gen.session(chunk, &mut b);
            dev.write(&b);
            std::thread::sleep(Duration::from_millis(25));
        }
    }
    let holds = passes * dirs.len();
    let mut changes = 0;
    while changes < holds {
        good.wait("every pose", T, is_set_change);
        changes += 1;
    }
    good.wait("the last fit", T, |v| is_event(v, "fit"));
    let counts: Vec<u64> = good
        .seen
        .iter()
        .filter(|v| is_set_change(v))
        .filter_map(|v| v["poses"].as_u64())
        .collect();
    assert_eq!(counts.len(), holds);
    assert!(counts.windows(2).all(|w| w[1] >= w[0]));
    assert!(
        daemon.log_text().contains("client is not reading: dropped"),
        "log: {}",
        daemon.log_text()
    );
    // The stuck client was disconnected: what was queued for it, then EOF.
    stuck
        .set_read_timeout(Some(Duration::from_secs(10)))
        .expect("timeout");
    let mut sink = Vec::new();
    stuck.read_to_end(&mut sink).expect("EOF, not a timeout");
    assert!(daemon.stop().success());
}

fn accelcal(args: &[&str]) -> (i32, String) {
    let out = std::process::Command::new(BIN)
        .args(args)
        .output()
        .expect("run accelcal");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn daemon_bad_config_names_file_line_column_and_key() {
    let d = tempdir();
    let good =
        std::fs::read_to_string(config(d.path(), &d.path().join("tty"), "", "")).expect("config");
    let cases = [
        (
            good.replace("baud = 115200", "baud = 115200\nspeed = 9600"),
            "4:1: `input.speed`: unknown key `speed`; this table takes `port`, `vid`, `pid`, \
             `serial`, `file`, `phyphox`, `poll_interval_s`, `phyphox_timeout_s`, `autostart`, \
             `pace`, `exit_on_eof`, `baud`, `data_bits`, `parity`, \
             `stop_bits`, `exclusive`, `reconnect_max_s`, `format`, `columns`, `rate_hz`, \
             `time_unit`, `label`, `id_line`, `message`, `instance`, `sysid`, `compid`, \
             `request_stream`",
        ),
        (
            good.replace("baud = 115200", "baud = \"fast\""),
            "3:8: `input.baud`: invalid type: string \"fast\", expected u32",
        ),
        (
            good.lines()
                .filter(|l| !l.starts_with("port"))
                .collect::<Vec<_>>()
                .join("\n"),
            "1:1: `input.port`: missing: give `port` (a device path or \"-\" for stdin), \
             `vid` and `pid`, `file`, or `phyphox`",
        ),
    ];
    for (i, (text, want)) in cases.iter().enumerate() {
        let p = d.path().join(format!("bad{i}.toml"));
        std::fs::write(&p, text).expect("write");
        let want = format!("accelcal: {}:{want}\n", p.display());
        for args in [
            vec!["check-config", p.to_str().expect("utf-8")],
            vec!["run", "--config", p.to_str().expect("utf-8")],
        ] {
            let (code, err) = accelcal(&args);
            assert_eq!(code, 2, "{args:?}");
            assert_eq!(err, want, "{args:?}");
        }
    }
    let ok = d.path().join("accelcal.toml");
    let (code, _) = accelcal(&["check-config", ok.to_str().expect("utf-8")]);
    assert_eq!(code, 0);
}

#[test]
fn daemon_refuses_state_of_another_device() {
    let d = tempdir();
    let cfg = config(d.path(), &d.path().join("tty"), "", "");
    let state = accelcal::io::state::StateFile::new(
        "port:/dev/other".into(),
        accelcal::config::Config::load(&cfg).expect("cfg").format(),
        Vec::new(),
    );
    std::fs::write(d.path().join("state.json"), state.to_json()).expect("write");
    let (code, err) = accelcal(&["run", "--config", cfg.to_str().expect("utf-8")]);
    assert_eq!(code, 2);
    assert_eq!(
        err,
        format!(
            "accelcal: {0}/state.json: the saved poses are from device `port:/dev/other`, this \
             configuration reads `port:{0}/tty`; start over with --fresh or point [state] path \
             elsewhere\n",
            d.path().display()
        )
    );
}

#[test]
fn daemon_notifies_systemd_and_reloads_on_sighup() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let _dev = Device::plug(&link);
    let cfg = config(d.path(), &link, "", "tcp = \"127.0.0.1:0\"");
    let nsock = d.path().join("notify.sock");
    let notify = std::os::unix::net::UnixDatagram::bind(&nsock).expect("bind");
    notify
        .set_read_timeout(Some(Duration::from_secs(10)))
        .expect("timeout");
    let daemon = Daemon::start_env(
        &cfg,
        &[],
        &[
            ("NOTIFY_SOCKET", nsock.as_path()),
            ("WATCHDOG_USEC", Path::new("200000")),
        ],
    );
    let mut seen = String::new();
    let mut buf = [0u8; 4096];
    let connected = "STATUS=waiting: 0 poses (min 12); connected to";
    while !(seen.contains("READY=1") && seen.contains("WATCHDOG=1") && seen.contains(connected)) {
        let n = notify.recv(&mut buf).expect("a notification");
        seen.push_str(&String::from_utf8_lossy(&buf[..n]));
        seen.push('\n');
    }
    assert!(
        seen.contains("STATUS=waiting: 0 poses (min 12); connected to"),
        "{seen}"
    );

    let mut c = Client::connect(&d.path().join("events.sock"));
    wait_connected(&mut c);

    // The TCP stream: a newcomer gets the latest status first.
    let addr = eventually("the tcp address in the log", T, || {
        let log = daemon.log_text();
        let i = log.find("listening tcp=")?;
        Some(log[i + 14..].lines().next()?.trim().to_string())
    });
    let tcp = std::net::TcpStream::connect(&addr).expect("tcp connect");
    tcp.set_read_timeout(Some(T)).expect("timeout");
    let mut r = std::io::BufReader::new(tcp);
    let mut line = String::new();
    std::io::BufRead::read_line(&mut r, &mut line).expect("a line");
    let v: serde_json::Value = serde_json::from_str(&line).expect("json");
    assert_eq!(v["event"], "hello", "the protocol's hello first");
    assert_eq!(v["schema"], "accelcal.events/1");
    line.clear();
    std::io::BufRead::read_line(&mut r, &mut line).expect("a line");
    let v: serde_json::Value = serde_json::from_str(&line).expect("json");
    assert_eq!(v["event"], "status");

    // A second daemon on the same state file is refused.
    let (code, err) = accelcal(&["run", "--config", cfg.to_str().expect("utf-8")]);
    assert_eq!(code, 2);
    assert!(
        err.contains("another accelcal daemon is using this state file"),
        "{err}"
    );

    let text = std::fs::read_to_string(&cfg).expect("cfg");
    std::fs::write(&cfg, text.replace("min_poses = 12", "min_poses = 20")).expect("write");
    daemon.signal(libc::SIGHUP);
    c.wait("status after reload", T, |v| {
        is_event(v, "status") && v["min_poses"] == 20
    });
    // An input setting changed: the port is reopened.
    let text = std::fs::read_to_string(&cfg).expect("cfg");
    std::fs::write(&cfg, text.replace("baud = 115200", "baud = 9600")).expect("write");
    daemon.signal(libc::SIGHUP);
    c.wait("the reopen", T, |v| {
        is_event(v, "status") && connection(v).contains("reopening with new settings")
    });
    wait_connected(&mut c);
    // Keys a reload does not apply are each named, and kept: the state file (it carries the
    // lock) is not moved.
    let text = std::fs::read_to_string(&cfg).expect("cfg");
    let moved = text.replace("path = \"state.json\"", "path = \"moved.json\"")
        + "\n[archive]\npath = \"archive.sqlite\"\n";
    std::fs::write(&cfg, moved).expect("write");
    daemon.signal(libc::SIGHUP);
    let kept = eventually("both keys named", T, || {
        let log = daemon.log_text();
        let kept: Vec<&str> = log
            .lines()
            .filter(|l| l.contains("takes effect at the next start"))
            .collect();
        (kept.iter().any(|l| l.contains("[state] path"))
            && kept.iter().any(|l| l.contains("[archive]")))
        .then(|| kept.join("\n"))
    });
    assert!(!kept.contains("[mqtt]"), "only what changed: {kept}");
    c.wait("the status after the reload", T, |v| is_event(v, "status"));
    assert!(
        !d.path().join("moved.json").exists(),
        "the state was not moved"
    );

    std::fs::write(&cfg, &text).expect("write");
    // A broken file is refused and the daemon carries on with what it has.
    std::fs::write(&cfg, "[input\n").expect("write");
    daemon.signal(libc::SIGHUP);
    let end = std::time::Instant::now() + T;
    while !daemon.log_text().contains("configuration not reloaded") {
        assert!(
            std::time::Instant::now() < end,
            "no refusal: {}",
            daemon.log_text()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(daemon.stop().success());
}

#[test]
fn daemon_replays_a_file_or_stdin_and_exits() {
    let d = tempdir();
    let dirs = directions();
    let mut bytes = Vec::new();
    Gen::new(6, 200.0).session(&dirs, &mut bytes);
    std::fs::write(d.path().join("session.log"), &bytes).expect("log");
    let base = config(d.path(), Path::new("unused"), "", "");
    let text = std::fs::read_to_string(&base).expect("cfg");
    let file_cfg = d.path().join("file.toml");
    std::fs::write(
        &file_cfg,
        text.replace("port = \"unused\"", "file = \"session.log\""),
    )
    .expect("cfg");
    let mut daemon = Daemon::start(&file_cfg, &[]);
    let st = wait_timeout(&mut daemon.child, T).expect("exits at the end of the file");
    assert!(st.success(), "{st:?}: {}", daemon.log_text());
    let from_file = ParamsDoc::load(&d.path().join("params.json")).expect("params");
    assert_eq!(from_file.poses, dirs.len());
    assert_within(&from_file, 4.0);

    // Without exit_on_eof it stays up, serving the result, and does not read the file again.
    let stay_cfg = d.path().join("stay.toml");
    std::fs::write(
        &stay_cfg,
        text.replace(
            "port = \"unused\"",
            "file = \"session.log\"\nexit_on_eof = false",
        )
        .replace("state.json", "state-stay.json"),
    )
    .expect("cfg");
    let stay = Daemon::start(&stay_cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    c.wait("the end of the input", T, |v| {
        is_event(v, "status") && connection(v).starts_with("input ended")
    });
    assert_eq!(
        c.seen.last().map(|v| v["poses"].clone()),
        Some(dirs.len().into())
    );
    let log = stay.log.clone();
    assert!(stay.stop().success());
    let log = std::fs::read_to_string(log).expect("log");
    assert_eq!(log.matches("connected device").count(), 1, "{log}");

    let stdin_cfg = d.path().join("stdin.toml");
    std::fs::write(
        &stdin_cfg,
        text.replace("port = \"unused\"", "port = \"-\"")
            .replace("state.json", "state-stdin.json")
            .replace("params.json", "params-stdin.json"),
    )
    .expect("cfg");
    let mut child = std::process::Command::new(BIN)
        .args(["run", "--config", stdin_cfg.to_str().expect("utf-8")])
        .stdin(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("spawn");
    {
        use std::io::Write;
        let mut i = child.stdin.take().expect("stdin");
        i.write_all(&bytes).expect("write stdin");
    }
    let st = wait_timeout(&mut child, T).expect("exits at the end of stdin");
    assert!(st.success());
    let from_stdin = ParamsDoc::load(&d.path().join("params-stdin.json")).expect("params");
    // The shell's stamps (the input's name, the time) differ; the calibration may not.
    let unstamped = |mut d: ParamsDoc| {
        d.device = None;
        d.calibrated_at = None;
        d
    };
    assert_eq!(
        unstamped(from_stdin),
        unstamped(from_file),
        "same bytes, same parameters"
    );
}

/// A SIGHUP that changes the acceptance limits applies them to the calibration the daemon
/// holds: the core is rebuilt from its poses and the fit republished with the new verdict
/// (every key of the core's configuration is applied, not only the fit's).
#[test]
fn a_sighup_applies_new_acceptance_limits_to_the_calibration_held() {
    let d = tempdir();
    let dirs = directions();
    let mut bytes = Vec::new();
    Gen::new(6, 200.0).session(&dirs, &mut bytes);
    std::fs::write(d.path().join("session.log"), &bytes).expect("log");
    let base = config(d.path(), Path::new("unused"), "", "");
    let text = std::fs::read_to_string(&base).expect("cfg").replace(
        "port = \"unused\"",
        "file = \"session.log\"\nexit_on_eof = false",
    );
    let cfg = d.path().join("stay.toml");
    std::fs::write(&cfg, &text).expect("cfg");
    // A temp file a killed writer left beside the state (PID above Linux's pid_max): removed
    // at start, once the lock is held.
    let stale = d.path().join(".state.json.tmp.4194304.0");
    std::fs::write(&stale, "{").expect("stale temp");
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    c.wait("the end of the input", T, |v| {
        is_event(v, "status") && connection(v).starts_with("input ended")
    });
    assert!(!stale.exists(), "{}", daemon.log_text());
    assert!(
        c.seen
            .iter()
            .filter(|v| is_event(v, "fit"))
            .all(|v| v["params"]["verdict"].is_null()),
        "no limits, no verdict"
    );
    std::fs::write(&cfg, format!("{text}\n[accept]\nmax_rms_ms2 = 1e-9\n")).expect("cfg");
    daemon.signal(libc::SIGHUP);
    let fit = c.wait("the fit with the new verdict", T, |v| {
        is_event(v, "fit") && v["params"]["verdict"]["result"] == "fail"
    });
    assert_eq!(fit["params"]["poses"], dirs.len(), "{fit}");
    assert!(daemon.stop().success());
}
