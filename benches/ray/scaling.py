"""Frames per minute of `binpick synth` on this machine against the same work through
`binpick.ray` with 1 and 2 Ray worker nodes (local clusters on 127.0.0.1), and the overhead
Ray adds per shard. Every Ray output is checked byte-equal to the single run's.

    .venv-py/bin/python benches/ray/scaling.py [--frames 24] [--shards 8] [--width 640 ...]

Prints a Markdown table and writes the figures as JSON (--json PATH).
"""

import argparse
import hashlib
import json
import os
import pathlib
import shutil
import tempfile
import time

os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"  # loopback only

import ray  # noqa: E402
from ray.cluster_utils import Cluster  # noqa: E402

import binpick  # noqa: E402
import binpick.ray as bray  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]


def tree(root):
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def ray_run(tmp, name, nodes, cpus_per_node, opts, frames, shards, reference):
    t0 = time.perf_counter()
    c = Cluster(initialize_head=True,
                head_node_args={"num_cpus": cpus_per_node, "include_dashboard": False})
    for _ in range(nodes - 1):
        c.add_node(num_cpus=cpus_per_node)
    ray.init(address=c.address, log_to_driver=False)
    c.wait_for_nodes()
    start_s = time.perf_counter() - t0
    try:
        # One warm-up shard so that worker start-up is not charged to the measured run.
        bray.synth(out=tmp / f"{name}-warm", count=nodes, shards=nodes,
                   num_cpus=cpus_per_node, **opts)
        out = tmp / name
        s = bray.synth(out=out, count=frames, shards=shards, num_cpus=cpus_per_node, **opts)
    finally:
        ray.shutdown()
        c.shutdown()
    assert tree(out) == reference, f"{name}: output differs from the single run"
    busy = sum(s["task_s"])
    workers = nodes
    return {
        "name": name,
        "workers": workers,
        "cpus_per_worker": cpus_per_node,
        "shards": s["shards"],
        "cluster_start_s": start_s,
        "elapsed_s": s["elapsed_s"],
        "frames_per_min": 60 * frames / s["elapsed_s"],
        "render_s_per_frame": sum(s["render_s"]) / frames,
        "unpack_s": s["unpack_s"],
        "merge_s": s["merge_s"],
        # Wall time not spent rendering inside a task, per shard, over all workers.
        "overhead_s_per_shard": (s["elapsed_s"] * workers - busy) / s["shards"],
        "nodes_used": len(set(s["nodes"])),
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--shards", type=int, default=8)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--objects", type=int, default=8)
    ap.add_argument("--mesh", default=str(ROOT / "fixtures" / "meshes" / "fandisk.obj"))
    ap.add_argument("--mesh-scale", type=float, default=0.02)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    opts = dict(meshes=[a.mesh], mesh_scale=a.mesh_scale, width=a.width, height=a.height,
                objects=a.objects, seed=11)
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="binpick-ray-bench-"))
    try:
        t0 = time.perf_counter()
        binpick.synth(tmp / "single", count=a.frames, **opts)
        single_s = time.perf_counter() - t0
        ref = tree(tmp / "single")
        rows = [{"name": "binpick.synth, one process", "workers": 1,
                 "cpus_per_worker": os.cpu_count(), "shards": 1, "elapsed_s": single_s,
                 "frames_per_min": 60 * a.frames / single_s}]
        ncpu = os.cpu_count() or 2
        rows.append(ray_run(tmp, "ray-1", 1, ncpu, opts, a.frames, a.shards, ref))
        rows.append(ray_run(tmp, "ray-2", 2, max(1, ncpu // 2), opts, a.frames, a.shards, ref))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    mb = None
    print(f"{a.frames} frames {a.width} x {a.height}, {a.objects} objects, {a.shards} shards, "
          f"{os.cpu_count()} cores\n")
    print("| run | workers x CPUs | frames / min | elapsed s | overhead / shard s | unpack + merge s |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        ov = r.get("overhead_s_per_shard")
        um = r.get("unpack_s", 0) + r.get("merge_s", 0) if "merge_s" in r else None
        print(f"| {r['name']} | {r['workers']} x {r['cpus_per_worker']} | {r['frames_per_min']:.1f} "
              f"| {r['elapsed_s']:.2f} | {'' if ov is None else f'{ov:.3f}'} "
              f"| {'' if um is None else f'{um:.2f}'} |")
    if a.json:
        pathlib.Path(a.json).write_text(json.dumps({"args": vars(a), "rows": rows}, indent=2))
    del mb


if __name__ == "__main__":
    main()
