//! The checks serde cannot express: combinations of keys, and two keys naming one file.

use super::ranges::{int, real, Low::Closed};
use super::*;

impl Config {
    /// Checks serde cannot express: the key path and what is wrong, for the first one.
    pub(super) fn validate(&self) -> Result<(), KeyError> {
        self.check_empty_paths()?;
        check_input_source(&self.input)?;
        check_input_format(&self.input)?;
        self.check_ranges()?;
        self.still
            .validate()
            .map_err(|m| KeyError::new("still", m))?;
        check_gravity(&self.fit)?;
        self.check_outputs()?;
        self.check_tables()
    }

    /// A path or port given as `""` (or only spaces) is refused by name: an empty
    /// `output.file` would be a write to the directory itself, an empty `input.port` an open
    /// of nothing retried forever. A path with a NUL byte names no file (`open(2)` cannot
    /// take it): refused here rather than failing at the first write.
    fn check_empty_paths(&self) -> Result<(), KeyError> {
        let blank = |s: &str| s.trim().is_empty();
        let os = |p: Option<&std::path::Path>| p.map(|p| p.as_os_str().as_encoded_bytes().to_vec());
        let every: [(&str, Option<Vec<u8>>); 11] = [
            (
                "input.port",
                self.input.port.as_ref().map(|p| p.as_bytes().to_vec()),
            ),
            ("input.file", os(self.input.file.as_deref())),
            ("output.file", os(self.output.file.as_deref())),
            ("output.socket", os(self.output.socket.as_deref())),
            ("output.dir", os(self.output.dir.as_deref())),
            (
                "record.path",
                os(self.record.as_ref().map(|r| r.path.as_path())),
            ),
            ("fit.thermal_model", os(self.fit.thermal_model.as_deref())),
            ("state.path", os(Some(self.state.path.as_path()))),
            (
                "archive.path",
                os(self.archive.as_ref().and_then(|a| a.path.as_deref())),
            ),
            (
                "archive.password_file",
                os(self
                    .archive
                    .as_ref()
                    .and_then(|a| a.password_file.as_deref())),
            ),
            (
                "mqtt.password_file",
                os(self.mqtt.as_ref().and_then(|m| m.password_file.as_deref())),
            ),
        ];
        if let Some((key, _)) = every
            .iter()
            .find(|(_, v)| v.as_ref().is_some_and(|b| b.contains(&0)))
        {
            return Err(KeyError::new(
                *key,
                "contains a NUL byte (\\u0000), which no file name can hold: give a path without it",
            ));
        }
        let paths: [(&str, Option<&str>); 7] = [
            ("input.port", self.input.port.as_deref()),
            (
                "input.file",
                self.input.file.as_deref().and_then(|p| p.to_str()),
            ),
            (
                "output.file",
                self.output.file.as_deref().and_then(|p| p.to_str()),
            ),
            (
                "output.socket",
                self.output.socket.as_deref().and_then(|p| p.to_str()),
            ),
            (
                "output.dir",
                self.output.dir.as_deref().and_then(|p| p.to_str()),
            ),
            (
                "record.path",
                self.record.as_ref().and_then(|r| r.path.to_str()),
            ),
            (
                "fit.thermal_model",
                self.fit.thermal_model.as_deref().and_then(|p| p.to_str()),
            ),
        ];
        match paths.iter().find(|(_, v)| v.is_some_and(blank)) {
            Some((key, _)) => Err(KeyError::new(
                *key,
                "is empty: give a path, or leave the key out",
            )),
            None => Ok(()),
        }
    }

    /// `[output]`, `[record]` and `[log]` values beyond their ranges.
    fn check_outputs(&self) -> Result<(), KeyError> {
        if self.output.client_queue == 0 {
            return Err(KeyError::new("output.client_queue", "must be > 0"));
        }
        if let Some(t) = &self.output.tcp {
            if t.parse::<std::net::SocketAddr>().is_err() {
                return Err(KeyError::new(
                    "output.tcp",
                    format!("`{t}` is not an address like 127.0.0.1:2947"),
                ));
            }
        }
        if let Some(r) = &self.record {
            if r.max_bytes == 0 {
                return Err(KeyError::new("record.max_bytes", "must be > 0"));
            }
        }
        if !matches!(
            self.log.level.as_str(),
            "error" | "warn" | "info" | "debug" | "trace"
        ) {
            return Err(KeyError::new(
                "log.level",
                "must be error, warn, info, debug or trace",
            ));
        }
        Ok(())
    }

