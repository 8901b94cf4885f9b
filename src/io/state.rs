//! The persisted pose set: what a restart (planned, crash, power cut) resumes from.
//!
//! Poses are in raw sensor units, so they mean something only for the same sensor read the same
//! way: the file records the device identity, the wire format and the model, and a mismatch is
//! refused rather than mixing two sensors' poses into one calibration. "The same way" is what
//! determines a pose's numbers — the device, the kind of format (its units) and which field is
//! which axis ([`pose_identity`]); a nominal rate, a time unit or a label only affect timing
//! and framing, so a change to them is applied, not refused.
//!
//! A file that cannot be read as a state (empty, truncated, garbage) or that holds a pose no
//! decoder could have produced is not trusted and not deleted: [`StateFile::load_or_set_aside`]
//! renames it beside the original and the daemon starts with no poses, saying so.

use crate::decode::{FormatSpec, TimeUnit};
use crate::pose::Pose;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Largest raw component accepted in a saved pose: far beyond any sensor's range (32-bit counts
/// reach 2.1e9) and low enough that the fit's squares and sums of many poses stay finite.
pub const MAX_ABS_RAW: f64 = 1e12;

/// The part of a wire format that determines a pose's numbers: the format kind (its units) and,
/// for text, which field is which axis. Rate, time unit and label are reset to their defaults.
pub fn pose_identity(f: &FormatSpec) -> FormatSpec {
    match f {
        FormatSpec::Text(t) => {
            let mut t = t.clone();
            t.rate_hz = None;
            t.time_unit = TimeUnit::default();
            t.label = None;
            FormatSpec::Text(t)
        }
        FormatSpec::WitMotion { .. } => FormatSpec::witmotion(),
        // The fallback rate times only frames without a time of their own: not the poses.
        FormatSpec::Xsens { .. } => FormatSpec::Xsens { rate_hz: None },
        FormatSpec::Vectornav { .. } => FormatSpec::Vectornav { rate_hz: None },
        FormatSpec::Mip { .. } => FormatSpec::Mip { rate_hz: None },
        other => other.clone(),
    }
}

/// Why a saved pose cannot be one a decoder produced; `None` if it is fine.
pub fn pose_problem(p: &Pose) -> Option<String> {
    if !p
        .mean
        .iter()
        .all(|m| m.is_finite() && m.abs() <= MAX_ABS_RAW)
    {
        return Some(format!(
            "mean {:?} is not finite or beyond ±{MAX_ABS_RAW:e}",
            p.mean
        ));
    }
    if p.mean.iter().all(|m| *m == 0.0) {
        return Some("mean 0,0,0 (no gravity)".into());
    }
    if !p.var.iter().all(|v| v.is_finite() && *v >= 0.0) {
        return Some(format!("variance {:?} is negative or not finite", p.var));
    }
    if !p.tilt_cov.iter().all(|v| v.is_finite()) || p.tilt_cov[..3].iter().any(|v| *v < 0.0) {
        return Some(format!(
            "turn covariance {:?} is not finite or has a negative variance",
            p.tilt_cov
        ));
    }
    if p.n == 0 {
        return Some("n = 0 samples".into());
    }
    if !(p.t_start_s.is_finite() && p.t_end_s.is_finite()) {
        return Some("times are not finite".into());
    }
    if let Some(t) = p.temp_c {
        if !(t.is_finite() && (-273.15..=1000.0).contains(&t)) {
            return Some(format!("temperature {t} °C is not a temperature"));
        }
    }
    None
}

/// What [`StateFile::load_or_set_aside`] found. Made once, at start: the size of its largest
/// variant (the whole state) costs nothing, and boxing it would only add a dereference.
#[derive(Debug)]
#[allow(clippy::large_enum_variant)]
pub enum Loaded {
    /// No state file yet.
    None,
    /// A compatible file. `note` says which non-identity settings differ from the file's.
    Resumed {
        state: StateFile,
        note: Option<String>,
    },
    /// The file was not a valid state; it was renamed to `to`.
    SetAside { to: PathBuf, why: String },
}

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
    /// A phone's resume point: the samples up to it are in `poses`, so a restart asks only
    /// for the ones after it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phone: Option<crate::io::phyphox::Resume>,
    /// On a rig, the calibration these poses belong to (`<state>.rig.json`'s record, kept
    /// opaque at this layer). Written with every pose set, so a restart can tell whose poses
    /// it resumes even when the record's own write was refused (a full disk at a unit change).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unit: Option<serde_json::Value>,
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
    #[error("{path}: pose {index}: {what}")]
    Pose {
        path: String,
        index: usize,
        what: String,
    },
    #[error(
        "{path}: {bytes} bytes, more than a state of [poses] max_poses = {max_poses} can hold \
         ({budget} bytes); not read (raise max_poses, or start over with --fresh)"
    )]
    TooLarge {
        path: String,
        bytes: u64,
        budget: u64,
        max_poses: usize,
    },
    #[error(
        "{path}: {found} poses, more than [poses] max_poses = {max_poses} (raise max_poses, or \
         start over with --fresh)"
    )]
    TooMany {
        path: String,
        found: usize,
        max_poses: usize,
    },
    #[error("{path}: not a state file and cannot be moved aside to {to}: {source}")]
    SetAside {
        path: String,
        to: String,
        source: std::io::Error,
    },
}

