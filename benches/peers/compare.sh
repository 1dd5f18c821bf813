#!/usr/bin/env bash
# Side-by-side timing of binpick against PCL 1.13 and Open3D on the same files, in one run,
# each operation timed for the three libraries back to back (the machines are shared and noisy).
# Prints a table of median times and the ratio binpick / faster peer. File IO is excluded.
#
#   bash benches/peers/install.sh      # once: Open3D, PCL, pcl_bench
#   bash benches/peers/compare.sh [REPS]   # PYTHON=... picks the interpreter with Open3D
#
# Inputs (written to .peers/): a dense 2,032,204-point synthetic bin scene (1920x1080) and the
# 241,407 finite points of PCL's organized milk_cartoon_all_small_clorox.pcd (NaN dropped,
# since Open3D mishandles NaN points: its voxel grid returns 1 point on the organized file).
set -euo pipefail
cd "$(dirname "$0")/../.."
REPS=${1:-5}
P=benches/peers
PY=${PYTHON:-python3}
OUT=.peers
mkdir -p "$OUT"
cargo build --release -q -p binpick-benches --bin peer_ops
B=target/release/peer_ops
[ -f "$OUT/scene_2m.pcd" ] || $B gen-scene "$OUT/scene_2m.pcd" 1920 1080 1
[ -f "$OUT/milk_dense.pcd" ] || $B dense fixtures/pcl/milk_cartoon_all_small_clorox.pcd "$OUT/milk_dense.pcd"
RES="$OUT/results.jsonl"
: > "$RES"
"$PY" $P/wait_quiet.py 0.25 120 >&2
run() { # file leaf opts
  local tag="$1 $2"
  echo "== $tag" >&2
  $B filters "$OUT/$1" "$2" "$REPS" "$3" | sed "s/^{/{\"file\":\"$1\",/" >> "$RES"
  $P/pcl_bench filters "$OUT/$1" "$2" "$REPS" "$3,skip_fpfh" | sed "s/^{/{\"file\":\"$1\",/" >> "$RES"
  "$PY" $P/bench_open3d.py filters "$OUT/$1" "$2" "$REPS" "$3,skip_fpfh" | sed "s/^{/{\"file\":\"$1\",/" >> "$RES"
}
run scene_2m.pcd 0.002 skip_full_sor
run milk_dense.pcd 0.002 full
$B voxel-rss "$OUT/scene_2m.pcd" 0.002 | sed 's/^{/{"file":"scene_2m.pcd",/' >> "$RES"
"$PY" $P/ratios.py "$RES"
