//! Temperature from the stream: a `temp` text column or WitMotion's field → each pose's mean
//! temperature → the document's `temperature_c` and a warning when the poses span too much.
//! Simulator bytes (a warming device) through the real core, and `fit` over the real binary.

use accelcal::decode::{Columns, FormatSpec, TextSpec};
use accelcal::pipeline::{Core, CoreConfig, Event};
use accelcal::simulate::device::Units;
use accelcal::simulate::encode::Format;
use accelcal::simulate::script::ScriptSpec;
use accelcal::simulate::{SimConfig, Simulator, Temperature};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_accelcal");

fn sim(format: Format, drift_c_per_min: f64) -> SimConfig {
    SimConfig {
        seed: 7,
        format,
        units: if format == Format::Witmotion {
            Units::G
        } else {
            Units::Ms2
        },
        temperature: Temperature {
            start_c: 21.0,
            drift_c_per_min,
            text_column: true,
        },
        script: ScriptSpec::Spread {
            poses: 20,
            hold_s: 3.0,
        },
        ..SimConfig::default()
    }
}

fn run(sim: SimConfig) -> (Core, Vec<Event>) {
    let spec = match sim.format {
        Format::Witmotion => FormatSpec::WitMotion {
            rate_hz: sim.rate_hz,
        },
        _ => FormatSpec::Text(TextSpec::new(
            Columns::parse("t,x,y,z,temp").expect("columns"),
        )),
    };
    let mut s = Simulator::new(sim).expect("simulator");
    let mut core = Core::new(CoreConfig {
        format: spec,
        ..CoreConfig::default()
    });
    let mut ev = Vec::new();
    while let Some(c) = s.next_chunk() {
        core.feed_into(&c.bytes, &mut ev);
    }
    ev.extend(core.finish());
    (core, ev)
}

fn warnings(ev: &[Event]) -> Vec<String> {
    ev.iter()
        .filter_map(|e| match e {
            Event::Warning { what, reason, .. } if what == "temperature_span" => {
                Some(reason.clone())
            }
            _ => None,
        })
        .collect()
}

#[test]
fn a_steady_device_reports_its_temperature_and_no_warning() {
    for format in [Format::Text, Format::Witmotion] {
        let (core, ev) = run(sim(format, 0.0));
        assert!(warnings(&ev).is_empty(), "{format:?}");
        let doc = &core.fit_event().expect("a fit").params;
        let t = doc.temperature_c.expect("temperature_c in the document");
        assert!(
            (t.mean - 21.0).abs() < 0.01 && t.max - t.min < 0.01,
            "{t:?}"
        );
        assert!(core.poses().iter().all(|p| p.temp_c.is_some()));
    }
}

#[test]
fn a_warming_device_is_warned_about_once() {
    // 20 holds of 3 s with moves between: about two minutes; 4 °C per minute spans ~8 °C.
    for format in [Format::Text, Format::Witmotion] {
        let (core, ev) = run(sim(format, 4.0));
        let w = warnings(&ev);
        assert_eq!(w.len(), 1, "{format:?}: {w:?}");
        assert!(w[0].contains("max_temp_span_c = 5"), "{}", w[0]);
        let t = core
            .fit_event()
            .expect("a fit")
            .params
            .temperature_c
            .expect("temperature_c");
        assert!(
            t.max - t.min > 5.0 && t.min >= 21.0 && t.mean < t.max,
            "{t:?}"
        );
        // Each pose carries the mean over its own samples: they rise with the stream.
        let temps: Vec<f64> = core.poses().iter().filter_map(|p| p.temp_c).collect();
        assert_eq!(temps.len(), core.poses().len());
        assert!(temps.windows(2).all(|w| w[1] > w[0]), "{temps:?}");
    }
}

#[test]
fn fit_reads_a_temp_column_and_warns() {
    let d = tempfile::tempdir().expect("tempdir");
    let log = d.path().join("warm.csv");
    let o = Command::new(BIN)
        .args(["simulate", "--seed", "7", "--poses", "20", "--fast"])
        .args([
            "--temp-column",
            "--temp-c",
            "21",
            "--temp-drift-c-per-min",
            "4",
        ])
        .arg("--output")
        .arg(&log)
        .output()
        .expect("simulate");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = Command::new(BIN)
        .arg("fit")
        .arg(&log)
        .args(["--columns", "t,x,y,z,temp", "--json"])
        .output()
        .expect("fit");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("warning: the poses span"), "{err}");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    let t = &v["temperature_c"];
    assert!(
        t["max"].as_f64().expect("max") - t["min"].as_f64().expect("min") > 5.0,
        "{v}"
    );
}
