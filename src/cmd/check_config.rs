//! `accelcal check-config FILE`: validate a daemon configuration without running it (for
//! `ExecStartPre=` and before `systemctl reload`).

use crate::config::Config;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    pub file: PathBuf,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let c = Config::load(&a.file)?;
    println!(
        "{}: ok (input {}, state {})",
        a.file.display(),
        c.source().identity(),
        c.state.path.display()
    );
    Ok(ExitCode::SUCCESS)
}
