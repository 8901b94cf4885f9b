//! `accelcal session`: a person (or a rig) is walked through a calibration.
//!
//! A thin shell over [`Core`]: the core decides what a pose is, when the fit is good enough and
//! which orientation would help most; the session only moves bytes in (a reader thread that
//! survives unplugs), keys in (`q`), and words, pictures and JSON lines out. Everything said is
//! rendered by the pure functions of [`view`]; this module only decides when.
//!
//! The fixed-prompt calibrations of flight stacks are criticised for looking stuck while they
//! wait for stillness, failing a whole run on one bad pose without saying why, a fixed order,
//! claiming success when nothing was saved, and taking too long. Hence: live still/hold state
//! with a progress bar, per-pose verdicts (merged, discarded and why), the next orientation
//! chosen by what it would do for the σ targets (`fit::design_order`, `fit::expected_gain`), a
//! save that is re-read before it is reported, and an end as soon as the targets are met.

pub mod drawing;
pub mod phone;
pub mod view;

use crate::params_doc::ParamsDoc;
use crate::params_file::ParamsDocFile;
use crate::pipeline::{CalState, Core, CoreConfig, Event, PoseAction, Suggestion};
use anyhow::Context;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::{BufRead, Read, Write};
use std::os::unix::fs::FileTypeExt;
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::mpsc::{self, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use view::Live;

/// How the person sees the session.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Display {
    /// A terminal: progress bar and live state.
    Tty,
    /// A pipe or a log: one plain line per state change, no escape codes.
    Plain,
    /// `--json`: only protocol lines on stdout.
    Json,
}

#[derive(Debug, Clone)]
pub struct SessionOptions {
    pub port: PathBuf,
    pub baud: u32,
    pub output: PathBuf,
    pub socket: Option<PathBuf>,
    pub display: Display,
    /// A phone running phyphox instead of `port`.
    pub phyphox: Option<crate::io::phyphox::PhoneSpec>,
}

/// What the reader and keyboard threads tell the loop.
#[derive(Debug)]
pub enum Input {
    Data(Vec<u8>),
    /// Samples with their own time (a phone).
    Frames(Vec<crate::frame::Frame>),
    /// The port (re)opened.
    Connected,
    /// The port broke or cannot be opened; `was_connected` tells an unplug from a device that
    /// is not there yet.
    Disconnected {
        reason: String,
        was_connected: bool,
    },
    /// End of a file input: the session cannot get more poses.
    Eof,
    Quit(String),
}

/// Longest wait between attempts to reopen a port: a replugged device is back within 1 s.
const MAX_BACKOFF: Duration = Duration::from_secs(1);

enum Source {
    Tty(serialport::TTYPort),
    File(std::fs::File),
}

fn open_source(path: &Path, baud: u32) -> std::io::Result<Source> {
    let meta = std::fs::metadata(path)?;
    if meta.file_type().is_char_device() {
        serialport::new(path.to_string_lossy(), baud)
            .timeout(Duration::from_millis(100))
            .open_native()
            .map(Source::Tty)
            .map_err(|e| std::io::Error::other(e.to_string()))
    } else {
        std::fs::File::open(path).map(Source::File)
    }
}

