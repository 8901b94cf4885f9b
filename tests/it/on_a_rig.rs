//! The README's "On a rig" section, run as written: its shell block with `sudo` dropped and
//! every absolute path moved under a temporary prefix (what a package build's DESTDIR does),
//! the test's own build of the binary standing in for `cargo build`, and the `systemctl`
//! lines left out (systemd is not PID 1 here). Then both instances the section configures
//! run side by side from the installed template, each on its own pty behind the link the udev
//! rule would make, and each must calibrate its own simulated sensor into its own directory.

use crate::common;

use accelcal::params_doc::ParamsDoc;
use accelcal::params_file::ParamsDocFile;
use common::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const T: Duration = Duration::from_secs(90);

/// The first ```sh block of the README section headed `## On a rig`.
fn on_a_rig_commands() -> Vec<String> {
    let readme = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md"))
        .expect("README.md");
    let section = readme
        .split("\n## On a rig\n")
        .nth(1)
        .expect("README has a section `## On a rig`");
    let section = section.split("\n## ").next().unwrap_or(section);
    let block = section
        .split("```sh\n")
        .nth(1)
        .and_then(|b| b.split("\n```").next())
        .expect("the section has a ```sh block");
    block.lines().map(str::to_string).collect()
}

/// One README line as it runs here, or `None` for a line that needs systemd as PID 1.
fn under_prefix(line: &str, prefix: &Path) -> Option<String> {
    let line = line.trim();
    let line = line.strip_prefix("sudo ").unwrap_or(line);
    // `systemd-sysusers` would add the group to this machine's own /etc.
    if line.is_empty() || line.starts_with("systemctl ") || line.starts_with("systemd-sysusers") {
        return None;
    }
    if line.starts_with("cargo build") {
        // The binary under test is already built; put it where `cargo build` leaves it.
        return Some(format!(
            "install -D -m 0755 '{}' target/release/accelcal",
            common::BIN
        ));
    }
    let p = prefix.display();
    Some(
        line.replace(" /usr/", &format!(" {p}/usr/"))
            .replace(" /etc/", &format!(" {p}/etc/")),
    )
}

/// A scratch copy of what a clone holds that the section uses.
fn checkout(dir: &Path) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for f in [
        "README.md",
        "config/accelcal.toml",
        "systemd/accelcal@.service",
        "systemd/accelcal.sysusers",
        "systemd/99-accelcal.rules",
    ] {
        let to = dir.join(f);
        std::fs::create_dir_all(to.parent().unwrap()).unwrap();
        std::fs::copy(root.join(f), &to).unwrap_or_else(|e| panic!("{f}: {e}"));
    }
}

fn run_script(lines: &[String], cwd: &Path, prefix: &Path) -> String {
    let script = format!("set -euo pipefail\n{}\n", lines.join("\n"));
    let path = format!(
        "{}/usr/bin:{}",
        prefix.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let o = Command::new("bash")
        .arg("-c")
        .arg(&script)
        .current_dir(cwd)
        .env("PATH", path)
        .output()
        .expect("bash");
    let out = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.status.success(), "script failed:\n{script}\n{out}");
    out
}

