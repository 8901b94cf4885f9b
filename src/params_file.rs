//! The parameters document on disk and in TOML: the core's [`ParamsDoc`] reads and writes JSON
//! text only, so the file and the second syntax live here with the other shells.

use crate::params_doc::{DocError, ParamsDoc};
use std::path::Path;

/// Why a parameters file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum DocFileError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    /// The text is not a parameters document.
    #[error(transparent)]
    Doc(#[from] DocError),
}

/// File and TOML access for [`ParamsDoc`] (`use accelcal::params_file::ParamsDocFile` brings
/// `ParamsDoc::load`, `ParamsDoc::parse` and `doc.to_toml()` into scope).
pub trait ParamsDocFile: Sized {
    /// Read a document, JSON or TOML by extension (JSON when the extension is not `.toml`).
    fn load(path: &Path) -> Result<Self, DocFileError>;
    /// [`ParamsDocFile::load`] without the file: documents also arrive over sockets and from
    /// tests, and the fuzzer needs the parser without touching the disk. Errors name the
    /// source `<text>`.
    fn parse(text: &str, is_toml: bool) -> Result<Self, DocError>;
    /// The document as TOML.
    fn to_toml(&self) -> String;
}

impl ParamsDocFile for ParamsDoc {
    fn load(path: &Path) -> Result<Self, DocFileError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| DocFileError::Io {
            path: p.clone(),
            source,
        })?;
        Ok(parse_named(
            &text,
            path.extension().is_some_and(|e| e == "toml"),
            &p,
        )?)
    }

    fn parse(text: &str, is_toml: bool) -> Result<Self, DocError> {
        parse_named(text, is_toml, "<text>")
    }

    fn to_toml(&self) -> String {
        match toml::to_string(self) {
            Ok(t) => readable_toml(&t),
            Err(e) => format!("# cannot render: {e}\n"),
        }
    }
}

/// toml's compact output, made for reading: the matrix one row per line, and each angle (in
/// radians, as the document holds them) with its degrees in a comment. Comments and line
/// breaks inside an array do not change the document: it reads back to the same values.
fn readable_toml(compact: &str) -> String {
    let mut out = String::with_capacity(compact.len() + 256);
    let mut table = String::new();
    for line in compact.lines() {
        if let Some(t) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            table = t.to_string();
        }
        let Some((key, value)) = line.split_once(" = ") else {
            out.push_str(line);
            out.push('\n');
            continue;
        };
        if table.is_empty() && key == "matrix" {
            if let Ok(rows) = serde_json::from_str::<Vec<Vec<f64>>>(value) {
                out.push_str("matrix = [\n");
                for r in &rows {
                    let cells: Vec<String> = r.iter().map(|v| format!("{v:?}")).collect();
                    out.push_str(&format!("    [{}],\n", cells.join(", ")));
                }
                out.push_str("]\n");
                continue;
            }
        }
        let angle_table = table == "angles" || table == "sigma.angles";
        match value.parse::<f64>() {
            Ok(rad) if angle_table && matches!(key, "phi" | "psi" | "theta") => {
                out.push_str(&format!("{line}  # {:.6}°\n", rad.to_degrees()));
            }
            _ => {
                out.push_str(line);
                out.push('\n');
            }
        }
    }
    out
}

fn parse_named(text: &str, is_toml: bool, source: &str) -> Result<ParamsDoc, DocError> {
    if !is_toml {
        return ParamsDoc::from_json(text, source);
    }
    let doc: ParamsDoc = toml::from_str(text).map_err(|e| DocError::Parse {
        path: source.to_string(),
        msg: e.to_string(),
    })?;
    doc.checked(source)
}

