#!/usr/bin/env bash
# What CI runs for fuzzing: build every target on stable without a sanitizer (`-s none`;
# AddressSanitizer needs nightly, which CI does not promise), seed the corpora, and run each
# target for FUZZ_SECONDS (default 20). Exits non-zero on a crash, a hang (-timeout) or an
# allocation over -rss_limit_mb; the reproducer is left in fuzz/artifacts/<target>/.
set -euo pipefail
cd "$(dirname "$0")"
export CARGO_TERM_COLOR=never
SECONDS_EACH=${FUZZ_SECONDS:-20}

if ! cargo fuzz --version >/dev/null 2>&1; then
  cargo install cargo-fuzz --locked
fi

# `shell`: the targets for the readers that live in the binary (see Cargo.toml).
cargo fuzz build -s none --features shell
./seed-corpus.sh corpus

logs=$(mktemp -d)
trap 'rm -rf "$logs"' EXIT
status=0
for t in $(cargo fuzz list); do
  echo "== $t (${SECONDS_EACH}s)"
  if ! cargo fuzz run -s none --features shell "$t" "corpus/$t" -- \
      -max_total_time="$SECONDS_EACH" -rss_limit_mb=512 -timeout=5 -print_final_stats=1 \
      2>"$logs/$t.log"; then
    echo "FAIL: $t"; tail -n 40 "$logs/$t.log"; status=1
  else
    grep -E "stat::number_of_executed_units|stat::new_units_added" "$logs/$t.log" || true
  fi
done
exit $status