/// Read the port forever: a tty that breaks (EOF, EIO — an unplug) is reopened with a backoff
/// of at most [`MAX_BACKOFF`]; a regular file or FIFO ends with [`Input::Eof`].
fn spawn_reader(path: PathBuf, baud: u32, tx: Sender<Input>) -> std::io::Result<()> {
    std::thread::Builder::new()
        .name("accelcal-session-port".into())
        .spawn(move || {
            let mut backoff = Duration::from_millis(50);
            let mut was_connected = false;
            let mut told = false;
            let mut buf = vec![0u8; 16 * 1024];
            loop {
                match open_source(&path, baud) {
                    Ok(Source::File(mut f)) => {
                        loop {
                            match f.read(&mut buf) {
                                Ok(0) => break,
                                Ok(n) => {
                                    if tx.send(Input::Data(buf[..n].to_vec())).is_err() {
                                        return;
                                    }
                                }
                                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                                Err(e) => {
                                    let _ = tx.send(Input::Quit(format!(
                                        "reading {}: {e}",
                                        path.display()
                                    )));
                                    return;
                                }
                            }
                        }
                        let _ = tx.send(Input::Eof);
                        return;
                    }
                    Ok(Source::Tty(mut p)) => {
                        if tx.send(Input::Connected).is_err() {
                            return;
                        }
                        was_connected = true;
                        backoff = Duration::from_millis(50);
                        let reason = loop {
                            match p.read(&mut buf) {
                                Ok(0) => break "end of file on the port".to_string(),
                                Ok(n) => {
                                    if tx.send(Input::Data(buf[..n].to_vec())).is_err() {
                                        return;
                                    }
                                }
                                Err(e)
                                    if matches!(
                                        e.kind(),
                                        std::io::ErrorKind::TimedOut
                                            | std::io::ErrorKind::WouldBlock
                                            | std::io::ErrorKind::Interrupted
                                    ) => {}
                                Err(e) => break e.to_string(),
                            }
                        };
                        if tx
                            .send(Input::Disconnected {
                                reason,
                                was_connected: true,
                            })
                            .is_err()
                        {
                            return;
                        }
                        told = true;
                    }
                    Err(e) => {
                        if !told {
                            told = true;
                            let msg = Input::Disconnected {
                                reason: format!("cannot open {}: {e}", path.display()),
                                was_connected,
                            };
                            if tx.send(msg).is_err() {
                                return;
                            }
                        }
                    }
                }
                std::thread::sleep(backoff);
                backoff = (backoff * 2).min(MAX_BACKOFF);
            }
        })
        .map(|_| ())
}

/// Puts a terminal stdin in non-canonical, no-echo mode so a single `q` ends the session, and
/// restores it on drop (also on the error paths, which all unwind through `run`).
struct RawStdin {
    saved: Option<libc::termios>,
}

impl RawStdin {
    fn new() -> Self {
        use std::io::IsTerminal;
        if !std::io::stdin().is_terminal() {
            return RawStdin { saved: None };
        }
        // SAFETY: tcgetattr/tcsetattr on fd 0 with a valid termios buffer.
        unsafe {
            let mut t: libc::termios = std::mem::zeroed();
            if libc::tcgetattr(0, &mut t) != 0 {
                return RawStdin { saved: None };
            }
            let saved = t;
            t.c_lflag &= !(libc::ICANON | libc::ECHO);
            t.c_cc[libc::VMIN] = 1;
            t.c_cc[libc::VTIME] = 0;
            if libc::tcsetattr(0, libc::TCSANOW, &t) != 0 {
                return RawStdin { saved: None };
            }
            RawStdin { saved: Some(saved) }
        }
    }
}

impl Drop for RawStdin {
    fn drop(&mut self) {
        if let Some(t) = self.saved {
            // SAFETY: restores the attributes read in `new`.
            unsafe {
                libc::tcsetattr(0, libc::TCSANOW, &t);
            }
        }
    }
}

/// `q` (a key on a terminal, or a line `q` on a pipe) ends the session. EOF on stdin does not:
/// a session started with `< /dev/null` runs until done.
fn spawn_keys(tx: Sender<Input>, raw: bool) {
    let _ = std::thread::Builder::new()
        .name("accelcal-session-keys".into())
        .spawn(move || {
            let stdin = std::io::stdin();
            let mut lock = stdin.lock();
            let mut buf = Vec::new();
            loop {
                buf.clear();
                // Non-canonical mode hands over single bytes; a pipe hands over lines.
                let mut b = [0u8; 1];
                match lock.read(&mut b) {
                    Ok(0) | Err(_) => return,
                    Ok(_) => {}
                }
                if b[0] == b'q' || b[0] == b'Q' {
                    let _ = tx.send(Input::Quit("you pressed q".into()));
                    return;
                }
                // On a pipe the rest of a line that is not `q` is skipped; in raw mode every
                // key is read on its own, so a stray key before `q` cannot swallow it.
                if !raw && b[0] != b'\n' {
                    let _ = lock.read_until(b'\n', &mut buf);
                }
            }
        });
}

/// The `--socket` server: every client gets every line, and the current `next` right after
/// connecting. A client that does not keep up (1 s write timeout) is dropped, never waited for.
#[derive(Clone)]
pub struct Broadcast {
    inner: Arc<Mutex<Clients>>,
}

#[derive(Default)]
struct Clients {
    streams: Vec<UnixStream>,
    last_next: Option<String>,
}

