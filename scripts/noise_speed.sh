#!/usr/bin/env bash
# accelcal noise against allantools on one simulated still record: 1 h at 1 kHz, three axes
# (117 MB of text). Prints accelcal's wall time and peak RSS (parsing, stillness check and
# Allan deviation), and Python's numpy.loadtxt and allantools.oadev times on the same file
# and the same averaging factors. Usage: scripts/noise_speed.sh [path/to/accelcal]
set -euo pipefail
bin=${1:-target/release/accelcal}
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
"$bin" simulate --fast --seed 2 --rate 1000 --still 3600 --random-walk-ms3 1e-4 --output "$dir/still.txt" 2>/dev/null
ls -l "$dir/still.txt"
/usr/bin/time -v "$bin" noise "$dir/still.txt" --json >"$dir/ours.json" 2>"$dir/time.txt"
grep -E "Elapsed|Maximum resident" "$dir/time.txt"
python3 - "$dir" <<'PY'
import json, sys, time
import allantools, numpy as np
d = sys.argv[1]
t0 = time.time(); data = np.loadtxt(f"{d}/still.txt", delimiter=",", comments="#"); t1 = time.time()
ours = json.load(open(f"{d}/ours.json"))
ms = np.array([p["m"] for p in ours["accel"]["axes"][0]["points"]], dtype=float)
t2 = time.time()
for k in range(3):
    allantools.oadev(data[:, 1 + k], rate=1000.0, data_type="freq", taus=ms / 1000.0)
t3 = time.time()
print(f"python: numpy.loadtxt {t1 - t0:.2f} s, allantools.oadev 3 axes x {len(ms)} taus {t3 - t2:.2f} s")
PY