    /// The rig's keys and the `[mqtt]`, `[metrics]` and `[archive]` tables, each checked by
    /// its own type.
    fn check_tables(&self) -> Result<(), KeyError> {
        check_rig_keys(self)?;
        if let Some(m) = &self.mqtt {
            m.check()?;
            int("mqtt.queue", m.queue as u64, 16, 1_000_000, " events")?;
            real(
                "mqtt.keep_alive_s",
                m.keep_alive_s,
                Closed(5.0),
                3600.0,
                " s",
            )?;
            real(
                "mqtt.reconnect_max_s",
                m.reconnect_max_s,
                Closed(0.1),
                600.0,
                " s",
            )?;
        }
        if let Some(m) = &self.metrics {
            m.check()?;
        }
        if let Some(a) = &self.archive {
            a.check()?;
        }
        Ok(())
    }

    /// Two keys naming one file would overwrite each other: the state with the parameters
    /// (after a kill -9 the poses are gone), or the recording appended to the file being
    /// replayed and read back. Checked on the resolved paths.
    pub(super) fn check_collisions(&self) -> Result<(), KeyError> {
        // The replayed input first: the recording appended to it would be read back.
        let mut files: Vec<(&str, &Path)> = Vec::new();
        if let Some(f) = &self.input.file {
            files.push(("input.file", f));
        }
        files.extend(self.written_files());
        for (k, (key, path)) in files.iter().enumerate() {
            if let Some((first, _)) = files[..k].iter().find(|(_, p)| same_file(p, path)) {
                return Err(KeyError::new(
                    key.to_string(),
                    format!("{} is also {first}: give each its own file", path.display()),
                ));
            }
        }
        Ok(())
    }
}

/// The same file: the same place once `.`, `..` and symbolic links are resolved (for a file
/// that does not exist yet, through its directory), or the same inode (a hard link).
pub(super) fn same_file(a: &Path, b: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    if a == b || resolved(a) == resolved(b) {
        return true;
    }
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
        _ => false,
    }
}

/// `p` with its directory resolved by the filesystem where it exists, and `.`/`..` removed
/// by hand where it does not (`sub/../state.json` is `state.json` whether or not `sub` exists).
pub(super) fn resolved(p: &Path) -> PathBuf {
    use std::path::Component;
    if let Ok(c) = std::fs::canonicalize(p) {
        return c;
    }
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                if !out.pop() {
                    out.push("..");
                }
            }
            other => out.push(other.as_os_str()),
        }
    }
    match (out.parent(), out.file_name()) {
        (Some(dir), Some(name)) => match std::fs::canonicalize(if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        }) {
            Ok(d) => d.join(name),
            Err(_) => out,
        },
        _ => out,
    }
}

/// The `[input]` keys of a phone, checked: the key path and what is wrong.
pub(super) fn check_phone_keys(i: &Input) -> Result<(), KeyError> {
    let err = |k: &str, m: &str| Err(KeyError::new(format!("input.{k}"), m));
    let Some(url) = &i.phyphox else {
        for (k, set) in [
            ("poll_interval_s", i.poll_interval_s.is_some()),
            ("phyphox_timeout_s", i.phyphox_timeout_s.is_some()),
            ("autostart", i.autostart),
        ] {
            if set {
                return err(k, "only with `phyphox`");
            }
        }
        return Ok(());
    };
    if url.starts_with("https://") {
        return err(
            "phyphox",
            "phyphox serves plain http (e.g. \"http://192.168.1.23:8080\"), not https",
        );
    }
    let host = url.strip_prefix("http://").unwrap_or("");
    if host.is_empty() || host.starts_with('/') || host.contains(char::is_whitespace) {
        return err(
            "phyphox",
            "expected the address phyphox shows under \"Allow remote access\", e.g. \"http://192.168.1.23:8080\"",
        );
    }
    if let Some(p) = i.poll_interval_s {
        if !(p.is_finite() && p > 0.0 && p <= 10.0) {
            return err("poll_interval_s", "must be > 0 and ≤ 10 (seconds)");
        }
    }
    if let Some(t) = i.phyphox_timeout_s {
        if !(t.is_finite() && t > 0.0 && t <= 60.0) {
            return err("phyphox_timeout_s", "must be > 0 and ≤ 60 (seconds)");
        }
    }
    if i.columns.is_some() || i.format != Format::Text {
        let k = if i.columns.is_some() {
            "columns"
        } else {
            "format"
        };
        return err(
            k,
            "not used with `phyphox` (its samples come as time and three axes)",
        );
    }
    Ok(())
}

/// Checks of the rig's keys, for `Config::validate`: the key path and what is wrong.
pub(super) fn check_rig_keys(cfg: &Config) -> Result<(), KeyError> {
    if let Some(p) = &cfg.input.id_line {
        crate::identity::IdScanner::new(p).map_err(|e| KeyError::new("input.id_line", e))?;
        if cfg.input.format != Format::Text {
            return Err(KeyError::new("input.id_line", "only for format = \"text\""));
        }
    }
    if let Some(a) = &cfg.accept {
        a.check().map_err(|e| {
            let key = e.split(' ').next().unwrap_or("accept").to_string();
            KeyError::new(key, e)
        })?;
    }
    Ok(())
}

