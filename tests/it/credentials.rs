//! Password files every user of the machine may read: `check-config` and the daemon's start
//! name the file, its mode and the `chmod` that fixes it; a private file says nothing. Real
//! files with real modes, the real binary.

use crate::common;

use common::*;
use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

const T: Duration = Duration::from_secs(20);

fn chmod(p: &Path, mode: u32) {
    std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode)).expect("chmod");
}

/// `check-config FILE`: exit code and stderr.
fn check_config(cfg: &Path) -> (i32, String) {
    let o = Command::new(BIN)
        .arg("check-config")
        .arg(cfg)
        .output()
        .expect("check-config");
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn a_password_file_others_may_read_is_warned_at_check_config_and_at_start() {
    let d = tempdir();
    let link = d.path().join("ttyACM0");
    let _dev = Device::plug(&link);
    let pw = d.path().join("mqtt-password");
    std::fs::write(&pw, "s3cret\n").expect("password file");
    // Nothing listens there: the daemon starts and retries the broker.
    let port = common::broker::free_port();
    let cfg = config(
        d.path(),
        &link,
        "",
        &format!(
            "\n[mqtt]\nurl = \"mqtt://127.0.0.1:{port}\"\nrig = \"bench-1\"\nusername = \"rig\"\n\
             password_file = \"mqtt-password\"\n"
        ),
    );
    let fix = format!("chmod 600 {}", pw.display());

    chmod(&pw, 0o644);
    let (code, err) = check_config(&cfg);
    assert_eq!(code, 0, "a warning, not a refusal: {err}");
    assert!(
        err.contains("warning: mqtt.password_file: ")
            && err.contains("is mode 0644, readable by every user of this machine")
            && err.contains(&fix),
        "{err}"
    );
    assert!(!err.contains("s3cret"), "{err}");
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    c.wait("a status", T, |v| is_event(v, "status"));
    let log = eventually("the warning in the log", T, || {
        let l = daemon.log_text();
        l.contains(&fix).then_some(l)
    });
    assert!(log.contains("WARN") && log.contains("mode 0644"), "{log}");
    assert!(daemon.stop().success());

    chmod(&pw, 0o600);
    let (code, err) = check_config(&cfg);
    assert_eq!(code, 0, "{err}");
    assert!(
        !err.contains("password_file"),
        "a private file is fine: {err}"
    );
    let daemon = Daemon::start(&cfg, &[]);
    let mut c = Client::connect(&d.path().join("events.sock"));
    c.wait("a status", T, |v| is_event(v, "status"));
    let log = daemon.log.clone();
    assert!(daemon.stop().success());
    let text = std::fs::read_to_string(&log).expect("log");
    assert!(
        !text.contains("chmod 600"),
        "a private file is fine: {text}"
    );
}
