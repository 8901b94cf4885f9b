//! Acceptance limits from a file (`fit --accept FILE`): the reading half of
//! [`crate::accept`], which stays pure in the core.

use crate::accept::AcceptLimits;
use serde::Deserialize;
use std::path::Path;

/// Why a limits file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum LimitsError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {msg}")]
    Parse { path: String, msg: String },
}

/// A file holding `[accept]` as a table of its own; what `fit --accept FILE` reads.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LimitsFile {
    accept: AcceptLimits,
}

/// Read limits from a TOML file: either an `[accept]` table (a daemon configuration's
/// section, copied) or the keys at the top level.
pub fn load(path: &Path) -> Result<AcceptLimits, LimitsError> {
    let p = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| LimitsError::Io {
        path: p.clone(),
        source,
    })?;
    let limits = if text.lines().any(|l| l.trim() == "[accept]") {
        toml::from_str::<LimitsFile>(&text).map(|f| f.accept)
    } else {
        toml::from_str::<AcceptLimits>(&text)
    }
    .map_err(|e| LimitsError::Parse {
        path: p.clone(),
        msg: e.to_string().trim_end().replace('\n', " "),
    })?;
    limits
        .check()
        .map_err(|msg| LimitsError::Parse { path: p, msg })?;
    Ok(limits)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accept_limits_file_reads_either_layout_and_refuses_bad_values() {
        let d = tempfile::tempdir().expect("tempdir");
        let a = d.path().join("a.toml");
        std::fs::write(&a, "[accept]\nmax_offset_ms2 = 0.5\n").expect("write");
        assert_eq!(load(&a).expect("table").max_offset_ms2, Some(0.5));
        std::fs::write(&a, "max_rms_ms2 = 0.01\n").expect("write");
        assert_eq!(load(&a).expect("bare").max_rms_ms2, Some(0.01));
        std::fs::write(&a, "max_ofset_ms2 = 0.5\n").expect("write");
        let e = load(&a).expect_err("typo").to_string();
        assert!(e.contains("max_ofset_ms2"), "{e}");
        std::fs::write(&a, "max_angle_deg = -1\n").expect("write");
        let e = load(&a).expect_err("negative").to_string();
        assert!(e.contains("accept.max_angle_deg = -1"), "{e}");
    }
}
