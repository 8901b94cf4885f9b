//! `/metrics` over HTTP/1.1 on a TCP listener, and the textfile writer. One request per
//! connection, answered and closed: a scraper every 15 s needs nothing more, and a client
//! that sends nothing is cut off after [`REQUEST_TIMEOUT`].

use super::Shared;
use crate::atomic_file::Persisted;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

pub const REQUEST_TIMEOUT: Duration = Duration::from_secs(5);
/// Connections answered at once. A scraper holds one for milliseconds; more than this are a
/// flood (or a port scan holding sockets open), and each would cost the daemon a descriptor
/// for up to [`REQUEST_TIMEOUT`]: beyond it a connection is closed at once, unanswered.
pub const MAX_CONNECTIONS: usize = 32;
const MAX_REQUEST_BYTES: usize = 8192;
const CONTENT_TYPE: &str = "text/plain; version=0.0.4; charset=utf-8";

/// The listener's task; ends when the handle is dropped (aborted).
pub struct Server {
    pub addr: std::net::SocketAddr,
    task: tokio::task::JoinHandle<()>,
}

impl Drop for Server {
    fn drop(&mut self) {
        self.task.abort();
    }
}

pub async fn listen(addr: &str, m: Shared) -> std::io::Result<Server> {
    let l = TcpListener::bind(addr).await?;
    let addr = l.local_addr()?;
    let slots = std::sync::Arc::new(tokio::sync::Semaphore::new(MAX_CONNECTIONS));
    let task = tokio::spawn(async move {
        loop {
            let Ok((s, _)) = l.accept().await else {
                tokio::time::sleep(Duration::from_millis(100)).await;
                continue;
            };
            let Ok(slot) = slots.clone().try_acquire_owned() else {
                drop(s);
                continue;
            };
            let m = m.clone();
            tokio::spawn(async move {
                let _ = tokio::time::timeout(REQUEST_TIMEOUT, answer(s, m)).await;
                drop(slot);
            });
        }
    });
    Ok(Server { addr, task })
}

async fn answer(mut s: TcpStream, m: Shared) -> std::io::Result<()> {
    let mut buf = Vec::with_capacity(512);
    let mut chunk = [0u8; 1024];
    while !buf.windows(4).any(|w| w == b"\r\n\r\n") && !buf.windows(2).any(|w| w == b"\n\n") {
        let n = s.read(&mut chunk).await?;
        if n == 0 {
            return Ok(());
        }
        buf.extend_from_slice(&chunk[..n]);
        if buf.len() > MAX_REQUEST_BYTES {
            return respond(
                &mut s,
                "431 Request Header Fields Too Large",
                "text/plain",
                "",
            )
            .await;
        }
    }
    let line = String::from_utf8_lossy(buf.split(|b| *b == b'\n').next().unwrap_or(b""))
        .trim()
        .to_string();
    let mut parts = line.split_whitespace();
    let (method, path) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""));
    let path = path.split('?').next().unwrap_or("");
    match (method, path) {
        ("GET", "/metrics") => respond(&mut s, "200 OK", CONTENT_TYPE, &m.render()).await,
        ("HEAD", "/metrics") => respond(&mut s, "200 OK", CONTENT_TYPE, "").await,
        ("GET" | "HEAD", _) => {
            respond(&mut s, "404 Not Found", "text/plain", "see /metrics\n").await
        }
        _ => respond(&mut s, "405 Method Not Allowed", "text/plain", "").await,
    }
}

async fn respond(s: &mut TcpStream, status: &str, ctype: &str, body: &str) -> std::io::Result<()> {
    let head = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    );
    s.write_all(head.as_bytes()).await?;
    s.write_all(body.as_bytes()).await?;
    s.shutdown().await
}

/// Writes the metrics to `w` every `every`, and once more at [`Textfile::flush`].
pub struct Textfile {
    writer: Persisted,
    m: Shared,
    task: tokio::task::JoinHandle<()>,
}

impl Textfile {
    pub fn start(path: std::path::PathBuf, every: Duration, m: Shared) -> Textfile {
        let writer = Persisted::new(path, 0o644);
        let w = writer.clone();
        let m2 = m.clone();
        let task = tokio::spawn(async move {
            let mut i = tokio::time::interval(every);
            i.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                i.tick().await;
                w.set(m2.render().into_bytes());
            }
        });
        Textfile { writer, m, task }
    }

    pub fn path(&self) -> &std::path::Path {
        self.writer.path()
    }

    /// The final values, on disk (shutdown).
    pub async fn flush(&self) -> std::io::Result<()> {
        self.writer.set(self.m.render().into_bytes());
        self.writer.flush().await
    }
}

impl Drop for Textfile {
    fn drop(&mut self) {
        self.task.abort();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Idle connections beyond the cap are closed at once; once the flood goes, a scrape is
    /// answered. Real sockets on loopback.
    #[tokio::test]
    async fn a_flood_of_idle_connections_is_capped_and_scrapes_resume() {
        let m: Shared = std::sync::Arc::new(super::super::Metrics::new());
        let server = listen("127.0.0.1:0", m).await.expect("listen");
        let mut idle = Vec::new();
        for _ in 0..MAX_CONNECTIONS {
            idle.push(TcpStream::connect(server.addr).await.expect("connect"));
        }
        // Let the server take them all before the one over the cap.
        tokio::time::sleep(Duration::from_millis(200)).await;
        let mut over = TcpStream::connect(server.addr).await.expect("connect");
        let mut b = [0u8; 16];
        let n = tokio::time::timeout(Duration::from_secs(2), over.read(&mut b))
            .await
            .expect("closed at once, not after the request timeout");
        assert!(matches!(n, Ok(0) | Err(_)), "closed unanswered: {n:?}");
        drop(idle);
        let mut ok = None;
        for _ in 0..50 {
            let mut s = TcpStream::connect(server.addr).await.expect("connect");
            s.write_all(b"GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n")
                .await
                .expect("write");
            let mut reply = Vec::new();
            let _ = s.read_to_end(&mut reply).await;
            if reply.starts_with(b"HTTP/1.1 200") {
                ok = Some(reply);
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        assert!(ok.is_some(), "a scrape is answered once the flood is gone");
    }
}
