#!/usr/bin/env bash
# Before/after speed of the fit and the core, side by side in one run: the same benchmarks of
# an earlier commit (default de8b5b0, the last single-crate tree) and of this checkout,
# alternated round by round so that the machine's load falls on both alike, then `accelcal
# fit` of both on one 10-million-line log, alternated the same way.
#
#   1. fit_30_poses/*        cargo bench --bench fit     (the benchmarks both trees define,
#                                                         plus each tree's own, marked)
#   2. core/*                cargo bench --bench pipeline
#   3. `accelcal fit LOG`    /usr/bin/time -v, both binaries, RUNS times each
#
# Usage: scripts/bench_compare.sh [REV]     (REV: the "before" commit; default de8b5b0)
#        ROUNDS=3 RUNS=3 BENCH_LINES=10000000 scripts/bench_compare.sh
# The earlier tree is checked out (git worktree, detached) under target/bench-before (or
# BENCH_BEFORE_TREE) and built there with its own target directory; about 2 GB of disk and one release build of each tree.
# Needs: cargo, git, python3, GNU time at /usr/bin/time.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=never
REV=${1:-de8b5b0}
ROUNDS=${ROUNDS:-2}
RUNS=${RUNS:-3}
LINES=${BENCH_LINES:-10000000}
OUT=target/bench-compare
BEFORE=${BENCH_BEFORE_TREE:-target/bench-before}
mkdir -p "$OUT"
AFTER=$(pwd)

if [ ! -d "$BEFORE/.git" ] && [ ! -f "$BEFORE/.git" ]; then
  git worktree add --detach "$BEFORE" "$REV"
else
  git -C "$BEFORE" checkout --quiet --detach "$REV"
fi
BEFORE=$(realpath -m "$BEFORE")
echo "== building $REV and $(git rev-parse --short HEAD) (release, benches)"
(cd "$BEFORE" && cargo build --release --quiet --bin accelcal --bench fit --bench pipeline)
cargo build --release --quiet --bin accelcal --bench fit --bench pipeline

# criterion id | which trees define it
FIT_IDS="fit_30_poses/accelcal_cold fit_30_poses/accelcal_refit_one_more_pose fit_30_poses/accelcal_full_report fit_30_poses/accelcal_full_report_one_more_pose"
CORE_IDS="core/text_no_fit core/text_with_refits core/witmotion_no_fit core/witmotion_with_refits"
FILTER='accelcal_cold$|accelcal_refit_one_more_pose$|accelcal_full_report|core/'

# Copies each estimate a bench run produced into $OUT/<side>-<round>/<id>.json.
keep() {
  local side=$1 round=$2 tree=$3
  local crit="$tree/target/criterion"
  for id in $FIT_IDS $CORE_IDS; do
    local f="$crit/$id/new/estimates.json"
    if [ -f "$f" ] && [ "$f" -nt "$OUT/stamp" ]; then
      mkdir -p "$OUT/$side-$round/$(dirname "$id")"
      cp "$f" "$OUT/$side-$round/$id.json"
    fi
  done
}

rm -rf "$OUT"/before-* "$OUT"/after-*
for r in $(seq 1 "$ROUNDS"); do
  for bench in fit pipeline; do
    for side in before after; do
      tree=$AFTER
      [ "$side" = before ] && tree=$BEFORE
      : > "$OUT/stamp"
      echo "== round $r: $side: cargo bench --bench $bench"
      (cd "$tree" && cargo bench --quiet --bench "$bench" -- "$FILTER" \
        --warm-up-time 2 --measurement-time 5 > "$AFTER/$OUT/$side-$r-$bench.txt" 2>&1)
      keep "$side" "$r" "$tree"
    done
  done
done

LOGFILE=target/bench-data/sim-$LINES.csv
mkdir -p target/bench-data
if [ ! -f "$LOGFILE" ] || [ "$(wc -l < "$LOGFILE")" -ne "$LINES" ]; then
  hold=$(python3 -c "print(max(2.0, $LINES / 24 / 1000))")
  target/release/accelcal simulate --fast --seed 3 --rate 1000 --poses 24 --hold-s "$hold" \
    --output target/bench-data/sim-full.csv
  head -n "$LINES" target/bench-data/sim-full.csv > "$LOGFILE"
  rm -f target/bench-data/sim-full.csv
fi
wc -l "$LOGFILE" > /dev/null
for r in $(seq 1 "$RUNS"); do
  for side in before after; do
    bin=target/release/accelcal
    [ "$side" = before ] && bin=$BEFORE/target/release/accelcal
    echo "== run $r: $side: accelcal fit $LOGFILE"
    /usr/bin/time -v -o "$OUT/$side-$r-fit.time" "$bin" fit "$LOGFILE" > "$OUT/$side-$r-fit.out" 2>&1 || {
      echo "$side: accelcal fit failed:"; tail -n 5 "$OUT/$side-$r-fit.out"; exit 1; }
  done
done

python3 - "$OUT" "$ROUNDS" "$RUNS" "$LINES" "$REV" "$(git rev-parse --short HEAD)" \
  $FIT_IDS $CORE_IDS <<'PY'
import json, os, re, statistics, sys
out, rounds, runs, lines, rev, head = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5], sys.argv[6]
ids = sys.argv[7:]

def med(side, r, cid):
    p = os.path.join(out, f"{side}-{r}", *cid.split("/")) + ".json"
    try:
        return json.load(open(p))["median"]["point_estimate"]
    except OSError:
        return None

def t(ns):
    return "—" if ns is None else (f"{ns/1e3:.1f} µs" if ns < 1e6 else f"{ns/1e6:.2f} ms")

print(f"\n== before = {rev}, after = {head}; medians per round (criterion), rounds alternated")
print(f"| benchmark | before | after |")
print(f"|---|---|---|")
for cid in ids:
    b = [med("before", r, cid) for r in range(1, rounds + 1)]
    a = [med("after", r, cid) for r in range(1, rounds + 1)]
    if all(x is None for x in b + a):
        continue
    fmt = lambda xs: " / ".join(t(x) for x in xs) if any(x is not None for x in xs) else "not in this tree"
    print(f"| `{cid}` | {fmt(b)} | {fmt(a)} |")

def gnu_time(path):
    txt = open(path).read()
    m = re.search(r"Elapsed \(wall clock\) time.*: (?:(\d+):)?(\d+):([\d.]+)", txt)
    wall = int(m.group(1) or 0) * 3600 + int(m.group(2)) * 60 + float(m.group(3))
    rss = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", txt).group(1))
    return wall, rss

print(f"\n| `accelcal fit`, {lines/1e6:g} M lines | before | after |")
print("|---|---|---|")
w = {s: [gnu_time(os.path.join(out, f"{s}-{r}-fit.time")) for r in range(1, runs + 1)] for s in ("before", "after")}
print("| wall, each run | " + " | ".join(" / ".join(f"{x[0]:.2f} s" for x in w[s]) for s in ("before", "after")) + " |")
print("| lines/s, median run | " + " | ".join(f"{lines / statistics.median(x[0] for x in w[s]) / 1e6:.2f} M" for s in ("before", "after")) + " |")
print("| max RSS | " + " | ".join(f"{max(x[1] for x in w[s]) / 1024:.1f} MiB" for s in ("before", "after")) + " |")
for s in ("before", "after"):
    tail = open(os.path.join(out, f"{s}-1-fit.out")).read().strip().splitlines()
    poses = next((l for l in tail if "pose" in l), "")
    print(f"{s}: {poses.strip()[:110]}")
PY
