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
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let c = match Config::load(&a.file) {
        Ok(c) => c,
        Err(e) => {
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
            return Err(e.into());
        }
    };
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
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "{}: ok (input {}, state {})",
        a.file.display(),
        c.source().identity(),
        c.state.path.display()
    );
    Ok(ExitCode::SUCCESS)
}
