#!/usr/bin/env python3
"""The reference for `accelcal noise`: allantools' overlapping Allan deviation, its SP 1065
degrees of freedom and its confidence intervals, on the same record.

    allan_check.py RECORD.txt COLUMN_FIRST RATE_HZ OURS.json SENSOR

RECORD.txt: the text log (comma separated, `#` comments); the three axes are the columns
COLUMN_FIRST..COLUMN_FIRST+2. OURS.json: `accelcal noise --json`; SENSOR: accel or gyro.
Prints one JSON object per axis: allantools' taus, adev, the EDF and the interval for the
noise type accelcal assumed at each point.
"""
import json
import sys

import allantools
import numpy as np

ALPHA = {"white_phase": 2, "white": 0, "flicker": -1, "random_walk": -2}


def main():
    path, first, rate, ours_path, sensor = sys.argv[1:6]
    first = int(first)
    rate = float(rate)
    data = np.loadtxt(path, delimiter=",", comments="#")
    with open(ours_path) as f:
        ours = json.load(f)
    out = []
    for k, axis in enumerate(ours[sensor]["axes"]):
        y = data[:, first + k]
        # The same averaging factors accelcal used, as taus at the same rate.
        ms = np.array([p["m"] for p in axis["points"]], dtype=float)
        taus, ad, _ade, ns = allantools.oadev(y, rate=rate, data_type="freq", taus=ms / rate)
        n_phase = len(y) + 1
        edf = [allantools.edf_simple(n_phase, int(p["m"]), ALPHA[p["noise"]]) for p in axis["points"]]
        ci = [allantools.confidence_interval(d, max(e, 1.0), ci=ours["confidence"]) for d, e in zip(ad, edf)]
        out.append({
            "axis": axis["axis"],
            "taus": list(map(float, taus)),
            "m": [int(round(t * rate)) for t in taus],
            "adev": list(map(float, ad)),
            "n": list(map(int, ns)),
            "edf": list(map(float, edf)),
            "low": [float(c[0]) for c in ci],
            "high": [float(c[1]) for c in ci],
        })
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
