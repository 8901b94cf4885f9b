//! The `accelcal` command line: clap parses, the library does the work.

// No function over 80 lines here either (`clippy.toml`), as in the library.
#![warn(clippy::too_many_lines)]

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
    /// Run the main job on the built-in simulated device: simulator → pty → daemon → verdict.
    Demo(accelcal::cmd::demo::Args),
    /// Worst-case |a| error from ignoring axis non-orthogonality (the seed's estimate).
    Bound(accelcal::cmd::bound::Args),
    /// The calibration daemon: a serial port in, parameters file and event socket out.
    Run(accelcal::cmd::run::Args),
    /// Replay a recording through the daemon, serving its events on a socket.
    Replay(accelcal::cmd::replay::Args),
    /// Validate a daemon configuration file without running it.
    CheckConfig(accelcal::cmd::check_config::Args),
    /// Calibrate from a log file (text, WitMotion…), through the same core as the daemon.
    Fit(accelcal::cmd::fit::Args),
    /// The noise of a long still record: Allan deviation, noise density, random walk, bias instability.
    Noise(accelcal::cmd::noise::Args),
    /// The thermal model from a warm-up soak in one orientation (offset polynomial in T); px4 / ardupilot-tcal exports.
    Thermal(accelcal::cmd::thermal::Args),
    /// A simulated accelerometer on a pty, in a file or on stdout (known truth, scripted poses, faults).
    Simulate(Box<accelcal::cmd::simulate::Args>),
    /// Guided calibration: asks for the most useful orientation, shows progress, saves when done.
    Session(accelcal::cmd::session::Args),
    /// Compare an estimate with the true parameters: errors, σ, worst-case |a| error.
    Compare(accelcal::cmd::compare::Args),
    /// The serial ports of this machine (by-id path, USB vid:pid, serial) and an `[input]` table for each.
    Ports(accelcal::cmd::ports::Args),
    /// The calibrations in the archive (SQLite): list them, or `show ROW` for one in full.
    Results(accelcal::cmd::results::Args),
    /// What arrives on a port (or in a file, on stdin) and how it decodes: before configuring it.
    Probe(accelcal::cmd::probe::Args),
    /// Every rig's calibrations from an MQTT broker into one archive (persistent session).
    Collect(accelcal::cmd::collect::Args),
    /// The rigs on an MQTT broker: a live table, or `--json` for one snapshot.
    Fleet(accelcal::cmd::fleet::Args),
}

fn main() -> ExitCode {
    quiet_broken_pipe();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(a) => accelcal::cmd::demo::run(a),
        Command::Bound(a) => accelcal::cmd::bound::run(a),
        Command::Run(a) => accelcal::cmd::run::run(a),
        Command::Replay(a) => accelcal::cmd::replay::run(a),
        Command::CheckConfig(a) => accelcal::cmd::check_config::run(a),
        Command::Fit(a) => accelcal::cmd::fit::run(a),
        Command::Noise(a) => accelcal::cmd::noise::run(a),
        Command::Thermal(a) => accelcal::cmd::thermal::run(a),
        Command::Simulate(a) => accelcal::cmd::simulate::run(*a),
        Command::Compare(a) => accelcal::cmd::compare::run(a),
        Command::Session(a) => accelcal::cmd::session::run(a),
        Command::Results(a) => accelcal::cmd::results::run(a),
        Command::Probe(a) => accelcal::cmd::probe::run(a),
        Command::Collect(a) => accelcal::cmd::collect::run(a),
        Command::Fleet(a) => accelcal::cmd::fleet::run(a),
        Command::Ports(a) => accelcal::cmd::ports::run(a),
    };
    accelcal::cmd::finish(result)
}

/// `accelcal fit LOG | head -1`: when the reader goes away, `println!` panics on EPIPE (Rust
/// ignores SIGPIPE). Like `cat` or `grep` under a shell, end quietly instead — with 0, since
/// the reader got what it asked for.
fn quiet_broken_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let p = info.payload();
        let msg = p
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| p.downcast_ref::<&str>().copied())
            .unwrap_or("");
        if msg.contains("failed printing to stdout") && msg.contains("Broken pipe") {
            std::process::exit(0);
        }
        default(info)
    }));
}
