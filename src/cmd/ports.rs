//! `accelcal ports`: the serial ports of this machine, what is behind each, and the `[input]`
//! table to paste into the daemon's configuration.

use crate::ports::{describe, scan};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Print the ports as JSON: `{"ports": [{"path", "by_id", "kind", "driver", "usb":
    /// {"vid", "pid", "serial", "manufacturer", "product", "interface"}, "snippet"}]}`.
    #[arg(long)]
    pub json: bool,
    /// The sysfs root to scan (for tests on a prepared tree).
    #[arg(long, default_value = "/sys", hide = true)]
    pub sysfs: PathBuf,
    /// The device directory (`/dev`) the port nodes and `serial/by-id` links are in.
    #[arg(long, default_value = "/dev", hide = true)]
    pub devfs: PathBuf,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let ports = scan(&a.sysfs, &a.devfs);
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({ "ports": ports }))?
        );
        return Ok(ExitCode::SUCCESS);
    }
    if ports.is_empty() {
        println!("no serial ports found (plug the device in; USB adapters appear as /dev/ttyUSB* or /dev/ttyACM*)");
        return Ok(ExitCode::SUCCESS);
    }
    for (i, p) in ports.iter().enumerate() {
        if i > 0 {
            println!();
        }
        println!("{}", describe(p));
        for l in &p.by_id {
            println!("  by-id {}", l.display());
        }
        for l in p.snippet.lines() {
            println!("    {l}");
        }
    }
    Ok(ExitCode::SUCCESS)
}
