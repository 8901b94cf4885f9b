//! The session's terminal: one frame redrawn in place (crossterm), and the keys that end it.
//!
//! A scrolling log leaves old instructions and old coverage maps on the screen beside the new
//! ones; a person cannot tell which is current. So on a terminal the whole frame
//! ([`super::view::frame_lines`]) is drawn on the alternate screen, line by line from the top,
//! every line cleared to its end and everything below the frame cleared, and at the end the
//! last frame is printed on the normal screen, where it stays after the program exits. The
//! frame is rebuilt from the session's state each time, so what it shows is consistent at
//! every moment.

use crossterm::event::{Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use crossterm::{cursor, queue, style::Print, terminal};
use std::io::{IsTerminal, Read, Write};
use tokio::sync::mpsc::UnboundedSender;

/// The alternate screen in raw mode; restored on drop, also on the error paths.
pub struct Screen {
    active: bool,
}

impl Screen {
    /// Takes over the terminal (stdout).
    pub fn start() -> std::io::Result<Screen> {
        let mut out = std::io::stdout();
        crossterm::execute!(out, terminal::EnterAlternateScreen, cursor::Hide)?;
        Ok(Screen { active: true })
    }

    /// Rows and columns of the terminal now (it may have been resized).
    pub fn size() -> (usize, usize) {
        terminal::size()
            .map(|(c, r)| (usize::from(r), usize::from(c)))
            .unwrap_or((24, 80))
    }

    /// Draws `lines` from the top left, each cut to the terminal's width so that none wraps
    /// and shifts the rest.
    pub fn draw(&mut self, lines: &[String]) -> std::io::Result<()> {
        let (rows, cols) = Self::size();
        let mut out = std::io::stdout().lock();
        for (i, l) in lines.iter().take(rows).enumerate() {
            let cut: String = l.chars().take(cols).collect();
            queue!(
                out,
                cursor::MoveTo(0, i as u16),
                Print(cut),
                terminal::Clear(terminal::ClearType::UntilNewLine)
            )?;
        }
        queue!(
            out,
            cursor::MoveTo(0, lines.len().min(rows) as u16),
            terminal::Clear(terminal::ClearType::FromCursorDown)
        )?;
        out.flush()
    }

    /// Gives the terminal back and prints the last frame on the normal screen.
    pub fn finish(mut self, lines: &[String]) {
        self.restore();
        let mut out = std::io::stdout().lock();
        for l in lines {
            let _ = writeln!(out, "{l}");
        }
        let _ = out.flush();
    }

    fn restore(&mut self) {
        if self.active {
            self.active = false;
            let _ = crossterm::execute!(
                std::io::stdout(),
                cursor::Show,
                terminal::LeaveAlternateScreen
            );
        }
    }
}

impl Drop for Screen {
    fn drop(&mut self) {
        self.restore();
    }
}

/// Single keys from a terminal stdin (raw mode: no echo, no line buffering, and Ctrl-C comes
/// as a key); restored on drop.
pub struct RawKeys {
    raw: bool,
}

impl RawKeys {
    /// Raw mode if stdin is a terminal; otherwise nothing changes and keys come as lines.
    pub fn new() -> RawKeys {
        let raw = std::io::stdin().is_terminal() && terminal::enable_raw_mode().is_ok();
        RawKeys { raw }
    }

    pub fn is_raw(&self) -> bool {
        self.raw
    }
}

impl Default for RawKeys {
    fn default() -> Self {
        Self::new()
    }
}

impl Drop for RawKeys {
    fn drop(&mut self) {
        if self.raw {
            let _ = terminal::disable_raw_mode();
        }
    }
}

/// Why the person ended the session, from a key: `q` (or Ctrl-C, which raw mode delivers as
/// a key rather than a signal).
pub fn quit_reason(k: &KeyEvent) -> Option<&'static str> {
    if k.kind == KeyEventKind::Release {
        return None;
    }
    match k.code {
        KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => Some("interrupted"),
        KeyCode::Char('q') | KeyCode::Char('Q') => Some("you pressed q"),
        _ => None,
    }
}

/// Reads keys on a thread of its own and sends why the session should end. On a terminal in
/// raw mode a single `q` does; on a pipe a line `q` does, and the end of the pipe does not (a
/// session started with `< /dev/null` runs until done).
pub fn spawn_keys(tx: UnboundedSender<String>, raw: bool) {
    let _ = std::thread::Builder::new()
        .name("accelcal-session-keys".into())
        .spawn(move || {
            if raw {
                loop {
                    match crossterm::event::read() {
                        Ok(Event::Key(k)) => {
                            if let Some(why) = quit_reason(&k) {
                                let _ = tx.send(why.into());
                                return;
                            }
                        }
                        Ok(_) => {}
                        Err(_) => return,
                    }
                }
            }
            let mut stdin = std::io::stdin().lock();
            let mut line = Vec::new();
            let mut b = [0u8; 1];
            loop {
                match stdin.read(&mut b) {
                    Ok(0) | Err(_) => return,
                    Ok(_) if b[0] == b'\n' => {
                        if matches!(line.as_slice(), b"q" | b"Q") {
                            let _ = tx.send("you pressed q".into());
                            return;
                        }
                        line.clear();
                    }
                    Ok(_) => line.push(b[0]),
                }
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn screen_q_and_ctrl_c_end_the_session() {
        let key = |c, m| KeyEvent::new(KeyCode::Char(c), m);
        assert_eq!(
            quit_reason(&key('q', KeyModifiers::NONE)),
            Some("you pressed q")
        );
        assert_eq!(
            quit_reason(&key('c', KeyModifiers::CONTROL)),
            Some("interrupted")
        );
        assert_eq!(quit_reason(&key('c', KeyModifiers::NONE)), None);
        assert_eq!(quit_reason(&key('x', KeyModifiers::NONE)), None);
    }
}
