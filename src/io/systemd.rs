//! Notifications to systemd (`READY=1`, `WATCHDOG=1`, `STATUS=…`) that never wait.
//!
//! `sd_notify::notify` sends on a blocking datagram socket: when the manager does not read
//! its socket for a while, the queue (`net.unix.max_dgram_qlen`, 10 on this machine) fills
//! and the next watchdog ping blocks the daemon's task — and with it the pipeline. Measured
//! with a notify socket nobody reads: the daemon stopped answering SIGHUP about a second in.
//! This is the same message on the same socket, sent non-blocking: a full queue loses that
//! one notification (the next ping follows within half the watchdog period), never the
//! pipeline.

use std::io::Write;
use std::os::unix::net::UnixDatagram;

/// Sends `states` to `$NOTIFY_SOCKET`, if set. Errors (no manager, a full queue) are
/// returned for the caller to ignore or log; nothing here waits.
pub fn notify(states: &[sd_notify::NotifyState]) -> std::io::Result<()> {
    let Some(path) = std::env::var_os("NOTIFY_SOCKET") else {
        return Ok(());
    };
    let mut msg = Vec::new();
    for s in states {
        writeln!(msg, "{s}")?;
    }
    let sock = UnixDatagram::unbound()?;
    sock.set_nonblocking(true)?;
    sock.connect(&path)?;
    sock.send(&msg).map(drop)
}
