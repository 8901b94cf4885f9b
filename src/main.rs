//! The `accelcal` command line: clap parses, the library does the work.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "accelcal",
    version,
    about = "Calibrate MEMS accelerometers from a live stream or a log"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Worst-case |a| error from ignoring axis non-orthogonality (the seed's estimate).
    Bound(accelcal::cmd::bound::Args),
    /// The calibration daemon: a serial port in, parameters file and event socket out.
    Run(accelcal::cmd::run::Args),
    /// Validate a daemon configuration file without running it.
    CheckConfig(accelcal::cmd::check_config::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Bound(a) => accelcal::cmd::bound::run(a),
        Command::Run(a) => accelcal::cmd::run::run(a),
        Command::CheckConfig(a) => accelcal::cmd::check_config::run(a),
    };
    accelcal::cmd::finish(result)
}
