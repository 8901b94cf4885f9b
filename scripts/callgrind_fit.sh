#!/usr/bin/env bash
# Instructions of `accelcal fit` on the first LINES lines of a log, exact (valgrind's
# callgrind: this VM has no hardware counters), for each binary given, side by side: the
# total, per line, and the functions that cost most (self cost, inlined callees included;
# one function's name can differ between trees when its module moved).
#
# Usage: scripts/callgrind_fit.sh LOG BIN [BIN...]
#        LINES=1000000 TOP=12 scripts/callgrind_fit.sh target/bench-data/sim-10000000.csv \
#          /path/to/before/accelcal target/release/accelcal
# LOG is the log scripts/bench_compare.sh makes (target/bench-data/sim-10000000.csv).
# Needs: valgrind (callgrind_annotate), python3. About 40 s per binary for 1 M lines.
set -euo pipefail
[ $# -ge 2 ] || { sed -n '2,11p' "$0"; exit 2; }
LOG=$1
shift
LINES=${LINES:-1000000}
TOP=${TOP:-12}
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
head -n "$LINES" "$LOG" > "$OUT/log.csv"
i=0
for bin in "$@"; do
  i=$((i + 1))
  # fit's exit status is its verdict (1 M lines of the log hold too few poses): not checked.
  valgrind --tool=callgrind --callgrind-out-file="$OUT/cg.$i" "$bin" fit "$OUT/log.csv" \
    > /dev/null 2> "$OUT/vg.$i" || true
  grep -q "Collected" "$OUT/vg.$i" || { echo "$bin: callgrind failed"; tail -n 5 "$OUT/vg.$i"; exit 1; }
  callgrind_annotate --threshold=100 --auto=no --inclusive=no "$OUT/cg.$i" > "$OUT/an.$i"
done

python3 - "$OUT" "$LINES" "$TOP" "$@" <<'PY'
import collections, os, re, sys
out, lines, top, bins = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4:]
runs = []
for i in range(1, len(bins) + 1):
    total, cost = 0, collections.Counter()
    for line in open(os.path.join(out, f"an.{i}")):
        m = re.match(r"\s*([\d,]+) \([^)]*\)\s+(.*)$", line)
        if not m:
            continue
        n, what = int(m.group(1).replace(",", "")), m.group(2)
        if what.startswith("PROGRAM TOTALS"):
            total = n
            continue
        fn = what.split(":", 1)[1] if ":" in what else what
        fn = re.sub(r" \([\d,]+x\)$", "", re.sub(r" \[.*\]$", "", fn))
        cost[fn] += n
    runs.append((total, cost))
print(f"instructions per {lines / 1e6:g} M lines (callgrind, exact)")
print("| | " + " | ".join(f"`{b}`" for b in bins) + " |")
print("|---" * (len(bins) + 1) + "|")
print("| total | " + " | ".join(f"{t / 1e6:.1f} M" for t, _ in runs) + " |")
print("| per line | " + " | ".join(f"{t / lines:.0f}" for t, _ in runs) + " |")
best = collections.Counter()
for _, c in runs:
    for k, v in c.items():
        best[k] = max(best[k], v)
for fn, _ in best.most_common(top):
    print(f"| `{fn[:90]}` | " + " | ".join(f"{c.get(fn, 0) / 1e6:.1f} M" for _, c in runs) + " |")
PY
