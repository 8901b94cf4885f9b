//! Another sensor on the link without an identity: the core tells it from the poses alone
//! (`pipeline`, "Another sensor on the link"). Simulator bytes through the real core; seeded.

use accelcal::decode::{Columns, FormatSpec, TextSpec};
use accelcal::model::Params;
use accelcal::pipeline::{Core, CoreConfig, Event, PoseAction};
use accelcal::simulate::device::Units;
use accelcal::simulate::encode::text_line;
use accelcal::simulate::script::ScriptSpec;
use accelcal::simulate::{SimConfig, Simulator};

struct Unit {
    bytes: Vec<u8>,
    truth: Params,
    end_s: f64,
}

/// A unit's session as `t,x,y,z` text, its clock starting at `t0_s`; `knock`: one hold whose
/// reading is pushed off by that much on x (m/s²), as a pose that was knocked mid-hold.
fn unit(
    seed: u64,
    params: Option<Params>,
    noise_ms2: f64,
    poses: usize,
    t0_s: f64,
    knock: Option<(usize, f64)>,
) -> Unit {
    let mut s = Simulator::new(SimConfig {
        seed,
        params,
        noise_ms2,
        units: Units::Ms2,
        script: ScriptSpec::Spread { poses, hold_s: 3.0 },
        ..SimConfig::default()
    })
    .expect("simulator");
    let truth = s.truth().params;
    let mut bytes = Vec::new();
    let mut end_s = t0_s;
    while let Some(c) = s.next_chunk() {
        let Some(mut smp) = c.sample else { continue };
        if let Some((hold, off)) = knock {
            if smp.hold == Some(hold) {
                smp.raw[0] += off * truth.scale[0];
            }
        }
        end_s = t0_s + smp.t_s;
        bytes.extend(text_line(Some(end_s), smp.raw, 4));
    }
    Unit {
        bytes,
        truth,
        end_s,
    }
}

fn core() -> Core {
    Core::new(CoreConfig {
        format: FormatSpec::Text(TextSpec::new(Columns::parse("t,x,y,z").expect("columns"))),
        ..CoreConfig::default()
    })
}

fn feed(core: &mut Core, bytes: &[u8], out: &mut Vec<Event>) {
    for c in bytes.chunks(4096) {
        core.feed_into(c, out);
    }
}

/// Largest |estimate − truth| / σ over the nine parameters of a fit event.
fn worst_z(e: &Event, truth: &Params) -> f64 {
    let Event::Fit(f) = e else { return 0.0 };
    let (est, t) = (f.params.params().to_array(), truth.to_array());
    let s = f.params.sigma.expect("σ").to_array();
    (0..9)
        .map(|k| ((est[k] - t[k]) / s[k]).abs())
        .fold(0.0, f64::max)
}

fn changes(ev: &[Event]) -> Vec<String> {
    ev.iter()
        .filter_map(|e| match e {
            Event::DeviceChanged { reason, .. } => Some(reason.clone()),
            _ => None,
        })
        .collect()
}

/// Every fit before the change is of the first unit, every one after it of the second: no
/// published fit mixes them (each within `k` σ of its own unit's truth).
fn assert_never_mixed(ev: &[Event], a: &Params, b: &Params, k: f64) {
    let at = ev
        .iter()
        .position(|e| matches!(e, Event::DeviceChanged { .. }))
        .expect("a device change");
    let mut fits = 0;
    for (i, e) in ev.iter().enumerate() {
        if !matches!(e, Event::Fit(_)) {
            continue;
        }
        fits += 1;
        let (truth, who) = if i < at { (a, "first") } else { (b, "second") };
        let z = worst_z(e, truth);
        assert!(z <= k, "fit {i} ({who} unit) is {z:.1} σ from its truth");
    }
    assert!(fits >= 4, "{fits} fits");
}

fn last_fit(ev: &[Event]) -> &Event {
    ev.iter()
        .rev()
        .find(|e| matches!(e, Event::Fit(_)))
        .expect("a fit")
}

