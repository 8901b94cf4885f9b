//! Properties every decoder must keep whatever the serial port hands it: no panics, the same
//! result however reads split the stream, and junk never turns into frames.

use accelcal::decode::{decoder_for, Columns, DecodeStats, FormatSpec, TextSpec};
use accelcal::frame::Frame;
use proptest::prelude::*;

fn text_spec(cols: &str) -> FormatSpec {
    FormatSpec::Text(TextSpec::new(Columns::parse(cols).expect("valid columns")))
}

fn wit() -> FormatSpec {
    FormatSpec::WitMotion { rate_hz: 100.0 }
}

/// Feeds `bytes` cut at `cuts` (any values; taken modulo the length and sorted).
fn run_split(spec: &FormatSpec, bytes: &[u8], cuts: &[usize]) -> (Vec<Frame>, DecodeStats) {
    let mut cuts: Vec<usize> = cuts.iter().map(|c| c % (bytes.len() + 1)).collect();
    cuts.sort_unstable();
    let mut d = decoder_for(spec);
    let mut out = Vec::new();
    let mut prev = 0;
    for c in cuts {
        d.feed(&bytes[prev..c], &mut out);
        prev = c;
    }
    d.feed(&bytes[prev..], &mut out);
    d.finish(&mut out);
    (out, d.stats().clone())
}

fn run_whole(spec: &FormatSpec, bytes: &[u8]) -> (Vec<Frame>, DecodeStats) {
    run_split(spec, bytes, &[])
}

fn wit_frame(ty: u8, d: [i16; 4]) -> Vec<u8> {
    let mut f = vec![0x55, ty];
    for v in d {
        f.extend_from_slice(&v.to_le_bytes());
    }
    let sum = f.iter().fold(0u8, |a, &b| a.wrapping_add(b));
    f.push(sum);
    f
}

/// One text field as written by a logger, and the value a correct parser must return for it.
fn number() -> impl Strategy<Value = (String, f64)> {
    prop_oneof![
        any::<i16>().prop_map(|v| v.to_string()),
        (-20.0f64..20.0, 0usize..7).prop_map(|(v, p)| format!("{v:.p$}")),
        (-40000.0f64..40000.0, 0usize..9).prop_map(|(v, p)| format!("{v:.p$e}")),
        any::<f64>()
            .prop_filter("finite", |v| v.is_finite())
            .prop_map(|v| v.to_string()),
    ]
    .prop_map(|s| {
        let v = s.parse::<f64>().expect("formatted number parses");
        (s, v)
    })
}

/// A valid `t,x,y,z` line with a random separator and line ending.
fn text_line() -> impl Strategy<Value = (String, [f64; 4])> {
    (
        [number(), number(), number(), number()],
        prop::sample::select(vec![",", ";", "\t", " ", "   ", ", ", " ; "]),
        prop::sample::select(vec!["\n", "\r\n"]),
        any::<bool>(),
    )
        .prop_map(|(vals, sep, eol, lead)| {
            let mut s = String::new();
            if lead {
                s.push_str("  ");
            }
            let fields: Vec<&str> = vals.iter().map(|(t, _)| t.as_str()).collect();
            s.push_str(&fields.join(sep));
            s.push_str(eol);
            (s, [vals[0].1, vals[1].1, vals[2].1, vals[3].1])
        })
}

