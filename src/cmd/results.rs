//! `accelcal results`: the calibrations in the archive, as a table, JSON or CSV, and one of
//! them in full (`results show ROW`).

use crate::archive::{Archive, Filter, Location, Row};
use anyhow::{bail, Context};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = false)]
pub struct Args {
    #[command(subcommand)]
    pub command: Option<Sub>,
    /// The archive: an SQLite file, or a PostgreSQL server (`postgres://USER@HOST/DATABASE`).
    /// Default: `[archive]` of --config.
    #[arg(long, global = true)]
    pub archive: Option<String>,
    /// A daemon configuration whose `[archive]` (`path` or `url`) to read.
    #[arg(long, global = true)]
    pub config: Option<PathBuf>,
    /// Only this unit.
    #[arg(long)]
    pub device: Option<String>,
    /// Only calibrations started at or after this UTC time (`2026-12-13` or `2026-12-13T12:00:00Z`).
    #[arg(long)]
    pub since: Option<String>,
    /// One JSON array, documents included.
    #[arg(long, conflicts_with = "csv")]
    pub json: bool,
    /// CSV with a header line (no documents).
    #[arg(long)]
    pub csv: bool,
}

#[derive(clap::Subcommand, Debug)]
pub enum Sub {
    /// Print one calibration: every column and its parameters document.
    Show {
        /// The row number (`id` in the list).
        row: i64,
    },
}

fn archive_location(a: &Args) -> anyhow::Result<Location> {
    if let Some(p) = &a.archive {
        return Location::parse(p).map_err(|e| anyhow::anyhow!("--archive {e}"));
    }
    let Some(c) = &a.config else {
        bail!("give --archive PATH (or postgres://…) or --config FILE (with an [archive] table)");
    };
    let cfg = crate::config::Config::load(c).map_err(|e| anyhow::anyhow!("{e}"))?;
    match cfg.archive {
        Some(ar) => crate::archive::Location::of(&ar).map_err(|e| anyhow::anyhow!("{e}")),
        None => bail!("{}: no [archive] table", c.display()),
    }
}

/// `2026-12-13`, `2026-12-13T12`, … `2026-12-13T12:00:00Z`: a prefix of the stored form, so
/// string order is time order.
fn check_since(s: &str) -> anyhow::Result<()> {
    let full = "0000-00-00T00:00:00Z";
    let shape_ok = s.len() >= 10
        && s.len() <= full.len()
        && s.bytes().zip(full.bytes()).all(|(c, f)| {
            if f == b'0' {
                c.is_ascii_digit()
            } else {
                c == f
            }
        });
    if !shape_ok {
        bail!("--since {s:?}: expected a UTC time like 2026-12-13 or 2026-12-13T12:00:00Z");
    }
    Ok(())
}

