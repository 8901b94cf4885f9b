//! Core throughput from an in-memory buffer: decoder + stillness detector + pose set (+ the
//! refits they trigger), one core, frames per second. `cargo bench --bench pipeline`.

use accelcal::decode::{Columns, FormatSpec, TextSpec};
use accelcal::pipeline::{Core, CoreConfig};
use accelcal::simulate::device::Units;
use accelcal::simulate::encode::Format;
use accelcal::simulate::script::ScriptSpec;
use accelcal::simulate::{SimConfig, Simulator};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use std::hint::black_box;

fn stream(format: Format, units: Units) -> (Vec<u8>, u64) {
    let cfg = SimConfig {
        seed: 3,
        units,
        format,
        rate_hz: 1000.0,
        script: ScriptSpec::Spread {
            poses: 60,
            hold_s: 3.0,
        },
        ..SimConfig::default()
    };
    let mut s = Simulator::new(cfg).expect("sim");
    let mut bytes = Vec::new();
    let mut frames = 0;
    while let Some(c) = s.next_chunk() {
        bytes.extend_from_slice(&c.bytes);
        frames += c.sample.is_some() as u64;
    }
    (bytes, frames)
}

fn run(bytes: &[u8], format: FormatSpec, fit: bool) -> usize {
    let cfg = CoreConfig {
        format,
        min_poses: if fit { 12 } else { usize::MAX },
        ..CoreConfig::default()
    };
    let mut core = Core::new(cfg);
    let mut ev = Vec::new();
    for c in bytes.chunks(64 * 1024) {
        core.feed_into(c, &mut ev);
    }
    ev.len()
}

fn benches(c: &mut Criterion) {
    let text_spec = FormatSpec::Text(TextSpec::new(Columns::parse("t,x,y,z").expect("columns")));
    let wit_spec = FormatSpec::WitMotion { rate_hz: 1000.0 };
    let (text, nt) = stream(Format::Text, Units::Counts);
    let (wit, nw) = stream(Format::Witmotion, Units::G);
    let mut g = c.benchmark_group("core");
    g.sample_size(10);
    g.throughput(Throughput::Elements(nt));
    g.bench_function("text_no_fit", |b| {
        b.iter(|| run(black_box(&text), text_spec.clone(), false))
    });
    g.bench_function("text_with_refits", |b| {
        b.iter(|| run(black_box(&text), text_spec.clone(), true))
    });
    g.throughput(Throughput::Elements(nw));
    g.bench_function("witmotion_no_fit", |b| {
        b.iter(|| run(black_box(&wit), wit_spec.clone(), false))
    });
    g.bench_function("witmotion_with_refits", |b| {
        b.iter(|| run(black_box(&wit), wit_spec.clone(), true))
    });
    g.finish();
}

criterion_group!(pipeline, benches);
criterion_main!(pipeline);