impl StateError {
    /// The file's content is unusable (as opposed to a valid state of another device, model or
    /// version, which is refused so the operator decides).
    pub fn is_corrupt(&self) -> bool {
        matches!(
            self,
            StateError::Parse { .. }
                | StateError::Pose { .. }
                | StateError::TooLarge { .. }
                | StateError::TooMany { .. }
        )
    }
}

/// The most bytes one saved pose takes (pretty JSON with every field at full precision is
/// about 400); the state file of `max_poses` poses may take this many per pose plus
/// [`STATE_SLACK_BYTES`].
pub const STATE_BYTES_PER_POSE: u64 = 1024;
/// Room for the header and formatting beyond the poses.
pub const STATE_SLACK_BYTES: u64 = 64 * 1024;

/// The largest state file a daemon with `max_poses` reads (0: no cap, then 64 MiB, the
/// memory budget of the systemd unit).
pub fn state_budget_bytes(max_poses: usize) -> u64 {
    if max_poses == 0 {
        64 << 20
    } else {
        max_poses as u64 * STATE_BYTES_PER_POSE + STATE_SLACK_BYTES
    }
}

impl StateFile {
    pub fn new(device: String, format: FormatSpec, poses: Vec<Pose>) -> Self {
        StateFile {
            version: VERSION,
            device,
            format,
            model: MODEL.into(),
            poses,
            phone: None,
            unit: None,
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

    /// [`StateFile::load`], except that a corrupt file (see [`StateError::is_corrupt`]) is
    /// renamed to `<path>.corrupt-<unix seconds>` and reported instead of refused: a daemon
    /// that stays down until someone deletes a truncated file loses more poses than one that
    /// starts over, and the old file is kept for a post-mortem.
    ///
    /// A file larger than a state of `max_poses` poses can be is not read at all, and one
    /// with more poses is refused the same way: a resume must not take more memory than the
    /// running daemon would (both are set aside with the reason, like a corrupt file).
    pub fn load_or_set_aside(
        path: &Path,
        device: &str,
        format: &FormatSpec,
        max_poses: usize,
    ) -> Result<Loaded, StateError> {
        let p = path.display().to_string();
        let loaded = match std::fs::metadata(path) {
            Ok(m) if m.len() > state_budget_bytes(max_poses) => Err(StateError::TooLarge {
                path: p,
                bytes: m.len(),
                budget: state_budget_bytes(max_poses),
                max_poses,
            }),
            _ => Self::load(path, device, format).and_then(|s| match s {
                Some(s) if max_poses > 0 && s.poses.len() > max_poses => Err(StateError::TooMany {
                    path: p,
                    found: s.poses.len(),
                    max_poses,
                }),
                s => Ok(s),
            }),
        };
        match loaded {
            Ok(None) => Ok(Loaded::None),
            Ok(Some(state)) => {
                let note = (&state.format != format).then(|| {
                    format!(
                        "the saved poses were read with other timing settings ({}); they do not \
                         change the poses, so the current ones apply",
                        serde_json::to_string(&state.format).unwrap_or_default()
                    )
                });
                Ok(Loaded::Resumed { state, note })
            }
            Err(e) if e.is_corrupt() => {
                let secs = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map(|d| d.as_secs())
                    .unwrap_or(0);
                let aside = |k: u32| {
                    let mut to = path.as_os_str().to_owned();
                    to.push(format!(".corrupt-{secs}"));
                    if k > 0 {
                        to.push(format!(".{k}"));
                    }
                    PathBuf::from(to)
                };
                let to = (0..1000)
                    .map(aside)
                    .find(|t| !t.exists())
                    .unwrap_or_else(|| aside(0));
                std::fs::rename(path, &to).map_err(|source| StateError::SetAside {
                    path: path.display().to_string(),
                    to: to.display().to_string(),
                    source,
                })?;
                Ok(Loaded::SetAside {
                    to,
                    why: e.to_string(),
                })
            }
            Err(e) => Err(e),
        }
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
        if pose_identity(&s.format) != pose_identity(format) {
            return Err(StateError::Format {
                path: p,
                found: serde_json::to_string(&s.format).unwrap_or_default(),
            });
        }
        if let Some((index, what)) = s
            .poses
            .iter()
            .enumerate()
            .find_map(|(i, q)| pose_problem(q).map(|w| (i, w)))
        {
            return Err(StateError::Pose {
                path: p,
                index,
                what,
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

    #[test]
    fn state_rejects_poses_no_decoder_produces() {
        let f = FormatSpec::witmotion();
        let ok = Pose::from_mean([1.0, 2.0, 3.0], [0.1; 3], 10);
        let bad = [
            Pose::from_mean([1e308, 0.0, 0.0], [0.1; 3], 10),
            Pose::from_mean([0.0, 0.0, 0.0], [0.1; 3], 10),
            Pose::from_mean([1.0, 2.0, 3.0], [0.1, -0.1, 0.1], 10),
            Pose::from_mean([1.0, 2.0, 3.0], [0.1; 3], 0),
            Pose {
                tilt_cov: [0.1, -0.1, 0.0, 0.0, 0.0, 0.0],
                ..ok
            },
        ];
        for b in bad {
            let s = StateFile::new("stdin".into(), f.clone(), vec![ok, b]);
            let e = StateFile::parse(&s.to_json(), "s", "stdin", &f).expect_err("invalid pose");
            assert!(
                e.is_corrupt() && e.to_string().contains("pose 1"),
                "{b:?}: {e}"
            );
        }
        // JSON has no NaN: serde writes null, which does not parse as a pose.
        let nan = Pose::from_mean([f64::NAN, 2.0, 3.0], [0.1; 3], 10);
        let s = StateFile::new("stdin".into(), f.clone(), vec![nan]);
        let e = StateFile::parse(&s.to_json(), "s", "stdin", &f).expect_err("NaN");
        assert!(e.is_corrupt(), "{e}");
    }

    #[test]
    fn state_identity_ignores_timing_settings() {
        use crate::decode::{Columns, TextSpec};
        let cols = Columns::parse("t,x,y,z").expect("cols");
        let saved = FormatSpec::Text(TextSpec::new(cols.clone()));
        let mut with_rate = TextSpec::new(cols);
        with_rate.rate_hz = Some(200.0);
        with_rate.time_unit = TimeUnit::Ms;
        let now = FormatSpec::Text(with_rate);
        let s = StateFile::new("stdin".into(), saved, Vec::new());
        assert!(StateFile::parse(&s.to_json(), "s", "stdin", &now).is_ok());
        let swapped = FormatSpec::Text(TextSpec::new(Columns::parse("t,y,x,z").expect("c")));
        let e = StateFile::parse(&s.to_json(), "s", "stdin", &swapped).expect_err("axes");
        assert!(matches!(e, StateError::Format { .. }), "{e}");
    }

    #[test]
    fn state_corrupt_file_is_set_aside_not_deleted() {
        let d = tempfile::tempdir().expect("tempdir");
        let p = d.path().join("state.json");
        let f = FormatSpec::witmotion();
        for bytes in [&b""[..], b"{\"version\": 1, \"dev", b"\x00\xff garbage"] {
            std::fs::write(&p, bytes).expect("write");
            match StateFile::load_or_set_aside(&p, "stdin", &f, 200).expect("set aside") {
                Loaded::SetAside { to, why } => {
                    assert!(!p.exists());
                    assert_eq!(std::fs::read(&to).expect("kept"), bytes, "{why}");
                    std::fs::remove_file(&to).expect("rm");
                }
                other => panic!("{other:?}"),
            }
        }
    }

    #[test]
    fn state_beyond_the_pose_cap_is_refused_not_loaded() {
        let d = tempfile::tempdir().expect("tempdir");
        let p = d.path().join("state.json");
        let f = FormatSpec::witmotion();
        let poses: Vec<Pose> = (0..30)
            .map(|k| Pose::from_mean([1.0, k as f64, 3.0], [0.1; 3], 10))
            .collect();
        let s = StateFile::new("stdin".into(), f.clone(), poses);
        std::fs::write(&p, s.to_json()).expect("write");
        // Within the cap: resumed.
        assert!(matches!(
            StateFile::load_or_set_aside(&p, "stdin", &f, 30).expect("ok"),
            Loaded::Resumed { .. }
        ));
        // More poses than the cap: refused with the numbers, the file kept.
        match StateFile::load_or_set_aside(&p, "stdin", &f, 20).expect("set aside") {
            Loaded::SetAside { to, why } => {
                assert!(
                    why.contains("30 poses, more than [poses] max_poses = 20"),
                    "{why}"
                );
                std::fs::rename(&to, &p).expect("back");
            }
            other => panic!("{other:?}"),
        }
        // A file far beyond what the cap allows is not even read.
        let mut big = s.to_json();
        big.resize(state_budget_bytes(12) as usize + 1, b' ');
        std::fs::write(&p, &big).expect("write");
        match StateFile::load_or_set_aside(&p, "stdin", &f, 12).expect("set aside") {
            Loaded::SetAside { why, .. } => {
                assert!(why.contains("not read"), "{why}");
            }
            other => panic!("{other:?}"),
        }
    }
}