impl Broadcast {
    pub fn serve(path: &Path) -> anyhow::Result<Broadcast> {
        if let Ok(meta) = std::fs::symlink_metadata(path) {
            if !meta.file_type().is_socket() {
                anyhow::bail!("{} exists and is not a socket", path.display());
            }
            if UnixStream::connect(path).is_ok() {
                anyhow::bail!("{}: another session is serving there", path.display());
            }
            std::fs::remove_file(path)
                .with_context(|| format!("removing the stale socket {}", path.display()))?;
        }
        let listener =
            UnixListener::bind(path).with_context(|| format!("binding {}", path.display()))?;
        let b = Broadcast {
            inner: Arc::new(Mutex::new(Clients::default())),
        };
        let inner = b.inner.clone();
        std::thread::Builder::new()
            .name("accelcal-session-socket".into())
            .spawn(move || {
                for mut s in listener.incoming().flatten() {
                    let _ = s.set_write_timeout(Some(Duration::from_secs(1)));
                    let Ok(mut c) = inner.lock() else { return };
                    let ok = match &c.last_next {
                        Some(l) => writeln!(s, "{l}").is_ok(),
                        None => true,
                    };
                    if ok {
                        c.streams.push(s);
                    }
                }
            })
            .context("starting the socket thread")?;
        Ok(b)
    }

    pub fn send(&self, line: &str) {
        if let Ok(mut c) = self.inner.lock() {
            c.streams.retain_mut(|s| writeln!(s, "{line}").is_ok());
        }
    }

    pub fn send_next(&self, line: &str) {
        if let Ok(mut c) = self.inner.lock() {
            c.last_next = Some(line.to_string());
            c.streams.retain_mut(|s| writeln!(s, "{line}").is_ok());
        }
    }

    /// Hang up on every client: a follower (rig, simulator) sees the end of the session.
    pub fn close(&self) {
        if let Ok(mut c) = self.inner.lock() {
            for s in c.streams.drain(..) {
                let _ = s.shutdown(std::net::Shutdown::Both);
            }
        }
    }
}

/// Write atomically (temp file in the same directory, fsync, rename, fsync the directory),
/// then read the file back and parse it: only a document that comes back equal was saved.
pub fn save_verified(path: &Path, doc: &ParamsDoc) -> anyhow::Result<()> {
    let text = if path.extension().is_some_and(|e| e == "toml") {
        doc.to_toml()
    } else {
        doc.to_json() + "\n"
    };
    crate::io::atomic::write_atomic(path, text.as_bytes(), 0o644)
        .map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))?;
    let back = ParamsDoc::load(path).map_err(|e| anyhow::anyhow!("reading it back: {e}"))?;
    if &back != doc {
        anyhow::bail!(
            "{}: the file read back differs from what was written",
            path.display()
        );
    }
    Ok(())
}

/// How a session ended.
#[derive(Debug, Clone, PartialEq)]
pub enum End {
    Converged,
    Early(String),
}

/// Where the lines go.
struct Out {
    display: Display,
    bar: Option<ProgressBar>,
    socket: Option<Broadcast>,
}

impl Out {
    /// A line for the person (not in `--json`): above the progress bar on a terminal.
    fn say(&self, line: &str) {
        if self.display == Display::Json {
            return;
        }
        for l in view::wrap(line) {
            match &self.bar {
                Some(b) => b.println(l),
                None => println!("{l}"),
            }
        }
    }

    fn say_all(&self, lines: &[String]) {
        for l in lines {
            self.say(l);
        }
    }

    /// A protocol line: stdout in `--json`, and every socket client.
    fn proto(&self, line: &str, is_next: bool) {
        if self.display == Display::Json {
            println!("{line}");
        }
        if let Some(s) = &self.socket {
            if is_next {
                s.send_next(line);
            } else {
                s.send(line);
            }
        }
    }
}

/// The session's decisions without its I/O: the core, what was last asked for, and the pose
/// being held. Deterministic (bytes in, requests out), so a test can drive exactly what the
/// command does with a simulator in the same process.
pub struct Guide {
    core: Core,
    request: Option<Suggestion>,
    /// Direction of a pose captured but not final yet (the person is still on it).
    holding: Option<[f64; 3]>,
}

