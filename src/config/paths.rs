//! `{instance}` expanded and relative paths resolved against the file's directory.

use super::*;

impl Config {
    /// Replace `{instance}` in every path and name that may carry it, so that one template
    /// serves every rig on a machine (`/var/lib/accelcal/{instance}/state.json`).
    pub(super) fn expand_instance(&mut self) -> Result<(), KeyError> {
        const PLACEHOLDER: &str = "{instance}";
        let instance = self.instance.clone();
        let valid = !instance.is_empty()
            && instance
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
            && !instance.starts_with('.');
        // The keys whose value uses the placeholder when the file name cannot stand for it.
        let mut bad: Vec<&str> = Vec::new();
        let mut text = |key: &'static str, v: &mut String| {
            if v.contains(PLACEHOLDER) {
                if valid {
                    *v = v.replace(PLACEHOLDER, &instance);
                } else {
                    bad.push(key);
                }
            }
        };
        fn path_text(p: &mut PathBuf, f: &mut dyn FnMut(&mut String)) {
            if let Some(s) = p.to_str() {
                let mut s = s.to_string();
                f(&mut s);
                *p = PathBuf::from(s);
            }
        }
        if let Some(p) = self.input.port.as_mut() {
            text("input.port", p);
        }
        if let Some(p) = self.input.file.as_mut() {
            path_text(p, &mut |s| text("input.file", s));
        }
        if let Some(p) = self.output.file.as_mut() {
            path_text(p, &mut |s| text("output.file", s));
        }
        if let Some(p) = self.output.socket.as_mut() {
            path_text(p, &mut |s| text("output.socket", s));
        }
        if let Some(p) = self.output.dir.as_mut() {
            path_text(p, &mut |s| text("output.dir", s));
        }
        path_text(&mut self.state.path, &mut |s| text("state.path", s));
        if let Some(r) = self.record.as_mut() {
            path_text(&mut r.path, &mut |s| text("record.path", s));
        }
        if let Some(p) = self.fit.thermal_model.as_mut() {
            path_text(p, &mut |s| text("fit.thermal_model", s));
        }
        if let Some(a) = self.archive.as_mut() {
            if let Some(p) = a.path.as_mut() {
                path_text(p, &mut |s| text("archive.path", s));
            }
            if let Some(r) = a.rig.as_mut() {
                text("archive.rig", r);
            }
        }
        let first_bad = bad.first().map(|k| k.to_string());
        match first_bad {
            Some(key) => Err(KeyError::new(
                key,
                format!(
                    "uses {{instance}}, but this file's name ({instance:?}) is not a usable \
                     instance name: name the file after the rig, e.g. rig1.toml"
                ),
            )),
            None => Ok(()),
        }
    }

    pub(super) fn resolve_paths(&mut self, base: &Path) {
        let fix = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        };
        if let Some(p) = self.input.port.as_mut() {
            if p != "-" && Path::new(p).is_relative() {
                *p = base.join(&*p).display().to_string();
            }
        }
        if let Some(p) = self.input.file.as_mut() {
            fix(p);
        }
        if let Some(p) = self.output.file.as_mut() {
            fix(p);
        }
        if let Some(p) = self.output.socket.as_mut() {
            fix(p);
        }
        if !self.state.path.as_os_str().is_empty() {
            fix(&mut self.state.path);
        }
        if let Some(r) = self.record.as_mut() {
            fix(&mut r.path);
        }
        if let Some(p) = self.fit.thermal_model.as_mut() {
            fix(p);
        }
        resolve_rig_paths(self, base);
        if let Some(m) = self.mqtt.as_mut() {
            m.resolve_paths(base);
        }
        if let Some(m) = self.metrics.as_mut() {
            m.resolve_paths(base);
        }
    }
}

/// Relative rig paths are relative to the configuration file, like the others.
pub(super) fn resolve_rig_paths(cfg: &mut Config, base: &Path) {
    let fix = |p: &mut PathBuf| {
        if p.is_relative() {
            *p = base.join(&*p);
        }
    };
    if let Some(a) = cfg.archive.as_mut() {
        if let Some(p) = a.path.as_mut() {
            fix(p);
        }
        if let Some(p) = a.password_file.as_mut() {
            if !p
                .to_string_lossy()
                .starts_with(super::credentials::CREDENTIALS_DIR)
            {
                fix(p);
            }
        }
    }
    if let Some(d) = cfg.output.dir.as_mut() {
        fix(d);
    }
}

impl Config {
    /// `[fit] thermal_model` read and checked (after the paths are resolved); `thermal = true`
    /// beside it is refused, as a given model is applied, not fitted again.
    pub(super) fn load_thermal_model(&mut self) -> Result<(), KeyError> {
        let Some(p) = &self.fit.thermal_model else {
            return Ok(());
        };
        if self.fit.thermal == Some(true) {
            return Err(KeyError::new(
                "fit.thermal",
                "give either `thermal = true` (fit the model) or `thermal_model` (apply one \
                 measured before), not both",
            ));
        }
        let m = crate::params_file::load_thermal_model(p)
            .map_err(|e| KeyError::new("fit.thermal_model", e))?;
        self.fit.thermal_model_loaded = Some(Box::new(m));
        Ok(())
    }
}
