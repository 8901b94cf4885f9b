//! What every decoder's tests do: feed a stream whole, cut in two at every point, or in
//! arbitrary chunks, and compare frames and counters. One copy, so that "the same result
//! however the stream is split" means the same thing for every decoder.

use super::{DecodeStats, Decoder};
use crate::frame::Frame;

/// Bytes from hex text (`"75 65 80 0E"`, spaces ignored). Test literals only.
pub(crate) fn hex(s: &str) -> Vec<u8> {
    let s: String = s.split_whitespace().collect();
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).expect("hex"))
        .collect()
}

/// `parts` fed one after the other into a fresh decoder, then `finish`.
pub(crate) fn fed<D: Decoder>(mut d: D, parts: &[&[u8]]) -> (Vec<Frame>, DecodeStats) {
    let mut out = Vec::new();
    for p in parts {
        d.feed(p, &mut out);
    }
    d.finish(&mut out);
    (out, d.stats().clone())
}

/// `s` cut into chunks of the lengths in `cuts`, repeated until the stream is used up.
pub(crate) fn chunked<'a>(s: &'a [u8], cuts: &[usize]) -> Vec<&'a [u8]> {
    let mut parts = Vec::new();
    let mut i = 0;
    for c in cuts.iter().cycle() {
        if i >= s.len() || *c == 0 {
            break;
        }
        let j = (i + c).min(s.len());
        parts.push(&s[i..j]);
        i = j;
    }
    parts
}

/// Asserts that `s` cut in two at every point gives what it gives whole.
pub(crate) fn assert_every_split_agrees<D: Decoder>(
    new: impl Fn() -> D,
    s: &[u8],
    whole: &(Vec<Frame>, DecodeStats),
) {
    for a in 0..=s.len() {
        let (frames, stats) = fed(new(), &[&s[..a], &s[a..]]);
        assert_eq!((&frames, &stats), (&whole.0, &whole.1), "split {a}");
    }
}
