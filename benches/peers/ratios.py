#!/usr/bin/env python3
"""Reads the JSON lines of compare.sh and prints binpick's median time over the faster peer's."""
import json
import sys

rows = [json.loads(l) for l in open(sys.argv[1]) if l.startswith("{")]
# Same operation under each library's name.
alias = {"normals_k30_omp": "normals_k30", "normals_k30": "normals_k30"}
t = {}
for r in rows:
    if "median_ms" not in r:
        continue
    op = alias.get(r["op"], r["op"])
    if r["lib"] == "pcl" and r["op"] == "normals_k30_1thread":
        continue
    t.setdefault((r["file"], op), {})[r["lib"]] = (r["median_ms"], r.get("in"), r.get("out"))
print(f"{'file':16} {'operation':14} {'points':>9} {'binpick ms':>11} {'PCL ms':>9} {'Open3D ms':>10} {'ratio':>7}")
for (f, op), libs in t.items():
    if "binpick" not in libs:
        continue
    b = libs["binpick"][0]
    peers = [libs[l][0] for l in ("pcl", "open3d") if l in libs]
    ratio = b / min(peers) if peers else float("nan")
    fmt = lambda l: f"{libs[l][0]:.1f}" if l in libs else "-"
    print(f"{f:16} {op:14} {libs['binpick'][1]:>9} {b:>11.1f} {fmt('pcl'):>9} {fmt('open3d'):>10} {ratio:>6.2f}x")
for r in rows:
    if r.get("op") == "voxel_peak_rss":
        print(f"peak RSS of one voxel pass ({r['in']} points, leaf {r['leaf']:.3f}): {r['peak_rss_bytes']/2**20:.1f} MiB "
              f"= {r['peak_over_cloud']:.2f}x the cloud's {r['cloud_bytes']/2**20:.1f} MiB")
