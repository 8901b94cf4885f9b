#!/usr/bin/env python3
"""Load an IMU configuration the way Kalibr does, and refuse what Kalibr would refuse.

Mirrors `ImuParameters` of Kalibr (aslam_offline_calibration/kalibr/python/kalibr_common/
ConfigReader.py), which `kalibr_calibrate_imu_camera --imu FILE` uses: the file is read with
PyYAML; `getRosTopic` needs a string `rostopic`; `getUpdateRate` needs `update_rate` and
`checkUpdateRate` refuses `<= 0.0`; `getAccelerometerStatistics` / `getGyroStatistics` need
`*_noise_density` and `*_random_walk` and refuse `<= 0.0`, and return the discrete-time σ
`density / sqrt(1 / update_rate)`. Kalibr's `<= 0.0` lets NaN (and strings in Python 2)
through; this checker also demands real, finite numbers, which is what Kalibr's maths needs.

usage: kalibr_check.py imu.yaml [--intrinsics imu-intrinsics.yaml]
Prints what was read as one JSON object; exit 1 with one line on stderr if anything fails.
"""
import json
import math
import sys

import yaml

MODELS = ("calibrated", "scale-misalignment", "scale-misalignment-size-effect")


class Invalid(Exception):
    pass


def number(data, key, where):
    if key not in data:
        raise Invalid(f"{where}: {key} field is missing")
    v = data[key]
    # bool is an int in Python; YAML `1e0` (no dot) is a str in PyYAML: both wrong here.
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise Invalid(f"{where}: {key} is not a number: {v!r}")
    if not math.isfinite(v):
        raise Invalid(f"{where}: {key} is not finite: {v!r}")
    if v <= 0.0:
        raise Invalid(f"{where}: invalid {key}")
    return float(v)


def imu_parameters(data, where):
    if not isinstance(data, dict):
        raise Invalid(f"{where}: not a mapping")
    if "rostopic" not in data:
        raise Invalid(f"{where}: rostopic field is missing")
    if not isinstance(data["rostopic"], str):
        raise Invalid(f"{where}: rostopic has to be a string")
    rate = number(data, "update_rate", where)
    out = {"rostopic": data["rostopic"], "update_rate": rate}
    for sensor in ("accelerometer", "gyroscope"):
        density = number(data, f"{sensor}_noise_density", where)
        walk = number(data, f"{sensor}_random_walk", where)
        out[f"{sensor}_noise_density"] = density
        out[f"{sensor}_random_walk"] = walk
        out[f"{sensor}_sigma_discrete"] = density / math.sqrt(1.0 / rate)
    return out


def intrinsics(path):
    with open(path) as f:
        doc = yaml.safe_load(f)
    imu = doc.get("imu0") if isinstance(doc, dict) else None
    if not isinstance(imu, dict):
        raise Invalid(f"{path}: no imu0 block")
    out = imu_parameters(imu, path)
    if imu.get("model") not in MODELS:
        raise Invalid(f"{path}: model {imu.get('model')!r} is not one of {MODELS}")
    m = imu.get("accelerometers", {}).get("M")
    if not (isinstance(m, list) and len(m) == 3 and all(isinstance(r, list) and len(r) == 3 for r in m)):
        raise Invalid(f"{path}: accelerometers.M is not a 3x3 list")
    for row in m:
        for v in row:
            if isinstance(v, bool) or not isinstance(v, float) or not math.isfinite(v):
                raise Invalid(f"{path}: accelerometers.M holds {v!r}, not a finite float")
    out["M"] = m
    extra = imu.get("accelcal", {})
    out["offset_m_s2"] = extra.get("offset_m_s2")
    return out


def main(argv):
    if len(argv) not in (2, 4) or (len(argv) == 4 and argv[2] != "--intrinsics"):
        print(__doc__.strip().splitlines()[-2], file=sys.stderr)
        return 2
    try:
        with open(argv[1]) as f:
            result = {"imu": imu_parameters(yaml.safe_load(f), argv[1])}
        if len(argv) == 4:
            result["intrinsics"] = intrinsics(argv[3])
    except (Invalid, OSError, yaml.YAMLError) as e:
        print(f"kalibr_check: {e}", file=sys.stderr)
        return 1
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
