//! Reading a log: its head, for detection, and its frames through the core's decoder.

use std::io::Read;
use std::path::Path;

use super::{LogError, HEAD_BYTES};
use crate::decode::{decoder_for, FormatSpec};
use crate::frame::Frame;

/// Every frame of the log at `path` within `window`, in order, as the core's decoder reads it
/// 64 KiB at a time (constant memory): the second passes of `fit --report` and `noise`. Returns
/// the decoder, for its counters and refusal.
pub fn for_each_frame(
    path: &Path,
    spec: &FormatSpec,
    window: crate::pipeline::TimeWindow,
    mut each: impl FnMut(&Frame),
) -> std::io::Result<Box<dyn crate::decode::Decoder>> {
    let mut dec = decoder_for(spec);
    let mut f = std::fs::File::open(path)?;
    let mut buf = vec![0u8; 64 * 1024];
    let mut frames = Vec::new();
    loop {
        let n = f.read(&mut buf)?;
        frames.clear();
        if n == 0 {
            dec.finish(&mut frames);
        } else {
            dec.feed(&buf[..n], &mut frames);
        }
        frames
            .iter()
            .filter(|fr| window.contains(fr.t_s))
            .for_each(&mut each);
        if n == 0 {
            return Ok(dec);
        }
    }
}

/// Reads the first [`HEAD_BYTES`] of a file for [`detect`](super::detect).
pub fn read_head(path: &Path) -> Result<Vec<u8>, LogError> {
    let io = |error| LogError::Io {
        file: path.display().to_string(),
        error,
    };
    let f = std::fs::File::open(path).map_err(io)?;
    let mut head = Vec::with_capacity(HEAD_BYTES);
    f.take(HEAD_BYTES as u64)
        .read_to_end(&mut head)
        .map_err(io)?;
    Ok(head)
}
