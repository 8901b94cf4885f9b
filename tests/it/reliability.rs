//! What a hostile tester does to the daemon — floods of clients, a second daemon, a disk that
//! goes away, a bad SIGHUP, a corrupt state file — over the real binary, a pty, real Unix
//! sockets and real files. Each test fails on a daemon without the behaviour it names.

use crate::common;

use common::*;
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

const T: Duration = Duration::from_secs(20);

fn open_fds(pid: i32) -> usize {
    std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map(|d| d.count())
        .unwrap_or(0)
}

fn rss_kib(pid: i32) -> u64 {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    s.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .unwrap_or(0)
}

fn wait_connected(c: &mut Client) {
    c.wait("connected status", T, |v| {
        is_event(v, "status") && connection(v).starts_with("connected")
    });
}

fn run_once(cfg: &Path) -> (i32, String) {
    let out = Command::new(BIN)
        .args(["run", "--config", cfg.to_str().expect("utf-8")])
        .stdin(Stdio::null())
        .output()
        .expect("run accelcal");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The daemon with a soft and hard `RLIMIT_NOFILE` of `n` (what `ulimit -n` sets).
fn start_with_fd_limit(cfg: &Path, n: u64) -> Daemon {
    use std::os::unix::process::CommandExt;
    let log = cfg.with_extension("lowfd.log");
    let f = std::fs::File::create(&log).expect("log");
    let mut cmd = Command::new(BIN);
    cmd.arg("run")
        .arg("--config")
        .arg(cfg)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(f);
    // SAFETY: setrlimit is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            let r = libc::rlimit {
                rlim_cur: n,
                rlim_max: n,
            };
            if libc::setrlimit(libc::RLIMIT_NOFILE, &r) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    Daemon {
        child: cmd.spawn().expect("spawn"),
        log,
    }
}

#[test]
fn reliab_clients_that_hang_up_are_freed_while_no_events_flow() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    // Plugged in and silent: no frame, no event, for the whole storm.
    let _dev = Device::plug(&link);
    let cfg = config(d.path(), &link, "", "");
    let daemon = Daemon::start(&cfg, &[]);
    let sock = d.path().join("events.sock");
    let mut c = Client::connect(&sock);
    wait_connected(&mut c);
    let pid = daemon.pid();
    // Warm-up: the first connections grow the runtime's and allocator's pools. Each now gets a
    // `hello` line written before its EOF is seen, so a writer lives a little longer and the
    // pools' high-water mark comes later (measured by hand: +224 KiB over the first 3000 after
    // 300, then about +20 KiB per further 3000).
    for _ in 0..1500 {
        drop(UnixStream::connect(&sock).expect("connect"));
    }
    let settled = |base: usize| {
        eventually("client fds released", T, || {
            (open_fds(pid) <= base + 2).then_some(())
        })
    };
    let fds0 = open_fds(pid);
    let rss0 = rss_kib(pid);
    for _ in 0..3000 {
        drop(UnixStream::connect(&sock).expect("connect"));
    }
    settled(fds0);
    let (fds1, rss1) = (open_fds(pid), rss_kib(pid));
    eprintln!("3000 connect/drop: fds {fds0} -> {fds1}, RSS {rss0} -> {rss1} KiB");
    assert!(
        rss1 <= rss0 + 512,
        "RSS grew {rss0} -> {rss1} KiB over 3000 closed clients"
    );
    // The daemon is still serving: a newcomer gets the latest status.
    let mut late = Client::connect(&sock);
    late.wait("the latest status", T, |v| is_event(v, "status"));
    assert!(daemon.stop().success());
}

