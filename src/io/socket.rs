//! The event stream to clients (Unix socket, TCP), as JSON lines.
//!
//! Each client has its own bounded queue and writer task. The pipeline only ever `try_send`s:
//! a client whose queue is full is not reading, and is dropped — waiting for it would stall the
//! calibration and every other client (gpsd does the same). A new client first gets the latest
//! `status` and `fit`, so it does not have to wait for the next pose to know where things stand.

use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tokio::io::{AsyncWrite, AsyncWriteExt};
use tokio::sync::mpsc;
use tokio::task::AbortHandle;

/// A connected client, handed from an accept task to the pipeline.
pub struct Client {
    pub peer: String,
    tx: mpsc::Sender<Arc<str>>,
    writer: AbortHandle,
}

impl Drop for Client {
    fn drop(&mut self) {
        self.writer.abort();
    }
}

/// Spawns the writer task of one connection.
fn client<W: AsyncWrite + Unpin + Send + 'static>(peer: String, mut w: W, queue: usize) -> Client {
    let (tx, mut rx) = mpsc::channel::<Arc<str>>(queue);
    let writer = tokio::spawn(async move {
        while let Some(line) = rx.recv().await {
            if w.write_all(line.as_bytes()).await.is_err() {
                return;
            }
        }
    })
    .abort_handle();
    Client { peer, tx, writer }
}

/// All clients and the lines a newcomer gets first.
#[derive(Default)]
pub struct Hub {
    clients: Vec<Client>,
    latest_status: Option<Arc<str>>,
    latest_fit: Option<Arc<str>>,
}

impl Hub {
    pub fn add(&mut self, c: Client) {
        tracing::info!(peer = %c.peer, clients = self.clients.len() + 1, "client connected");
        for l in [&self.latest_status, &self.latest_fit]
            .into_iter()
            .flatten()
        {
            if c.tx.try_send(l.clone()).is_err() {
                return;
            }
        }
        self.clients.push(c);
    }

    pub fn set_latest_status(&mut self, line: Arc<str>) {
        self.latest_status = Some(line);
    }

    pub fn set_latest_fit(&mut self, line: Arc<str>) {
        self.latest_fit = Some(line);
    }

    /// Queue a line (with its newline) for every client; drop those that cannot take it.
    pub fn broadcast(&mut self, line: &Arc<str>) {
        self.clients.retain(|c| match c.tx.try_send(line.clone()) {
            Ok(()) => true,
            Err(mpsc::error::TrySendError::Full(_)) => {
                tracing::warn!(peer = %c.peer, "client is not reading: dropped");
                false
            }
            Err(mpsc::error::TrySendError::Closed(_)) => {
                tracing::info!(peer = %c.peer, "client disconnected");
                false
            }
        });
    }

    pub fn len(&self) -> usize {
        self.clients.len()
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
/// stream). A stale socket left by a crash is replaced; any other file at the path is not.
pub fn listen_unix(
    path: &Path,
    queue: usize,
    joins: mpsc::UnboundedSender<Client>,
) -> std::io::Result<Listener> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_socket() => std::fs::remove_file(path)?,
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
                    let (_r, w) = s.into_split();
                    if joins.send(client(format!("unix#{n}"), w, queue)).is_err() {
                        return;
                    }
                }
                Err(e) => {
                    tracing::warn!(error = %e, "accept on unix socket");
                    tokio::time::sleep(std::time::Duration::from_millis(100)).await;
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
    queue: usize,
    joins: mpsc::UnboundedSender<Client>,
) -> std::io::Result<Listener> {
    let l = tokio::net::TcpListener::bind(addr).await?;
    let local = l.local_addr().ok().map(|a| a.to_string());
    let accept = tokio::spawn(async move {
        loop {
            match l.accept().await {
                Ok((s, peer)) => {
                    let (_r, w) = s.into_split();
                    if joins.send(client(format!("tcp:{peer}"), w, queue)).is_err() {
                        return;
                    }
                }
                Err(e) => {
                    tracing::warn!(error = %e, "accept on tcp socket");
                    tokio::time::sleep(std::time::Duration::from_millis(100)).await;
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
