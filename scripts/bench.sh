#!/usr/bin/env bash
# Reproduces the README's speed figures in one run:
#   1. cargo bench --bench fit       the full fit report on 30 poses, cold and after one more
#   2. cargo bench --bench pipeline  core throughput (decoder + stillness + poses [+ refits])
#   3. cargo bench --bench decode    decoders alone
#   4. cargo bench --bench still     stillness detector alone
#   5. `accelcal fit` on a BENCH_LINES-line text log from the simulator, under
#      /usr/bin/time -v, next to `wc -l` on the same file (the floor for reading the bytes).
# and prints one summary table at the end. Every criterion row of the summary is in BENCHES
# below; before anything runs the script checks that each is defined (`cargo bench -- --list`)
# and fails if one is not, and afterwards it fails if one did not produce an estimate in this
# run.
#
# Usage: scripts/bench.sh            (10 M lines; about 1 GB of temporary disk in BENCH_DIR)
#        BENCH_LINES=1000000 scripts/bench.sh
#        BENCH_SKIP_CRITERION=1 scripts/bench.sh   (only part 5)
# Needs: cargo, python3 (reads criterion's estimates), GNU time at /usr/bin/time.
# The machine should be otherwise idle: on 2 shared cores the figures are indicative only.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=never
LINES=${BENCH_LINES:-10000000}
DIR=${BENCH_DIR:-target/bench-data}
LOG=$DIR/bench.log
mkdir -p "$DIR"
: > "$LOG"
CRIT=$(cargo metadata --format-version 1 --no-deps \
  | sed -n 's/.*"target_directory":"\([^"]*\)".*/\1/p')/criterion

# bench target | criterion id (group/name) | label in the summary
BENCHES=(
  "fit|fit_30_poses/accelcal_full_report|fit: full report, 30 poses, cold"
  "fit|fit_30_poses/accelcal_full_report_one_more_pose|fit: full report after one more pose (warm)"
  "pipeline|core/text_no_fit|core: text_no_fit"
  "pipeline|core/text_with_refits|core: text_with_refits"
  "pipeline|core/witmotion_no_fit|core: witmotion_no_fit"
  "pipeline|core/witmotion_with_refits|core: witmotion_with_refits"
  "decode|decode/text_t_x_y_z|decode: text t,x,y,z"
  "decode|decode/witmotion_0x51|decode: WitMotion 0x51"
  "still|still/push|still: detector push"
)
TARGETS=(fit pipeline decode still)
STAMP=$DIR/bench.start
: > "$STAMP"

if [ -z "${BENCH_SKIP_CRITERION:-}" ]; then
  # Every benchmark the summary names must exist before an hour is spent running the others.
  for b in "${TARGETS[@]}"; do
    cargo bench --quiet --bench "$b" -- --list 2>/dev/null > "$DIR/list-$b.txt"
  done
  missing=0
  for row in "${BENCHES[@]}"; do
    IFS='|' read -r target id _ <<< "$row"
    if ! grep -qxF "$id: benchmark" "$DIR/list-$target.txt"; then
      echo "bench.sh: benches/$target.rs defines no benchmark $id" >&2
      missing=1
    fi
  done
  [ "$missing" -eq 0 ] || exit 1
  for b in "${TARGETS[@]}"; do
    echo "== cargo bench --bench $b" | tee -a "$LOG"
    cargo bench --quiet --bench "$b" 2>&1 | tee -a "$LOG"
  done
fi

echo "== accelcal fit on $LINES lines" | tee -a "$LOG"
cargo build --release --quiet --bin accelcal
BIN=target/release/accelcal
LOGFILE=$DIR/sim-$LINES.csv
if [ ! -f "$LOGFILE" ] || [ "$(wc -l < "$LOGFILE")" -ne "$LINES" ]; then
  # 24 well-spread holds at 1 kHz; the hold time makes the session at least LINES samples
  # (moves between holds add more), then the file is cut to exactly LINES lines.
  hold=$(python3 -c "print(max(2.0, $LINES / 24 / 1000))")
  "$BIN" simulate --fast --seed 3 --rate 1000 --poses 24 --hold-s "$hold" \
    --output "$DIR/sim-full.csv"
  head -n "$LINES" "$DIR/sim-full.csv" > "$LOGFILE"
  rm -f "$DIR/sim-full.csv"