/// A junk line that can never be a frame: no digits, no newline.
fn junk_line() -> impl Strategy<Value = String> {
    "[a-zA-Z #:/,;\t\r=._-]{0,40}".prop_map(|s| s + "\n")
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic_and_split_invariant(
        bytes in prop::collection::vec(any::<u8>(), 0..2000),
        cuts in prop::collection::vec(any::<usize>(), 0..8),
    ) {
        for spec in [text_spec("t,x,y,z"), text_spec("x,y,z,_,_,_"), wit()] {
            let whole = run_whole(&spec, &bytes);
            let split = run_split(&spec, &bytes, &cuts);
            prop_assert_eq!(&whole, &split);
            prop_assert_eq!(whole.0.len() as u64, whole.1.frames);
        }
    }

    #[test]
    fn text_like_bytes_split_invariant(
        bytes in prop::collection::vec(prop::sample::select(b"0123456789.,;-+eE \t\r\nnaif#x".to_vec()), 0..3000),
        cuts in prop::collection::vec(any::<usize>(), 0..8),
    ) {
        // Mostly number-ish bytes exercise the error counters far more than uniform bytes.
        for spec in [text_spec("t,x,y,z"), text_spec("x,y,z")] {
            prop_assert_eq!(run_whole(&spec, &bytes), run_split(&spec, &bytes, &cuts));
        }
    }

    #[test]
    fn text_valid_stream_any_split(
        lines in prop::collection::vec(text_line(), 0..60),
        cuts in prop::collection::vec(any::<usize>(), 0..10),
        final_newline in any::<bool>(),
    ) {
        let mut s: String = lines.iter().map(|(l, _)| l.as_str()).collect();
        if !final_newline {
            while s.ends_with('\n') || s.ends_with('\r') {
                s.pop();
            }
        }
        let spec = text_spec("t,x,y,z");
        let whole = run_whole(&spec, s.as_bytes());
        prop_assert_eq!(&whole, &run_split(&spec, s.as_bytes(), &cuts));
        prop_assert_eq!(whole.1.errors(), 0);
        prop_assert_eq!(whole.0.len(), lines.len());
        for (f, (_, v)) in whole.0.iter().zip(&lines) {
            prop_assert_eq!(f.t_s.to_bits(), v[0].to_bits());
            prop_assert_eq!(f.raw.map(f64::to_bits), [v[1], v[2], v[3]].map(f64::to_bits));
        }
    }

    #[test]
    fn text_junk_lines_yield_only_valid_frames(
        items in prop::collection::vec(prop_oneof![
            text_line().prop_map(|(l, v)| (l, Some(v))),
            junk_line().prop_map(|l| (l, None)),
        ], 0..80),
        cuts in prop::collection::vec(any::<usize>(), 0..6),
    ) {
        let s: String = items.iter().map(|(l, _)| l.as_str()).collect();
        // No `t` column here, so the time checks that the index counts valid frames only.
        let spec = text_spec("_,x,y,z");
        let (frames, stats) = run_split(&spec, s.as_bytes(), &cuts);
        let want: Vec<[f64; 4]> = items.iter().filter_map(|(_, v)| *v).collect();
        prop_assert_eq!(frames.len(), want.len());
        prop_assert_eq!(stats.frames, want.len() as u64);
        for (i, (f, v)) in frames.iter().zip(&want).enumerate() {
            prop_assert_eq!(f.t_s, i as f64 / 100.0);
            prop_assert_eq!(f.raw.map(f64::to_bits), [v[1], v[2], v[3]].map(f64::to_bits));
        }
    }

    #[test]
    fn witmotion_valid_stream_any_split(
        frames in prop::collection::vec((prop::sample::select(vec![0x50u8, 0x51, 0x51, 0x52, 0x53, 0x54, 0x59]), any::<[i16; 4]>()), 0..100),
        cuts in prop::collection::vec(any::<usize>(), 0..12),
    ) {
        let bytes: Vec<u8> = frames.iter().flat_map(|(t, d)| wit_frame(*t, *d)).collect();
        let whole = run_whole(&wit(), &bytes);
        prop_assert_eq!(&whole, &run_split(&wit(), &bytes, &cuts));
        prop_assert_eq!(whole.1.errors(), 0);
        let acc: Vec<&[i16; 4]> = frames.iter().filter(|(t, _)| *t == 0x51).map(|(_, d)| d).collect();
        prop_assert_eq!(whole.0.len(), acc.len());
        prop_assert_eq!(whole.1.other_frames as usize, frames.len() - acc.len());
        for (i, (f, d)) in whole.0.iter().zip(acc).enumerate() {
            prop_assert_eq!(f.t_s, i as f64 / 100.0);
            prop_assert_eq!(f.raw, [d[0], d[1], d[2]].map(|v| v as f64 / 32768.0 * 16.0));
            prop_assert_eq!(f.temp_c, Some(d[3] as f64 / 100.0));
        }
    }

    #[test]
    fn witmotion_garbage_interleaved_yields_only_valid_frames(
        items in prop::collection::vec(prop_oneof![
            any::<[i16; 4]>().prop_map(|d| (wit_frame(0x51, d), Some(d))),
            // Garbage without a header byte cannot start a frame, so only the real ones count.
            prop::collection::vec(any::<u8>().prop_filter("no header", |b| *b != 0x55), 1..30)
                .prop_map(|g| (g, None)),
        ], 0..60),
        cuts in prop::collection::vec(any::<usize>(), 0..8),
    ) {
        let bytes: Vec<u8> = items.iter().flat_map(|(b, _)| b.clone()).collect();
        let garbage: usize = items.iter().filter(|(_, d)| d.is_none()).map(|(b, _)| b.len()).sum();
        let want: Vec<[i16; 4]> = items.iter().filter_map(|(_, d)| *d).collect();
        let (frames, stats) = run_split(&wit(), &bytes, &cuts);
        prop_assert_eq!(stats.garbage_bytes as usize, garbage);
        prop_assert_eq!(stats.bad_checksum, 0);
        prop_assert_eq!(frames.len(), want.len());
        for (f, d) in frames.iter().zip(&want) {
            prop_assert_eq!(f.raw, [d[0], d[1], d[2]].map(|v| v as f64 / 32768.0 * 16.0));
        }
    }

    #[test]
    fn witmotion_corrupted_frames_split_invariant(
        items in prop::collection::vec((any::<[i16; 4]>(), any::<bool>(), 1usize..11, 1u8..=255), 0..40),
        cuts in prop::collection::vec(any::<usize>(), 0..8),
    ) {
        // Corrupted frames drive the checksum resync path, which must not depend on where the
        // reads split the stream either.
        let mut bytes = Vec::new();
        for (d, corrupt, at, x) in &items {
            let mut f = wit_frame(0x51, *d);
            if *corrupt {
                f[*at] ^= x;
            }
            bytes.extend_from_slice(&f);
        }
        prop_assert_eq!(run_whole(&wit(), &bytes), run_split(&wit(), &bytes, &cuts));
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn text_overlong_lines_split_invariant(
        items in prop::collection::vec(prop_oneof![
            text_line().prop_map(|(l, _)| l.into_bytes()),
            (4000usize..9000, any::<bool>()).prop_map(|(n, nl)| {
                let mut v = vec![b'1'; n];
                if nl {
                    v.push(b'\n');
                }
                v
            }),
        ], 0..12),
        cuts in prop::collection::vec(any::<usize>(), 0..10),
    ) {
        let bytes: Vec<u8> = items.concat();
        let spec = text_spec("t,x,y,z");
        prop_assert_eq!(run_whole(&spec, &bytes), run_split(&spec, &bytes, &cuts));
    }
}
