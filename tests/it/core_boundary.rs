//! The core crate is I/O-free by construction, not by convention: nothing that does I/O, keeps
//! time or starts threads may enter its dependency tree or its source. These tests read the
//! real `cargo tree` and the real source files, so a new dependency or a `std::fs` call in
//! `crates/accelcal-core` fails the suite.

use std::path::{Path, PathBuf};
use std::process::Command;

/// Crates that do I/O, time, terminal output or randomness (and their families).
const FORBIDDEN_CRATES: [&str; 6] = [
    "tokio",
    "clap",
    "serialport",
    "plotters",
    "indicatif",
    "rand",
];

/// What the core's source must not name: files, sockets, the wall clock, threads.
const FORBIDDEN_PATHS: [&str; 4] = ["std::fs", "std::net", "SystemTime", "std::thread"];

fn core_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("crates/accelcal-core")
}

/// The crate names in `cargo tree --prefix none` output (`name vX.Y.Z (path)` per line).
fn tree_crates(tree: &str) -> Vec<String> {
    tree.lines()
        .filter_map(|l| l.split_whitespace().next())
        .map(str::to_string)
        .collect()
}

/// The forbidden crates among `names`: an exact name or one of its family (`rand_core`,
/// `tokio-util`, `clap_builder`).
fn forbidden_in(names: &[String]) -> Vec<String> {
    let mut bad: Vec<String> = names
        .iter()
        .filter(|n| {
            FORBIDDEN_CRATES.iter().any(|f| {
                n.as_str() == *f
                    || n.strip_prefix(f)
                        .is_some_and(|rest| rest.starts_with('_') || rest.starts_with('-'))
            })
        })
        .cloned()
        .collect();
    bad.sort();
    bad.dedup();
    bad
}

/// Lines of `src` naming a forbidden path, either spelled out (`std::fs::read`) or inside a
/// grouped import (`use std::{fs, io}`).
fn forbidden_lines(src: &str) -> Vec<(usize, String)> {
    let mut hits = Vec::new();
    for (i, line) in src.lines().enumerate() {
        let squeezed: String = line.chars().filter(|c| !c.is_whitespace()).collect();
        let direct = FORBIDDEN_PATHS.iter().any(|p| squeezed.contains(p));
        let grouped = squeezed.split("std::{").skip(1).any(|group| {
            let group = group.split('}').next().unwrap_or("");
            group.split(',').any(|item| {
                ["fs", "net", "thread"].contains(&item.split("::").next().unwrap_or(""))
            }) || group.contains("SystemTime")
        });
        if direct || grouped {
            hits.push((i + 1, line.trim().to_string()));
        }
    }
    hits
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("read core source directory") {
        let path = entry.expect("directory entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn core_dependency_tree_has_no_io_time_or_thread_crates() {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "tree",
            "-p",
            "accelcal-core",
            "-e",
            "normal",
            "--prefix",
            "none",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run cargo tree");
    assert!(
        out.status.success(),
        "cargo tree failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let tree = String::from_utf8(out.stdout).expect("utf-8 tree");
    let names = tree_crates(&tree);
    assert_eq!(
        names.first().map(String::as_str),
        Some("accelcal-core"),
        "{tree}"
    );
    assert!(names.iter().any(|n| n == "nalgebra"), "{tree}");
    let bad = forbidden_in(&names);
    assert!(bad.is_empty(), "the core depends on {bad:?}:\n{tree}");
}

#[test]
fn core_source_names_no_files_sockets_clock_or_threads() {
    let mut files = Vec::new();
    rust_files(&core_dir().join("src"), &mut files);
    assert!(files.len() > 10, "found only {files:?}");
    let mut hits = Vec::new();
    for f in &files {
        let src = std::fs::read_to_string(f).expect("read core source");
        for (line, text) in forbidden_lines(&src) {
            hits.push(format!("{}:{line}: {text}", f.display()));
        }
    }
    assert!(hits.is_empty(), "I/O in the core:\n{}", hits.join("\n"));
}

#[test]
fn the_checks_catch_what_they_look_for() {
    let names: Vec<String> = [
        "accelcal-core",
        "nalgebra",
        "rand_core",
        "tokio-util",
        "randomize",
    ]
    .map(String::from)
    .to_vec();
    assert_eq!(forbidden_in(&names), ["rand_core", "tokio-util"]);
    let src = "use std::fs::File;\nuse std::{io, net::TcpStream};\nlet t = std::time::SystemTime::now();\nuse std::{ thread };\nuse std::io::Read;\n// fsync\n";
    let lines: Vec<usize> = forbidden_lines(src).into_iter().map(|(l, _)| l).collect();
    assert_eq!(lines, [1, 2, 3, 4]);
}
