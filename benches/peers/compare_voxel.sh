#!/usr/bin/env bash
# The voxel grid against PCL 1.13 (and Open3D where installed) on scenes of different extent
# and density, in one run, each scene timed for the libraries back to back. Prints median
# times, the ratio binpick / faster peer per scene and the worst one, and checks that the
# output equals PCL's (same voxels in the same order, centroids within 1e-6 m + 2e-7 relative).
#
#   bash benches/peers/install.sh      # once: PCL (Debian), pcl_bench, Open3D
#   bash benches/peers/compare_voxel.sh [REPS]
#
# Scenes (written to .peers/):
#   scene_2m          2,032,204-point synthetic bin at 1920x1080 (peer_ops gen-scene), leaf 2 mm
#   scene_2m_outlier  the same plus one point 10 m away: 20x the grid's extent, leaf 2 mm
#   milk_dense        PCL's real Kinect scan milk_cartoon_all_small_clorox.pcd, finite points, 2 mm
#   mug_dense         PCL's real stereo scan table_scene_mug_stereo_textured.pcd, finite points, 5 mm
#   lidar             a sparse 64-ring LiDAR-like scan, 2-60 m (peer_ops gen-lidar), leaf 5 cm
set -euo pipefail
cd "$(dirname "$0")/../.."
REPS=${1:-7}
P=benches/peers
OUT=.peers
PY=${PYTHON:-python3}
mkdir -p "$OUT"
cargo build --release -q -p binpick-benches --bin peer_ops
B=target/release/peer_ops
[ -x $P/pcl_bench ] || bash $P/build_pcl_bench.sh
[ -f "$OUT/scene_2m.pcd" ] || $B gen-scene "$OUT/scene_2m.pcd" 1920 1080 1
[ -f "$OUT/scene_2m_outlier.pcd" ] || $B with-outlier "$OUT/scene_2m.pcd" "$OUT/scene_2m_outlier.pcd" 0 0 10
[ -f "$OUT/milk_dense.pcd" ] || $B dense fixtures/pcl/milk_cartoon_all_small_clorox.pcd "$OUT/milk_dense.pcd"
[ -f "$OUT/mug_dense.pcd" ] || $B dense fixtures/pcl/table_scene_mug_stereo_textured.pcd "$OUT/mug_dense.pcd"
[ -f "$OUT/lidar.pcd" ] || $B gen-lidar "$OUT/lidar.pcd"
RES="$OUT/voxel.jsonl"
: > "$RES"
"$PY" $P/wait_quiet.py 0.25 120 >&2 || true
O3D=$("$PY" -c "import open3d" 2>/dev/null && echo 1 || true)
for round in 1 2; do
  for sl in scene_2m:0.002 scene_2m_outlier:0.002 milk_dense:0.002 mug_dense:0.005 lidar:0.05; do
    f=${sl%%:*}; leaf=${sl##*:}
    $B filters "$OUT/$f.pcd" "$leaf" "$REPS" voxel_only "$OUT/vox_binpick_$f.pcd" | sed "s/^{/{\"file\":\"$f\",/" >> "$RES"
    $P/pcl_bench filters "$OUT/$f.pcd" "$leaf" "$REPS" voxel_only "$OUT/vox_pcl_$f.pcd" | sed "s/^{/{\"file\":\"$f\",/" >> "$RES"
    if [ -n "$O3D" ]; then
      "$PY" $P/bench_open3d.py filters "$OUT/$f.pcd" "$leaf" "$REPS" voxel_only | sed "s/^{/{\"file\":\"$f\",/" >> "$RES"
    fi
  done
done
"$PY" - "$RES" "$OUT" <<'PY'
import json, sys
import numpy as np
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
out = sys.argv[2]
def read_pcd(path):
    with open(path, "rb") as f:
        head = {}
        while True:
            line = f.readline().decode().strip()
            k, *v = line.split()
            head[k] = v
            if k == "DATA":
                break
        n = int(head["POINTS"][0])
        fields = head["FIELDS"]
        if head["DATA"][0] == "ascii":
            a = np.loadtxt(f, ndmin=2)
            return a[:, :3].astype(np.float64)
        a = np.frombuffer(f.read(), dtype=np.float32, count=n * len(fields)).reshape(n, len(fields))
        return a[:, :3].astype(np.float64)
files = list(dict.fromkeys(r["file"] for r in rows))
print("| scene | points | leaf | voxels | binpick ms | PCL ms | Open3D ms | ratio to the faster peer | equal to PCL |")
print("|---|---|---|---|---|---|---|---|---|")
worst = 0
for f in files:
    t = {lib: min(r["median_ms"] for r in rows if r["file"] == f and r["lib"].startswith(lib) and r["op"] == "voxel_grid")
         for lib in ("binpick", "pcl", "open3d") if any(r["file"] == f and r["lib"].startswith(lib) for r in rows)}
    b = next(r for r in rows if r["file"] == f and r["lib"] == "binpick")
    peer = min(v for k, v in t.items() if k != "binpick")
    worst = max(worst, t["binpick"] / peer)
    x, y = read_pcd(f"{out}/vox_binpick_{f}.pcd"), read_pcd(f"{out}/vox_pcl_{f}.pcd")
    same = len(x) == len(y)
    if same:
        # Both come out in PCL's order (z, y, x index): compared point for point. PCL sums in
        # float, we in double: a few float ulps apart (an ulp is 4e-6 m at 60 m).
        d = np.abs(x - y)
        ok = (d <= 1e-6 + 2e-7 * np.abs(y)).all()
        eq = f"yes, in the same order (max {d.max():.1e} m)" if ok else f"counts equal, centroids differ by {d.max():.1e} m"
    else:
        eq = f"no: {len(x)} against {len(y)}"
    o3d = f"{t['open3d']:.1f}" if "open3d" in t else "-"
    print(f"| {f} | {b['in']:,} | {b['leaf']:g} | {b['out']:,} | {t['binpick']:.1f} | {t['pcl']:.1f} | {o3d} | {t['binpick'] / peer:.2f}x | {eq} |")
print(f"\nworst ratio: {worst:.2f}x")
PY
