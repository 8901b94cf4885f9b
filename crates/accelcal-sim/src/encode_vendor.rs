//! The wire side of the simulated device for the vendor IMU protocols: Xsens MTData2, VectorNav
//! binary output, MicroStrain MIP. Written from the makers' layouts as their public readers
//! implement them (Xsens MT Low-Level Communication Protocol via `einride/xsens-go`; the
//! VectorNav Programming Library and ArduPilot's `SIM_VectorNav.cpp`; LORD-MicroStrain
//! `mip_sdk` and ArduPilot's `MicroStrain_common.cpp`), never by calling the core's decoders,
//! so a round trip compares two readings of the documents. The checksums are written out here
//! in their textbook form (a bitwise CRC loop rather than the decoder's shift trick).

/// Xsens: preamble, bus id of the device itself, MTData2 message id.
const XSENS_HEADER: [u8; 3] = [0xFA, 0xFF, 0x36];

/// One MTData2 item: XDI (u16 BE), size (u8), value.
fn xsens_item(out: &mut Vec<u8>, xdi: u16, value: &[u8]) {
    out.extend_from_slice(&xdi.to_be_bytes());
    out.push(value.len() as u8);
    out.extend_from_slice(value);
}

fn f32s_be(v: [f64; 3]) -> Vec<u8> {
    v.iter().flat_map(|x| (*x as f32).to_be_bytes()).collect()
}

fn f32s_le(v: [f64; 3]) -> Vec<u8> {
    v.iter().flat_map(|x| (*x as f32).to_le_bytes()).collect()
}

/// An Xsens MTData2 message as an MTi sends it with PacketCounter, SampleTimeFine,
/// Acceleration (float32, m/s²), RateOfTurn (float32, rad/s) and Temperature (float32, °C).
///
/// Checksum: the byte that makes the sum of everything after the preamble 0 mod 256.
pub fn xsens_mtdata2(
    packet_counter: u16,
    sample_time_fine: u32,
    acc_ms2: [f64; 3],
    gyro_rad_s: [f64; 3],
    temp_c: f64,
) -> Vec<u8> {
    let mut data = Vec::with_capacity(49);
    xsens_item(&mut data, 0x1020, &packet_counter.to_be_bytes());
    xsens_item(&mut data, 0x1060, &sample_time_fine.to_be_bytes());
    xsens_item(&mut data, 0x4020, &f32s_be(acc_ms2));
    xsens_item(&mut data, 0x8020, &f32s_be(gyro_rad_s));
    xsens_item(&mut data, 0x0810, &(temp_c as f32).to_be_bytes());
    let mut m = XSENS_HEADER.to_vec();
    // Below 255 bytes the length is one byte (0xFF would announce an extended length).
    m.push(data.len() as u8);
    m.extend_from_slice(&data);
    let sum: u32 = m[1..].iter().map(|&b| b as u32).sum();
    m.push((256 - sum % 256) as u8);
    m
}

/// Xsens SampleTimeFine for a time in seconds: 10 kHz ticks, wrapping at 32 bits.
pub fn xsens_sample_time_fine(t_s: f64) -> u32 {
    ((t_s * 10_000.0).round() as u64 % (1u64 << 32)) as u32
}

