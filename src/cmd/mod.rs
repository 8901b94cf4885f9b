//! One module per subcommand: argument struct (clap) and `run`. Each `run` returns the exit
//! code it wants; errors travel as `anyhow::Error` and are printed on one line by [`finish`].

use std::process::ExitCode;

pub mod bound;
pub mod check_config;
pub mod compare;
pub mod demo;
pub mod fit;
pub mod run;
pub mod session;
pub mod simulate;

/// Print an error the way ripgrep does — `accelcal: <what>: <why>` on one line — and map it to
/// exit code 2 (usage/config/input errors); a command that completed but failed its goal returns
/// its own code (1).
pub fn finish(result: anyhow::Result<ExitCode>) -> ExitCode {
    match result {
        Ok(code) => code,
        Err(e) => {
            let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            eprintln!("accelcal: {}", chain.join(": "));
            ExitCode::from(2)
        }
    }
}
