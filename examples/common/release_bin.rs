//! The accelcal binary a load example drives: `--bin PATH` as given, else this checkout's
//! release build, built first (the examples measure the binary as shipped, not a dev build).

use std::path::{Path, PathBuf};
use std::process::Command;

/// `bin`, or `target/release/accelcal` (under `CARGO_TARGET_DIR` if set) after `cargo build --release --bin accelcal`.
pub fn release_bin(bin: Option<&Path>) -> PathBuf {
    if let Some(b) = bin {
        return b.to_path_buf();
    }
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let st = Command::new(cargo)
        .args(["build", "--release", "--bin", "accelcal"])
        .current_dir(dir)
        .status()
        .expect("run cargo build");
    assert!(st.success(), "cargo build --release failed");
    // Where cargo put it: `CARGO_TARGET_DIR` when the build was told another directory.
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| dir.join("target"));
    target.join("release/accelcal")
}