/// A client that reads promptly is never dropped, however the pipeline batches its events. A
/// stream pushed as fast as the daemon reads makes bursts far longer than a 16-line queue (the
/// events held while a state write is in flight are released at once); the client must get
/// every pose, and the log must drop nobody. `daemon_slow_client_does_not_stall_others` holds
/// the other side: a client that does not read is still dropped.
#[test]
fn reliab_a_reading_client_is_never_dropped_by_a_burst() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let mut dev = Device::plug(&link);
    let cfg = config(d.path(), &link, "", "client_queue = 16");
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    wait_connected(&mut c);
    let mut gen = Gen::new(23, 100.0);
    let mut bytes = Vec::new();
    for _ in 0..2 {
        gen.session(&directions(), &mut bytes);
    }
    dev.write(&bytes);
    eventually("the pty drained", T, || dev.drained().then_some(()));
    drop(dev);
    c.wait("the disconnected status", T, |v| {
        is_event(v, "status") && connection(v).starts_with("disconnected")
    });
    let log = daemon.log_text();
    let logged = log
        .lines()
        .filter(|l| l.contains(" pose action=Added") || l.contains(" pose action=Merged"))
        .count();
    let seen = c.seen.iter().filter(|v| is_set_change(v)).count();
    eprintln!(
        "{} bytes pushed; {logged} pose set changes logged, {seen} seen by the client",
        bytes.len()
    );
    assert!(
        !log.contains("client is not reading"),
        "a reading client was dropped: {}",
        log.lines()
            .filter(|l| l.contains("not reading"))
            .collect::<Vec<_>>()
            .join("\n")
    );
    assert!(logged >= directions().len(), "{logged} pose set changes");
    assert_eq!(seen, logged, "the client missed pose events");
    assert!(daemon.stop().success());
}

#[test]
fn reliab_low_fd_limit_keeps_capturing_and_recovers() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let mut dev = Some(Device::plug(&link));
    let cfg = config(d.path(), &link, "", "");
    let daemon = start_with_fd_limit(&cfg, 64);
    let sock = d.path().join("events.sock");
    let mut c = Client::connect(&sock);
    wait_connected(&mut c);
    // More clients than descriptors: those beyond the cap are closed at once.
    let flood: Vec<UnixStream> = (0..100)
        .map(|_| UnixStream::connect(&sock).expect("connect"))
        .collect();
    eventually("the cap in the log", T, || {
        daemon
            .log_text()
            .contains("too many clients: connection closed")
            .then_some(())
    });
    let dirs = directions();
    let mut gen = Gen::new(11, 200.0);
    let mut bytes = Vec::new();
    gen.session(&dirs[..6], &mut bytes);
    dev.as_mut().expect("dev").write(&bytes);
    c.wait("poses while flooded", T, |v| {
        is_set_change(v) && v["poses"].as_u64() == Some(6)
    });
    // Unplug and replug with the flood still connected: the port must reopen.
    {
        let dv = dev.as_ref().expect("dev");
        eventually("the pty drained", T, || dv.drained().then_some(()));
    }
    drop(dev.take());
    c.wait("disconnected", T, |v| {
        is_event(v, "status") && connection(v).starts_with("disconnected")
    });
    dev = Some(Device::plug(&link));
    wait_connected(&mut c);
    let mut bytes = Vec::new();
    gen.session(&dirs[6..10], &mut bytes);
    dev.as_mut().expect("dev").write(&bytes);
    c.wait("poses after the replug", T, |v| {
        is_set_change(v) && v["poses"].as_u64() == Some(10)
    });
    drop(flood);
    // Room again: a new client is served.
    let mut late = Client::connect(&sock);
    late.wait("status for a new client", T, |v| {
        is_event(v, "status") && v["poses"] == 10
    });
    assert!(
        !daemon.log_text().contains("Too many open files"),
        "{}",
        daemon.log_text()
    );
    assert!(daemon.stop().success());
}

