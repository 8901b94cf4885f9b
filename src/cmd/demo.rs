//! `accelcal demo`: the main job on the built-in simulated device, for a newcomer.
//!
//! One process, three parts, all of them the real thing: the simulator writes a scripted
//! session (known truth, holds, hand shake between them) into a pseudo-terminal behind a stable
//! link; the daemon reads that link as it would a USB serial port and publishes to a parameters
//! file and a Unix socket; this command is a socket client that narrates the events. At the end
//! it compares the published file with the truth and exits 0 only if every parameter is within
//! 4 σ.

use crate::compare;
use crate::config::Config;
use crate::params_doc::ParamsDoc;
use crate::params_file::ParamsDocFile;
use crate::pipeline::{CalState, Event, PoseAction};
use crate::simulate::device::Units;
use crate::simulate::encode::Format;
use crate::simulate::script::ScriptSpec;
use crate::simulate::sink::{spawn_pty, Pacing, PtyDevice, PtyOptions};
use crate::simulate::SimConfig;
use anyhow::Context;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};
use tokio::io::{AsyncBufReadExt, BufReader};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Seed of the simulated sensor and its session.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Holds in the scripted session.
    #[arg(long, default_value_t = 18)]
    pub poses: usize,
    /// Simulated seconds per real second.
    #[arg(long, default_value_t = 10.0)]
    pub speed: f64,
    /// text or witmotion.
    #[arg(long, default_value = "text")]
    pub format: String,
    /// Keep the working directory (config, parameters, state, truth) instead of removing it.
    #[arg(long)]
    pub keep: bool,
    /// Print the daemon's events as JSON lines instead of the narration.
    #[arg(long)]
    pub json: bool,
}

/// The daemon's configuration for the demo, built as values and given a file's checks.
fn demo_config(dir: &Path, link: &Path, witmotion: bool, g: f64) -> anyhow::Result<Config> {
    let mut cfg = Config::built(dir.join("state.json"))?;
    cfg.input.port = Some(link.display().to_string());
    // The simulator holds the pty itself; an exclusive open would shut it out.
    cfg.input.exclusive = false;
    cfg.input.rate_hz = Some(100.0);
    if witmotion {
        cfg.input.format = crate::config::Format::Witmotion;
    } else {
        cfg.input.format = crate::config::Format::Text;
        cfg.input.columns = Some(crate::decode::Columns::parse("t,x,y,z")?);
    }
    cfg.fit.g = Some(g);
    cfg.fit.min_poses = Some(12);
    cfg.output.file = Some(dir.join("params.json"));
    cfg.output.socket = Some(dir.join("events.sock"));
    cfg.log.level = "warn".into();
    Ok(cfg.checked("demo configuration", dir)?)
}

/// A line for the person: stdout, or stderr under `--json` (stdout then holds JSON lines only).
macro_rules! human {
    ($json:expr) => {
        if $json { eprintln!() } else { println!() }
    };
    ($json:expr, $($t:tt)*) => {
        if $json { eprintln!($($t)*) } else { println!($($t)*) }
    };
}

/// The narration: one line per thing a newcomer should notice.
struct Narrator {
    start: Instant,
    fits: usize,
    json: bool,
}

impl Narrator {
    fn say(&self, what: &str) {
        human!(
            self.json,
            "[{:5.1} s] {what}",
            self.start.elapsed().as_secs_f64()
        );
    }

    fn event(&mut self, line: &str) -> Option<Event> {
        if self.json {
            println!("{line}");
        }
        let ev: Event = serde_json::from_str(line).ok()?;
        if self.json {
            return Some(ev);
        }
        match &ev {
            Event::Still { .. } => self.say("device still — measuring"),
            Event::Pose(p) => match p.action {
                PoseAction::Captured => self.say(&format!(
                    "  ✓ pose captured: {}",
                    p.dir_name.as_deref().unwrap_or("?")
                )),
                PoseAction::Added => self.say(&format!(
                    "  → kept as pose {} ({} in the set)",
                    p.index.map_or(0, |i| i + 1),
                    p.poses
                )),
                PoseAction::Merged => self.say(&format!(
                    "  → merged: {}",
                    p.reason.as_deref().unwrap_or("")
                )),
                PoseAction::Discarded => self.say(&format!(
                    "  ✗ hold discarded: {}",
                    p.reason.as_deref().unwrap_or("")
                )),
                PoseAction::Held => self.say(&format!(
                    "  ? pose held: {}",
                    p.reason.as_deref().unwrap_or("")
                )),
            },
            Event::Fit(f) => {
                self.fits += 1;
                let q = &f.params;
                self.say(&format!(
                    "  fit {} on {} poses: RMS |a|−g {:.2e} m/s², held-out {:.3} % of g, σ/target {:.2} — {}",
                    self.fits,
                    q.poses,
                    q.rms_residual.unwrap_or(f64::NAN),
                    100.0 * q.holdout_relative_error.map_or(f64::NAN, |h| h.rms),
                    f.worst_sigma_ratio,
                    f.state.as_str()
                ));
                if f.state == CalState::Converged && self.fits == 1 {
                    self.say("  (converged: every σ and the held-out error under target)");
                }
            }
            Event::Refused { reason, .. } => self.say(&format!("  not yet: {reason}")),
            _ => {}
        }
        Some(ev)
    }
}