/// What one batch of the core's events did to the session's plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Step {
    /// The request changed: a new `next` line goes out.
    pub changed: bool,
    /// The targets are met: the session ends.
    pub done: bool,
}

impl Guide {
    pub fn new(cfg: CoreConfig) -> Self {
        Guide {
            core: Core::new(cfg),
            request: None,
            holding: None,
        }
    }

    pub fn core(&self) -> &Core {
        &self.core
    }

    /// The current request (what the last `next` line said).
    pub fn request(&self) -> Option<&Suggestion> {
        self.request.as_ref()
    }

    /// Recompute the request; true if it changed (a new `next` line is due).
    pub fn replan(&mut self) -> bool {
        let st = self.core.status();
        let cover = self.core.config().poses.cover_deg;
        let req = view::choose_request(&st.next, self.holding, cover);
        let changed = !view::same_request(req.as_ref(), self.request.as_ref());
        self.request = req;
        changed
    }

    pub fn feed(&mut self, bytes: &[u8]) -> Vec<Event> {
        self.core.feed(bytes)
    }

    /// Frames that arrive already decoded (a phone's samples with their own time).
    pub fn feed_frames(&mut self, frames: &[crate::frame::Frame]) -> Vec<Event> {
        let mut ev = Vec::new();
        self.core.frames_into(frames, &mut ev);
        ev
    }

    /// The device went away: a hold in progress is over.
    pub fn disconnected(&mut self) -> Vec<Event> {
        let ev = self.core.disconnected();
        self.holding = None;
        ev
    }

    pub fn finish(&mut self) -> Vec<Event> {
        self.core.finish()
    }

    /// Take the core's events: track the pose being held, and replan after a pose, fit,
    /// status or refusal unless the targets are met.
    pub fn take(&mut self, events: &[Event]) -> Step {
        let mut replan = false;
        for ev in events {
            match ev {
                Event::Pose(p) => {
                    match p.action {
                        PoseAction::Captured => self.holding = p.dir,
                        _ => self.holding = None,
                    }
                    replan = true;
                }
                Event::Fit(_) | Event::Status(_) | Event::Refused { .. } => replan = true,
                _ => {}
            }
        }
        let done = self.core.state() == CalState::Converged;
        let changed = replan && !done && self.replan();
        Step { changed, done }
    }
}

/// The session's state beyond the guide's: where lines go and what was last shown.
struct Session {
    guide: Guide,
    out: Out,
    live: Option<Live>,
    started: Instant,
    output: PathBuf,
    /// The port is open (a file input counts as open from the start).
    connected: bool,
    /// The device is a phone: orientations are said the way a person holding one says them.
    phone: bool,
}

impl Session {
    /// Recompute the request; on a change, send the `next` line and return true (the caller
    /// shows the block once the event lines are printed, so the screen reads in order).
    fn replan(&mut self) -> bool {
        let changed = self.guide.replan();
        if changed {
            self.send_next();
        }
        changed
    }

    fn send_next(&self) {
        if let Some(r) = self.guide.request() {
            self.out.proto(&view::next_json(r), true);
        }
    }

    /// Coverage, quality and the instruction: the screen a person acts on.
    fn show_request(&self) {
        let st = self.guide.core.status();
        self.out.say("");
        self.out
            .say_all(&view::coverage_lines(&st, self.guide.request()));
        self.out
            .say(&view::quality_line(self.guide.core.fit_event(), &st));
        match self.guide.request() {
            Some(r) if self.phone => self.out.say_all(&phone::instruction_lines(r)),
            Some(r) => self.out.say_all(&view::instruction_lines(r)),
            None => self
                .out
                .say("every reference direction is covered: hold any new orientation"),
        }
    }

    fn refresh_live(&mut self) {
        let state = self.guide.core.still_state();
        let progress = self.guide.core.hold_progress();
        if let Some(b) = &self.out.bar {
            if self.connected {
                b.set_message(view::live_message(
                    state,
                    progress,
                    self.guide.holding.is_some(),
                ));
                b.set_position((100.0 * progress.unwrap_or(0.0)).round() as u64);
            } else {
                b.set_message("device disconnected — waiting");
                b.set_position(0);
            }
        }
        let live = view::live_of(state);
        if self.live != Some(live) {
            self.live = Some(live);
            if self.out.bar.is_none() {
                self.out.say(view::live_line(live));
            }
        }
    }