#[test]
fn reliab_a_live_socket_is_never_taken_over() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let _dev = Device::plug(&link);
    let cfg = config(d.path(), &link, "exclusive = false", "");
    let mut first = Daemon::start(&cfg, &[]);
    let sock = d.path().join("events.sock");
    let mut c = Client::connect(&sock);
    wait_connected(&mut c);
    // Another instance, own state file, same socket.
    let text = std::fs::read_to_string(&cfg).expect("cfg");
    let other = d.path().join("other.toml");
    std::fs::write(
        &other,
        text.replace("state.json", "other-state.json")
            .replace("params.json", "other-params.json"),
    )
    .expect("cfg");
    let (code, err) = run_once(&other);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains(&format!("another daemon serves {}", sock.display())),
        "{err}"
    );
    // The first one still answers on its path.
    let mut again = Client::connect(&sock);
    again.wait("status from the first daemon", T, |v| is_event(v, "status"));
    // A socket left by a crash is replaced.
    first.signal(libc::SIGKILL);
    wait_timeout(&mut first.child, T).expect("killed");
    assert!(sock.exists(), "kill -9 leaves the socket file");
    let second = Daemon::start(&other, &[]);
    let mut c2 = Client::connect(&sock);
    c2.wait("status from the second daemon", T, |v| {
        is_event(v, "status")
    });
    assert!(second.stop().success());
}

/// The state directory replaced by a file: every write fails (ENOTDIR), even for root.
fn break_dir(dir: &Path) {
    std::fs::rename(dir, dir.with_extension("gone")).expect("move dir");
    std::fs::write(dir, b"not a directory").expect("file");
}

#[test]
fn reliab_unsaved_state_is_in_the_status_and_the_exit_code() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let mut dev = Device::plug(&link);
    let cfg = config(d.path(), &link, "", "");
    let text = std::fs::read_to_string(&cfg).expect("cfg");
    std::fs::write(&cfg, text.replace("\"state.json\"", "\"var/state.json\"")).expect("cfg");
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    wait_connected(&mut c);
    let dirs = directions();
    let mut gen = Gen::new(12, 200.0);
    let mut bytes = Vec::new();
    gen.session(&dirs[..3], &mut bytes);
    dev.write(&bytes);
    let st = c.wait("3 poses saved", T, |v| {
        is_event(v, "status") && v["poses"] == 3 && v["saved_poses"] == 3
    });
    assert!(st.get("problems").is_none(), "{st}");
    break_dir(&d.path().join("var"));
    let mut bytes = Vec::new();
    gen.session(&dirs[3..5], &mut bytes);
    dev.write(&bytes);
    let st = c.wait("the failure in the status", T, |v| {
        is_event(v, "status") && v["poses"] == 5 && v["problems"].is_array()
    });
    assert_eq!(st["saved_poses"], 3, "{st}");
    assert!(
        st["problems"][0]
            .as_str()
            .is_some_and(|p| p.starts_with("state not saved")),
        "{st}"
    );
    let mut daemon = daemon;
    daemon.signal(libc::SIGTERM);
    let code = wait_timeout(&mut daemon.child, T).expect("stops");
    assert_eq!(code.code(), Some(1), "{}", daemon.log_text());
    assert!(
        daemon.log_text().contains("state not saved"),
        "{}",
        daemon.log_text()
    );
}

#[test]
fn reliab_output_directories_are_checked_at_start() {
    let d = tempdir();
    let link = d.path().join("tty");
    let cfg = config(d.path(), &link, "", "");
    let text = std::fs::read_to_string(&cfg).expect("cfg");
    // A missing directory is created (the daemon owns its outputs)…
    std::fs::write(
        &cfg,
        text.replace("\"params.json\"", "\"out/new/params.json\""),
    )
    .expect("cfg");
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    c.wait("a status", T, |v| is_event(v, "status"));
    assert!(d.path().join("out/new").is_dir());
    assert!(daemon.stop().success());
    // …one that cannot be is a refusal naming it.
    std::fs::write(d.path().join("blocked"), b"a file").expect("file");
    std::fs::write(
        &cfg,
        text.replace("\"params.json\"", "\"blocked/params.json\""),
    )
    .expect("cfg");
    let (code, err) = run_once(&cfg);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains(&format!(
            "{}: cannot create the parameters file directory",
            d.path().join("blocked").display()
        )),
        "{err}"
    );
}

