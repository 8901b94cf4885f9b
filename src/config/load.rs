//! Reading a file (or a configuration built in code) through every check, in order.

use super::error::{find_key, line_col, table_offset, toml_error};
use super::*;

impl Config {
    /// Read, parse and validate; relative paths become relative to the file's directory.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        Self::load_as(path, Use::Daemon, |_| {})
    }

    /// [`Config::load`] for `user`, with `adjust` (the command line's overrides) applied to
    /// the parsed values before the checks, so that a bad value from either is refused the
    /// same way (a key the file does not hold is named without a line).
    pub fn load_as(
        path: &Path,
        user: Use,
        adjust: impl FnOnce(&mut Config),
    ) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            file: path.to_path_buf(),
            line: 0,
            column: 0,
            key: String::new(),
            message: e.to_string(),
        })?;
        let base = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        Self::parse_as(&text, path, base, user, adjust)
    }

    /// Parse `text` as if read from `file`; relative paths are joined to `base`.
    pub fn parse(text: &str, file: &Path, base: &Path) -> Result<Config, ConfigError> {
        Self::parse_as(text, file, base, Use::Daemon, |_| {})
    }

    /// [`Config::parse`] for `user`, `adjust` applied before the checks (see
    /// [`Config::load_as`]).
    pub fn parse_as(
        text: &str,
        file: &Path,
        base: &Path,
        user: Use,
        adjust: impl FnOnce(&mut Config),
    ) -> Result<Config, ConfigError> {
        let err_at = |offset: usize, key: String, message: String| {
            ConfigError::at_offset(file, text, offset, key, message)
        };
        let mut cfg: Config = toml::from_str(text).map_err(|e| toml_error(file, text, &e))?;
        adjust(&mut cfg);
        if user == Use::Daemon && cfg.state.path.as_os_str().is_empty() {
            let (line, column) = line_col(text, table_offset(text, "state").unwrap_or(0));
            return Err(ConfigError {
                file: file.to_path_buf(),
                line,
                column,
                key: "state".into(),
                message: "missing: a [state] table with `path`, the file where the daemon keeps \
                          its poses across restarts"
                    .into(),
            });
        }
        cfg.instance = instance_of(file);
        cfg.expand_instance().map_err(|KeyError { key, message }| {
            let offset = find_key(text, &key).unwrap_or(0);
            err_at(offset, key, message)
        })?;
        cfg.validate().map_err(|KeyError { key, message }| {
            let table = key.split('.').next().unwrap_or("");
            let offset = find_key(text, &key)
                .or_else(|| table_offset(text, table))
                .unwrap_or(0);
            err_at(offset, key, message)
        })?;
        cfg.resolve_paths(base);
        cfg.load_thermal_model()
            .map_err(|KeyError { key, message }| {
                let offset = find_key(text, &key).unwrap_or(0);
                err_at(offset, key, message)
            })?;
        cfg.check_collisions()
            .map_err(|KeyError { key, message }| {
                let offset = find_key(text, &key).unwrap_or(0);
                err_at(offset, key, message)
            })?;
        Ok(cfg)
    }

    /// A configuration built in code instead of read from a file (`demo`, `replay`): every key
    /// at the default a file that leaves it out gets — serde's own defaults, so the two cannot
    /// drift — with `input` empty and the state at `state_path`. Set what the command needs on
    /// the typed fields, then pass it through [`Config::checked`], the checks a file gets.
    pub fn built(state_path: PathBuf) -> anyhow::Result<Config> {
        let defaults = serde_json::json!({
            "input": {},
            "output": {},
            "state": { "path": state_path },
        });
        Ok(serde_json::from_value(defaults)?)
    }

    /// The checks [`Config::parse`] applies to a file, for a configuration built in code:
    /// ranges, collisions, relative paths joined to `base`. `origin` stands where a file name
    /// would in the error (`replay arguments: fit.min_poses: …`), as there is no line to name.
    pub fn checked(mut self, origin: &str, base: &Path) -> Result<Config, ConfigError> {
        let err = |KeyError { key, message }: KeyError| ConfigError {
            file: PathBuf::from(origin),
            line: 0,
            column: 0,
            message: format!("{key}: {message}"),
            key,
        };
        self.expand_instance().map_err(err)?;
        self.validate().map_err(err)?;
        self.resolve_paths(base);
        self.load_thermal_model().map_err(err)?;
        self.check_collisions().map_err(err)?;
        Ok(self)
    }
}

/// The instance a configuration file is for: its name without the `.toml` extension, taken
/// from the path as given (a symbolic link keeps its own name).
pub(super) fn instance_of(file: &Path) -> String {
    file.file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or_default()
        .to_string()
}
