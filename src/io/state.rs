//! The persisted pose set: what a restart (planned, crash, power cut) resumes from.
//!
//! Poses are in raw sensor units, so they mean something only for the same sensor read the same
//! way: the file records the device identity, the wire format and the model, and a mismatch is
//! refused rather than mixing two sensors' poses into one calibration.

use crate::decode::FormatSpec;
use crate::pose::Pose;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const VERSION: u32 = 1;
pub const MODEL: &str = "seed9";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateFile {
    pub version: u32,
    /// `port:/dev/serial/by-id/…`, `usb:1a86:7523:SN`, `file:…` or `stdin`.
    pub device: String,
    pub format: FormatSpec,
    pub model: String,
    pub poses: Vec<Pose>,
}

#[derive(Debug, thiserror::Error)]
pub enum StateError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not a state file: {msg}")]
    Parse { path: String, msg: String },
    #[error("{path}: state version {found}, this accelcal reads version {VERSION}")]
    Version { path: String, found: u32 },
    #[error("{path}: the saved poses are from device `{found}`, this configuration reads `{want}`; start over with --fresh or point [state] path elsewhere")]
    Device {
        path: String,
        found: String,
        want: String,
    },
    #[error(
        "{path}: the saved poses are for model `{found}`, not `{MODEL}`; start over with --fresh"
    )]
    Model { path: String, found: String },
    #[error("{path}: the saved poses were read with another input format ({found}); start over with --fresh")]
    Format { path: String, found: String },
}

impl StateFile {
    pub fn new(device: String, format: FormatSpec, poses: Vec<Pose>) -> Self {
        StateFile {
            version: VERSION,
            device,
            format,
            model: MODEL.into(),
            poses,
        }
    }

    pub fn to_json(&self) -> Vec<u8> {
        let mut v = serde_json::to_vec_pretty(self).unwrap_or_default();
        v.push(b'\n');
        v
    }

    /// The saved poses, if there is a compatible file; `Ok(None)` when there is none yet.
    pub fn load(
        path: &Path,
        device: &str,
        format: &FormatSpec,
    ) -> Result<Option<StateFile>, StateError> {
        let p = path.display().to_string();
        let text = match std::fs::read(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => return Err(StateError::Io { path: p, source }),
        };
        Self::parse(&text, &p, device, format).map(Some)
    }

    /// [`StateFile::load`] on bytes already read: the checks are the same whatever the bytes
    /// came from, and the fuzzer reaches them without a file. `path` only names the source in
    /// errors.
    pub fn parse(
        text: &[u8],
        path: &str,
        device: &str,
        format: &FormatSpec,
    ) -> Result<StateFile, StateError> {
        let p = path.to_string();
        let s: StateFile = serde_json::from_slice(text).map_err(|e| StateError::Parse {
            path: p.clone(),
            msg: format!("line {}, column {}: {e}", e.line(), e.column()),
        })?;
        if s.version != VERSION {
            return Err(StateError::Version {
                path: p,
                found: s.version,
            });
        }
        if s.model != MODEL {
            return Err(StateError::Model {
                path: p,
                found: s.model,
            });
        }
        if s.device != device {
            return Err(StateError::Device {
                path: p,
                found: s.device,
                want: device.into(),
            });
        }
        if &s.format != format {
            return Err(StateError::Format {
                path: p,
                found: serde_json::to_string(&s.format).unwrap_or_default(),
            });
        }
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_round_trip_and_refusals() {
        let d = tempfile::tempdir().expect("tempdir");
        let p = d.path().join("state.json");
        let f = FormatSpec::witmotion();
        assert!(StateFile::load(&p, "stdin", &f).expect("none").is_none());
        let s = StateFile::new(
            "port:/dev/x".into(),
            f.clone(),
            vec![Pose::from_mean([1.0, 2.0, 3.0], [0.1; 3], 10)],
        );
        std::fs::write(&p, s.to_json()).expect("write");
        assert_eq!(
            StateFile::load(&p, "port:/dev/x", &f).expect("ok"),
            Some(s.clone())
        );
        let e = StateFile::load(&p, "port:/dev/y", &f).expect_err("device");
        assert!(e.to_string().contains("from device `port:/dev/x`"), "{e}");
        let mut m = s.clone();
        m.model = "six".into();
        std::fs::write(&p, m.to_json()).expect("write");
        let e = StateFile::load(&p, "port:/dev/x", &f).expect_err("model");
        assert!(e.to_string().contains("model `six`"), "{e}");
    }
}
