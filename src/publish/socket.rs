//! The event stream to clients (Unix socket, TCP), as JSON lines.
//!
//! Each client has its own queue and writer task. The pipeline never waits for a client: one
//! that is not reading is dropped — waiting for it would stall the calibration and every other
//! client (gpsd does the same). "Not reading" is judged by the socket, not by the queue alone:
//! a client is dropped when `client_queue` lines wait for it *and* its writer has been blocked
//! on a full socket buffer for [`STALL`]. A full queue by itself only means the pipeline
//! produced a burst faster than the writers were scheduled (a fast replay, or the events held
//! until the pose set is saved and then released at once); a client that reads promptly has
//! room in its socket buffer and is never dropped for that. A new client first gets the latest
//! `status` and `fit` (after a `hello` naming the protocol), so it does not have to wait for the
//! next pose to know where things stand.
//!
//! The writer task also watches the read half: a client that closes (EOF, reset) is freed at
//! once, not at the next event — with the device unplugged or held still there may be none for
//! hours, and each forgotten connection would hold a file descriptor. The number of clients is
//! capped below the descriptor limit so that a flood of them can never leave the daemon unable
//! to reopen its port or write its state.
//!
//! The stream is one-way (server → client, `docs/protocol.md`): what a client sends is read
//! only to see its end, and a client that sends more than [`MAX_CLIENT_INPUT`] bytes is closed
//! ([`Admission::closed_for_input`] counts them). Reading and discarding without a bound let
//! one client writing junk as fast as it could keep the daemon's one thread busy.

use super::envelope::{hello_line, HelloInfo};
use crate::io::limit::LogLimit;
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::OnceLock;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::sync::mpsc;
use tokio::task::AbortHandle;

/// File descriptors kept for the daemon itself (port, state and parameter writes, recording,
/// listeners, the runtime) when the client cap is derived from `RLIMIT_NOFILE`.
pub const RESERVED_FDS: usize = 32;

/// How long a client's writer must have been blocked on a full socket buffer (with its queue
/// full too) before the client counts as not reading. A reader descheduled for a moment on a
/// loaded machine is not dropped; one that stopped reading is, a quarter second after its
/// ~200 kB socket buffer and its queue filled.
pub const STALL: Duration = Duration::from_millis(250);

/// Queued lines past which a client is dropped even if its writer is not blocked: a bound on
/// memory, as a multiple of `client_queue` (the writer runs as soon as the pipeline yields,
/// so a reading client's queue never comes near it).
pub const BURST_FACTOR: usize = 64;

/// Bytes a client may send over its connection before it is closed. Nothing a client sends
/// means anything; this leaves room for a person typing into `nc -U` by mistake (or a client
/// library's greeting) and closes a program streaming into the socket after one read or two.
pub const MAX_CLIENT_INPUT: usize = 4096;

/// Milliseconds since a fixed instant, + 1 (0 means "not blocked").
fn now_ms() -> u64 {
    static EPOCH: OnceLock<Instant> = OnceLock::new();
    EPOCH.get_or_init(Instant::now).elapsed().as_millis() as u64 + 1
}

/// What a client's writer tells the hub: how many lines wait for it, and since when it has
/// been blocked in a write (the socket buffer is full), 0 when it is not. A write that does
/// not block completes within one poll of the writer, so the hub, on the same runtime, only
/// ever sees a nonzero `blocked_since_ms` for a write the kernel could not take.
#[derive(Default)]
struct Link {
    queued: AtomicUsize,
    blocked_since_ms: AtomicU64,
}

/// What the accept tasks tell the pipeline.
pub enum HubMsg {
    Join(Client),
    /// The client with this id closed its end (or its writer failed).
    Gone(u64),
}

/// A connected client, handed from an accept task to the pipeline.
pub struct Client {
    pub id: u64,
    pub peer: String,
    tx: mpsc::UnboundedSender<Arc<str>>,
    link: Arc<Link>,
    /// `client_queue` when it connected.
    queue: usize,
    /// Aborted when the client is dropped, unless [`Hub::close`] took it to let the queue drain.
    writer: Option<AbortHandle>,
}

impl Drop for Client {
    fn drop(&mut self) {
        if let Some(w) = self.writer.take() {
            w.abort();
        }
    }
}

/// Shared by every listener of one daemon: the per-client queue length (changed by SIGHUP
/// without rebinding), the number of live connections and their cap.
pub struct Admission {
    queue: AtomicUsize,
    live: AtomicUsize,
    cap: usize,
    next_id: AtomicU64,
    refused_log: Mutex<LogLimit>,
    accept_log: Mutex<LogLimit>,
    /// Clients closed for sending more than [`MAX_CLIENT_INPUT`] bytes, since start.
    closed_for_input: AtomicU64,
    input_log: Mutex<LogLimit>,
}

