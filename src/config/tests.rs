use super::error::line_col;
use super::*;

const GOOD: &str = r#"
[input]
port = "tty0"
baud = 115200
format = "text"
columns = "t,x,y,z"
rate_hz = 100.0

[fit]
g = 9.81
min_poses = 12

[output]
file = "params.json"
socket = "/run/accelcal/s.sock"

[state]
path = "state.json"
"#;

fn parse(t: &str) -> Result<Config, ConfigError> {
    Config::parse(t, Path::new("/etc/a.toml"), Path::new("/etc"))
}

#[test]
fn config_paths_that_are_one_file_are_refused_however_spelled() {
    let d = tempfile::tempdir().expect("tempdir");
    let at = |t: &str| {
        Config::parse(t, &d.path().join("a.toml"), d.path())
            .err()
            .map(|e| e.to_string())
    };
    let base = "[input]\nport = \"tty0\"\nformat = \"text\"\ncolumns = \"t,x,y,z\"\n\
                [state]\npath = \"state.json\"\n";
    // The archive on the state file.
    let e = at(&format!("{base}[archive]\npath = \"state.json\"\n")).expect("refused");
    assert!(
        e.contains("archive.path") && e.contains("is also state.path"),
        "{e}"
    );
    // Through a directory that does not exist yet.
    let e = at(&format!("{base}[output]\nfile = \"sub/../state.json\"\n")).expect("refused");
    assert!(e.contains("output.file") && e.contains("state.path"), "{e}");
    // A hard link to the recording's input.
    std::fs::write(d.path().join("in.log"), "0,0,0,9.8\n").expect("write");
    std::fs::hard_link(d.path().join("in.log"), d.path().join("rec.log")).expect("link");
    let file_in = "[input]\nfile = \"in.log\"\nformat = \"text\"\ncolumns = \"t,x,y,z\"\n\
                   [state]\npath = \"state.json\"\n[record]\npath = \"rec.log\"\n";
    let e = at(file_in).expect("refused");
    assert!(e.contains("record.path") && e.contains("input.file"), "{e}");
    assert_eq!(
        at(&format!("{base}[archive]\npath = \"archive.sqlite\"\n")),
        None
    );
}

#[test]
fn config_good_resolves_paths_and_maps() {
    let c = parse(GOOD).expect("good");
    assert_eq!(c.source(), Source::Port(PathBuf::from("/etc/tty0")));
    assert_eq!(
        c.output.file.as_deref(),
        Some(Path::new("/etc/params.json"))
    );
    assert_eq!(
        c.output.socket.as_deref(),
        Some(Path::new("/run/accelcal/s.sock"))
    );
    assert_eq!(c.state.path, PathBuf::from("/etc/state.json"));
    let cc = c.core_config();
    assert_eq!(cc.fit.g, 9.81);
    assert_eq!(cc.min_poses, 12);
}

#[test]
fn config_instance_is_the_file_name_in_every_path() {
    let t = GOOD
        .replace("\"tty0\"", "\"/dev/accelcal-{instance}\"")
        .replace(
            "\"params.json\"",
            "\"/var/lib/accelcal/{instance}/params.json\"",
        )
        .replace(
            "/run/accelcal/s.sock",
            "/run/accelcal/{instance}/events.sock",
        )
        .replace("\"state.json\"", "\"{instance}/state.json\"");
    let c = Config::parse(
        &t,
        Path::new("/etc/accelcal/rig2.toml"),
        Path::new("/etc/accelcal"),
    )
    .expect("good");
    assert_eq!(c.instance, "rig2");
    assert_eq!(
        c.source(),
        Source::Port(PathBuf::from("/dev/accelcal-rig2"))
    );
    assert_eq!(
        c.output.file.as_deref(),
        Some(Path::new("/var/lib/accelcal/rig2/params.json"))
    );
    assert_eq!(
        c.output.socket.as_deref(),
        Some(Path::new("/run/accelcal/rig2/events.sock"))
    );
    assert_eq!(c.state.path, PathBuf::from("/etc/accelcal/rig2/state.json"));
    // A file name that cannot name an instance is refused where the placeholder is used…
    let e = Config::parse(&t, Path::new("/etc/my rig.toml"), Path::new("/etc")).unwrap_err();
    assert_eq!(e.key, "input.port");
    assert!(e.message.contains("not a usable instance name"), "{e}");
    assert_eq!((e.line, e.column), (3, 1));
    // …and is fine where it is not.
    assert!(Config::parse(GOOD, Path::new("/etc/my rig.toml"), Path::new("/etc")).is_ok());
}

