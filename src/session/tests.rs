use super::*;
use crate::params_doc::Sigma;
use crate::params_file::ParamsDocFile;

fn doc() -> ParamsDoc {
    let mut p = crate::model::Params::orthogonal([0.1, -0.2, 0.3], [1.01, 0.99, 1.0]);
    p.phi_rad = std::f64::consts::FRAC_PI_2 + 1e-3 / 3.0;
    let mut d = ParamsDoc::from_params(&p, 9.80665, "standard gravity");
    d.sigma = Some(Sigma::from_array(&[1.0 / 3.0; 9]));
    d.rms_residual = Some(0.1 + 0.2);
    d
}

#[test]
fn saves_are_atomic_and_verified_in_json_and_toml() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["cal.json", "cal.toml"] {
        let p = dir.path().join(name);
        let saved = save_verified(&p, &doc(), "U-1").unwrap();
        assert_eq!(ParamsDoc::load(&p).unwrap(), saved);
        assert_eq!(saved.device.as_deref(), Some("U-1"));
        assert!(saved.calibrated_at.is_some());
    }
    // No temporary left behind.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
    let missing = dir.path().join("no/such/dir/cal.json");
    let e = save_verified(&missing, &doc(), "U-1")
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("cannot write ") && e.contains("no/such/dir does not exist: create it"),
        "{e}"
    );
}