impl Admission {
    /// `cap` clients at most; `None` derives it from the soft `RLIMIT_NOFILE`.
    pub fn new(queue: usize, cap: Option<usize>) -> Arc<Self> {
        Arc::new(Admission {
            queue: AtomicUsize::new(queue.max(1)),
            live: AtomicUsize::new(0),
            cap: cap.unwrap_or_else(fd_cap).max(1),
            next_id: AtomicU64::new(1),
            refused_log: Mutex::new(LogLimit::new(Duration::from_secs(10))),
            accept_log: Mutex::new(LogLimit::new(Duration::from_secs(10))),
            closed_for_input: AtomicU64::new(0),
            input_log: Mutex::new(LogLimit::new(Duration::from_secs(10))),
        })
    }

    pub fn set_queue(&self, queue: usize) {
        self.queue.store(queue.max(1), Ordering::Relaxed);
    }

    /// Connections whose writer task is running.
    pub fn live(&self) -> usize {
        self.live.load(Ordering::Relaxed)
    }

    pub fn cap(&self) -> usize {
        self.cap
    }

    fn refused(&self, peer: &str) {
        let mut l = self.refused_log.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(held) = l.allow(Instant::now()) {
            tracing::warn!(
                peer,
                clients = self.live(),
                cap = self.cap,
                similar = held,
                "too many clients: connection closed"
            );
        }
    }

    /// Clients closed because they sent more than [`MAX_CLIENT_INPUT`] bytes, since start.
    pub fn closed_for_input(&self) -> u64 {
        self.closed_for_input.load(Ordering::Relaxed)
    }

    fn sent_too_much(&self, peer: &str, bytes: usize) {
        let n = self.closed_for_input.fetch_add(1, Ordering::Relaxed) + 1;
        let mut l = self.input_log.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(held) = l.allow(Instant::now()) {
            tracing::warn!(
                peer,
                bytes,
                total = n,
                similar = held,
                "client sent {bytes} bytes (the event stream is one-way; at most {MAX_CLIENT_INPUT}): connection closed"
            );
        }
    }

    fn accept_failed(&self, kind: &str, e: &std::io::Error) {
        let mut l = self.accept_log.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(held) = l.allow(Instant::now()) {
            tracing::warn!(error = %e, similar = held, "accept on {kind} socket");
        }
    }
}

/// The client cap for the current `RLIMIT_NOFILE`: what is left after [`RESERVED_FDS`].
fn fd_cap() -> usize {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes one struct into the pointer we pass.
    let ok = unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut r) } == 0;
    let soft = if ok { r.rlim_cur as usize } else { 1024 };
    soft.saturating_sub(RESERVED_FDS).clamp(1, 65_536)
}

/// Decrements the live count when a writer task ends, however it ends (abort included), and
/// tells the pipeline.
struct LiveGuard {
    id: u64,
    admission: Arc<Admission>,
    hub: mpsc::UnboundedSender<HubMsg>,
}

impl Drop for LiveGuard {
    fn drop(&mut self) {
        self.admission.live.fetch_sub(1, Ordering::Relaxed);
        let _ = self.hub.send(HubMsg::Gone(self.id));
    }
}

/// Accepts one connection: spawns its writer task, which also reads (and discards) what the
/// client sends so that its EOF or reset is seen at once; past [`MAX_CLIENT_INPUT`] bytes the
/// client is closed.
fn admit<R, W>(
    peer: String,
    mut r: R,
    mut w: W,
    admission: &Arc<Admission>,
    hub: &mpsc::UnboundedSender<HubMsg>,
) -> bool
where
    R: AsyncRead + Unpin + Send + 'static,
    W: AsyncWrite + Unpin + Send + 'static,
{
    if admission.live() >= admission.cap {
        admission.refused(&peer);
        return true;
    }
    admission.live.fetch_add(1, Ordering::Relaxed);
    let id = admission.next_id.fetch_add(1, Ordering::Relaxed);
    let guard = LiveGuard {
        id,
        admission: admission.clone(),
        hub: hub.clone(),
    };
    let queue = admission.queue.load(Ordering::Relaxed);
    let (tx, mut rx) = mpsc::unbounded_channel::<Arc<str>>();
    let link = Arc::new(Link::default());
    let wlink = link.clone();
    let wadmission = admission.clone();
    let wpeer = peer.clone();
    let writer = tokio::spawn(async move {
        let _guard = guard;
        let mut sink = [0u8; 1024];
        let mut received = 0usize;
        loop {
            tokio::select! {
                line = rx.recv() => match line {
                    Some(line) => {
                        wlink.queued.fetch_sub(1, Ordering::Relaxed);
                        wlink.blocked_since_ms.store(now_ms(), Ordering::Relaxed);
                        let ok = w.write_all(line.as_bytes()).await.is_ok();
                        wlink.blocked_since_ms.store(0, Ordering::Relaxed);
                        if !ok {
                            return;
                        }
                    }
                    None => return,
                },
                n = r.read(&mut sink) => match n {
                    Ok(0) | Err(_) => return,
                    Ok(n) => {
                        received += n;
                        if received > MAX_CLIENT_INPUT {
                            wadmission.sent_too_much(&wpeer, received);
                            return;
                        }
                    }
                },
            }
        }
    })
    .abort_handle();
    hub.send(HubMsg::Join(Client {
        id,
        peer,
        tx,
        link,
        queue,
        writer: Some(writer),
    }))
    .is_ok()
}

