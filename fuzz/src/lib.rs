//! Shared checks for the fuzz targets. Every target ends in one of these so the invariants
//! (finite frames, split-independence) are stated once and hold for all decoders alike.

use accelcal_core::decode::{decoder_for, DecodeStats, FormatSpec};
use accelcal_core::frame::Frame;

/// Chunk lengths to re-split an input with. 1 exercises every carry boundary; the odd sizes
/// cut text lines and 11-byte WitMotion frames at every offset.
pub const CHUNKS: [usize; 8] = [1, 2, 3, 7, 11, 64, 4096, usize::MAX];

/// Feeds `data` in pieces of `chunk` bytes, then finishes.
pub fn decode(spec: &FormatSpec, data: &[u8], chunk: usize) -> (Vec<Frame>, DecodeStats) {
    let mut d = decoder_for(spec);
    let mut out = Vec::new();
    for c in data.chunks(chunk.max(1)) {
        d.feed(c, &mut out);
    }
    d.finish(&mut out);
    (out, d.stats().clone())
}

/// The decoder contract: frames are finite, counted, and the same however the bytes are
/// split. `sel` picks the second split so the fuzzer explores all of them.
pub fn check_decoder(spec: &FormatSpec, data: &[u8], sel: u8) {
    let (whole, ws) = decode(spec, data, usize::MAX);
    for f in &whole {
        assert!(
            f.t_s.is_finite() && f.raw.iter().all(|v| v.is_finite()),
            "non-finite frame {f:?}"
        );
        assert!(f.temp_c.is_none_or(f64::is_finite), "non-finite temp {f:?}");
    }
    assert_eq!(ws.frames, whole.len() as u64, "frames counter");
    let chunk = CHUNKS[sel as usize % CHUNKS.len()];
    let (split, ss) = decode(spec, data, chunk);
    assert_eq!(
        whole, split,
        "frames differ when fed in {chunk}-byte chunks"
    );
    assert_eq!(ws, ss, "stats differ when fed in {chunk}-byte chunks");
}
