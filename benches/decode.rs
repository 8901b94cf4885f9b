//! Decoder throughput in frames/s from an in-memory buffer, fed in 4 KiB reads like a serial or
//! file reader would. The pipeline budget (decoder + stillness + poses on one core) is
//! ≥ 3 M frames/s for text and ≥ 15 M frames/s for WitMotion, so the decoder alone must be
//! well above that.

use accelcal::decode::{decoder_for, Columns, FormatSpec, TextSpec};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use std::hint::black_box;

const N: usize = 200_000;
const CHUNK: usize = 4096;

/// Deterministic, realistic `t,x,y,z` lines: 100 Hz time with 4 decimals and m/s² with 5
/// decimals around a still pose, as an Arduino/phone logger writes them.
fn text_buffer() -> Vec<u8> {
    let mut s = String::with_capacity(N * 40);
    let mut r: u32 = 12345;
    let mut noise = || {
        r ^= r << 13;
        r ^= r >> 17;
        r ^= r << 5;
        (r % 2000) as f64 / 100_000.0 - 0.01
    };
    for i in 0..N {
        let t = i as f64 * 0.01;
        let (x, y, z) = (0.1234 + noise(), -0.2345 + noise(), 9.7812 + noise());
        s.push_str(&format!("{t:.4},{x:.5},{y:.5},{z:.5}\r\n"));
    }
    s.into_bytes()
}

fn witmotion_buffer() -> Vec<u8> {
    let mut b = Vec::with_capacity(N * 11);
    for i in 0..N {
        let d = [(i % 100) as i16, -45, 2049 + (i % 7) as i16, 2534];
        let mut f = vec![0x55, 0x51];
        for v in d {
            f.extend_from_slice(&v.to_le_bytes());
        }
        let sum = f.iter().fold(0u8, |a, &x| a.wrapping_add(x));
        f.push(sum);
        b.extend_from_slice(&f);
    }
    b
}

/// v2 RAW_IMU frames (41 bytes each) as the simulator sends them.
fn mavlink_buffer() -> Vec<u8> {
    let mut b = Vec::with_capacity(N * 41);
    for i in 0..N {
        let acc = [(i % 100) as i16, -45, -4000 + (i % 7) as i16];
        b.extend(accelcal::simulate::encode::mavlink_raw_imu(
            i as u8,
            i as u64 * 10_000,
            acc,
            [1, 2, 3],
            0,
            2534,
        ));
    }
    b
}

/// The simulator's stream on a vendor protocol (clean, default script), `N` samples of it, and
/// how many frames it holds.
fn simulated(format: accelcal::simulate::encode::Format) -> (Vec<u8>, usize) {
    use accelcal::simulate::{SimConfig, Simulator};
    let units = format
        .fixed_units()
        .unwrap_or(accelcal::simulate::device::Units::Ms2);
    let mut sim = Simulator::new(SimConfig {
        format,
        units,
        ..SimConfig::default()
    })
    .expect("simulator");
    let (mut b, mut n) = (Vec::new(), 0);
    while let Some(c) = sim.next_chunk() {
        b.extend_from_slice(&c.bytes);
        n += usize::from(c.sample.is_some());
        if n == N {
            break;
        }
    }
    (b, n)
}

fn run(spec: &FormatSpec, buf: &[u8], out: &mut Vec<accelcal::frame::Frame>) -> usize {
    let mut d = decoder_for(spec);
    out.clear();
    for c in buf.chunks(CHUNK) {
        d.feed(c, out);
    }
    d.finish(out);
    out.len()
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("decode");
    g.throughput(Throughput::Elements(N as u64));
    let mut out = Vec::with_capacity(N);

    let text = text_buffer();
    let spec = FormatSpec::Text(TextSpec::new(
        Columns::parse("t,x,y,z").expect("valid columns"),
    ));
    assert_eq!(run(&spec, &text, &mut out), N);
    g.bench_function("text_t_x_y_z", |b| {
        b.iter(|| run(&spec, black_box(&text), &mut out))
    });

    let wit = witmotion_buffer();
    let spec = FormatSpec::WitMotion { rate_hz: 100.0 };
    assert_eq!(run(&spec, &wit, &mut out), N);
    g.bench_function("witmotion_0x51", |b| {
        b.iter(|| run(&spec, black_box(&wit), &mut out))
    });

    let mav = mavlink_buffer();
    let spec = FormatSpec::Mavlink(accelcal::decode::MavlinkSpec::default());
    assert_eq!(run(&spec, &mav, &mut out), N);
    g.bench_function("mavlink_raw_imu", |b| {
        b.iter(|| run(&spec, black_box(&mav), &mut out))
    });

    use accelcal::simulate::encode::Format;
    for (name, format, spec) in [
        (
            "xsens_mtdata2",
            Format::Xsens,
            FormatSpec::Xsens { rate_hz: None },
        ),
        (
            "vectornav_binary",
            Format::Vectornav,
            FormatSpec::Vectornav { rate_hz: None },
        ),
        (
            "mip_imu_0x80",
            Format::Mip,
            FormatSpec::Mip { rate_hz: None },
        ),
    ] {
        let (buf, n) = simulated(format);
        assert_eq!(run(&spec, &buf, &mut out), n, "{name}");
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(name, |b| b.iter(|| run(&spec, black_box(&buf), &mut out)));
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