async fn connect(sock: &Path, deadline: Instant) -> anyhow::Result<tokio::net::UnixStream> {
    loop {
        match tokio::net::UnixStream::connect(sock).await {
            Ok(s) => return Ok(s),
            Err(e) if Instant::now() > deadline => {
                return Err(e)
                    .with_context(|| format!("connecting to the daemon at {}", sock.display()))
            }
            Err(_) => tokio::time::sleep(Duration::from_millis(20)).await,
        }
    }
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let witmotion = match a.format.as_str() {
        "text" => false,
        "witmotion" => true,
        other => anyhow::bail!("--format {other:?}: expected text or witmotion"),
    };
    if !(a.speed.is_finite() && a.speed > 0.0 && a.speed <= 1000.0) {
        anyhow::bail!("--speed {}: expected a factor between 0 and 1000", a.speed);
    }
    if a.poses < 12 {
        anyhow::bail!(
            "--poses {}: the daemon needs at least 12 poses before it fits",
            a.poses
        );
    }
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_max_level(tracing::Level::ERROR)
        .with_target(false)
        .try_init();
    let dir = std::env::temp_dir().join(format!("accelcal-demo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| dir.display().to_string())?;
    let result = demo(&a, &dir, witmotion);
    if a.keep {
        human!(a.json, "working directory kept: {}", dir.display());
    } else {
        let _ = std::fs::remove_dir_all(&dir);
    }
    result
}

/// The demo in its working directory: the device, the daemon on its link with the
/// narration, then the published calibration beside the truth; exit 0 only if every
/// parameter is within 4 σ.
fn demo(a: &Args, dir: &Path, witmotion: bool) -> anyhow::Result<ExitCode> {
    let link = dir.join("ttyACM0");
    let device = start_device(a, &link, witmotion)?;
    let truth = *device.truth();
    let truth_doc = ParamsDoc::from_params(&truth.params, truth.g, "the simulated world");
    let truth_path = dir.join("truth.json");
    std::fs::write(&truth_path, truth_doc.to_json())
        .with_context(|| truth_path.display().to_string())?;
    introduce(a, dir, &link, &device, witmotion);

    let cfg = demo_config(dir, &link, witmotion, truth.g)?;
    // For `--keep`: the configuration the daemon ran with, as a file would give it.
    let cfg_path = dir.join("accelcal.toml");
    let text = format!(
        "# the configuration `accelcal demo` ran the daemon with\n{}",
        toml::to_string(&cfg).context("the demo configuration as TOML")?
    );
    std::fs::write(&cfg_path, &text).with_context(|| cfg_path.display().to_string())?;
    let out_path: PathBuf = dir.join("params.json");
    let sock = dir.join("events.sock");
    run_daemon(a, cfg, cfg_path, &sock, device)?;
    human!(a.json);
    judge(a, &truth_doc, &out_path)
}

/// The simulated device on a pseudo-terminal behind `link`: a scripted session of `--poses`
/// holds, in raw counts as text or in g as WitMotion frames.
fn start_device(a: &Args, link: &Path, witmotion: bool) -> anyhow::Result<PtyDevice> {
    let sim = SimConfig {
        seed: a.seed,
        units: if witmotion { Units::G } else { Units::Counts },
        format: if witmotion {
            Format::Witmotion
        } else {
            Format::Text
        },
        script: ScriptSpec::Spread {
            poses: a.poses,
            hold_s: 4.0,
        },
        ..SimConfig::default()
    };
    spawn_pty(
        sim,
        PtyOptions {
            link: Some(link.to_path_buf()),
            pacing: Pacing::Speed(a.speed),
            ..PtyOptions::default()
        },
    )
    .context("starting the simulated device")
}

/// What the demo runs on and where the daemon publishes, before anything happens.
fn introduce(a: &Args, dir: &Path, link: &Path, device: &PtyDevice, witmotion: bool) {
    human!(
        a.json,
        "accelcal demo: a simulated {} accelerometer on a pseudo-terminal",
        if witmotion {
            "WitMotion (g units)"
        } else {
            "16-bit (raw counts)"
        }
    );
    human!(
        a.json,
        "  device {} (link {}), {} scripted holds, {}× real time",
        device
            .device_path()
            .map(|p| p.display().to_string())
            .unwrap_or_default(),
        link.display(),
        a.poses,
        a.speed
    );
    human!(
        a.json,
        "  the daemon reads the link as a serial port and publishes to {}/params.json",
        dir.display()
    );
    human!(a.json);
}

/// The daemon on the link, narrated from its socket until the script has played out, then
/// stopped; its error, or the narration's, if either failed.
fn run_daemon(
    a: &Args,
    cfg: Config,
    cfg_path: PathBuf,
    sock: &Path,
    device: PtyDevice,
) -> anyhow::Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let outcome: anyhow::Result<()> = rt.block_on(async {
        let daemon = tokio::spawn(crate::daemon::run(
            cfg,
            crate::daemon::Options {
                config_path: Some(cfg_path.clone()),
                fresh: true,
                signals: false,
                shutdown: Some(stop_rx),
                wait_for_client: None,
            },
        ));
        narrate(a, sock, device).await?;
        let _ = stop_tx.send(true);
        match tokio::time::timeout(Duration::from_secs(5), daemon).await {
            Ok(Ok(r)) => r.map(|_| ()),
            Ok(Err(e)) => Err(anyhow::anyhow!("daemon task: {e}")),
            Err(_) => Err(anyhow::anyhow!("the daemon did not stop within 5 s")),
        }
    });
    rt.shutdown_timeout(Duration::from_millis(200));
    outcome
}

/// Narrates the daemon's events until the device has unplugged at the end of its script and
/// the daemon has gone quiet, or the time budget is used up.
async fn narrate(a: &Args, sock: &Path, device: PtyDevice) -> anyhow::Result<()> {
    let sim_s = device.duration_s();
    let start = Instant::now();
    let stream = connect(sock, start + Duration::from_secs(10)).await?;
    let mut lines = BufReader::new(stream).lines();
    let mut narrator = Narrator {
        start,
        fits: 0,
        json: a.json,
    };
    // The script's length in real time, plus the drain: then the last hold is final.
    let budget = Duration::from_secs_f64(sim_s / a.speed + 20.0);
    let device_done = tokio::task::spawn_blocking(move || device.wait());
    tokio::pin!(device_done);
    let mut device_finished = false;
    let mut quiet_since: Option<Instant> = None;
    loop {
        tokio::select! {
            line = lines.next_line() => match line {
                Ok(Some(l)) => { narrator.event(&l); }
                _ => break,
            },
            r = &mut device_done, if !device_finished => {
                device_finished = true;
                quiet_since = Some(Instant::now());
                if let Ok(Err(e)) = r { narrator.say(&format!("simulator: {e}")); }
                narrator.say("device unplugged at the end of the script");
            }
            _ = tokio::time::sleep(Duration::from_millis(100)) => {
                if start.elapsed() > budget { narrator.say("time budget used up"); break; }
                // After the device is gone the daemon finalises the last hold at once;
                // half a second of silence means everything has been published.
                if quiet_since.is_some_and(|q| q.elapsed() > Duration::from_millis(500)) { break; }
            }
        }
    }
    Ok(())
}

/// The published calibration beside the truth, and the verdict: exit 0 only if every
/// parameter is within 4 σ.
fn judge(a: &Args, truth_doc: &ParamsDoc, out_path: &Path) -> anyhow::Result<ExitCode> {
    let est = ParamsDoc::load(out_path).with_context(|| {
        format!(
            "{}: the daemon published no calibration",
            out_path.display()
        )
    })?;
    let cmp = compare::compare(truth_doc, &est, 4.0)?;
    human!(
        a.json,
        "calibration published by the daemon, beside the truth:"
    );
    if a.json {
        eprint!("{}", cmp.to_text());
    } else {
        print!("{}", cmp.to_text());
    }
    let verdict = if cmp.within {
        "PASS: every parameter within 4 σ of the truth"
    } else {
        "FAIL: a parameter is more than 4 σ from the truth"
    };
    human!(
        a.json,
        "{verdict} ({} poses, RMS |a|−g {:.2e} m/s²)",
        est.poses,
        est.rms_residual.unwrap_or(f64::NAN)
    );
    if a.json {
        // The verdict as the last JSON line: `compare --json`'s document.
        println!("{}", serde_json::to_string(&cmp.to_json())?);
    }
    Ok(if cmp.within {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
