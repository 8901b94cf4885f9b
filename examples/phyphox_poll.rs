//! Poll latency, CPU and lost/duplicated samples of the phyphox poller against the fake phone
//! of the tests (a real HTTP server on loopback), at a phone's real pace: 100 Hz samples,
//! 10 polls per second.
//!
//! ```sh
//! cargo run --example phyphox_poll -- [--polls 1000] [--rate-hz 100] [--interval-ms 100]
//! ```
//!
//! CPU is the poller thread's own (getrusage RUSAGE_THREAD), over the wall time of the run;
//! the fake phone's threads are not counted. Latency is from sending the request to having the
//! frames parsed.

#[path = "../tests/it/phone/mod.rs"]
mod phone;

use accelcal::io::phyphox::{Phone, PhoneSpec, PollState};
use phone::{wire, FakePhone};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn thread_cpu_s() -> f64 {
    // SAFETY: getrusage with a zeroed out-parameter of the right type.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut u) };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(u.ru_utime) + tv(u.ru_stime)
}

fn arg(name: &str, default: f64) -> f64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map(|v| {
            v.parse()
                .unwrap_or_else(|_| panic!("{name} {v}: not a number"))
        })
        .unwrap_or(default)
}

fn main() {
    let polls = arg("--polls", 1000.0) as usize;
    let rate_hz = arg("--rate-hz", 100.0);
    let interval = Duration::from_secs_f64(arg("--interval-ms", 100.0) / 1000.0);
    let phone = FakePhone::start();
    // The phone's sensor: a sample every 1/rate s of real time, as the app records them.
    let stop = Arc::new(AtomicBool::new(false));
    let (state, s2) = (phone.state.clone(), stop.clone());
    let sensor = std::thread::spawn(move || {
        let start = Instant::now();
        let mut k: u64 = 0;
        while !s2.load(Ordering::Relaxed) {
            let due = (start.elapsed().as_secs_f64() * rate_hz) as u64;
            {
                let mut s = state.lock().unwrap();
                while k < due {
                    k += 1;
                    let t = k as f64 / rate_hz;
                    let w = t * 0.7;
                    s.samples.push((
                        t,
                        [0.3 * w.sin(), 0.3 * w.cos(), 9.81 + 0.01 * (3.0 * w).sin()],
                    ));
                }
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    });
    let mut spec = PhoneSpec::new(&phone.url());
    spec.poll_interval = interval;
    let mut client = Phone::connect(&spec, PollState::default()).expect("the fake phone");
    let mut got: Vec<(f64, [f64; 3])> = Vec::new();
    let mut lat_ms: Vec<f64> = Vec::with_capacity(polls);
    let cpu0 = thread_cpu_s();
    let t0 = Instant::now();
    let mut next = Instant::now();
    for _ in 0..polls {
        let q = Instant::now();
        let p = client.poll().expect("poll");
        lat_ms.push(q.elapsed().as_secs_f64() * 1e3);
        got.extend(p.frames.iter().map(|f| (f.t_s, f.raw)));
        next += interval;
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    let cpu = thread_cpu_s() - cpu0;
    stop.store(true, Ordering::Relaxed);
    sensor.join().expect("sensor");
    // Everything the phone recorded up to the last sample received must have arrived once.
    let last_t = got.last().map_or(0.0, |g| g.0);
    let want: Vec<(f64, [f64; 3])> = phone.with(|s| {
        s.samples
            .iter()
            .map(|(t, a)| (wire(*t), a.map(wire)))
            .filter(|(t, _)| *t <= last_t)
            .collect()
    });
    let lost = want.iter().filter(|w| !got.contains(w)).count();
    let mut times: Vec<f64> = got.iter().map(|g| g.0).collect();
    times.dedup();
    let duplicated = got.len() - times.len();
    lat_ms.sort_by(f64::total_cmp);
    let pct = |p: f64| lat_ms[((lat_ms.len() - 1) as f64 * p).round() as usize];
    println!(
        "{polls} polls every {:.0} ms of a {rate_hz} Hz phone over {wall:.1} s: {} samples received",
        interval.as_secs_f64() * 1e3,
        got.len()
    );
    println!(
        "poll latency: median {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        pct(0.5),
        pct(0.99),
        pct(1.0)
    );
    println!(
        "poller CPU: {:.3} s over {wall:.1} s = {:.2} % of one core ({:.0} µs per poll)",
        cpu,
        100.0 * cpu / wall,
        1e6 * cpu / polls as f64
    );
    println!(
        "samples lost: {lost}, duplicated: {duplicated} (of {} recorded up to the last one received)",
        want.len()
    );
    println!(
        "requests without Connection: close: {}",
        phone.with(|s| s.keep_alive_requests)
    );
    if lost + duplicated > 0 {
        std::process::exit(1);
    }
}