/// CRC-16-CCITT as VectorNav specifies it (poly 0x1021, initial value 0, MSB first), bit by bit.
pub fn vectornav_crc(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0;
    for &b in bytes {
        crc ^= (b as u16) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// A VectorNav binary output frame with two groups: common (group 1) TimeStartup, and IMU
/// (group 3) UncompAccel (m/s²), UncompGyro (rad/s) and Temp (°C). Group byte 0x05, then the
/// two field masks (u16 LE) 0x0001 and 0x001C, the fields in group then bit order (LE), and the
/// CRC over everything after the sync, sent MSB first.
pub fn vectornav_imu(
    time_startup_ns: u64,
    uncomp_accel_ms2: [f64; 3],
    uncomp_gyro_rad_s: [f64; 3],
    temp_c: f64,
) -> Vec<u8> {
    let mut f = vec![0xFA, 0x05];
    f.extend_from_slice(&0x0001u16.to_le_bytes());
    f.extend_from_slice(&0x001Cu16.to_le_bytes());
    f.extend_from_slice(&time_startup_ns.to_le_bytes());
    f.extend_from_slice(&f32s_le(uncomp_accel_ms2));
    f.extend_from_slice(&f32s_le(uncomp_gyro_rad_s));
    f.extend_from_slice(&(temp_c as f32).to_le_bytes());
    let crc = vectornav_crc(&f[1..]);
    f.extend_from_slice(&crc.to_be_bytes());
    f
}

/// A MIP field: length (counting itself and the descriptor), descriptor, data.
fn mip_field(out: &mut Vec<u8>, desc: u8, data: &[u8]) {
    out.push(data.len() as u8 + 2);
    out.push(desc);
    out.extend_from_slice(data);
}

/// MIP's two-byte Fletcher checksum over header and payload (two running sums mod 256).
pub fn mip_checksum(bytes: &[u8]) -> [u8; 2] {
    let (mut a, mut b) = (0u8, 0u8);
    for &x in bytes {
        a = a.wrapping_add(x);
        b = b.wrapping_add(a);
    }
    [a, b]
}

/// A MIP IMU data packet (descriptor set 0x80): scaled accel (0x04, g), scaled gyro (0x05,
/// rad/s) and the shared reference timestamp (0xD5, u64 ns), all big-endian.
pub fn mip_imu(ref_time_ns: u64, accel_g: [f64; 3], gyro_rad_s: [f64; 3]) -> Vec<u8> {
    let mut payload = Vec::with_capacity(38);
    mip_field(&mut payload, 0x04, &f32s_be(accel_g));
    mip_field(&mut payload, 0x05, &f32s_be(gyro_rad_s));
    mip_field(&mut payload, 0xD5, &ref_time_ns.to_be_bytes());
    let mut p = vec![0x75, 0x65, 0x80, payload.len() as u8];
    p.extend_from_slice(&payload);
    let ck = mip_checksum(&p);
    p.extend_from_slice(&ck);
    p
}

/// A MIP packet of another descriptor set that a real IMU interleaves: filter data (0x82)
/// with a filter status field (0x10: state, dynamics mode, flags as u16 BE).
pub fn mip_filter_status() -> Vec<u8> {
    let mut payload = Vec::new();
    mip_field(&mut payload, 0x10, &[0x00, 0x02, 0x00, 0x01, 0x00, 0x00]);
    let mut p = vec![0x75, 0x65, 0x82, payload.len() as u8];
    p.extend_from_slice(&payload);
    let ck = mip_checksum(&p);
    p.extend_from_slice(&ck);
    p
}

/// Nanoseconds for a time in seconds, as VectorNav's TimeStartup and MIP's reference time count.
pub fn nanoseconds(t_s: f64) -> u64 {
    (t_s * 1e9).round().max(0.0) as u64
}

/// What a decoder reads back from a float32 field.
pub fn f32_value(x: f64) -> f64 {
    x as f32 as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xsens_checksum_and_layout() {
        let m = xsens_mtdata2(7, 123_456, [0.0, 0.0, 9.81], [0.0; 3], 25.0);
        assert_eq!(&m[..4], &[0xFA, 0xFF, 0x36, 49]);
        assert_eq!(m.len(), 4 + 49 + 1);
        let sum: u32 = m[1..].iter().map(|&b| b as u32).sum();
        assert_eq!(sum % 256, 0);
        // PacketCounter item first, value 7.
        assert_eq!(&m[4..9], &[0x10, 0x20, 0x02, 0x00, 0x07]);
        // The xsens-go client test's empty MTData2, FA FF 36 00 CB, has the same rule.
        let sum_empty: u32 = [0xFFu32, 0x36, 0x00, 0xCB].iter().sum();
        assert_eq!(sum_empty % 256, 0);
        assert_eq!(xsens_sample_time_fine(1.5), 15_000);
        assert_eq!(xsens_sample_time_fine(429_496.729_6), 0); // the 32-bit wrap
    }

    #[test]
    fn vectornav_crc_check_value_and_frame() {
        assert_eq!(vectornav_crc(b"123456789"), 0x31C3);
        let f = vectornav_imu(1, [0.0; 3], [0.0; 3], 20.0);
        assert_eq!(&f[..6], &[0xFA, 0x05, 0x01, 0x00, 0x1C, 0x00]);
        assert_eq!(f.len(), 6 + 8 + 12 + 12 + 4 + 2);
        assert_eq!(
            vectornav_crc(&f[1..]),
            0,
            "the CRC over the frame and its CRC is 0"
        );
    }

    #[test]
    fn mip_checksum_matches_the_sdk_example() {
        // mip_sdk test/data/packet_example_cpp_check.txt: empty 0x01 packet is 75 65 01 00 DB 05.
        assert_eq!(mip_checksum(&[0x75, 0x65, 0x01, 0x00]), [0xDB, 0x05]);
        let p = mip_imu(23_067_000_000, [0.0, 0.0, -1.0], [0.0; 3]);
        assert_eq!(&p[..4], &[0x75, 0x65, 0x80, 38]);
        assert_eq!(&p[4..6], &[0x0E, 0x04]);
        assert_eq!(p.len(), 4 + 38 + 2);
    }
}
