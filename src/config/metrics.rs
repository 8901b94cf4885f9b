//! `[metrics]`: where the metrics go.

use crate::key_error::KeyError;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetricsConfig {
    /// Serve `/metrics` here, e.g. `127.0.0.1:9948`.
    #[serde(default)]
    pub listen: Option<String>,
    /// Serve `listen` on an address other than loopback (the metrics have no
    /// authentication, like the event stream's `output.allow_remote`).
    #[serde(default)]
    pub allow_remote: bool,
    /// Write the metrics here (atomically, replacing the file) for node_exporter's textfile
    /// collector; the name must end in `.prom`.
    #[serde(default)]
    pub textfile: Option<PathBuf>,
    /// Seconds between two writes of `textfile`.
    #[serde(default = "default_interval_s")]
    pub textfile_interval_s: f64,
}

fn default_interval_s() -> f64 {
    15.0
}

impl MetricsConfig {
    pub fn check(&self) -> Result<(), KeyError> {
        if self.listen.is_none() && self.textfile.is_none() {
            return Err(KeyError::new(
                "metrics.listen",
                "give `listen` (an address) or `textfile` (a path), or both",
            ));
        }
        if let Some(l) = &self.listen {
            let a: std::net::SocketAddr = l.parse().map_err(|_| {
                KeyError::new(
                    "metrics.listen",
                    format!("`{l}` is not IP:PORT (e.g. 127.0.0.1:9948)"),
                )
            })?;
            if !a.ip().is_loopback() && !self.allow_remote {
                return Err(KeyError::new(
                    "metrics.listen",
                    format!(
                        "{a} is not a loopback address; the metrics have no authentication: \
                         use 127.0.0.1, or set `allow_remote = true` in [metrics]"
                    ),
                ));
            }
        }
        if let Some(t) = &self.textfile {
            if t.extension().is_none_or(|e| e != "prom") {
                return Err(KeyError::new(
                    "metrics.textfile",
                    format!(
                        "{}: node_exporter reads only files ending in .prom",
                        t.display()
                    ),
                ));
            }
        }
        let i = self.textfile_interval_s;
        if !(i.is_finite() && (1.0..=3600.0).contains(&i)) {
            return Err(KeyError::new(
                "metrics.textfile_interval_s",
                format!("{i} is outside [1, 3600] s"),
            ));
        }
        Ok(())
    }

    pub fn resolve_paths(&mut self, base: &Path) {
        if let Some(p) = self.textfile.as_mut() {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
    }
}