#[test]
fn reliab_sighup_binds_before_it_drops() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let _dev = Device::plug(&link);
    let cfg = config(d.path(), &link, "", "");
    let daemon = Daemon::start(&cfg, &[]);
    let sock = d.path().join("events.sock");
    let mut c = Client::connect(&sock);
    wait_connected(&mut c);
    let text = std::fs::read_to_string(&cfg).expect("cfg");
    // The new path is a regular file: the bind fails, the old socket stays.
    std::fs::write(d.path().join("plain"), b"x").expect("file");
    std::fs::write(&cfg, text.replace("\"events.sock\"", "\"plain\"")).expect("cfg");
    daemon.signal(libc::SIGHUP);
    eventually("the refusal in the log", T, || {
        daemon
            .log_text()
            .contains("SIGHUP: cannot listen; keeping the old listeners")
            .then_some(())
    });
    let mut after = Client::connect(&sock);
    after.wait("status on the old socket", T, |v| is_event(v, "status"));
    // A good new path: served, and the old one removed.
    std::fs::write(&cfg, text.replace("\"events.sock\"", "\"events2.sock\"")).expect("cfg");
    daemon.signal(libc::SIGHUP);
    let new_sock = d.path().join("events2.sock");
    let mut moved = Client::connect(&new_sock);
    moved.wait("status on the new socket", T, |v| is_event(v, "status"));
    eventually("the old socket removed", T, || {
        (!sock.exists()).then_some(())
    });
    assert!(daemon.stop().success());
}

fn write_state(
    path: &Path,
    cfg: &Path,
    format: Option<accelcal::decode::FormatSpec>,
    poses: Vec<accelcal::pose::Pose>,
) {
    let c = accelcal::config::Config::load(cfg).expect("cfg");
    let s = accelcal::io::state::StateFile::new(
        c.source().identity(),
        format.unwrap_or_else(|| c.format()),
        poses,
    );
    std::fs::write(path, s.to_json()).expect("state");
}

#[test]
fn reliab_state_identity_is_what_determines_the_poses() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let _dev = Device::plug(&link);
    let cfg = config(d.path(), &link, "", "");
    // Saved by a configuration without `rate_hz` (unused with a time column).
    let cols = accelcal::decode::Columns::parse("t,x,y,z").expect("cols");
    let old = accelcal::decode::FormatSpec::Text(accelcal::decode::TextSpec::new(cols));
    let pose = accelcal::pose::Pose::from_mean([100.0, 200.0, 16_000.0], [16.0; 3], 500);
    write_state(&d.path().join("state.json"), &cfg, Some(old), vec![pose]);
    let daemon = Daemon::start(&cfg, &[]);
    assert_eq!(resumed_poses(&daemon), 1, "{}", daemon.log_text());
    assert!(daemon.log_text().contains("do not change the poses"));
    assert!(daemon.stop().success());
}

#[test]
fn reliab_corrupt_state_is_set_aside_and_the_daemon_starts() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let _dev = Device::plug(&link);
    let cfg = config(d.path(), &link, "", "");
    let state = d.path().join("state.json");
    let good = accelcal::pose::Pose::from_mean([100.0, 200.0, 16_000.0], [16.0; 3], 500);
    let huge = accelcal::pose::Pose::from_mean([1e308, 0.0, 0.0], [16.0; 3], 500);
    write_state(&state, &cfg, None, vec![good, huge]);
    let whole = std::fs::read(&state).expect("state");
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("empty", Vec::new()),
        ("truncated", whole[..whole.len() / 2].to_vec()),
        ("a pose of mean 1e308", whole.clone()),
    ];
    for (what, bytes) in cases {
        std::fs::write(&state, &bytes).expect("write");
        let daemon = Daemon::start(&cfg, &[]);
        let mut c = Client::connect(&d.path().join("events.sock"));
        let st = c.wait("a status", T, |v| is_event(v, "status"));
        assert_eq!(st["poses"], 0, "{what}");
        let p = st["problems"][0].as_str().unwrap_or("").to_string();
        assert!(p.starts_with("state file set aside as "), "{what}: {st}");
        let aside = p["state file set aside as ".len()..]
            .split(" (")
            .next()
            .expect("path")
            .to_string();
        assert_eq!(std::fs::read(&aside).expect("kept"), bytes, "{what}");
        assert!(daemon.log_text().contains(&aside), "{what}: log names it");
        assert!(daemon.stop().success(), "{what}");
        std::fs::remove_file(&aside).expect("rm");
    }
}