/// Exactly one source, and the serial line's settings.
fn check_input_source(i: &Input) -> Result<(), KeyError> {
    let n = [
        i.port.is_some(),
        i.vid.is_some() || i.pid.is_some(),
        i.file.is_some(),
        i.phyphox.is_some(),
    ]
    .iter()
    .filter(|b| **b)
    .count();
    if n == 0 {
        return Err(KeyError::new(
            "input.port",
            "missing: give `port` (a device path or \"-\" for stdin), `vid` and `pid`, `file`, \
             or `phyphox`",
        ));
    }
    if n > 1 {
        return Err(KeyError::new(
            "input.port",
            "give only one of `port`, `vid`/`pid`, `file` and `phyphox`",
        ));
    }
    if i.vid.is_some() != i.pid.is_some() {
        let k = if i.vid.is_none() { "vid" } else { "pid" };
        return Err(KeyError::new(
            format!("input.{k}"),
            "missing: `vid` and `pid` go together",
        ));
    }
    if i.serial.is_some() && i.vid.is_none() {
        return Err(KeyError::new(
            "input.serial",
            "`serial` needs `vid` and `pid`",
        ));
    }
    if i.baud == 0 {
        return Err(KeyError::new("input.baud", "must be > 0"));
    }
    if !(5..=8).contains(&i.data_bits) {
        return Err(KeyError::new("input.data_bits", "must be 5, 6, 7 or 8"));
    }
    if !(1..=2).contains(&i.stop_bits) {
        return Err(KeyError::new("input.stop_bits", "must be 1 or 2"));
    }
    if !(i.reconnect_max_s.is_finite() && i.reconnect_max_s > 0.0 && i.reconnect_max_s <= 1.0) {
        return Err(KeyError::new(
            "input.reconnect_max_s",
            "must be > 0 and ≤ 1 (seconds)",
        ));
    }
    if let Some(r) = i.rate_hz {
        if !(r.is_finite() && r > 0.0) {
            return Err(KeyError::new("input.rate_hz", "must be > 0"));
        }
    }
    Ok(())
}

/// The keys that belong to one format only, and pacing.
fn check_input_format(i: &Input) -> Result<(), KeyError> {
    check_phone_keys(i)?;
    match i.format {
        Format::Text if i.phyphox.is_some() => {}
        Format::Text => {
            if i.columns.is_none() {
                return Err(KeyError::new(
                    "input.columns",
                    "missing: text input needs a column map, e.g. \"t,x,y,z\"",
                ));
            }
        }
        Format::Witmotion | Format::Mavlink | Format::Xsens | Format::Vectornav | Format::Mip => {
            // `columns` is tolerated (the daemon warns): it is among the keys every text
            // config has, and a rig switching format keeps its file otherwise intact.
            for (k, set) in [
                ("time_unit", i.time_unit.is_some()),
                ("label", i.label.is_some()),
            ] {
                if set {
                    return Err(KeyError::new(
                        format!("input.{k}"),
                        "only for format = \"text\"",
                    ));
                }
            }
        }
    }
    if i.format != Format::Mavlink {
        for (k, set) in [
            ("message", i.message.is_some()),
            ("instance", i.instance.is_some()),
            ("sysid", i.sysid.is_some()),
            ("compid", i.compid.is_some()),
            ("request_stream", i.request_stream.is_some()),
        ] {
            if set {
                return Err(KeyError::new(
                    format!("input.{k}"),
                    "only for format = \"mavlink\"",
                ));
            }
        }
    }
    if i.pace == Pace::Rate && i.format.is_imu_protocol() {
        return Err(KeyError::new(
            "input.pace",
            "pace = \"rate\" is for text and WitMotion; the IMU protocols' frames vary in \
             length (use pace = \"fast\")",
        ));
    }
    if i.pace == Pace::Rate && i.rate_hz.is_none() {
        return Err(KeyError::new(
            "input.pace",
            "pace = \"rate\" needs `rate_hz`",
        ));
    }
    Ok(())
}

/// `g` or a latitude (with an optional height), each plausible.
fn check_gravity(f: &Fit) -> Result<(), KeyError> {
    if f.g.is_some() && f.latitude_deg.is_some() {
        return Err(KeyError::new(
            "fit.g",
            "give either `g` or `latitude_deg`, not both",
        ));
    }
    if f.height_m.is_some() && f.latitude_deg.is_none() {
        return Err(KeyError::new("fit.height_m", "needs `latitude_deg`"));
    }
    if let Some(g) = f.g {
        if !(g.is_finite() && (5.0..=15.0).contains(&g)) {
            return Err(KeyError::new(
                "fit.g",
                format!("{g} m/s² is not a plausible g"),
            ));
        }
    }
    if let Some(l) = f.latitude_deg {
        if !(l.is_finite() && (-90.0..=90.0).contains(&l)) {
            return Err(KeyError::new("fit.latitude_deg", "must be within ±90"));
        }
    }
    Ok(())
}