#[test]
fn config_errors_name_place_and_key() {
    let e = parse(&GOOD.replace("baud = 115200", "baud = 115200\nbogus = 1")).unwrap_err();
    assert_eq!(
        (e.line, e.column, e.key.as_str()),
        (5, 1, "input.bogus"),
        "{e}"
    );
    let e = parse(&GOOD.replace("baud = 115200", "baud = \"fast\"")).unwrap_err();
    assert_eq!(
        (e.line, e.column, e.key.as_str()),
        (4, 8, "input.baud"),
        "{e}"
    );
    let e = parse(&GOOD.replace("port = \"tty0\"\n", "")).unwrap_err();
    assert_eq!(
        (e.line, e.column, e.key.as_str()),
        (2, 1, "input.port"),
        "{e}"
    );
    let e = parse(&GOOD.replace("[state]\npath = \"state.json\"", "")).unwrap_err();
    assert_eq!(e.key, "state", "{e}");
    let e = parse(&GOOD.replace("t,x,y,z", "t,x,x,z")).unwrap_err();
    assert_eq!((e.line, e.key.as_str()), (6, "input.columns"), "{e}");
}

#[test]
fn config_line_col_counts_characters() {
    assert_eq!(line_col("a\nbé=1", 5), (2, 3));
    assert_eq!(line_col("", 3), (1, 1));
}

mod example {
    use super::*;

    const EXAMPLE: &str = include_str!("../../config/accelcal.toml");

    #[test]
    fn config_example_parses_and_shows_every_key() {
        let c = Config::parse(
            EXAMPLE,
            Path::new("config/accelcal.toml"),
            Path::new("config"),
        )
        .expect("the example parses");
        assert!(matches!(c.source(), Source::Port(_)));
        // Every key of every table, set or commented out.
        let keys = [
            "port",
            "vid",
            "pid",
            "serial",
            "file",
            "phyphox",
            "poll_interval_s",
            "phyphox_timeout_s",
            "autostart",
            "pace",
            "exit_on_eof",
            "baud",
            "data_bits",
            "parity",
            "stop_bits",
            "exclusive",
            "reconnect_max_s",
            "format",
            "columns",
            "rate_hz",
            "time_unit",
            "label",
            "window_s",
            "min_hold_s",
            "k",
            "abs_threshold",
            "trim_s",
            "merge_deg",
            "same_deg",
            "cover_deg",
            "detect_swap",
            "max_poses",
            "g",
            "latitude_deg",
            "height_m",
            "min_poses",
            "outlier_sigma",
            "folds",
            "max_iterations",
            "max_temp_span_c",
            "sigma_offset_ms2",
            "sigma_scale_rel",
            "sigma_angle_deg",
            "holdout_rel",
            "socket",
            "tcp",
            "client_queue",
            "status_next",
            "allow_remote",
            "path",
            "max_bytes",
            "keep",
            "level",
            "url",
            "client_id",
            "site",
            "rig",
            "topic_prefix",
            "username",
            "password_file",
            "events",
            "queue",
            "keep_alive_s",
            "listen",
            "textfile",
            "textfile_interval_s",
        ];
        for k in keys {
            let shown = EXAMPLE.lines().any(|l| {
                let l = l.trim_start_matches('#').trim_start();
                l.split('=').next().map(str::trim) == Some(k)
            });
            assert!(shown, "config/accelcal.toml does not show `{k}`");
        }
        // And the struct has no key the list above forgot.
        let toml = toml::to_string(&c).expect("serialises");
        for line in toml.lines() {
            if let Some((k, _)) = line.split_once(" = ") {
                assert!(keys.contains(&k.trim()), "key `{k}` missing from the list");
            }
        }
    }
}