fn opt<T: std::fmt::Display>(v: &Option<T>) -> String {
    v.as_ref().map(|x| x.to_string()).unwrap_or_default()
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

const CSV_HEADER: &str = "id,device,rig,started_utc,finished_utc,state,reason,verdict,failed,poses,rms_ms2,holdout_rel,temp_mean_c,temp_min_c,temp_max_c,version,key";

fn csv_line(r: &Row) -> String {
    let c = &r.record;
    [
        r.id.to_string(),
        c.device.clone(),
        c.rig.clone(),
        c.started_utc.clone(),
        opt(&c.finished_utc),
        c.state.clone(),
        opt(&c.reason),
        opt(&c.verdict),
        opt(&c.failed),
        c.poses.to_string(),
        opt(&c.rms_ms2),
        opt(&c.holdout_rel),
        opt(&c.temp_mean_c),
        opt(&c.temp_min_c),
        opt(&c.temp_max_c),
        c.version.clone(),
        c.key.clone(),
    ]
    .iter()
    .map(|s| csv_field(s))
    .collect::<Vec<_>>()
    .join(",")
}

/// A row as JSON with its document as an object, not a string.
fn json_row(r: &Row) -> serde_json::Value {
    let mut v = serde_json::to_value(r).unwrap_or_default();
    if let Some(m) = v.as_object_mut() {
        let doc = serde_json::from_str(&r.record.document).unwrap_or(serde_json::Value::Null);
        m.insert("document".into(), doc);
    }
    v
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let path = archive_location(&a)?;
    let ar = Archive::connect_existing(&path).map_err(|e| anyhow::anyhow!("{e}"))?;
    if let Some(Sub::Show { row }) = a.command {
        return show(&ar, row, a.json);
    }
    if let Some(s) = &a.since {
        check_since(s)?;
    }
    let rows = ar
        .list(&Filter {
            device: a.device.clone(),
            since_utc: a.since.clone(),
        })
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| "listing".to_string())?;
    if a.json {
        let v: Vec<serde_json::Value> = rows.iter().map(json_row).collect();
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else if a.csv {
        println!("{CSV_HEADER}");
        for r in &rows {
            println!("{}", csv_line(r));
        }
    } else {
        print_table(&rows);
        eprintln!("accelcal: {} calibration(s) in {}", rows.len(), path);
    }
    Ok(ExitCode::SUCCESS)
}

/// `results show ROW`: every column of one calibration, then its parameters document (or
/// the row as JSON).
fn show(ar: &Archive, row: i64, json: bool) -> anyhow::Result<ExitCode> {
    let r = ar.get(row).map_err(|e| anyhow::anyhow!("{e}"))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&json_row(&r))?);
        return Ok(ExitCode::SUCCESS);
    }
    let c = &r.record;
    println!("calibration {} of {} on {}", r.id, c.device, c.rig);
    println!("  state        {}", c.state);
    if let Some(why) = &c.reason {
        println!("  reason       {why}");
    }
    println!(
        "  verdict      {}",
        c.verdict.as_deref().unwrap_or("(no limits)")
    );
    if let Some(f) = &c.failed {
        println!("  failed       {f}");
    }
    println!("  started      {}", c.started_utc);
    println!(
        "  finished     {}",
        c.finished_utc.as_deref().unwrap_or("(open)")
    );
    println!("  poses        {}", c.poses);
    println!("  RMS          {} m/s²", opt(&c.rms_ms2));
    println!("  held-out     {}", opt(&c.holdout_rel));
    if c.temp_mean_c.is_some() {
        println!(
            "  temperature  {} °C (min {}, max {})",
            opt(&c.temp_mean_c),
            opt(&c.temp_min_c),
            opt(&c.temp_max_c)
        );
    }
    println!("  accelcal     {}", c.version);
    println!("  key          {}", c.key);
    println!("{}", c.document);
    Ok(ExitCode::SUCCESS)
}

/// The human table: one calibration per line under a header.
fn print_table(rows: &[Row]) {
    println!(
        "{:>4}  {:<24} {:<11} {:<7} {:>5} {:>10} {:>9}  {:<20} {:<20}",
        "id", "device", "state", "verdict", "poses", "RMS m/s²", "held-out", "started", "finished"
    );
    for r in rows {
        let c = &r.record;
        println!(
            "{:>4}  {:<24} {:<11} {:<7} {:>5} {:>10} {:>9}  {:<20} {:<20}",
            r.id,
            c.device,
            c.state,
            c.verdict.as_deref().unwrap_or("-"),
            c.poses,
            c.rms_ms2.map_or("-".into(), |x| format!("{x:.2e}")),
            c.holdout_rel
                .map_or("-".into(), |x| format!("{:.3} %", 100.0 * x)),
            c.started_utc,
            c.finished_utc.as_deref().unwrap_or("-")
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_since_accepts_prefixes_of_utc_times_only() {
        for ok in ["2026-12-13", "2026-12-13T12", "2026-12-13T12:00:00Z"] {
            assert!(check_since(ok).is_ok(), "{ok}");
        }
        for bad in ["yesterday", "13/12/2026", "2026-12-1", "2026-12-13 12:00"] {
            assert!(check_since(bad).is_err(), "{bad}");
        }
        assert_eq!(csv_field("a,b"), "\"a,b\"");
        assert_eq!(csv_field("say \"x\""), "\"say \"\"x\"\"\"");
    }
}
