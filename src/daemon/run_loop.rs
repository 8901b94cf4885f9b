//! The select loop: one task owns the core, and every other source (the port, clients, the
//! state writer, the outbox, signals, ticks) is a branch of one `select!`.

use super::{Daemon, Options, RunSummary, LINK_CHECK, METRICS_SAMPLE};
use crate::config::Config;
use crate::pipeline::Event;
use std::time::Duration;
use tokio::signal::unix::{signal, Signal, SignalKind};
use tokio::sync::watch;

/// Runs until SIGTERM/SIGINT, `shutdown`, or the end of a file/stdin input with
/// `exit_on_eof`. Errors are start-up errors (bad state file, socket cannot be bound, an output
/// directory that cannot be written) or [`NotSaved`] at the end; once running, I/O trouble is
/// logged and retried, never fatal.
pub async fn run(cfg: Config, opts: Options) -> anyhow::Result<RunSummary> {
    // Handlers first: a SIGTERM during start-up (which waits for the first state write) is
    // then a clean stop once started, not the default action's abrupt exit.
    let mut sighup = opt_signal(opts.signals, SignalKind::hangup())?;
    let mut sigterm = opt_signal(opts.signals, SignalKind::terminate())?;
    let mut sigint = opt_signal(opts.signals, SignalKind::interrupt())?;
    let mut d = Daemon::start(
        cfg,
        opts.fresh,
        opts.config_path.as_deref(),
        opts.wait_for_client.is_some(),
    )
    .await?;
    let mut shutdown = opts.shutdown;
    let mut metrics_tick = d.metrics_on.then(|| delayed_interval(METRICS_SAMPLE));
    if let Some(wait) = opts.wait_for_client {
        if !wait_for_first_client(&mut d, wait, &mut sigterm, &mut sigint, &mut shutdown).await {
            return d.stop().await;
        }
        d.restart_input();
    }
    let mut link_tick = delayed_interval(LINK_CHECK);
    let mut watchdog = sd_notify::watchdog_enabled()
        .map(|t| delayed_interval((t / 2).max(Duration::from_millis(100))));
    loop {
        let restart_at = d.input_restart_at;
        tokio::select! {
            m = d.input_rx.recv(), if !d.input_ended && restart_at.is_none() => match m {
                Some(m) => {
                    if d.on_input(m) {
                        break;
                    }
                    // A fast replay can have many chunks queued: let the client writers run
                    // between them, or a burst would overflow queues of clients that do read.
                    if !d.hub.is_empty() {
                        tokio::task::yield_now().await;
                    }
                }
                None => d.input_died().await,
            },
            _ = sleep_until(restart_at) => {
                d.input_restart_at = None;
                d.restart_input();
            }
            Some(m) = d.hub_rx.recv() => d.hub.handle(m),
            Ok(()) = d.state_outcome.changed() => d.on_saved(),
            Ok(()) = d.outbox_changes.changed() => {
                // A sink delivered or failed: the status says so (and the metrics).
                d.outbox_changes.borrow_and_update();
                d.announce(Event::Status(Box::new(d.core.status())));
            }
            _ = recv(&mut sighup) => {
                match &opts.config_path {
                    Some(p) => d.reload(p).await,
                    None => tracing::warn!("SIGHUP: no configuration file to reload"),
                }
            }
            _ = recv(&mut sigterm) => { tracing::info!("SIGTERM"); break; }
            _ = recv(&mut sigint) => { tracing::info!("SIGINT"); break; }
            _ = stopped(&mut shutdown) => break,
            _ = tick(&mut metrics_tick) => d.sample_metrics(),
            _ = link_tick.tick() => d.check_link(),
            _ = tick(&mut watchdog) => {
                let _ = crate::io::systemd::notify(&[sd_notify::NotifyState::Watchdog]);
            }
        }
    }
    d.stop().await
}

async fn sleep_until(t: Option<tokio::time::Instant>) {
    match t {
        Some(t) => tokio::time::sleep_until(t).await,
        None => std::future::pending().await,
    }
}
fn opt_signal(on: bool, k: SignalKind) -> std::io::Result<Option<Signal>> {
    if on {
        signal(k).map(Some)
    } else {
        Ok(None)
    }
}

async fn recv(s: &mut Option<Signal>) {
    match s {
        Some(s) => {
            s.recv().await;
        }
        None => std::future::pending().await,
    }
}

async fn stopped(s: &mut Option<watch::Receiver<bool>>) {
    match s {
        Some(rx) => {
            if *rx.borrow() {
                return;
            }
            while rx.changed().await.is_ok() {
                if *rx.borrow() {
                    return;
                }
            }
        }
        None => std::future::pending().await,
    }
}

async fn tick(i: &mut Option<tokio::time::Interval>) {
    match i {
        Some(i) => {
            i.tick().await;
        }
        None => std::future::pending().await,
    }
}

/// A tick that, when the loop was busy, comes late rather than in a burst.
fn delayed_interval(every: Duration) -> tokio::time::Interval {
    let mut i = tokio::time::interval(every);
    i.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    i
}

/// `replay`: no input is read until a first client is there (or `wait` has passed), so a fast
/// replay is not over before anyone listens. False when a signal or `shutdown` came first.
async fn wait_for_first_client(
    d: &mut Daemon,
    wait: Duration,
    sigterm: &mut Option<Signal>,
    sigint: &mut Option<Signal>,
    shutdown: &mut Option<watch::Receiver<bool>>,
) -> bool {
    tracing::info!(
        timeout_s = wait.as_secs_f64(),
        "waiting for the first client before reading the input"
    );
    let deadline = tokio::time::Instant::now() + wait;
    while d.hub.is_empty() {
        tokio::select! {
            Some(m) = d.hub_rx.recv() => d.hub.handle(m),
            _ = tokio::time::sleep_until(deadline) => {
                tracing::warn!("no client within {:.1} s: reading the input anyway", wait.as_secs_f64());
                break;
            }
            _ = recv(sigterm) => { tracing::info!("SIGTERM"); return false; }
            _ = recv(sigint) => { tracing::info!("SIGINT"); return false; }
            _ = stopped(shutdown) => return false,
        }
    }
    true
}
