#!/usr/bin/env bash
# Side-by-side registration against Open3D 0.20 in one run: the whole pipeline (voxel, normals
# 2v, FPFH 5v, RANSAC 100 k / 0.999 with the same checkers, point-to-plane ICP), timed from the
# loaded clouds to the refined pose, for seeds 1..SEEDS on
#   - PCL's bun0 -> bun4 scans at voxel 1 cm (success: within 2.5 deg and 5 mm of PCL's truth);
#   - the fandisk CAD model (20 k points sampled from fixtures/meshes/fandisk.obj x 0.02) against
#     10 cluttered crops (0.3 mm noise, a cut, part of a second instance, 5 % outliers) at voxel
#     4 mm (success: within 2 deg and 2 mm).
# binpick's time is `register --json`'s compute_ms (model built from the same cloud, no IO);
# the row "binpick .bpm" registers against the model prebuilt by `binpick model`.
#
#   bash benches/peers/install.sh           # once
#   bash benches/peers/compare_register.sh [SEEDS]
set -euo pipefail
cd "$(dirname "$0")/../.."
SEEDS=${1:-10}
P=benches/peers
OUT=.peers/pose
cargo build --release -q -p binpick-cli -p binpick-benches
B=target/release/binpick
[ -f "$OUT/scene_9.pcd" ] || target/release/peer_ops gen-pose "$OUT" 10
RES=.peers/register_results.jsonl
: > "$RES"
python3 $P/wait_quiet.py 0.25 120 >&2
ours() { # case model scene voxel gt maxrot maxtrans extra...
  local c=$1 m=$2 s=$3 v=$4 gt=$5 mr=$6 mt=$7; shift 7
  for seed in $(seq 1 "$SEEDS"); do
    $B register --model "$m" --scene "$s" --voxel "$v" --seed "$seed" --json "$@" \
      | python3 $P/register_row.py "$c" "$gt" "$mr" "$mt" "$seed" "${LIB:-binpick}" >> "$RES"
  done
}
theirs() {
  local c=$1 m=$2 s=$3 v=$4 gt=$5 mr=$6 mt=$7
  python3 $P/bench_open3d.py pipeline "$m" "$s" "$v" "$gt" "$SEEDS" "$mr" "$mt" \
    | sed "s/^{/{\"case\":\"$c\",/" >> "$RES"
}
echo "== bun0 -> bun4" >&2
ours bun fixtures/pcl/bun0.pcd fixtures/pcl/bun4.pcd 0.01 fixtures/pcl/gt_bun0_to_bun4_pcl.txt 2.5 0.005
theirs bun fixtures/pcl/bun0.pcd fixtures/pcl/bun4.pcd 0.01 fixtures/pcl/gt_bun0_to_bun4_pcl.txt 2.5 0.005
$B model "$OUT/model.pcd" "$OUT/model.bpm" --voxel 0.004 >/dev/null 2>&1
for k in $(seq 0 9); do
  echo "== fandisk scene $k" >&2
  ours fandisk "$OUT/model.pcd" "$OUT/scene_$k.pcd" 0.004 "$OUT/gt_$k.txt" 2 0.002
  LIB="binpick .bpm" ours fandisk "$OUT/model.bpm" "$OUT/scene_$k.pcd" 0.004 "$OUT/gt_$k.txt" 2 0.002
  theirs fandisk "$OUT/model.pcd" "$OUT/scene_$k.pcd" 0.004 "$OUT/gt_$k.txt" 2 0.002
done
python3 $P/register_table.py "$RES"
