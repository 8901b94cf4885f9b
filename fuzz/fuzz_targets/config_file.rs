//! The daemon's configuration loader on arbitrary text. A configuration that validates must
//! give a core the daemon can start, and every error must point inside the file.
#![no_main]
use accelcal::config::Config;
use accelcal::pipeline::Core;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match Config::parse(text, Path::new("fuzz.toml"), Path::new("/etc/accelcal")) {
        Ok(cfg) => {
            let _ = cfg.source().identity();
            let mut core = Core::new(cfg.core_config());
            let _ = core.feed(b"0.0,0.1,0.2,9.8\n");
            let _ = core.finish();
        }
        Err(e) => {
            let _ = e.to_string();
            assert!(
                e.line <= text.lines().count() + 1,
                "error line {} past the end",
                e.line
            );
        }
    }
});
