//! `accelcal check-config FILE`: validate a daemon configuration without running it (for
//! `ExecStartPre=` and before `systemctl reload`).

use crate::config::Config;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    pub file: PathBuf,
    /// Print the verdict as JSON: `{"file", "ok": true, "input", "state", "output", "socket",
    /// "tcp"}`, or `{"file", "ok": false, "error": {"line", "column", "key", "message"}}` (the
    /// one-line error still goes to stderr, exit 2).
    #[arg(long)]
    pub json: bool,
    /// Check the file as `accelcal session --config` reads it: `[state]` may be left out and
    /// the port may come from `--port` instead.
    #[arg(long)]
    pub session: bool,
}

/// A port path that is not there now: fine for a device that is plugged in later (the
/// daemon waits for it), but worth saying.
fn missing_port_warning(c: &Config) -> Option<String> {
    match c.source() {
        crate::config::Source::Port(p) if !p.exists() => Some(format!(
            "warning: port {} is not there now; the daemon will wait for it (hotplug). \
             `accelcal ports` lists the ports on this machine",
            p.display()
        )),
        _ => None,
    }
}

/// Password files every user of the machine may read: said here as at every start (the daemon
/// still uses them; `docs/daemon.md` says why). A `$CREDENTIALS_DIRECTORY` path is systemd's
/// own (mode 0400) and only known at start.
fn credential_warnings(c: &Config) -> Vec<String> {
    use crate::config::credentials::{credentials_path, exposure};
    let files = [
        (
            "mqtt.password_file",
            c.mqtt.as_ref().and_then(|m| m.password_file.as_ref()),
        ),
        (
            "archive.password_file",
            c.archive.as_ref().and_then(|a| a.password_file.as_ref()),
        ),
    ];
    files
        .into_iter()
        .filter_map(|(key, p)| exposure(key, &credentials_path(p?).ok()?))
        .map(|w| format!("warning: {w}"))
        .collect()
}

/// The refusal: the one-line error (exit 2), and with `--json` the verdict on stdout too.
fn refused(a: &Args, e: crate::config::ConfigError) -> anyhow::Result<ExitCode> {
    if a.json {
        let v = serde_json::json!({
            "file": a.file.display().to_string(),
            "ok": false,
            "error": {
                "line": e.line,
                "column": e.column,
                "key": e.key,
                "message": e.message,
            },
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    }
    Err(e.into())
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let user = if a.session {
        crate::config::Use::Session
    } else {
        crate::config::Use::Daemon
    };
    let c = match Config::load_as(&a.file, user, |_| {}) {
        Ok(c) => c,
        Err(e) => {
            return refused(&a, e);
        }
    };
    if let Some((key, why)) = c.unwritable_location() {
        return refused(&a, crate::config::ConfigError::at_key(&a.file, key, why));
    }
    let warnings: Vec<String> = missing_port_warning(&c)
        .into_iter()
        .chain(credential_warnings(&c))
        .collect();
    for w in &warnings {
        eprintln!("{}: {w}", a.file.display());
    }
    if a.json {
        let path = |p: Option<&std::path::Path>| p.map(|p| p.display().to_string());
        let v = serde_json::json!({
            "file": a.file.display().to_string(),
            "ok": true,
            "input": c.source().identity(),
            "state": c.state.path.display().to_string(),
            "output": path(c.output.file.as_deref()),
            "socket": path(c.output.socket.as_deref()),
            "tcp": c.output.tcp,
            "warnings": warnings,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(ExitCode::SUCCESS);
    }
    if a.session {
        println!(
            "{}: ok for a session (input {})",
            a.file.display(),
            c.source().identity()
        );
    } else {
        println!(
            "{}: ok (input {}, state {})",
            a.file.display(),
            c.source().identity(),
            c.state.path.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}
