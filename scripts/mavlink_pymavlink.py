#!/usr/bin/env python3
"""An independent MAVLink stream for the core's decoder, encoded by pymavlink.

Writes DIR/mavlink_pymavlink.bin (the bytes) and DIR/mavlink_pymavlink.json (what a correct
decoder reads from them, for several decoder specs). The decoder test
crates/accelcal-core/tests/mavlink_pymavlink.rs decodes the bytes and compares bit for bit, so a
framing, CRC_EXTRA, truncation or unit mistake in the Rust decoder (or in the `mavlink` crate it
uses) shows up against a second implementation written by other people.

Regenerate the committed fixture with (pymavlink 2.4.50 from PyPI):

    pip install pymavlink==2.4.50
    python3 scripts/mavlink_pymavlink.py crates/accelcal-core/tests/data

The stream holds v1 and v2 frames (v1 via pymavlink's force_mavlink1), RAW_IMU with its id and
temperature extensions, SCALED_IMU2, HIGHRES_IMU, a heartbeat and an attitude, a signed v2
frame, a frame with a corrupted CRC, and garbage between frames.
"""

import json
import os
import struct
import sys

from pymavlink.dialects.v20 import common as mavlink2


class Sink:
    """The file object pymavlink writes packed frames to."""

    def __init__(self):
        self.data = bytearray()

    def write(self, b):
        self.data += b