#[test]
fn swap_without_a_disconnect_starts_a_new_calibration() {
    let a = unit(11, None, 0.01, 26, 0.0, None);
    let b = unit(12, None, 0.01, 26, a.end_s + 2.0, None);
    let mut c = core();
    let mut ev = Vec::new();
    feed(&mut c, &a.bytes, &mut ev);
    feed(&mut c, &b.bytes, &mut ev);
    ev.extend(c.finish());
    let ch = changes(&ev);
    assert_eq!(ch.len(), 1, "{ch:?}");
    assert!(ch[0].contains("without a disconnect"), "{}", ch[0]);
    assert_never_mixed(&ev, &a.truth, &b.truth, 4.0);
    assert!(worst_z(last_fit(&ev), &b.truth) <= 4.0);
}

#[test]
fn swap_after_a_disconnect_starts_a_new_calibration() {
    let a = unit(13, None, 0.01, 26, 0.0, None);
    // A replugged device's clock starts over.
    let b = unit(14, None, 0.01, 26, 0.0, None);
    let mut c = core();
    let mut ev = Vec::new();
    feed(&mut c, &a.bytes, &mut ev);
    ev.extend(c.disconnected());
    feed(&mut c, &b.bytes, &mut ev);
    ev.extend(c.finish());
    let ch = changes(&ev);
    assert_eq!(ch.len(), 1, "{ch:?}");
    assert!(ch[0].contains("after a disconnect"), "{}", ch[0]);
    assert_never_mixed(&ev, &a.truth, &b.truth, 4.0);
    assert!(worst_z(last_fit(&ev), &b.truth) <= 4.0);
}

/// The case a pooled set got wrong: a second unit whose x scale is 4 % off the first's, so
/// that the first's calibration is 4 % of g wrong for it with x vertical and right with x
/// horizontal.
#[test]
fn a_unit_four_percent_of_g_off_in_one_direction_is_told_apart() {
    for (seed, gap) in [(21, false), (22, true), (23, false)] {
        let a = unit(seed, None, 0.01, 26, 0.0, None);
        let mut p = a.truth;
        p.scale[0] *= 1.04;
        let b = unit(seed + 100, Some(p), 0.01, 26, a.end_s + 2.0, None);
        let mut c = core();
        let mut ev = Vec::new();
        feed(&mut c, &a.bytes, &mut ev);
        if gap {
            ev.extend(c.disconnected());
        }
        feed(&mut c, &b.bytes, &mut ev);
        ev.extend(c.finish());
        let ch = changes(&ev);
        assert_eq!(ch.len(), 1, "seed {seed}: {ch:?}");
        assert_never_mixed(&ev, &a.truth, &b.truth, 4.0);
        assert!(
            worst_z(last_fit(&ev), &b.truth) <= 4.0,
            "seed {seed}: the second unit's own fit"
        );
    }
}

#[test]
fn a_knocked_pose_is_not_another_sensor() {
    for (seed, hold, off) in [(31, 15, 0.3), (32, 20, -0.15), (33, 18, 0.5)] {
        let a = unit(seed, None, 0.01, 26, 0.0, Some((hold, off)));
        let mut c = core();
        let mut ev = Vec::new();
        feed(&mut c, &a.bytes, &mut ev);
        ev.extend(c.finish());
        assert_eq!(changes(&ev), Vec::<String>::new(), "seed {seed}");
        let knocked = ev.iter().any(|e| {
            matches!(e, Event::Pose(p) if p.action == PoseAction::Discarded
                && p.reason.as_deref().is_some_and(|r| r.contains("a knock")))
        });
        assert!(knocked, "seed {seed}: the knocked pose is discarded as one");
        assert!(worst_z(last_fit(&ev), &a.truth) <= 4.0, "seed {seed}");
        assert!(c.held_poses().is_empty());
    }
}

#[test]
fn a_noisy_sensor_is_not_another_sensor() {
    for (seed, noise) in [(41, 0.05), (42, 0.1), (43, 0.03)] {
        let a = unit(seed, None, noise, 40, 0.0, None);
        let mut c = core();
        let mut ev = Vec::new();
        feed(&mut c, &a.bytes, &mut ev);
        ev.extend(c.disconnected());
        ev.extend(c.finish());
        assert_eq!(changes(&ev), Vec::<String>::new(), "seed {seed}");
        let held = ev
            .iter()
            .filter(|e| matches!(e, Event::Pose(p) if p.action == PoseAction::Held))
            .count();
        assert_eq!(held, 0, "seed {seed}: noise {noise} m/s² held a pose");
        assert!(worst_z(last_fit(&ev), &a.truth) <= 4.0, "seed {seed}");
    }
}