fn session_log(dir: &Path) -> std::path::PathBuf {
    let mut bytes = Vec::new();
    Gen::new(13, 200.0).session(&directions(), &mut bytes);
    let p = dir.join("session.log");
    std::fs::write(&p, bytes).expect("log");
    p
}

#[test]
fn reliab_fit_reads_stdin_like_a_file() {
    use std::io::Write;
    let d = tempdir();
    let log = session_log(d.path());
    let from_file = Command::new(BIN)
        .args(["fit", "--columns", "t,x,y,z"])
        .arg(&log)
        .output()
        .expect("fit FILE");
    assert!(from_file.status.success());
    let mut child = Command::new(BIN)
        .args(["fit", "--columns", "t,x,y,z", "-"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("fit -");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(&std::fs::read(&log).expect("log"))
        .expect("write");
    let out = child.wait_with_output().expect("wait");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Everything but the publication stamps: the shell's clock, and the unit (named after
    // the input: `file:-` for stdin).
    let unstamped = |b: &[u8]| -> String {
        String::from_utf8_lossy(b)
            .lines()
            .filter(|l| !l.starts_with("calibrated_at") && !l.starts_with("device"))
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(
        unstamped(&out.stdout),
        unstamped(&from_file.stdout),
        "same bytes, same result"
    );
}

#[test]
fn reliab_fit_into_a_closed_pipe_ends_quietly() {
    let d = tempdir();
    let log = session_log(d.path());
    let mut child = Command::new(BIN)
        .args(["fit", "--columns", "t,x,y,z"])
        .arg(&log)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("fit");
    // The reader is gone before anything is printed (`| head -0`).
    drop(child.stdout.take());
    let out = child.wait_with_output().expect("wait");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

/// A user created for one test and removed after it.
struct TempUser(String);

impl Drop for TempUser {
    fn drop(&mut self) {
        let _ = Command::new("userdel").arg(&self.0).output();
    }
}

struct TempGroup(String);

impl Drop for TempGroup {
    fn drop(&mut self) {
        let _ = Command::new("groupdel").arg(&self.0).output();
    }
}

fn id_of(args: &[&str]) -> u32 {
    let o = Command::new("id").args(args).output().expect("id");
    String::from_utf8_lossy(&o.stdout)
        .trim()
        .parse()
        .expect("numeric id")
}

fn getent_gid(group: &str) -> u32 {
    let o = Command::new("getent")
        .args(["group", group])
        .output()
        .expect("getent");
    String::from_utf8_lossy(&o.stdout)
        .split(':')
        .nth(2)
        .and_then(|g| g.parse().ok())
        .expect("gid")
}

/// `connect(2)` to `sock` as `uid` with primary group `gid` and supplementary `groups`, in a
/// forked child that drops root first; the errno, 0 on success.
fn connect_as(sock: &Path, uid: u32, gid: u32, groups: &[u32]) -> i32 {
    use std::os::unix::ffi::OsStrExt;
    // Everything the child needs is prepared before the fork: it only makes system calls.
    // SAFETY: zeroed sockaddr_un is a valid value.
    let mut addr: libc::sockaddr_un = unsafe { std::mem::zeroed() };
    addr.sun_family = libc::AF_UNIX as libc::sa_family_t;
    let p = sock.as_os_str().as_bytes();
    assert!(p.len() < addr.sun_path.len(), "socket path too long");
    for (d, s) in addr.sun_path.iter_mut().zip(p) {
        *d = *s as libc::c_char;
    }
    let gs: Vec<libc::gid_t> = groups.to_vec();
    // SAFETY: the child calls only async-signal-safe functions (setgroups, setgid, setuid,
    // socket, connect, _exit) on memory prepared before the fork.
    unsafe {
        let pid = libc::fork();
        assert!(pid >= 0, "fork");
        if pid == 0 {
            let code = if libc::setgroups(gs.len(), gs.as_ptr()) != 0
                || libc::setgid(gid) != 0
                || libc::setuid(uid) != 0
            {
                100
            } else {
                let fd = libc::socket(libc::AF_UNIX, libc::SOCK_STREAM, 0);
                let r = libc::connect(
                    fd,
                    &addr as *const libc::sockaddr_un as *const libc::sockaddr,
                    std::mem::size_of::<libc::sockaddr_un>() as libc::socklen_t,
                );
                if r == 0 {
                    0
                } else {
                    *libc::__errno_location()
                }
            };
            libc::_exit(code);
        }
        let mut st = 0;
        libc::waitpid(pid, &mut st, 0);
        libc::WEXITSTATUS(st)
    }
}

/// The unit's group (`Group=accelcal` from `systemd/accelcal.sysusers`) owns the runtime
/// directory (0750) and the socket (0660): an operator in the group connects, another user
/// does not. Here a setgid directory gives the socket the test group, as systemd's
/// `RuntimeDirectory=` with `Group=` gives it `accelcal`.
#[test]
fn reliab_socket_is_reachable_by_the_group_and_nobody_else() {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!(
            "note: reliab_socket_is_reachable_by_the_group_and_nobody_else needs root \
             (useradd, setuid): skipped"
        );
        return;
    }
    let tag = std::process::id();
    let (grp, inside, outside) = (
        format!("acg{tag}"),
        format!("aci{tag}"),
        format!("aco{tag}"),
    );
    let ok = |c: &mut Command| c.output().map(|o| o.status.success()).unwrap_or(false);
    assert!(ok(Command::new("groupadd").arg(&grp)), "groupadd");
    let _g = TempGroup(grp.clone());
    assert!(
        ok(Command::new("useradd").args(["-M", "-N", "-G", &grp, &inside])),
        "useradd"
    );
    let _u1 = TempUser(inside.clone());
    assert!(
        ok(Command::new("useradd").args(["-M", "-N", &outside])),
        "useradd"
    );
    let _u2 = TempUser(outside.clone());
    let gid = getent_gid(&grp);

    let d = tempdir();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(d.path(), std::fs::Permissions::from_mode(0o755)).expect("chmod");
    let run = d.path().join("run");
    std::fs::create_dir(&run).expect("run dir");
    std::os::unix::fs::chown(&run, Some(0), Some(gid)).expect("chown");
    std::fs::set_permissions(&run, std::fs::Permissions::from_mode(0o2750)).expect("chmod");
    let link = d.path().join("ttyACM0");
    let _dev = Device::plug(&link);
    let cfg = config(d.path(), &link, "exclusive = false", "");
    let text = std::fs::read_to_string(&cfg)
        .expect("config")
        .replace("socket = \"events.sock\"", "socket = \"run/events.sock\"");
    std::fs::write(&cfg, text).expect("config");
    let daemon = Daemon::start(&cfg, &[]);
    let sock = run.join("events.sock");
    let _c = Client::connect(&sock);
    use std::os::unix::fs::MetadataExt;
    let m = std::fs::metadata(&sock).expect("socket");
    assert_eq!(m.mode() & 0o777, 0o660, "socket mode");
    assert_eq!(m.gid(), gid, "socket group");
    let (uin, uout) = (id_of(&["-u", &inside]), id_of(&["-u", &outside]));
    let (gin, gout) = (id_of(&["-g", &inside]), id_of(&["-g", &outside]));
    assert_eq!(
        connect_as(&sock, uin, gin, &[gid]),
        0,
        "an operator in the group connects"
    );
    assert_eq!(
        connect_as(&sock, uout, gout, &[]),
        libc::EACCES,
        "a user outside the group is refused"
    );
    assert!(daemon.stop().success());
}

/// The wrong `format` for the device: bytes arrive, no frame decodes. The status and the log
/// say what the bytes look like; the same for a clock that does not advance.
#[test]
fn reliab_wrong_format_and_frozen_clock_are_named_in_status_and_log() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let mut dev = Device::plug(&link);
    let cfg = config(d.path(), &link, "exclusive = false", "");
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    wait_connected(&mut c);
    let wit = d.path().join("wit.bin");
    let o = Command::new(BIN)
        .args([
            "simulate",
            "--format",
            "witmotion",
            "--poses",
            "2",
            "--fast",
        ])
        .arg("--output")
        .arg(&wit)
        .output()
        .expect("simulate");
    assert!(o.status.success());
    let bytes = std::fs::read(&wit).expect("bytes");
    dev.write(&bytes[..bytes.len().min(20_000)]);
    let s = c.wait("a status with the format hint", T, |v| {
        is_event(v, "status")
            && v["hints"].as_array().is_some_and(|h| {
                h.iter().any(|x| {
                    x.as_str()
                        .unwrap_or("")
                        .contains("bytes look like WitMotion frames; format = \"witmotion\"?")
                })
            })
    });
    assert_eq!(s["poses"], 0);
    eventually("the hint in the log", T, || {
        daemon
            .log_text()
            .contains("bytes look like WitMotion frames")
            .then_some(())
    });
    // Text that decodes, with a stuck clock.
    let mut b = Vec::new();
    for k in 0..200 {
        b.extend(format!("5.000,{}.0,0.1,9.8\n", k % 7).into_bytes());
    }
    dev.write(&b);
    c.wait("a status with the frozen-clock hint", T, |v| {
        is_event(v, "status")
            && v["hints"].as_array().is_some_and(|h| {
                h.iter().any(|x| {
                    x.as_str()
                        .unwrap_or("")
                        .contains("timestamps do not advance")
                })
            })
    });
    assert!(daemon.stop().success());
}

/// Without a time column the rate gives frames their time: a device sending far faster than
/// `rate_hz` is named in the status and the log with the measured rate.
#[test]
fn reliab_frames_far_from_rate_hz_are_named() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let mut dev = Device::plug(&link);
    let cfg = config(d.path(), &link, "exclusive = false", "");
    let text = std::fs::read_to_string(&cfg)
        .expect("config")
        .replace("columns = \"t,x,y,z\"", "columns = \"x,y,z\"");
    std::fs::write(&cfg, text).expect("config");
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    wait_connected(&mut c);
    // About 10 000 lines a second for 5 s of wall time, against rate_hz = 200.
    use serialport::SerialPort;
    dev.master
        .set_timeout(Duration::from_secs(10))
        .expect("timeout");
    let end = std::time::Instant::now() + Duration::from_secs(5);
    let mut k = 0u64;
    while std::time::Instant::now() < end {
        std::thread::sleep(Duration::from_millis(10));
        let mut b = Vec::new();
        for _ in 0..100 {
            k += 1;
            b.extend(format!("0.{},0.2,9.8\n", k % 9).into_bytes());
        }
        dev.write(&b);
    }
    c.wait("a status with the rate hint", T, |v| {
        is_event(v, "status")
            && v["hints"].as_array().is_some_and(|h| {
                h.iter().any(|x| {
                    x.as_str()
                        .unwrap_or("")
                        .contains("but rate_hz = 200 gives them their time")
                })
            })
    });
    assert!(daemon.log_text().contains("frames arrive at"));
    assert!(daemon.stop().success());
}
