#!/usr/bin/env bash
# Runs every fuzz target for SECONDS each (cargo-fuzz on the stable toolchain, --sanitizer
# none), JOBS at a time, from the seed corpus in fuzz/corpus/ (new inputs go to a scratch
# folder, so the committed corpus stays as make_corpus.sh wrote it). Prints one line per
# target: runs, executions per second, coverage (libFuzzer's cov and ft) and the corpus size.
# A crash fails the run and leaves its input in fuzz/artifacts/TARGET/.
#
#   bash fuzz/run.sh [SECONDS] [JOBS]      # CI: 20 1; the figures in docs/testing.md: 600 2
# Needs cargo-fuzz (`cargo install cargo-fuzz --locked`) and, for the safetensors target,
# libtorch (`eval "$(bash scripts/setup-libtorch.sh)"`; without it that target is skipped).
set -euo pipefail
cd "$(dirname "$0")"
SECS=${1:-20}
JOBS=${2:-1}
ALL="pcd ply obj stl coco cell bpm multipart"
FEATURES=()
if [ -n "${LIBTORCH:-}" ]; then
  ALL="$ALL safetensors"
  FEATURES=(--features torch)
fi
# FUZZ_TARGETS="obj coco" runs only those.
TARGETS=${FUZZ_TARGETS:-$ALL}
export OMP_WAIT_POLICY=PASSIVE
cargo fuzz build --sanitizer none "${FEATURES[@]}"
SCRATCH=$(mktemp -d)
trap 'rm -rf "$SCRATCH"' EXIT
run_one() {
  local t=$1
  mkdir -p "$SCRATCH/$t"
  if cargo fuzz run --sanitizer none "${FEATURES[@]}" "$t" "$SCRATCH/$t" "corpus/$t" -- \
      -max_total_time="$SECS" -rss_limit_mb=2048 -timeout=10 -print_final_stats=1 \
      >"$SCRATCH/$t.log" 2>&1; then
    local stat runs eps cov ft
    runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$SCRATCH/$t.log" | grep -o '[0-9]*$')
    eps=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$SCRATCH/$t.log" | grep -o '[0-9]*$')
    stat=$(grep -E '^#[0-9]+.*(pulse|DONE|NEW|REDUCE)' "$SCRATCH/$t.log" | tail -1)
    cov=$(echo "$stat" | grep -o 'cov: [0-9]*' | grep -o '[0-9]*')
    ft=$(echo "$stat" | grep -o 'ft: [0-9]*' | grep -o '[0-9]*')
    echo "fuzz $t: ${SECS} s, $runs runs, $eps exec/s, cov $cov, ft $ft, corpus $(( $(ls "$SCRATCH/$t" | wc -l) + $(ls "corpus/$t" | wc -l) )) inputs"
  else
    echo "fuzz $t: FAILED"
    tail -40 "$SCRATCH/$t.log"
    return 1
  fi
}
status=0
for t in $TARGETS; do
  while [ "$(jobs -rp | wc -l)" -ge "$JOBS" ]; do wait -n || status=1; done
  run_one "$t" &
done
while [ "$(jobs -rp | wc -l)" -gt 0 ]; do wait -n || status=1; done
exit $status
