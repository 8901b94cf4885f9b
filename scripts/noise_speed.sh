#!/usr/bin/env bash
# accelcal noise against allantools on simulated still records at 1 kHz, three axes, in one
# run: accelcal's wall time and peak RSS on a short record and a long one (the memory must not
# grow with the record), and Python's numpy.loadtxt and allantools.oadev times on the long one,
# at the same averaging factors; wall and CPU time (CPU time is the steadier figure on a loaded
# machine). Usage:
#   scripts/noise_speed.sh [path/to/accelcal] [LONG_S] [SHORT_S]
# (defaults: target/release/accelcal, 10800 s = 3 h, 600 s; the 3 h file is about 350 MB of
# text, written to a temporary directory under $TMPDIR and removed at the end).
set -euo pipefail
bin=${1:-target/release/accelcal}
long_s=${2:-10800}
short_s=${3:-600}
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
for s in "$short_s" "$long_s"; do
    "$bin" simulate --fast --seed 2 --rate 1000 --still "$s" --random-walk-ms3 1e-4 --output "$dir/still-$s.txt" 2>/dev/null
    echo "record: $s s at 1 kHz, $(wc -l <"$dir/still-$s.txt") lines, $(du -m "$dir/still-$s.txt" | cut -f1) MB"
    /usr/bin/time -v "$bin" noise "$dir/still-$s.txt" --json >"$dir/ours-$s.json" 2>"$dir/time-$s.txt"
    cpu=$(awk -F': ' '/User time|System time/ {t += $2} END {printf "%.2f", t}' "$dir/time-$s.txt")
    echo "  accelcal noise: $(grep -E 'Elapsed' "$dir/time-$s.txt" | sed 's/.*: //') wall, ${cpu} s CPU, $(grep -E 'Maximum resident' "$dir/time-$s.txt" | sed 's/.*: //') kB peak RSS"
done
python3 - "$dir" "$long_s" <<'PY'
import json, sys, time
import allantools, numpy as np
d, s = sys.argv[1], sys.argv[2]
c0 = time.process_time()
t0 = time.time(); data = np.loadtxt(f"{d}/still-{s}.txt", delimiter=",", comments="#"); t1 = time.time()
ours = json.load(open(f"{d}/ours-{s}.json"))
worst = {"exact": 0.0, "strided": 0.0}
t_oadev = 0.0
for k in range(3):
    pts = ours["accel"]["axes"][k]["points"]
    ms = np.array([p["m"] for p in pts], dtype=float)
    t2 = time.time()
    _, ad, _, _ = allantools.oadev(data[:, 1 + k], rate=1000.0, data_type="freq", taus=ms / 1000.0)
    t_oadev += time.time() - t2
    for p, a in zip(pts, ad):
        key = "exact" if p["stride"] == 1 else "strided"
        worst[key] = max(worst[key], abs(p["adev"] / a - 1.0))
cpu = time.process_time() - c0
print(f"python on the {s} s record: numpy.loadtxt {t1 - t0:.2f} s, allantools.oadev 3 axes x {len(ms)} taus {t_oadev:.2f} s, {t1 - t0 + t_oadev:.2f} s wall in all, {cpu:.2f} s CPU")
print(f"accelcal vs allantools on it: largest relative difference {worst['exact']:.1e} (exact points), {worst['strided']:.1e} (strided points)")
PY