def f32(x):
    """The double a receiver gets from an f32 field: pymavlink packs floats as '<f'."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def main(out_dir):
    sink = Sink()
    mav = mavlink2.MAVLink(sink, srcSystem=1, srcComponent=1)
    # What each decoder spec must produce, in stream order.
    raw_all, raw_id1, scaled2, highres = [], [], [], []
    # Every frame with a good CRC (its length): the rest of the bytes are garbage or bad CRCs.
    valid = []
    garbage = 0

    def send(msg, v1=False):
        """Sends `msg`; returns its payload length on the wire."""
        start = len(sink.data)
        mav.send(msg, force_mavlink1=v1)
        valid.append(len(sink.data) - start)
        return sink.data[start + 1]

    def junk(b):
        nonlocal garbage
        assert 0xFD not in b and 0xFE not in b
        sink.data += b
        garbage += len(b)

    def raw_imu(t_us, acc, gyro, mag, imu_id, temp_cdeg, v1=False):
        n = send(mav.raw_imu_encode(t_us, *acc, *gyro, *mag, id=imu_id, temperature=temp_cdeg), v1)
        # pymavlink's v1 frames keep the extension bytes (len 29, as the C library would read
        # them); a v1 frame of the base length 26 has none: id reads 0, temperature 0 = n/a.
        # (A v2 frame's truncation drops zero bytes only, so it changes no value.)
        if v1 and n < 27:
            imu_id = 0
        if v1 and n < 29:
            temp_cdeg = 0
        frame = {
            "t_s": t_us / 1e6,
            "raw": [float(a) for a in acc],
            "temp_c": temp_cdeg / 100 if temp_cdeg != 0 else None,
            "gyro_rad_s": None,
        }
        raw_all.append(frame)
        if imu_id == 1:
            raw_id1.append(frame)

    def scaled_imu2(t_ms, acc, gyro, mag, temp_cdeg, v1=False):
        n = send(mav.scaled_imu2_encode(t_ms, *acc, *gyro, *mag, temperature=temp_cdeg), v1)
        if v1 and n < 24:
            temp_cdeg = 0
        scaled2.append(
            {
                "t_s": t_ms / 1e3,
                "raw": [float(a) for a in acc],
                "temp_c": temp_cdeg / 100 if temp_cdeg != 0 else None,
                "gyro_rad_s": [g / 1000 for g in gyro],
            }
        )

    def highres_imu(t_us, acc, gyro, mag, temp_c, imu_id=0):
        send(
            mav.highres_imu_encode(
                t_us, *acc, *gyro, *mag, 1013.25, 0.5, 120.0, temp_c, 0x1FFF, id=imu_id
            )
        )
        highres.append(
            {
                "t_s": t_us / 1e6,
                "raw": [f32(a) for a in acc],
                "temp_c": f32(temp_c),
                "gyro_rad_s": [f32(g) for g in gyro],
            }
        )

    junk(b"\x00\x11noise at connect\r\n")
    send(
        mav.heartbeat_encode(
            mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 81, 4, 4
        )
    )
    raw_imu(1_000_000, (12, -8, -1001), (3, -2, 1), (210, -35, 410), 0, 2534)
    raw_imu(1_010_000, (13, -7, -1002), (2, -1, 0), (211, -34, 409), 0, -150)
    raw_imu(1_020_000, (-4000, 5, 16000), (0, 0, 0), (0, 0, 0), 0, 1)
    raw_imu(1_025_000, (100, 200, -300), (1, 1, 1), (5, 5, 5), 1, 4000)
    raw_imu(1_030_000, (14, -6, -1003), (1, 0, -1), (212, -33, 408), 0, 2450, v1=True)
    scaled_imu2(5_000, (10, 20, -990), (5, -6, 7), (100, 0, -100), 0)
    junk(b"\x55\x51\x00")
    scaled_imu2(5_020, (-11, 21, -991), (-5, 6, -7), (0, 0, 0), 3050)
    scaled_imu2(5_040, (12, -22, -992), (1000, -32768, 32767), (1, 2, 3), 4500, v1=True)
    highres_imu(7_000_000, (0.1, -0.2, -9.80665), (0.001, -0.002, 0.003), (0.2, 0.1, 0.4), 31.7)
    highres_imu(7_005_000, (1e-7, 3.4e38, -1.5), (-0.5, 0.25, 1 / 3), (0.0, 0.0, 0.0), -12.3)
    send(mav.attitude_encode(1234, 0.1, -0.2, 0.3, 0.0, 0.0, 0.0))
    send(mav.scaled_imu_encode(9_000, 1, 2, 3, 4, 5, 6, 7, 8, 9, temperature=2200))

    # A signed v2 frame (incompat flag 0x01, 13-byte signature after the CRC).
    mav.signing.secret_key = bytes([0x42] * 32)
    mav.signing.link_id = 3
    mav.signing.timestamp = 1_000_000
    mav.signing.sign_outgoing = True
    raw_imu(1_040_000, (15, -5, -1004), (0, 0, 0), (213, -32, 407), 0, 2600)
    mav.signing.sign_outgoing = False

    # A RAW_IMU with its CRC corrupted: counted as a bad checksum, not decoded. Its body must
    # hold no start byte, so that the expected garbage count is exact.
    bad = bytearray(mav.raw_imu_encode(1_050_000, 1, 2, 3, 4, 5, 6, 7, 8, 9, id=0, temperature=2700).pack(mav))
    mav.seq = (mav.seq + 1) % 256
    bad[-1] ^= 0xA5
    assert bad[0] == 0xFD and 0xFD not in bad[1:] and 0xFE not in bad[1:]
    sink.data += bad
    bad_checksum = 1
    garbage += len(bad) - 1

    raw_imu(1_060_000, (16, -4, -1005), (0, 0, 0), (214, -31, 406), 0, 2610)

    # What a daemon sends a flight controller: a GCS heartbeat, then SET_MESSAGE_INTERVAL for
    # RAW_IMU (27) every 10 000 µs, from system 255 component 190 to system 1 component 1.
    req = Sink()
    gcs = mavlink2.MAVLink(req, srcSystem=255, srcComponent=190)
    gcs.seq = 7
    gcs.send(
        gcs.heartbeat_encode(
            mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE
        )
    )
    gcs.send(
        gcs.command_long_encode(
            1, 1, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 27, 10_000, 0, 0, 0, 0, 0
        )
    )

    data = bytes(sink.data)
    total_valid = sum(valid)
    assert garbage + bad_checksum == len(data) - total_valid

    def expect(spec, frames):
        n_valid = len(valid)
        return {
            "spec": spec,
            "frames": frames,
            "stats": {
                "frames": len(frames),
                "other_frames": n_valid - len(frames),
                "bad_checksum": bad_checksum,
                "garbage_bytes": garbage,
            },
        }

    doc = {
        "generator": "scripts/mavlink_pymavlink.py",
        "pymavlink": getattr(sys.modules.get("pymavlink"), "__version__", None),
        "bytes": len(data),
        "valid_frames": len(valid),
        "cases": [
            expect({"message": "raw_imu"}, raw_all),
            expect({"message": "raw_imu", "id": 1}, raw_id1),
            expect({"message": "raw_imu", "sysid": 2}, []),
            expect({"message": "scaled_imu2"}, scaled2),
            expect({"message": "highres_imu"}, highres),
        ],
        "stream_request_raw_imu_100hz_seq7_hex": bytes(req.data).hex(),
    }
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, "mavlink_pymavlink.bin"), "wb") as f:
        f.write(data)
    with open(os.path.join(out_dir, "mavlink_pymavlink.json"), "w") as f:
        json.dump(doc, f, indent=1)
        f.write("\n")
    print(f"{len(data)} bytes, {len(valid)} valid frames, {garbage} garbage bytes", file=sys.stderr)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "crates/accelcal-core/tests/data")
