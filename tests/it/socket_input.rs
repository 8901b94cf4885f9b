//! What a client sends on the event socket: the stream is one-way, so a client streaming
//! junk into it is closed after a few kilobytes (and counted in the metrics), while a client
//! that only reads keeps getting every event. The real binary, a pty, a real Unix socket.

use crate::common;

use common::*;
use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(20);

/// GET /metrics over plain TCP.
fn scrape(port: u16) -> String {
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).expect("metrics port");
    s.set_read_timeout(Some(Duration::from_secs(5)))
        .expect("timeout");
    s.write_all(b"GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n")
        .expect("request");
    let mut out = String::new();
    s.read_to_string(&mut out).expect("response");
    out
}

fn metric(body: &str, name: &str) -> Option<f64> {
    body.lines()
        .find_map(|l| l.strip_prefix(name)?.strip_prefix(' ')?.parse().ok())
}

/// Writes junk until the daemon closes the connection (or `limit` bytes went in); returns the
/// bytes written and whether it was closed.
fn junk_until_closed(s: &mut UnixStream, limit: usize) -> (usize, bool) {
    let chunk = vec![b'x'; 64 * 1024];
    let mut sent = 0;
    while sent < limit {
        match s.write(&chunk) {
            Ok(n) => sent += n,
            Err(_) => return (sent, true),
        }
    }
    (sent, false)
}

#[test]
fn a_client_sending_junk_is_closed_and_a_reading_one_keeps_receiving() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let mut dev = Device::plug(&link);
    let port = common::broker::free_port();
    let cfg = config(
        d.path(),
        &link,
        "",
        &format!("\n[metrics]\nlisten = \"127.0.0.1:{port}\"\n"),
    );
    let daemon = Daemon::start(&cfg, &[]);
    let sock = d.path().join("events.sock");
    let mut good = Client::connect(&sock);
    good.wait("connected status", T, |v| {
        is_event(v, "status") && connection(v).starts_with("connected")
    });

    // A few bytes (a person typing into `nc -U`) are read and ignored: the client stays.
    let mut typist = UnixStream::connect(&sock).expect("connect");
    typist.write_all(b"hello?\n").expect("a line");

    // A client streaming junk: closed, long before 256 MiB went in (the kernel's socket
    // buffers take a few hundred kB before the daemon's first read).
    let mut junk = UnixStream::connect(&sock).expect("connect");
    junk.set_write_timeout(Some(T)).expect("timeout");
    let t0 = Instant::now();
    let (sent, closed) = junk_until_closed(&mut junk, 256 << 20);
    eprintln!(
        "junk client: {sent} bytes written, closed {closed} after {:.2} s",
        t0.elapsed().as_secs_f64()
    );
    assert!(
        closed,
        "{sent} bytes of junk taken without closing the client"
    );
    eventually("the log line", T, || {
        daemon
            .log_text()
            .contains("the event stream is one-way")
            .then_some(())
    });

    // The reading client gets every pose of a session streamed after it.
    let mut gen = Gen::new(31, 200.0);
    let mut bytes = Vec::new();
    gen.session(&directions()[..8], &mut bytes);
    dev.write(&bytes);
    let logged = || {
        daemon
            .log_text()
            .lines()
            .filter(|l| l.contains(" pose action=Added") || l.contains(" pose action=Merged"))
            .count()
    };
    eventually("the pty drained", T, || dev.drained().then_some(()));
    let n = eventually("the session's poses in the log", T, || {
        let n = logged();
        (n >= 6).then_some(n)
    });
    while good.seen.iter().filter(|v| is_set_change(v)).count() < n {
        good.wait("the next pose", T, is_set_change);
    }
    let body = eventually("the closed client in the metrics", T, || {
        let b = scrape(port);
        (metric(&b, "accelcal_socket_client_input_closes_total") == Some(1.0)).then_some(b)
    });
    assert_eq!(
        metric(&body, "accelcal_socket_clients"),
        Some(2.0),
        "the reader and the typist stay connected"
    );
    assert!(daemon.stop().success());
}
