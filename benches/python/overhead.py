"""What the Python binding costs on top of the Rust library, in one run:

- voxel grid (leaf 2 mm) of a 2.03 M point scene: `peer_ops filters ... voxel_only` (the same
  Rust call from a Rust binary) against `binpick.voxel_grid` on a `Cloud` (no copy in) and on
  a bare (N, 3) float32 array (one copy in), interleaved round by round;
- the whole pick on the fandisk fixture frame: the wall time of `Pipeline.pick(frame)` from
  Python against the `compute_ms` the library measures inside the same call, so the difference
  is exactly the binding's share (argument handling, GIL release, the result to a dict).

    python benches/python/overhead.py --peer-ops target/release/peer_ops --scene .peers/scene_2m.pcd
"""

import argparse
import json
import pathlib
import statistics
import subprocess
import time

import numpy as np

import binpick

ROOT = pathlib.Path(__file__).resolve().parents[2]


def med(xs):
    return statistics.median(xs)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--peer-ops", required=True)
    ap.add_argument("--scene", required=True)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--picks", type=int, default=50)
    a = ap.parse_args()

    cloud = binpick.read_cloud(a.scene)
    arr = np.array(cloud.points)  # a plain, writable (N, 3) float32 array
    rust, py_cloud, py_array = [], [], []
    for _ in range(a.rounds):
        out = subprocess.run([a.peer_ops, "filters", a.scene, "0.002", str(a.reps), "voxel_only"],
                             check=True, capture_output=True, text=True).stdout
        rust.append(json.loads(out.splitlines()[0])["median_ms"])
        for dst, src in ((py_cloud, cloud), (py_array, arr)):
            ts = []
            for _ in range(a.reps):
                t = time.perf_counter()
                v = binpick.voxel_grid(src, leaf=0.002)
                ts.append((time.perf_counter() - t) * 1e3)
            dst.append(med(ts))
    r, c, b = med(rust), med(py_cloud), med(py_array)
    rows = [
        {"op": "voxel_grid 2 mm", "input": f"{len(cloud)} points, Cloud", "rust_ms": r,
         "python_ms": c, "overhead_pct": 100 * (c - r) / r, "out": len(v)},
        {"op": "voxel_grid 2 mm", "input": f"{len(cloud)} points, (N, 3) array", "rust_ms": r,
         "python_ms": b, "overhead_pct": 100 * (b - r) / r, "out": len(v)},
    ]

    cell = ROOT / "fixtures" / "synth" / "fandisk" / "cell.toml"
    frame = binpick.Frame.load(ROOT / "fixtures" / "synth" / "fandisk" / "frames" / "000000")
    p = binpick.Pipeline.from_cell(cell)
    for _ in range(3):
        p.pick(frame)
    walls, inner = [], []
    for _ in range(a.picks):
        t = time.perf_counter()
        res = p.pick(frame)
        walls.append((time.perf_counter() - t) * 1e3)
        inner.append(res["compute_ms"])
    over = [w - i for w, i in zip(walls, inner)]
    rows.append({"op": "whole pick", "input": f"fandisk frame {frame.width}x{frame.height}",
                 "rust_ms": med(inner), "python_ms": med(walls),
                 "overhead_ms": med(over), "overhead_pct": 100 * med(over) / med(inner)})
    for row in rows:
        print(json.dumps(row))
    print()
    print("| operation | input | Rust ms | from Python ms | overhead |")
    print("|---|---|---|---|---|")
    for row in rows:
        print(f"| {row['op']} | {row['input']} | {row['rust_ms']:.1f} | {row['python_ms']:.1f} | "
              f"{row['overhead_pct']:+.1f} % |")


if __name__ == "__main__":
    main()
