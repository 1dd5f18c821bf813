#!/usr/bin/env bash
# ICP's cost per iteration against Open3D 0.20's, in one run (issue 16): point-to-plane, the
# same voxelized clouds and normals (hybrid 2v, 30), correspondences within 1.5v, exactly 30
# iterations from the truth perturbed by 5 degrees about the source's centroid and
# (1, -1, 0.5) v, median of REPS calls, each call building its target's kd-tree (as Open3D's
# registration_icp does). Cases: PCL's bun0 -> bun4 scans (PCL's truth); the fandisk model
# against a cluttered crop (benches' gen-pose truth); PCL's milk model in its whole 307 k-point
# Kinect scan (the reference pose is binpick's PPF result, which Open3D's recipe agrees with to
# 0.05 degrees / 0.6 mm: there is no published truth). Prints one row per case and library:
# points, ms, ms per iteration, and the end pose's error.
#
#   bash benches/peers/install.sh          # once (Open3D)
#   PY=/path/to/python bash benches/peers/compare_icp.sh [REPS]
set -euo pipefail
cd "$(dirname "$0")/../.."
REPS=${1:-10}
PY=${PY:-python3}
S=../shared/data/pcl
cargo build --release -q -p binpick-benches --bin peer_ops
B=target/release/peer_ops
[ -f .peers/pose/scene_0.pcd ] || $B gen-pose .peers/pose 10
# The milk's reference pose, model -> scene (row-major 4 x 4).
MILK=.peers/gt_milk_ppf.txt
cat > "$MILK" <<'GT'
9.999998924696869018e-01 -9.168151710628925802e-05 -1.377436003021053734e-04 1.049429608858824982e-04
9.178727049971025767e-05 9.999996070765895251e-01 7.679452772356879864e-04 -5.999803051514835750e-04
1.376731527107227782e-04 -7.679579098332627593e-04 9.999996018023891153e-01 -1.207789048387043442e-04
0 0 0 1
GT
row() {
  python3 -c "
import json, sys
d = json.loads(sys.stdin.read())
print(f\"| $1 | $2 | {d['src']} / {d['tgt']} | {d['median_ms']:.2f} | {d['ms_per_iteration']:.3f} | {d['rot_err_deg']:.2f} deg / {d['trans_err'] * 1e3:.2f} mm |\")"
}
python3 benches/peers/wait_quiet.py 0.25 120 >/dev/null
echo "| case | library | points (source / target) | ms (30 iterations) | ms per iteration | end error |"
echo "|---|---|---:|---:|---:|---|"
one() {
  local name=$1; shift
  $B icp "$@" 30 "$REPS" | grep '"op":"icp_point_to_plane_fixed"' | row "$name" binpick
  "$PY" benches/peers/bench_open3d.py icp "$@" 30 "$REPS" | row "$name" "Open3D"
}
one "bun0 -> bun4, v 1 cm" $S/bun0.pcd $S/bun4.pcd 0.01 $S/gt_bun0_to_bun4_pcl.txt
for v in 0.004 0.002 0.001; do
  one "fandisk crop, v ${v#0.00} mm" .peers/pose/model.pcd .peers/pose/scene_0.pcd $v .peers/pose/gt_0.txt
done
for v in 0.005 0.003; do
  one "milk in its scan, v ${v#0.00} mm" $S/milk.pcd $S/milk_cartoon_all_small_clorox.pcd $v "$MILK"
done
