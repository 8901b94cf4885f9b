//! `accelcal collect --broker URL --archive PATH|postgres://…`: the lab's calibrations into
//! one archive (see [`crate::mqtt::collect`]).

use crate::archive::Location;
use crate::config::archive::ArchiveConfig;
use crate::config::mqtt::BrokerUrl;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The broker, `mqtt://host:port`.
    #[arg(long)]
    pub broker: String,
    /// The archive: an SQLite file (created if missing), or a PostgreSQL server
    /// (`postgres://USER@HOST[:PORT]/DATABASE`); the same schema as a rig's `[archive]`.
    #[arg(long)]
    pub archive: String,
    /// A file whose first line is the PostgreSQL password (instead of one in the URL, which
    /// every user of the machine can read in the process list).
    #[arg(long)]
    pub archive_password_file: Option<PathBuf>,
    /// Share the lab's messages with the other collectors of this group (MQTT 5
    /// `$share/GROUP/…`): each message goes to one of them. Give each collector its own
    /// --client-id.
    #[arg(long)]
    pub share_group: Option<String>,
    /// The session's name at the broker: keep it fixed, or the broker keeps nothing for it.
    #[arg(long, default_value = "accelcal-collector")]
    pub client_id: String,
    #[command(flatten)]
    pub auth: Auth,
    /// Log lines on stderr as text (default) or one JSON object per line.
    #[arg(long, value_enum, default_value_t)]
    pub log_format: crate::stderr_log::LogFormat,
}

/// `--username` and `--password-file`, shared with `fleet`.
#[derive(clap::Args, Debug, Clone)]
pub struct Auth {
    #[arg(long)]
    pub username: Option<String>,
    /// A file whose first line is the password.
    #[arg(long, requires = "username")]
    pub password_file: Option<PathBuf>,
}

impl Auth {
    pub fn credentials(&self) -> anyhow::Result<Option<(String, String)>> {
        let Some(u) = &self.username else {
            return Ok(None);
        };
        let pw = match &self.password_file {
            Some(p) => crate::config::credentials::read_password("--password-file", p)
                .map_err(|e| anyhow::anyhow!("{e}"))?,
            None => String::new(),
        };
        Ok(Some((u.clone(), pw)))
    }
}

pub fn broker(url: &str) -> anyhow::Result<BrokerUrl> {
    BrokerUrl::parse(url).map_err(|e| anyhow::anyhow!("--broker: {e}"))
}

/// SIGTERM or SIGINT.
pub async fn terminated() {
    use tokio::signal::unix::{signal, SignalKind};
    match (
        signal(SignalKind::terminate()),
        signal(SignalKind::interrupt()),
    ) {
        (Ok(mut t), Ok(mut i)) => {
            tokio::select! {
                _ = t.recv() => {}
                _ = i.recv() => {}
            }
        }
        _ => std::future::pending().await,
    }
}

/// `--archive` and `--archive-password-file` as a location.
fn archive(a: &Args) -> anyhow::Result<Location> {
    let loc = Location::parse(&a.archive).map_err(|e| anyhow::anyhow!("--archive {e}"))?;
    match (loc, &a.archive_password_file) {
        (Location::Postgres(u), Some(pf)) => {
            let cfg = ArchiveConfig {
                path: None,
                url: Some(u),
                password_file: Some(pf.clone()),
                rig: None,
            };
            Location::of(&cfg).map_err(|e| anyhow::anyhow!("{e}"))
        }
        (Location::Sqlite(_), Some(_)) => {
            anyhow::bail!("--archive-password-file: only with a postgres:// --archive")
        }
        (loc, None) => Ok(loc),
    }
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    crate::stderr_log::init(tracing::Level::INFO, a.log_format);
    if let Some(g) = &a.share_group {
        crate::mqtt::collect::check_share_group(g)
            .map_err(|e| anyhow::anyhow!("--share-group {e}"))?;
    }
    let o = crate::mqtt::collect::Options {
        broker: broker(&a.broker)?,
        archive: archive(&a)?,
        share_group: a.share_group.clone(),
        client_id: a.client_id,
        credentials: a.auth.credentials()?,
        reconnect_max: std::time::Duration::from_secs(10),
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(crate::mqtt::collect::run(o, Box::pin(terminated())))?;
    Ok(ExitCode::SUCCESS)
}
