//! `accelcal fleet --broker URL`: a live table of the rigs on a broker; `--json` for one
//! snapshot (see [`crate::mqtt::fleet`]).

use super::collect::{broker, terminated, Auth};
use std::io::{IsTerminal, Write};
use std::process::ExitCode;
use std::time::Duration;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The broker, `mqtt://host:port`.
    #[arg(long)]
    pub broker: String,
    /// Print one JSON snapshot (an array of rigs) once the retained topics have arrived, and
    /// exit.
    #[arg(long)]
    pub json: bool,
    /// The snapshot is taken once no message came for this long (ms) after subscribing.
    #[arg(long, default_value_t = 300)]
    pub quiet_ms: u64,
    #[command(flatten)]
    pub auth: Auth,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let b = broker(&a.broker)?;
    let creds = a.auth.credentials()?;
    // `fleet` has no log (its output is the table): the warning goes to stderr itself.
    let exposed = a
        .auth
        .password_file
        .as_deref()
        .and_then(|p| crate::config::credentials::exposure("--password-file", p));
    if let Some(w) = exposed {
        eprintln!("accelcal: warning: {w}");
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let json = a.json;
    let tty = std::io::stdout().is_terminal();
    let fleet = rt.block_on(crate::mqtt::fleet::watch(
        &b,
        creds,
        Duration::from_millis(a.quiet_ms),
        |f, settled| {
            if json {
                // One snapshot, once everything retained is in.
                return !settled;
            }
            let mut out = std::io::stdout().lock();
            if tty {
                let _ = write!(out, "\x1b[H\x1b[2J");
            }
            let _ = write!(out, "{}", f.table());
            if !tty {
                let _ = writeln!(out);
            }
            let _ = out.flush();
            true
        },
        Box::pin(terminated()),
    ))?;
    if json {
        let rows: Vec<_> = fleet.rigs.values().collect();
        println!("{}", serde_json::to_string_pretty(&rows)?);
    }
    Ok(ExitCode::SUCCESS)
}
