//! The parameters document: the one schema that `fit --json`, the daemon's output file, the
//! simulator's `--truth` file and `compare` all read and write. External tools rely on these
//! key names, so they are fixed here once.

use crate::model::{Params, STANDARD_GRAVITY};
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Angles {
    pub phi: f64,
    pub psi: f64,
    pub theta: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sigma {
    pub offset: [f64; 3],
    pub scale: [f64; 3],
    pub angles: Angles,
}

impl Sigma {
    pub fn to_array(&self) -> [f64; 9] {
        let [a, b, c] = self.offset;
        let [d, e, f] = self.scale;
        [
            a,
            b,
            c,
            d,
            e,
            f,
            self.angles.phi,
            self.angles.psi,
            self.angles.theta,
        ]
    }
    pub fn from_array(s: &[f64; 9]) -> Self {
        Sigma {
            offset: [s[0], s[1], s[2]],
            scale: [s[3], s[4], s[5]],
            angles: Angles {
                phi: s[6],
                psi: s[7],
                theta: s[8],
            },
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rejected {
    /// Index of the pose in the set that was offered to the fit.
    pub pose: usize,
    pub reason: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Holdout {
    pub rms: f64,
    pub max: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SixParam {
    pub rms_residual: f64,
}

/// The parameters and, for a fit, its quality. A truth file (simulator) has no quality fields.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParamsDoc {
    /// Always "seed9".
    pub model: String,
    /// The `g` the fit used (m/s²).
    pub g: f64,
    /// Where `g` came from, in words.
    #[serde(default)]
    pub g_source: String,
    pub offset: [f64; 3],
    pub scale: [f64; 3],
    pub angles: Angles,
    /// `a = matrix·(raw − offset)`, lower triangular.
    pub matrix: [[f64; 3]; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<Sigma>,
    /// Number of poses the fit used.
    #[serde(default)]
    pub poses: usize,
    #[serde(default)]
    pub rejected: Vec<Rejected>,
    /// RMS over the poses of `|a| − g`, in m/s² (the unit of `g`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rms_residual: Option<f64>,
    /// Largest `| |a| − g | / g` over the poses.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_relative_error: Option<f64>,
    /// k-fold held-out `| |a| − g | / g`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub holdout_relative_error: Option<Holdout>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub six_param: Option<SixParam>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub skew_significant: Option<bool>,
}

#[derive(Debug, thiserror::Error)]
pub enum DocError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {msg}")]
    Parse { path: String, msg: String },
    #[error("{path}: not a seed9 parameters document (model = {model:?})")]
    WrongModel { path: String, model: String },
}

impl ParamsDoc {
    /// A bare parameters document (no quality fields): the simulator's truth file.
    pub fn from_params(p: &Params, g: f64, g_source: &str) -> Self {
        let m = p.matrix().map(|m| {
            [
                [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
                [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
                [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
            ]
        });
        ParamsDoc {
            model: "seed9".into(),
            g,
            g_source: g_source.into(),
            offset: p.offset,
            scale: p.scale,
            angles: Angles {
                phi: p.phi_rad,
                psi: p.psi_rad,
                theta: p.theta_rad,
            },
            matrix: m.unwrap_or([[f64::NAN; 3]; 3]),
            sigma: None,
            poses: 0,
            rejected: Vec::new(),
            rms_residual: None,
            max_relative_error: None,
            holdout_relative_error: None,
            six_param: None,
            skew_significant: None,
        }
    }

    pub fn params(&self) -> Params {
        Params {
            offset: self.offset,
            scale: self.scale,
            phi_rad: self.angles.phi,
            psi_rad: self.angles.psi,
            theta_rad: self.angles.theta,
        }
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}"))
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# cannot render: {e}\n"))
    }

    /// Read a document, JSON or TOML by extension (JSON when the extension is not `.toml`).
    pub fn load(path: &Path) -> Result<Self, DocError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| DocError::Io {
            path: p.clone(),
            source,
        })?;
        Self::parse_named(&text, path.extension().is_some_and(|e| e == "toml"), &p)
    }

    /// [`ParamsDoc::load`] without the file: documents also arrive over sockets and from
    /// tests, and the fuzzer needs the parser without touching the disk. Errors name the
    /// source `<text>`.
    pub fn parse(text: &str, is_toml: bool) -> Result<Self, DocError> {
        Self::parse_named(text, is_toml, "<text>")
    }

    fn parse_named(text: &str, is_toml: bool, p: &str) -> Result<Self, DocError> {
        let doc: ParamsDoc = if is_toml {
            toml::from_str(text).map_err(|e| DocError::Parse {
                path: p.to_string(),
                msg: e.to_string(),
            })?
        } else {
            serde_json::from_str(text).map_err(|e| DocError::Parse {
                path: p.to_string(),
                msg: format!("line {}, column {}: {e}", e.line(), e.column()),
            })?
        };
        if doc.model != "seed9" {
            return Err(DocError::WrongModel {
                path: p.to_string(),
                model: doc.model,
            });
        }
        Ok(doc)
    }
}

impl Default for ParamsDoc {
    fn default() -> Self {
        Self::from_params(&Params::identity(), STANDARD_GRAVITY, "standard gravity")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_doc_parse_round_trips_both_writers() {
        let doc = ParamsDoc::default();
        assert_eq!(ParamsDoc::parse(&doc.to_json(), false).expect("json"), doc);
        assert_eq!(ParamsDoc::parse(&doc.to_toml(), true).expect("toml"), doc);
        // serde_json's default parser reads this one ulp low (found by fuzz/params_doc).
        let mut m = doc.clone();
        m.matrix[1][1] = 0.9943823747765839;
        assert_eq!(ParamsDoc::parse(&m.to_json(), false).expect("json"), m);
        let e = ParamsDoc::parse("{", false)
            .expect_err("bad json")
            .to_string();
        assert!(e.starts_with("<text>: line 1, column 1"), "{e}");
        let wrong = doc.to_json().replace("seed9", "six");
        assert!(matches!(
            ParamsDoc::parse(&wrong, false),
            Err(DocError::WrongModel { .. })
        ));
    }
}