/// Why a line could not be queued for a client.
enum Refusal {
    /// Its queue is full and its socket has taken nothing for [`STALL`].
    NotReading,
    Closed,
}

impl Client {
    /// Queue a line unless the client is not reading (see [`STALL`]) or gone.
    fn offer(&self, line: Arc<str>) -> Result<(), Refusal> {
        let queued = self.link.queued.load(Ordering::Relaxed);
        if queued >= self.queue {
            let since = self.link.blocked_since_ms.load(Ordering::Relaxed);
            let stalled = since != 0 && now_ms().saturating_sub(since) >= STALL.as_millis() as u64;
            if stalled || queued >= self.queue.saturating_mul(BURST_FACTOR) {
                return Err(Refusal::NotReading);
            }
        }
        self.link.queued.fetch_add(1, Ordering::Relaxed);
        self.tx.send(line).map_err(|_| {
            self.link.queued.fetch_sub(1, Ordering::Relaxed);
            Refusal::Closed
        })
    }
}

/// All clients and the lines a newcomer gets first: a `hello`, then the latest `status` and
/// `fit`. The lines arrive built and numbered ([`super::envelope::Stamper`]); the hub
/// only knows the next number, for the `hello`.
#[derive(Default)]
pub struct Hub {
    clients: Vec<Client>,
    latest_status: Option<Arc<str>>,
    latest_fit: Option<Arc<str>>,
    latest_next: Option<Arc<str>>,
    /// Clients dropped for not reading, since start.
    drops: u64,
    /// The `seq` of the next line (for the `hello`).
    next_seq: u64,
    hello: HelloInfo,
}

impl Hub {
    pub fn handle(&mut self, m: HubMsg) {
        match m {
            HubMsg::Join(c) => self.add(c),
            HubMsg::Gone(id) => self.remove(id),
        }
    }

    pub fn add(&mut self, c: Client) {
        if c.tx.is_closed() {
            // Gone before it was handed over.
            return;
        }
        let clients = self.clients.len() + 1;
        tracing::info!(peer = %c.peer, clients, "client connected");
        let mut hello = hello_line(
            &self.hello,
            clients,
            self.next_seq.max(1),
            SystemTime::now(),
        );
        hello.push('\n');
        if c.offer(hello.into()).is_err() {
            return;
        }
        for l in [&self.latest_status, &self.latest_fit, &self.latest_next]
            .into_iter()
            .flatten()
        {
            if c.offer(l.clone()).is_err() {
                return;
            }
        }
        self.clients.push(c);
    }

    /// What the `hello` of the next connections says (the unit changes on a rig).
    pub fn set_hello(&mut self, info: HelloInfo) {
        self.hello = info;
    }

    /// The `seq` the next line will carry, for the `hello` of the next connections.
    pub fn set_next_seq(&mut self, next: u64) {
        self.next_seq = next;
    }

    fn remove(&mut self, id: u64) {
        if let Some(i) = self.clients.iter().position(|c| c.id == id) {
            let c = self.clients.swap_remove(i);
            tracing::info!(peer = %c.peer, clients = self.clients.len(), "client disconnected");
        }
    }

    pub fn set_latest_status(&mut self, line: Arc<str>) {
        self.latest_status = Some(line);
    }

    pub fn set_latest_fit(&mut self, line: Arc<str>) {
        self.latest_fit = Some(line);
    }

    /// The guided session's current request: a newcomer (a rig, `simulate --follow`) learns
    /// where to turn without waiting for the next change.
    pub fn set_latest_next(&mut self, line: Arc<str>) {
        self.latest_next = Some(line);
    }

