//! The outbox's own thread: it writes each new version of a calibration to the outbox (an
//! fsync, never on the core's task) and delivers what the archive has not confirmed, oldest
//! first, retrying with one bounded backoff while the archive is locked, full or missing. A
//! file that is not an archive is set aside and a fresh one started
//! ([`Archive::open_or_set_aside`]). The archive's calls (SQLite with its 5 s busy timeout, or
//! a PostgreSQL server's round trips) run here only, so a locked or unreachable archive costs
//! the pipeline nothing.

use super::{Archive, Location};
use crate::backoff::Backoff;
use crate::publish::outbox::{lock, Entry, Shared, ARCHIVE};
use std::sync::mpsc;
use std::time::Duration;

/// First wait after a failed delivery; doubled per failure up to [`RETRY_MAX`].
pub const RETRY_FIRST: Duration = Duration::from_millis(100);
pub const RETRY_MAX: Duration = Duration::from_secs(10);

enum Msg {
    /// A new version to store in the outbox (then deliver).
    Put(Box<Entry>),
    /// Something new is in the outbox.
    Wake,
    /// Deliver what can be delivered, then end.
    Stop,
}

/// The daemon's handle: every method returns at once.
pub struct OutboxTask {
    tx: mpsc::Sender<Msg>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl OutboxTask {
    /// `archive`: where `[archive]` says, when it is configured.
    pub fn spawn(outbox: Shared, archive: Option<Location>) -> OutboxTask {
        let (tx, rx) = mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("accelcal-outbox".into())
            .spawn(move || run(outbox, archive, rx))
            .ok();
        OutboxTask { tx, thread }
    }

    /// Store `e` (a new document of the open calibration) and deliver it, off this thread.
    pub fn put(&self, e: Entry) {
        let _ = self.tx.send(Msg::Put(Box::new(e)));
    }

    /// The outbox changed (an entry written by the caller).
    pub fn wake(&self) {
        let _ = self.tx.send(Msg::Wake);
    }

    /// Deliver what can be delivered within `wait`, then stop; what is not delivered stays in
    /// the outbox for the next start.
    pub async fn stop(mut self, wait: Duration) {
        let _ = self.tx.send(Msg::Stop);
        let Some(t) = self.thread.take() else { return };
        let joined = tokio::task::spawn_blocking(move || t.join());
        if tokio::time::timeout(wait, joined).await.is_err() {
            tracing::warn!(
                wait_s = wait.as_secs_f64(),
                "outbox: the archive did not take everything in time; the rest is kept for the next start"
            );
        }
    }
}

struct Delivery {
    outbox: Shared,
    path: Option<Location>,
    archive: Option<Archive>,
    backoff: Backoff,
    /// The last attempt failed: retry after `backoff`.
    failing: bool,
}

fn run(outbox: Shared, path: Option<Location>, rx: mpsc::Receiver<Msg>) {
    let mut d = Delivery {
        outbox,
        path,
        archive: None,
        backoff: Backoff::new(RETRY_FIRST, RETRY_MAX),
        failing: false,
    };
    let mut stopping = false;
    while !stopping {
        d.attempt();
        let msg = if d.failing || d.unwritten() {
            match rx.recv_timeout(d.backoff.peek()) {
                Ok(m) => Some(m),
                Err(mpsc::RecvTimeoutError::Timeout) => None,
                Err(mpsc::RecvTimeoutError::Disconnected) => Some(Msg::Stop),
            }
        } else {
            Some(rx.recv().unwrap_or(Msg::Stop))
        };
        // Take everything queued: one delivery round for a burst.
        let mut next = msg;
        while let Some(m) = next {
            match m {
                Msg::Put(e) => d.store(*e),
                Msg::Wake => {}
                Msg::Stop => stopping = true,
            }
            next = rx.try_recv().ok();
        }
    }
    d.attempt();
}

impl Delivery {
    fn store(&mut self, e: Entry) {
        let key = e.key.clone();
        let was = self.unwritten();
        if let Err(err) = lock(&self.outbox).put(e) {
            // A full disk fails every version of the open calibration: said once.
            if !was {
                tracing::error!(key = %key, error = %err, "outbox: not written; kept in memory and retried");
            }
        }
    }

    /// Some entry's last version is in memory only (a failed write here or on the
    /// pipeline's task): written again on every attempt until the disk takes it.
    fn unwritten(&self) -> bool {
        lock(&self.outbox).unwritten() > 0
    }

    fn attempt(&mut self) {
        if lock(&self.outbox).unwritten() > 0 {
            match lock(&self.outbox).retry_writes() {
                Ok(()) => tracing::info!("outbox: written again"),
                Err(e) => tracing::debug!(error = %e, "outbox: still not written"),
            }
        }
        let Some(path) = self.path.clone() else {
            // No archive: only the rewrites wait, longer each time.
            return self.succeeded();
        };
        let pending = lock(&self.outbox).pending(ARCHIVE);
        if pending.is_empty() {
            self.succeeded();
            return;
        }
        if self.archive.is_none() {
            match Archive::connect(&path) {
                Ok((a, note)) => {
                    if let Some(n) = note {
                        tracing::error!("{n}");
                        lock(&self.outbox).note(ARCHIVE, n);
                    }
                    self.archive = Some(a);
                }
                Err(e) => return self.fail(e.to_string()),
            }
        }
        for e in pending {
            let Some(a) = self.archive.as_mut() else {
                return;
            };
            match a.store(&e) {
                Ok(id) => {
                    tracing::info!(id, key = %e.key, version = e.version, closed = e.finished_utc.is_some(), "archive: stored");
                    if let Err(err) = lock(&self.outbox).delivered(&e.key, ARCHIVE, e.version) {
                        tracing::warn!(error = %err, "outbox: confirmation not written (delivered again later; harmless)");
                    }
                }
                Err(err) => {
                    // Reopened on the next attempt: the file may have been replaced or damaged.
                    self.archive = None;
                    return self.fail(err.to_string());
                }
            }
        }
        self.succeeded();
    }

    fn succeeded(&mut self) {
        if self.failing {
            tracing::info!("archive: delivering again");
        }
        self.failing = false;
        if self.unwritten() {
            // The outbox's disk is still full: the next rewrite waits longer.
            self.backoff.next_wait();
        } else {
            self.backoff.reset();
        }
    }

    fn fail(&mut self, why: String) {
        if !self.failing {
            tracing::error!(error = %why, "archive: calibrations not stored yet; kept in the outbox and retried");
        }
        lock(&self.outbox).failed(ARCHIVE, why);
        if self.failing {
            self.backoff.next_wait();
        }
        self.failing = true;
    }
}