fi
wc -l "$LOGFILE" > /dev/null # page cache warm for both timed runs
/usr/bin/time -v -o "$DIR/wc.time" wc -l "$LOGFILE" | tee -a "$LOG"
/usr/bin/time -v -o "$DIR/fit.time" "$BIN" fit "$LOGFILE" > "$DIR/fit.out" 2>&1 || {
  echo "accelcal fit failed:"; cat "$DIR/fit.out"; exit 1; }
tail -n 20 "$DIR/fit.out" | tee -a "$LOG"

python3 - "$CRIT" "$DIR" "$LINES" "$(stat -c %s "$LOGFILE")" "${BENCH_SKIP_CRITERION:-}" \
  "${BENCHES[@]}" <<'PY'
import json, os, re, sys
crit, d, lines, size, skip = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
benches = [r.split("|") for r in sys.argv[6:]]
start = os.path.getmtime(os.path.join(d, "bench.start"))

def est(cid):
    """Median (ns) and elements per iteration of a benchmark run by this invocation."""
    p = os.path.join(crit, *cid.split("/"), "new")
    try:
        if os.path.getmtime(os.path.join(p, "estimates.json")) < start:
            return None, None  # left over from an earlier run
        e = json.load(open(os.path.join(p, "estimates.json")))
        b = json.load(open(os.path.join(p, "benchmark.json")))
    except OSError:
        return None, None
    ns = e["median"]["point_estimate"]
    elems = (b.get("throughput") or {}).get("Elements")
    return ns, elems

def t(ns):
    return f"{ns/1e3:.1f} µs" if ns < 1e6 else f"{ns/1e6:.2f} ms"

rows, medians, not_run = [], {}, []
for _target, cid, label in ([] if skip else benches):
    ns, elems = est(cid)
    if ns is None:
        not_run.append(cid)
        rows.append((label, "NOT RUN", ""))
        continue
    medians[cid] = ns
    rate = f"{elems / (ns * 1e-9) / 1e6:.1f} M frames/s" if elems else ""
    rows.append((label, t(ns), rate))
# No peer row: imu-calib is no longer built beside accelcal (it needs another nalgebra); its
# comparison is in docs/figures.md with the commit that measured it.

def gnu_time(path):
    txt = open(path).read()
    m = re.search(r"Elapsed \(wall clock\) time.*: (?:(\d+):)?(\d+):([\d.]+)", txt)
    wall = (int(m.group(1) or 0) * 3600 + int(m.group(2)) * 60 + float(m.group(3)))
    rss = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", txt).group(1))
    return wall, rss

for label, f in [("wc -l", "wc.time"), ("accelcal fit", "fit.time")]:
    wall, rss = gnu_time(os.path.join(d, f))
    rows.append((f"{label}, {lines/1e6:g} M lines ({size/1e6:.0f} MB)",
                 f"{wall:.2f} s wall, {rss/1024:.1f} MiB max RSS",
                 f"{lines / wall / 1e6:.2f} M lines/s"))

w = max(len(r[0]) for r in rows)
w2 = max(len(r[1]) for r in rows)
print("\n== summary")
print(f"{'what':<{w}}  {'median / time':<{w2}}  throughput")
for r in rows:
    print(f"{r[0]:<{w}}  {r[1]:<{w2}}  {r[2]}")
if not_run:
    print(f"bench.sh: no estimate from this run for: {', '.join(not_run)}", file=sys.stderr)
    sys.exit(1)
PY
