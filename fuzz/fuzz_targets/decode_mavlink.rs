//! MAVLink v1/v2 decoder; byte 0 picks the message (low 3 bits) and the filters (bits 3–5),
//! byte 1 the second chunking.
#![no_main]
use accelcal_core::decode::{FormatSpec, ImuMessage, MavlinkSpec};
use libfuzzer_sys::fuzz_target;

const MESSAGES: [ImuMessage; 5] = [
    ImuMessage::RawImu,
    ImuMessage::ScaledImu,
    ImuMessage::ScaledImu2,
    ImuMessage::ScaledImu3,
    ImuMessage::HighresImu,
];

fuzz_target!(|data: &[u8]| {
    let [a, b, rest @ ..] = data else { return };
    let spec = MavlinkSpec {
        message: MESSAGES[(*a & 7) as usize % MESSAGES.len()],
        id: (*a & 0x08 != 0).then_some(0),
        sysid: (*a & 0x10 != 0).then_some(1),
        compid: (*a & 0x20 != 0).then_some(1),
    };
    let spec = FormatSpec::Mavlink(spec);
    accelcal_fuzz::check_decoder(&spec, rest, *b);
    let (frames, st) = accelcal_fuzz::decode(&spec, rest, usize::MAX);
    // The shortest frame that yields a sample is a v2 one with an empty (zero-filled)
    // payload: 12 bytes (v1 ones need their full payload).
    assert!(frames.len() * 12 <= rest.len());
    // Each input byte is used once: in a frame, or counted as garbage or a bad CRC start.
    assert!(st.garbage_bytes + st.bad_checksum <= rest.len() as u64);
    // Time never goes back or repeats, and the gyro is finite where there is one.
    assert!(frames.windows(2).all(|w| w[1].t_s > w[0].t_s));
    assert!(frames
        .iter()
        .all(|f| f.gyro_rad_s.is_none_or(|g| g.iter().all(|v| v.is_finite()))));
});