    fn events(&mut self, events: Vec<Event>) -> Option<End> {
        for ev in &events {
            self.out.proto(&ev.to_json_line(), false);
        }
        let Step { changed, done } = self.guide.take(&events);
        if changed {
            self.send_next();
        }
        for ev in &events {
            if let Some(l) = view::event_line(ev, self.guide.request()) {
                self.out.say(&l);
            }
            // The request block carries the quality line; the summary does at the end.
            if let (Event::Fit(f), false, false) = (ev, changed, done) {
                self.out
                    .say(&view::quality_line(Some(f), &self.guide.core().status()));
            }
        }
        if changed {
            self.show_request();
        }
        self.refresh_live();
        done.then_some(End::Converged)
    }

    fn handle(&mut self, input: Input) -> Option<End> {
        match input {
            Input::Data(b) => {
                let ev = self.guide.feed(&b);
                self.events(ev)
            }
            // An empty batch is the reader checking that the session is still there.
            Input::Frames(f) if f.is_empty() => None,
            Input::Frames(f) => {
                let ev = self.guide.feed_frames(&f);
                self.events(ev)
            }
            Input::Connected => {
                self.connected = true;
                self.out.say("device connected");
                self.refresh_live();
                None
            }
            Input::Disconnected {
                reason,
                was_connected,
            } => {
                self.connected = false;
                if was_connected {
                    self.out
                        .say(&format!("device disconnected — waiting ({reason})"));
                    let ev = self.guide.disconnected();
                    return self.events(ev);
                }
                self.out.say(&format!("waiting for the device ({reason})"));
                self.refresh_live();
                None
            }
            Input::Eof => {
                let ev = self.guide.finish();
                self.events(ev).or(Some(End::Early(
                    "the input ended before the targets were met".into(),
                )))
            }
            Input::Quit(why) => Some(End::Early(why)),
        }
    }

    /// Save (only when converged), say how it went, tell the clients, and pick the exit code.
    fn finish(self, end: End) -> ExitCode {
        if let Some(b) = &self.out.bar {
            b.finish_and_clear();
        }
        let out = Out {
            bar: None,
            ..self.out
        };
        let status = self.guide.core.status();
        let fit = self.guide.core.fit_event();
        let (ok, saved, reason) = match (&end, fit, self.guide.core.fit()) {
            (End::Converged, Some(fe), Some(fr)) => match save_verified(&self.output, &fe.params) {
                Ok(()) => {
                    let path = self.output.display().to_string();
                    let ba = view::before_after(self.guide.core.poses(), &fr.params, fr.g);
                    out.say("");
                    out.say_all(&view::done_lines(
                        fe,
                        &status,
                        &path,
                        ba,
                        self.started.elapsed().as_secs_f64(),
                    ));
                    (true, Some(path), "converged".to_string())
                }
                Err(e) => {
                    let why = format!("converged, but the parameters were NOT saved: {e:#}");
                    out.say(&why);
                    out.say(&fe.params.to_json());
                    if out.display == Display::Json {
                        eprintln!("accelcal: {why}");
                    }
                    (false, None, why)
                }
            },
            (End::Early(why), _, _) => {
                let lines = view::early_lines(why, fit, &status);
                out.say("");
                out.say_all(&lines);
                if out.display == Display::Json {
                    eprintln!("accelcal: session ended early: {why}");
                }
                (false, None, why.clone())
            }
            (End::Converged, _, _) => (false, None, "internal: converged without a fit".into()),
        };
        let missing: Vec<String> = match fit {
            Some(f) if !ok => f.unmet.clone(),
            _ => Vec::new(),
        };
        let end_line = serde_json::json!({
            "event": "end", "ok": ok, "reason": reason, "saved": saved,
            "poses": status.poses, "unmet": missing, "missing_directions": status.missing,
        });
        out.proto(&end_line.to_string(), false);
        if let Some(s) = &out.socket {
            s.close();
        }
        if ok {
            ExitCode::SUCCESS
        } else {
            ExitCode::from(1)
        }
    }
}

fn progress_bar() -> ProgressBar {
    let b = ProgressBar::with_draw_target(Some(100), ProgressDrawTarget::stdout());
    let style = ProgressStyle::with_template("{msg:40!} [{bar:30}] {pos:>3}%")
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("#>-");
    b.set_style(style);
    b.enable_steady_tick(Duration::from_millis(200));
    b
}

