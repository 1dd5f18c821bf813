#!/usr/bin/env bash
# The main job on data that ships with the repository: clean an organized 640x480 Kinect scan
# (PCL's milk_cartoon_all_small_clorox.pcd) as a bin-picking cell would before pose estimation:
# pass-through on depth, voxel grid, statistical outlier removal, normals. Writes out/demo/ and
# prints one JSON line per stage.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p binpick-cli
B=target/release/binpick
IN=fixtures/pcl/milk_cartoon_all_small_clorox.pcd
OUT=out/demo
mkdir -p "$OUT"
echo "input:       $($B info "$IN" --json)"
echo "passthrough: $($B passthrough "$IN" "$OUT/near.pcd" --axis z --min 0.5 --max 1.2 --json)"
echo "voxel 3 mm:  $($B voxel "$OUT/near.pcd" "$OUT/voxel.pcd" --leaf 0.003 --json)"
echo "sor 50/1.0:  $($B sor "$OUT/voxel.pcd" "$OUT/clean.pcd" --k 50 --std 1.0 --json)"
echo "normals k30: $($B normals "$OUT/clean.pcd" "$OUT/clean_normals.ply" --k 30 --json)"
echo "wrote $OUT/clean_normals.ply"
# The whole pick on a bundled rendered frame (8 fandisk parts; fixtures/synth/make.sh).
echo "pick:"
$B pick --cell fixtures/synth/fandisk/cell.toml --frame fixtures/synth/fandisk/frames/000000 --out "$OUT/pick"
echo "wrote $OUT/pick/overlay.png, aligned.ply, result.json"
# The polarized Mask R-CNN on a bundled spoof bin, when libtorch is installed
# (bash scripts/setup-libtorch.sh; scripts/test.sh runs it).
if [[ -f .libtorch/.binpick-libtorch-2.13.0 ]]; then
  eval "$(bash scripts/setup-libtorch.sh 2>/dev/null)"
  export OMP_WAIT_POLICY=PASSIVE
  cargo build --release -q -p binpick-cli --features torch
  echo "mask r-cnn:  $($B segment --weights fixtures/models/transparent-polarized.safetensors \
    --frame fixtures/models/frames/spoofs/frames/000000 --out "$OUT/seg" --attention "$OUT/attention" --json)"
  echo "wrote $OUT/seg/overlay.png and $OUT/attention/attention_p2..p5.png"
else
  echo "mask r-cnn:  skipped (run bash scripts/setup-libtorch.sh to install libtorch, then this again)"
fi
