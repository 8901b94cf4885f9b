//! `kill -9` of the rig daemon and of the lab's collector at seeded random moments of a run
//! of units. Not part of `cargo test` (`tests/it/kill_run.rs` runs a small one):
//!
//! ```text
//! cargo run --release --example kill_run -- --units 100 --daemon-kills 10 --collector-kills 10
//! ```
//!
//! A rig daemon (the release binary, or `--bin`) reads the simulator's ptys one unit after
//! another (an id line per unit, `--poses` holds of `--hold-s` at `--speed`× real time),
//! archives into its SQLite and publishes to a real mosquitto on loopback; `accelcal collect`
//! archives the broker's messages into the lab's SQLite. Both are killed with SIGKILL at
//! seeded moments (a unit and an offset into it) and started again at once. At the end every
//! unit must be in the rig's archive once and in the lab's archive once, at the same pose
//! count. Prints the table; exits 1 otherwise.

#[path = "common/kill_run.rs"]
mod kill_run;
#[path = "common/release_bin.rs"]
mod release_bin;

use clap::Parser;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(about = "kill -9 of the daemon and the collector during a run of units")]
struct Args {
    #[arg(long, default_value_t = 100)]
    units: usize,
    #[arg(long, default_value_t = 10)]
    daemon_kills: usize,
    #[arg(long, default_value_t = 10)]
    collector_kills: usize,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Poses per unit.
    #[arg(long, default_value_t = 20)]
    poses: usize,
    /// Each hold (simulated seconds; a restarted daemon learns the noise floor from ~2 s of
    /// stillness before it takes poses again).
    #[arg(long, default_value_t = 2.5)]
    hold_s: f64,
    /// The simulator's pace, times real time.
    #[arg(long, default_value_t = 30.0)]
    speed: f64,
    /// Give up after this many seconds.
    #[arg(long, default_value_t = 900.0)]
    max_s: f64,
    /// The accelcal binary; default: build and use target/release/accelcal.
    #[arg(long)]
    bin: Option<PathBuf>,
    /// Keep the temp dir (logs, archives) and print its path.
    #[arg(long)]
    keep: bool,
}

fn main() {
    let a = Args::parse();
    let bin = release_bin::release_bin(a.bin.as_deref());
    let mut d = tempfile::tempdir().expect("tempdir");
    if a.keep {
        d.disable_cleanup(true);
        eprintln!("keeping {}", d.path().display());
    }
    let plan = kill_run::Plan {
        bin,
        units: a.units,
        daemon_kills: a.daemon_kills,
        collector_kills: a.collector_kills,
        seed: a.seed,
        poses: a.poses,
        hold_s: a.hold_s,
        speed: a.speed,
        max: Duration::from_secs_f64(a.max_s),
        dir: d.path().to_path_buf(),
    };
    let out = kill_run::run(&plan);
    println!("{}", out.table(&plan));
    if !out.ok() {
        std::process::exit(1);
    }
}
