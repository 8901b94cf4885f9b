//! How a session ends: the parameters saved (only when converged) and verified, the outcome
//! said to the person — in the terminal's last frame or as printed lines — the `end` line to
//! the clients, and the exit code.

use std::process::ExitCode;

use super::{save_verified, screen, view, Display, End, Line, Session};
use crate::fit::FitResult;
use crate::pipeline::{FitEvent, Status};
use crate::publish::envelope::{self, ShellEvent};

/// How the session ended: what the person is told, and the `end` line's verdict.
struct Outcome {
    /// The lines for the person.
    lines: Vec<String>,
    /// The parameters were saved and read back equal.
    ok: bool,
    /// Where they were saved.
    saved: Option<String>,
    /// Why it ended, in the `end` line's words.
    reason: String,
}

impl Session {
    /// Save (only when converged), say how it went, tell the clients, and pick the exit code.
    pub(super) fn finish(&mut self, end: End) -> ExitCode {
        let status = self.guide.core.status();
        let fit = self.guide.core.fit_event().cloned();
        let outcome = match (&end, &fit, self.guide.core.fit()) {
            (End::Converged, Some(fe), Some(fr)) => self.save(fe, fr, &status),
            (End::Early(why), _, _) if !self.health.ever_frames() => self.never_heard(why),
            (End::Early(why), _, _) => self.ended_early(why, fit.as_ref(), &status),
            (End::Converged, _, _) => Outcome {
                lines: Vec::new(),
                ok: false,
                saved: None,
                reason: "internal: converged without a fit".into(),
            },
        };
        self.show_outcome(&outcome.lines);
        let ok = outcome.ok;
        self.send_end(outcome, fit.as_ref(), &status);
        if ok {
            ExitCode::SUCCESS
        } else {
            ExitCode::from(1)
        }
    }

    /// Converged: the document saved and verified, and the summary of the run; or, when the
    /// save failed, why and the document itself, so the calibration is not lost.
    fn save(&self, fe: &FitEvent, fr: &FitResult, status: &Status) -> Outcome {
        match save_verified(&self.output, &fe.params, &self.out.device) {
            Ok(_) => {
                let path = self.output.display().to_string();
                let ba = view::before_after(self.guide.core.poses(), &fr.params, fr.g);
                let lines =
                    view::done_lines(fe, status, &path, ba, self.started.elapsed().as_secs_f64());
                Outcome {
                    lines,
                    ok: true,
                    saved: Some(path),
                    reason: "converged".to_string(),
                }
            }
            Err(e) => {
                let why = format!("converged, but the parameters were NOT saved: {e:#}");
                let lines = vec![why.clone(), fe.params.to_json()];
                if self.out.display == Display::Json {
                    eprintln!("accelcal: {why}");
                }
                Outcome {
                    lines,
                    ok: false,
                    saved: None,
                    reason: why,
                }
            }
        }
    }

    /// Ended before the device sent a single frame: say what was wrong with the link, since
    /// no calibration figure means anything.
    fn never_heard(&self, why: &str) -> Outcome {
        let what = match (&self.link_problem, &self.waiting, self.connected) {
            (Some(p), _, true) => p.clone(),
            (_, Some(w), false) => format!("the device never connected ({w})"),
            _ => format!("no data from {}", self.source),
        };
        let lines = vec![format!(
            "ENDED EARLY: {why} — nothing saved: the device never sent a frame: {what}"
        )];
        if self.out.display == Display::Json {
            eprintln!(
                "accelcal: session ended early: {why}; the device never sent a frame: {what}"
            );
        }
        Outcome {
            lines,
            ok: false,
            saved: None,
            reason: format!("{why}; the device never sent a frame: {what}"),
        }
    }

    /// Ended before the targets were met: the quality so far, what is still missing and the
    /// acceptance verdict.
    fn ended_early(&self, why: &str, fit: Option<&FitEvent>, status: &Status) -> Outcome {
        let mut lines = vec![self.quality_line()];
        lines.extend(view::early_lines(why, fit, status));
        lines.push(format!("verdict: {}", self.guide.core.verdict().line));
        if self.out.display == Display::Json {
            eprintln!("accelcal: session ended early: {why}");
        }
        Outcome {
            lines,
            ok: false,
            saved: None,
            reason: why.to_string(),
        }
    }

    /// On a terminal, the last frame: coverage as it ends, the outcome in place of the
    /// request. Elsewhere the outcome is printed after a blank line.
    fn show_outcome(&mut self, outcome: &[String]) {
        match self.out.screen.take() {
            Some(screen) => {
                let (rows, _) = screen::Screen::size();
                let lines = view::frame_lines(
                    &view::Frame {
                        header: &self.header,
                        coverage: view::coverage_lines(
                            &self.guide.coverage(),
                            self.guide.poses_now().0,
                            self.guide.poses_now().1,
                            None,
                        ),
                        state: outcome.iter().flat_map(|l| view::wrap(l)).collect(),
                        log: &self.out.log,
                    },
                    rows.saturating_sub(2),
                );
                screen.finish(&lines);
            }
            None => {
                self.out.say("");
                for l in outcome {
                    self.out.say(l);
                }
            }
        }
    }

    /// The `end` line: the verdict, where it was saved, and — unless it succeeded — the
    /// targets not met.
    fn send_end(&mut self, outcome: Outcome, fit: Option<&FitEvent>, status: &Status) {
        let missing: Vec<String> = match fit {
            Some(f) if !outcome.ok => f.unmet.clone(),
            _ => Vec::new(),
        };
        let end = ShellEvent::End {
            ok: outcome.ok,
            reason: outcome.reason,
            saved: outcome.saved,
            poses: status.poses,
            unmet: missing,
            missing_directions: status.missing.clone(),
        };
        self.out.proto(envelope::Line::Shell(&end), Line::Other);
    }
}
