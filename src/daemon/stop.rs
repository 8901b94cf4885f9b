//! The end of a run: a hold in progress finalised, everything written, an error if the last
//! state or parameters are not on disk.

use super::{Connection, Daemon, NotSaved, RunSummary};
use std::time::Duration;

impl Daemon {
    /// Finalise a hold in progress, write everything, close the listeners. An error if the
    /// last state or parameters could not be written.
    pub(super) async fn stop(mut self) -> anyhow::Result<RunSummary> {
        let _ = crate::io::systemd::notify(&[sd_notify::NotifyState::Stopping]);
        self.input.abort();
        if !matches!(self.connection, Connection::Ended { .. }) {
            let ev = self.core.disconnected();
            self.publish(ev);
        }
        self.save_state();
        let mut unsaved = Vec::new();
        if let Err(e) = self.state.flush().await {
            tracing::error!(path = %self.state.path().display(), error = %e, "state not saved");
            unsaved.push(format!(
                "{}: state not saved: {e} ({} poses in memory)",
                self.state.path().display(),
                self.core.poses().len()
            ));
        }
        self.on_saved();
        self.release_all();
        if let Some(w) = &self.params {
            if let Err(e) = w.flush().await {
                tracing::error!(path = %w.path().display(), error = %e, "parameters not saved");
                unsaved.push(format!("{}: parameters not saved: {e}", w.path().display()));
            }
        }
        self.rig.flush().await;
        if let Some(m) = self.mqtt.take() {
            m.shutdown().await;
        }
        self.rig.stop_outbox(OUTBOX_STOP_WAIT).await;
        self.sample_metrics();
        if let Some(t) = &self.textfile {
            if let Err(e) = t.flush().await {
                tracing::error!(path = %t.path().display(), error = %e, "metrics not written");
            }
        }
        if let Some(r) = self.recorder.take() {
            let _ = tokio::task::spawn_blocking(move || r.finish()).await;
        }
        self.unix = None;
        self.tcp = None;
        self.hub.close(Duration::from_secs(2)).await;
        tracing::info!(poses = self.core.poses().len(), "stopped");
        let status = self.core.status();
        if unsaved.is_empty() {
            Ok(RunSummary {
                frames: status.decode.frames,
                poses: status.poses,
                state: status.state.as_str().to_string(),
                params: self.core.fit_event().map(|f| f.params.clone()),
                refused: status.refused,
            })
        } else {
            Err(NotSaved(unsaved.join("; ")).into())
        }
    }
}

/// How long a stop waits for the archive to take what the outbox holds (the rest is
/// delivered at the next start).
const OUTBOX_STOP_WAIT: Duration = Duration::from_secs(3);