#[test]
fn the_readme_install_runs_and_two_instances_calibrate_side_by_side() {
    let d = tempdir();
    let src = d.path().join("clone");
    let prefix = d.path().join("root");
    checkout(&src);
    let lines: Vec<String> = on_a_rig_commands()
        .iter()
        .filter_map(|l| under_prefix(l, &prefix))
        .collect();
    assert!(
        lines.iter().any(|l| l.contains("check-config")),
        "the section checks its configs: {lines:?}"
    );
    let out = run_script(&lines, &src, &prefix);

    // `check-config` resolved each instance's own paths from the one template.
    for rig in ["rig1", "rig2"] {
        assert!(
            out.contains(&format!("/var/lib/accelcal/{rig}/state.json")),
            "check-config of {rig} shows its own state path:\n{out}"
        );
        assert!(
            out.contains(&format!("/dev/accelcal-{rig}")),
            "check-config of {rig} shows its own port:\n{out}"
        );
    }
    let bin = prefix.join("usr/bin/accelcal");
    assert!(bin.exists(), "installed binary");
    assert!(prefix.join("usr/share/doc/accelcal/README.md").exists());
    assert!(prefix.join("etc/systemd/system/accelcal@.service").exists());

    // What systemd and udev provide for each instance, under the prefix: StateDirectory=,
    // RuntimeDirectory= and the /dev/accelcal-rigN link. The installed template is pointed
    // there the same way the install lines were.
    let template = prefix.join("etc/accelcal/rig.toml");
    let text = std::fs::read_to_string(&template).expect("installed template");
    let p = prefix.display();
    let text = text
        .replace("\"/var/lib/", &format!("\"{p}/var/lib/"))
        .replace("\"/run/", &format!("\"{p}/run/"))
        .replace("\"/dev/accelcal-", &format!("\"{p}/dev/accelcal-"));
    std::fs::write(&template, text).unwrap();
    std::fs::create_dir_all(prefix.join("dev")).unwrap();

    let mut daemons = Vec::new();
    let mut sims = Vec::new();
    for (k, rig) in ["rig1", "rig2"].iter().enumerate() {
        for top in ["var/lib/accelcal", "run/accelcal"] {
            std::fs::create_dir_all(prefix.join(top).join(rig)).unwrap();
        }
        let config = prefix.join(format!("etc/accelcal/{rig}.toml"));
        assert!(config.is_symlink(), "{rig}.toml is the README's link");
        let log = d.path().join(format!("{rig}.log"));
        let daemon = Command::new(&bin)
            .args(["run", "--config"])
            .arg(&config)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .expect("daemon");
        daemons.push((daemon, log));
        let link = prefix.join(format!("dev/accelcal-{rig}"));
        let truth = d.path().join(format!("truth-{rig}.json"));
        let seed = (31 + k).to_string();
        let sim = Command::new(&bin)
            .args(["simulate", "--seed", &seed, "--poses", "26", "--fast"])
            .arg("--link")
            .arg(&link)
            .arg("--truth")
            .arg(&truth)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("simulate");
        sims.push((sim, truth));
    }
    let mut results: Vec<(PathBuf, ParamsDoc)> = Vec::new();
    for (k, rig) in ["rig1", "rig2"].iter().enumerate() {
        let st = wait_timeout(&mut sims[k].0, T).expect("the simulator ends once read");
        assert!(st.success());
        let params = prefix.join(format!("var/lib/accelcal/{rig}/params.json"));
        let doc = eventually(&format!("{rig}'s converged parameters"), T, || {
            ParamsDoc::load(&params)
                .ok()
                .filter(|d| d.state.as_ref().map(|s| s.as_str()) == Some("converged"))
        });
        assert!(
            prefix
                .join(format!("run/accelcal/{rig}/events.sock"))
                .exists(),
            "{rig}'s socket in its own runtime directory"
        );
        results.push((params, doc));
    }
    for (mut daemon, log) in daemons {
        // SAFETY: kill(2) on our own child.
        unsafe {
            libc::kill(daemon.id() as i32, libc::SIGTERM);
        }
        let st = wait_timeout(&mut daemon, Duration::from_secs(10)).expect("daemon stops");
        assert!(
            st.success(),
            "daemon exit {st:?}; log:\n{}",
            std::fs::read_to_string(&log).unwrap_or_default()
        );
    }
    // Each instance calibrated its own sensor: compare against its own truth and the other's.
    for (k, (params, _)) in results.iter().enumerate() {
        let own = &sims[k].1;
        let other = &sims[1 - k].1;
        let verdict = |truth: &Path| {
            Command::new(&bin)
                .arg("compare")
                .arg(truth)
                .arg(params)
                .output()
                .expect("compare")
                .status
                .code()
        };
        assert_eq!(
            verdict(own),
            Some(0),
            "{} against its own truth",
            params.display()
        );
        assert_ne!(
            verdict(other),
            Some(0),
            "{} is not the other rig's sensor",
            params.display()
        );
    }
}
