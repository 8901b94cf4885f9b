//! The daemon's state-file loader on arbitrary bytes, then the resume it feeds: a state file
//! that is accepted must restart a core without panicking and survive its own writer.
#![no_main]
use accelcal::decode::{Columns, FormatSpec, TextSpec};
use accelcal::io::state::StateFile;
use accelcal::pipeline::{Core, CoreConfig};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let [a, rest @ ..] = data else { return };
    let format = if a & 1 == 0 {
        FormatSpec::witmotion()
    } else {
        FormatSpec::Text(TextSpec::new(
            Columns::parse("t,x,y,z").unwrap_or_else(|_| unreachable!()),
        ))
    };
    let Ok(s) = StateFile::parse(rest, "state.json", "stdin", &format) else {
        return;
    };
    let back = StateFile::parse(&s.to_json(), "state.json", "stdin", &format)
        .expect("own state file reads back");
    assert_eq!(back, s);
    let mut cfg = CoreConfig {
        format: s.format.clone(),
        ..CoreConfig::default()
    };
    // A small cap: a resume beyond it is thinned by the eviction rule, never kept whole.
    cfg.poses.max_poses = 24;
    let mut poses = s.poses;
    poses.truncate(256);
    let core = Core::with_poses(cfg, poses);
    assert!(core.poses().len() <= 24);
    let _ = core.status();
});
