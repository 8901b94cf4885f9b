//! `kill -9` of the rig daemon and of the collector at seeded moments of a short run of units
//! (the CI-sized `examples/kill_run.rs`): the real binary, the simulator's real ptys, a real
//! mosquitto, real SQLite on both sides. Every unit once in each archive.

use crate::common;
#[path = "../../examples/common/kill_run.rs"]
mod harness;
use harness as kill_run;

use std::time::Duration;

#[test]
fn kill_run_six_units_two_kills_of_each_every_unit_once_in_both_archives() {
    if common::broker::tools().is_none() {
        return;
    }
    let d = common::tempdir();
    let plan = kill_run::Plan {
        bin: common::BIN.into(),
        units: 6,
        daemon_kills: 2,
        collector_kills: 2,
        seed: 7,
        poses: 20,
        hold_s: 2.5,
        speed: 30.0,
        max: Duration::from_secs(60),
        dir: d.path().to_path_buf(),
    };
    let out = kill_run::run(&plan);
    eprintln!("{}", out.table(&plan));
    assert_eq!((out.daemon_kills, out.collector_kills), (2, 2));
    assert!(out.ok(), "{}", out.table(&plan));
    assert!(
        out.no_fit.len() <= 1,
        "most units must reach a fit: {}",
        out.table(&plan)
    );
    assert!(out.wall < Duration::from_secs(60), "{:?}", out.wall);
}