/// A thermal model from a file, checked before use: a parameters document's `thermal`
/// section (JSON or TOML by extension), or the section alone as JSON (what `accelcal thermal
/// SOAKLOG` prints without `--params`). The error names the file and what to do.
pub fn load_thermal_model(path: &Path) -> Result<crate::thermal::ThermalModel, String> {
    let name = path.display();
    let text = std::fs::read_to_string(path).map_err(|e| format!("{name}: {e}"))?;
    let model = match serde_json::from_str::<crate::thermal::ThermalModel>(&text) {
        Ok(m) => m,
        Err(_) => ParamsDoc::load(path)
            .map_err(|e| e.to_string())?
            .thermal
            .ok_or_else(|| {
                format!(
                    "{name}: the document has no `thermal` section: measure one with \
                     `accelcal thermal SOAKLOG --params DOC --output DOC` or `accelcal fit LOG \
                     --thermal --output DOC`"
                )
            })?,
    };
    model.check().map_err(|e| format!("{name}: {e}"))?;
    Ok(model)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_doc_parse_round_trips_both_writers() {
        let doc = ParamsDoc::default();
        assert_eq!(ParamsDoc::parse(&doc.to_json(), false).expect("json"), doc);
        assert_eq!(ParamsDoc::parse(&doc.to_toml(), true).expect("toml"), doc);
        let wrong = doc.to_toml().replace("seed9", "six");
        assert!(matches!(
            ParamsDoc::parse(&wrong, true),
            Err(DocError::WrongModel { .. })
        ));
    }

    #[test]
    fn params_doc_toml_is_readable_and_reads_back() {
        let p = crate::model::Params {
            phi_rad: 91f64.to_radians(),
            ..crate::model::Params::identity()
        };
        let mut doc = ParamsDoc::from_params(&p, 9.80665, "standard gravity");
        doc.sigma = Some(crate::params_doc::Sigma::from_array(&[1e-3; 9]));
        let t = doc.to_toml();
        let rows: Vec<&str> = t.lines().filter(|l| l.starts_with("    [")).collect();
        assert_eq!(rows.len(), 3, "{t}");
        assert!(t.contains("matrix = [\n    ["), "{t}");
        assert!(
            t.lines()
                .any(|l| l.starts_with("phi = ") && l.ends_with("# 91.000000°")),
            "{t}"
        );
        assert!(
            t.contains("# 0.057296°"),
            "σ of the angles in degrees too: {t}"
        );
        assert_eq!(ParamsDoc::parse(&t, true).expect("toml"), doc);
    }

    #[test]
    fn load_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("missing.json");
        let e = ParamsDoc::load(&p).expect_err("no file").to_string();
        assert!(e.starts_with(&p.display().to_string()), "{e}");
        let t = dir.path().join("p.toml");
        std::fs::write(&t, ParamsDoc::default().to_toml()).unwrap();
        assert_eq!(ParamsDoc::load(&t).unwrap(), ParamsDoc::default());
    }

    #[test]
    fn params_doc_reads_documents_written_before_the_schema_key() {
        // A fit document as written before `schema`, `state`, `device`… existed.
        let old = r#"{"model":"seed9","g":9.80665,"g_source":"standard gravity",
            "offset":[0.1,0.2,0.3],"scale":[1.0,1.0,1.0],
            "angles":{"phi":1.5707963267948966,"psi":1.5707963267948966,"theta":1.5707963267948966},
            "matrix":[[1,0,0],[0,1,0],[0,0,1]],"poses":14,"rejected":[],"rms_residual":0.002}"#;
        let d = ParamsDoc::parse(old, false).expect("old document");
        assert_eq!(d.schema, crate::params_doc::LEGACY_SCHEMA);
        assert_eq!(
            (d.state, d.device.as_deref(), d.verdict.as_ref()),
            (None, None, None)
        );
        assert_eq!(d.poses, 14);
        let new = ParamsDoc {
            state: Some(crate::params_doc::DocState::Converged),
            device: Some("unit-7".into()),
            calibrated_at: Some("2026-12-13T12:43:56Z".into()),
            temperature_c: Some(crate::params_doc::TemperatureC {
                mean: 31.0,
                min: 30.5,
                max: 31.5,
            }),
            ..ParamsDoc::default()
        };
        let j = new.to_json();
        assert!(j.contains(r#""schema": "accelcal.params/2""#), "{j}");
        assert!(j.contains(r#""state": "converged""#), "{j}");
        assert_eq!(ParamsDoc::parse(&j, false).expect("json"), new);
        assert_eq!(ParamsDoc::parse(&new.to_toml(), true).expect("toml"), new);
    }
}
