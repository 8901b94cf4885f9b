//! The decoders on the real recordings in `../shared/data`: frame counts, first and last
//! values, the MPU-6050 sketch's metadata rate, and chunking invariance. Missing recordings
//! skip locally and fail under CI (`accelcal::testdata`).

use accelcal::decode::{decoder_for, Columns, DecodeStats, FormatSpec, TextSpec};
use accelcal::frame::Frame;
use accelcal::testdata::recording_bytes;

fn spec(cols: &str) -> TextSpec {
    TextSpec::new(Columns::parse(cols).expect("valid columns"))
}

fn run(spec: &TextSpec, input: &[u8], chunk: usize) -> (Vec<Frame>, DecodeStats) {
    let mut d = decoder_for(&FormatSpec::Text(spec.clone()));
    let mut out = Vec::new();
    for c in input.chunks(chunk) {
        d.feed(c, &mut out);
    }
    d.finish(&mut out);
    (out, d.stats().clone())
}

#[test]
fn decode_text_xsens_acc_mat_every_line_and_chunking_invariant() {
    let Some(bytes) = recording_bytes("imu_tk/xsens_acc.mat") else {
        return;
    };
    let (frames, st) = run(&spec("t,x,y,z"), &bytes, bytes.len());
    assert_eq!(frames.len(), 51_175);
    assert_eq!(st.frames, 51_175);
    assert_eq!(st.errors(), 0, "{st:?}");
    assert_eq!(st.skipped_lines, 0);
    assert_eq!(frames[0].t_s, 2.984e-2);
    assert_eq!(frames[0].raw, [33108.0, 33329.0, 36429.0]);
    assert_eq!(frames[frames.len() - 1].t_s, 511.718);
    let (chunked, _) = run(&spec("t,x,y,z"), &bytes, 977);
    assert_eq!(chunked, frames);
}

#[test]
fn decode_text_tomisuarez_csv_rows_and_metadata_rate() {
    let Some(bytes) = recording_bytes("mpu6050-tomisuarez/example_data_calibration.csv") else {
        return;
    };
    let (frames, st) = run(&spec("x,y,z,_,_,_"), &bytes, bytes.len());
    // 10,245 data rows after the file's 5 metadata/header lines (10,250 lines in all).
    assert_eq!(frames.len(), 10_245);
    assert_eq!(st.skipped_lines, 5);
    assert_eq!(st.errors(), 0, "{st:?}");
    assert_eq!(frames[0].raw, [-12.0, -812.0, 15032.0]);
    // No time column: the sketch's 100 Hz metadata line gives the time.
    assert_eq!(frames[0].t_s, 0.0);
    assert_eq!(frames[1].t_s, 0.01);
    assert_eq!(frames[250].t_s, 2.5);
    // A configured rate wins over the metadata.
    let mut s = spec("x,y,z,_,_,_");
    s.rate_hz = Some(50.0);
    let (frames, _) = run(&s, &bytes, 4096);
    assert_eq!(frames[1].t_s, 0.02);
}