/// Run a session until the targets are met (exit 0, file saved and verified), `q`, a signal
/// or the end of a file input (exit 1, with what is missing).
pub fn run(cfg: CoreConfig, opts: SessionOptions) -> anyhow::Result<ExitCode> {
    let socket = match &opts.socket {
        Some(p) => Some(Broadcast::serve(p)?),
        None => None,
    };
    let (tx, rx) = mpsc::channel();
    match &opts.phyphox {
        Some(spec) => phone::spawn_reader(spec.clone(), tx.clone()),
        None => spawn_reader(opts.port.clone(), opts.baud, tx.clone()),
    }
    .context("starting the port reader")?;
    let raw = RawStdin::new();
    spawn_keys(tx, raw.saved.is_some());
    crate::cmd::install_interrupt_handlers();
    let bar = (opts.display == Display::Tty).then(progress_bar);
    let mut s = Session {
        guide: Guide::new(cfg),
        out: Out {
            display: opts.display,
            bar,
            socket,
        },
        live: None,
        started: Instant::now(),
        output: opts.output.clone(),
        connected: true,
        phone: opts.phyphox.is_some(),
    };
    s.out.say(&format!(
        "accelcal session on {} — results go to {}",
        opts.phyphox
            .as_ref()
            .map_or(opts.port.display().to_string(), |p| p.url.clone()),
        opts.output.display()
    ));
    s.out.say(if s.phone {
        "\"screen up\" means the phone lies on its back, screen to the sky. Press q to stop."
    } else {
        "\"+Z up\" means the sensor's +Z axis points to the sky. Press q to stop."
    });
    s.replan();
    s.show_request();
    s.refresh_live();
    let end = loop {
        if crate::cmd::interrupted() {
            break End::Early("interrupted".into());
        }
        match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(input) => {
                if let Some(end) = s.handle(input) {
                    break end;
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => {
                break End::Early("internal: every input thread ended".into())
            }
        }
    };
    drop(raw);
    let code = s.finish(end);
    if let Some(p) = &opts.socket {
        let _ = std::fs::remove_file(p);
    }
    Ok(code)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params_doc::Sigma;

    fn doc() -> ParamsDoc {
        let mut p = crate::model::Params::orthogonal([0.1, -0.2, 0.3], [1.01, 0.99, 1.0]);
        p.phi_rad = std::f64::consts::FRAC_PI_2 + 1e-3 / 3.0;
        let mut d = ParamsDoc::from_params(&p, 9.80665, "standard gravity");
        d.sigma = Some(Sigma::from_array(&[1.0 / 3.0; 9]));
        d.rms_residual = Some(0.1 + 0.2);
        d
    }

    #[test]
    fn saves_are_atomic_and_verified_in_json_and_toml() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["cal.json", "cal.toml"] {
            let p = dir.path().join(name);
            save_verified(&p, &doc()).unwrap();
            assert_eq!(ParamsDoc::load(&p).unwrap(), doc());
        }
        // No temporary left behind.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
        let missing = dir.path().join("no/such/dir/cal.json");
        let e = save_verified(&missing, &doc()).unwrap_err().to_string();
        assert!(e.contains("writing"), "{e}");
    }

    #[test]
    fn socket_clients_get_the_current_request_then_every_line() {
        use std::io::BufRead;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.sock");
        let b = Broadcast::serve(&path).unwrap();
        b.send_next(r#"{"event":"next","n":1}"#);
        // A second server on the same path is refused while the first is alive.
        assert!(Broadcast::serve(&path).is_err());
        let c = UnixStream::connect(&path).unwrap();
        c.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut r = std::io::BufReader::new(c);
        let mut line = String::new();
        r.read_line(&mut line).unwrap();
        assert_eq!(line.trim(), r#"{"event":"next","n":1}"#);
        // The accept thread has registered the client once its first line arrived.
        b.send(r#"{"event":"still"}"#);
        line.clear();
        r.read_line(&mut line).unwrap();
        assert_eq!(line.trim(), r#"{"event":"still"}"#);
        b.close();
        line.clear();
        assert_eq!(r.read_line(&mut line).unwrap(), 0);
    }
}