    /// Queue a line (with its newline) for every client; drop those that are not reading.
    pub fn broadcast(&mut self, line: &Arc<str>) {
        self.clients.retain(|c| match c.offer(line.clone()) {
            Ok(()) => true,
            Err(Refusal::NotReading) => {
                tracing::warn!(
                    peer = %c.peer,
                    queued = c.link.queued.load(Ordering::Relaxed),
                    "client is not reading: dropped"
                );
                self.drops += 1;
                false
            }
            Err(Refusal::Closed) => {
                tracing::info!(peer = %c.peer, "client disconnected");
                false
            }
        });
    }

    /// Clients dropped for not reading, since start.
    pub fn drops(&self) -> u64 {
        self.drops
    }

    pub fn len(&self) -> usize {
        self.clients.len()
    }

    /// At shutdown: every client gets what is queued for it, then its connection is closed (a
    /// fast replay ends a few milliseconds after its last event; dropping the queues would
    /// lose the whole tail). A client that has not taken it `within` is cut off.
    pub async fn close(&mut self, within: Duration) {
        let writers: Vec<AbortHandle> = self
            .clients
            .iter_mut()
            .filter_map(|c| c.writer.take())
            .collect();
        // Dropping the senders ends each writer once its queue is written.
        self.clients.clear();
        let end = tokio::time::Instant::now() + within;
        while writers.iter().any(|w| !w.is_finished()) && tokio::time::Instant::now() < end {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        for w in writers {
            w.abort();
        }
    }

    pub fn is_empty(&self) -> bool {
        self.clients.is_empty()
    }
}

/// A listening socket; stops accepting (and removes a Unix socket's path) when dropped.
pub struct Listener {
    accept: AbortHandle,
    path: Option<PathBuf>,
    local: Option<String>,
}

impl Listener {
    /// The bound TCP address (port 0 in the config picks a free one).
    pub fn local_addr(&self) -> Option<String> {
        self.local.clone()
    }
}

impl Drop for Listener {
    fn drop(&mut self) {
        self.accept.abort();
        if let Some(p) = &self.path {
            let _ = std::fs::remove_file(p);
        }
    }
}

/// Binds a Unix socket, mode 0660 (the group — e.g. the rig's operators — may read the
/// stream). A socket at the path is probed first: if something accepts a connection there,
/// another daemon serves it and the bind is refused (taking the path over would leave that
/// daemon unreachable, and whichever exits first would remove the other's socket); a socket
/// nobody answers on was left by a crash and is replaced. Any other file is left alone.
pub fn listen_unix(
    path: &Path,
    admission: Arc<Admission>,
    hub: mpsc::UnboundedSender<HubMsg>,
) -> std::io::Result<Listener> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_socket() => {
            if std::os::unix::net::UnixStream::connect(path).is_ok() {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::AddrInUse,
                    format!(
                        "another daemon serves {} (it accepted a connection); stop it or give \
                         this one another [output] socket",
                        path.display()
                    ),
                ));
            }
            std::fs::remove_file(path)?
        }
        Ok(_) => {
            return Err(std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                format!("{} exists and is not a socket", path.display()),
            ))
        }
        Err(_) => {}
    }
    if let Some(d) = path.parent() {
        if !d.as_os_str().is_empty() {
            std::fs::create_dir_all(d)?;
        }
    }
    let l = tokio::net::UnixListener::bind(path)?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o660))?;
    let accept = tokio::spawn(async move {
        let mut n = 0u64;
        loop {
            match l.accept().await {
                Ok((s, _)) => {
                    n += 1;
                    let (r, w) = s.into_split();
                    if !admit(format!("unix#{n}"), r, w, &admission, &hub) {
                        return;
                    }
                }
                Err(e) => {
                    admission.accept_failed("unix", &e);
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            }
        }
    })
    .abort_handle();
    Ok(Listener {
        accept,
        path: Some(path.to_path_buf()),
        local: None,
    })
}

pub async fn listen_tcp(
    addr: &str,
    admission: Arc<Admission>,
    hub: mpsc::UnboundedSender<HubMsg>,
) -> std::io::Result<Listener> {
    let l = tokio::net::TcpListener::bind(addr).await?;
    let local = l.local_addr().ok().map(|a| a.to_string());
    let accept = tokio::spawn(async move {
        loop {
            match l.accept().await {
                Ok((s, peer)) => {
                    let (r, w) = s.into_split();
                    if !admit(format!("tcp:{peer}"), r, w, &admission, &hub) {
                        return;
                    }
                }
                Err(e) => {
                    admission.accept_failed("tcp", &e);
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            }
        }
    })
    .abort_handle();
    Ok(Listener {
        accept,
        path: None,
        local,
    })
}
