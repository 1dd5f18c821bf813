#!/usr/bin/env python3
"""Registration alone on the same crops (issue 16): binpick's point-pair features and FPFH +
RANSAC, PCL 1.13's PPFRegistration and Open3D's FPFH + RANSAC, each finished by point-to-plane
ICP, in one run.

  python3 compare_crops.py OUT DATASET... [--binpick target/release/binpick] [--pcl pcl_bench]
      [--methods "binpick ppf,open3d fpfh-ransac"]

Each DATASET is a `binpick synth` folder (as benches/poses/run.sh renders): per frame, the crop is
the pixels of the object nearest the camera (the 10th percentile of its depths) by the true
instance image, its truth from gt.json. The model: 20 000 points sampled from the cell's mesh
with the mesh's normals (model.pcd, for PCL and Open3D) and `binpick model --ppf` of the same
mesh (model.bpm). The voxel is the diameter / 40 and the PPF step 5 % of it (binpick's
defaults) for every library. Success: ADD-S under 10 % of the diameter. Times: from the loaded
scene cloud to the refined pose; each model's table or features are built once, apart. Open3D
uses every core, PCL and binpick theirs.
"""
import argparse
import json
import os
import subprocess
import sys
import time
import tomllib

import numpy as np
import open3d as o3d

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from glue_open3d import add_s, by_closeness  # noqa: E402  (the same scoring as the glue's)

reg = o3d.pipelines.registration
HY = o3d.geometry.KDTreeSearchParamHybrid


def write_pcd(path, pts, normals=None):
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    if normals is not None:
        pc.normals = o3d.utility.Vector3dVector(normals)
    o3d.io.write_point_cloud(path, pc, write_ascii=False)


def export(ds, out, frames):
    """The model and each frame's nearest true crop; returns (mesh, scale, model points, diameter, crops)."""
    with open(os.path.join(ds, "cell.toml"), "rb") as f:
        cell = tomllib.load(f)
    (_, m), = cell["models"].items()
    mesh_path, scale = os.path.join(ds, m["mesh"]), float(m.get("mesh_scale", 1.0))
    mesh = o3d.io.read_triangle_mesh(mesh_path)
    mesh.scale(scale, center=(0, 0, 0))
    mesh.compute_triangle_normals()
    o3d.utility.random.seed(0)
    model = mesh.sample_points_uniformly(number_of_points=20000, use_triangle_normal=True)
    mp = np.asarray(model.points)
    write_pcd(os.path.join(out, "model.pcd"), mp, np.asarray(model.normals))
    diameter = float(np.linalg.norm(mp.max(0) - mp.min(0)))
    crops = []
    for fr in sorted(os.listdir(os.path.join(ds, "frames")))[:frames]:
        d = os.path.join(ds, "frames", fr)
        xyz = np.asarray(o3d.io.read_point_cloud(os.path.join(d, "cloud.pcd"), remove_nan_points=False,
                                                 remove_infinite_points=False).points)
        ids = np.asarray(o3d.io.read_image(os.path.join(d, "instances.png"))).reshape(-1)
        ok = np.isfinite(xyz).all(1)
        obj = by_closeness(np.where(ok, xyz[:, 2], np.nan), ids)[0]
        gt = {i["id"]: np.array(i["pose"]) for i in json.load(open(os.path.join(d, "gt.json")))["instances"]}[obj]
        path = os.path.join(out, f"crop_{fr}.pcd")
        write_pcd(path, xyz[ok & (ids == obj)])
        crops.append((path, gt))
    return mesh_path, scale, mp, diameter, crops


def binpick(b, mesh, scale, out, v, crops, method):
    bpm = os.path.join(out, "model.bpm")
    if not os.path.exists(bpm):
        subprocess.run([b, "model", mesh, bpm, "--mesh-scale", str(scale), "--voxel", str(v), "--ppf"],
                       check=True, capture_output=True)
    rows = []
    for path, _ in crops:
        r = subprocess.run([b, "register", "--model", bpm, "--scene", path, "--voxel", str(v), "--method", method,
                            "--json"], capture_output=True, text=True)
        if r.returncode != 0:
            rows.append(None)
            continue
        j = json.loads(r.stdout)
        rows.append((np.array(j["transform"]), j["compute_ms"]))
    return rows


def pcl(exe, out, step, v, crops):
    r = subprocess.run([exe, "ppf", os.path.join(out, "model.pcd"), str(step), str(v)] + [p for p, _ in crops],
                       capture_output=True, text=True, check=True)
    by = {}
    for line in r.stdout.splitlines():
        if not line.startswith("{"):
            continue  # PCL's own messages
        j = json.loads(line)
        if j["op"] == "ppf":
            by[j["scene"]] = (np.array(j["transform"]), j["ms"])
    return [by.get(p) for p, _ in crops]


def open3d(out, v, crops):
    model = o3d.io.read_point_cloud(os.path.join(out, "model.pcd"))
    src = model.voxel_down_sample(v)
    fs = reg.compute_fpfh_feature(src, HY(radius=5 * v, max_nn=100))
    rows = []
    for path, _ in crops:
        scene = o3d.io.read_point_cloud(path)
        o3d.utility.random.seed(1)
        a = time.perf_counter()
        tgt = scene.voxel_down_sample(v)
        tgt.estimate_normals(HY(radius=2 * v, max_nn=30))
        tgt.orient_normals_towards_camera_location(np.zeros(3))
        ft = reg.compute_fpfh_feature(tgt, HY(radius=5 * v, max_nn=100))
        res = reg.registration_ransac_based_on_feature_matching(
            src, tgt, fs, ft, False, 1.5 * v, reg.TransformationEstimationPointToPoint(False), 3,
            [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(1.5 * v)],
            reg.RANSACConvergenceCriteria(100000, 0.999))
        fine = reg.registration_icp(src, tgt, 1.5 * v, res.transformation, reg.TransformationEstimationPointToPlane(),
                                    reg.ICPConvergenceCriteria(max_iteration=30))
        rows.append((np.asarray(fine.transformation), (time.perf_counter() - a) * 1e3))
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out")
    ap.add_argument("datasets", nargs="+")
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--binpick", default="target/release/binpick")
    ap.add_argument("--pcl", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "pcl_bench"))
    ap.add_argument("--methods", default="binpick ppf,binpick fpfh-ransac,pcl PPFRegistration,open3d fpfh-ransac",
                    help="comma-separated: which of the four to run (default all)")
    a = ap.parse_args()
    want = set(m.strip() for m in a.methods.split(","))
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    print("| part | method | success (ADD-S < 10 %) | median ms | p90 ms |")
    print("|---|---|---|---|---|")
    for ds in a.datasets:
        part = os.path.basename(os.path.normpath(ds))
        out = os.path.join(a.out, part)
        os.makedirs(out, exist_ok=True)
        mesh, scale, mp, diameter, crops = export(ds, out, a.frames)
        v, step = diameter / 40, 0.05 * diameter
        runners = {
            "binpick ppf": lambda: binpick(a.binpick, mesh, scale, out, v, crops, "ppf"),
            "binpick fpfh-ransac": lambda: binpick(a.binpick, mesh, scale, out, v, crops, "fpfh-ransac"),
            "pcl PPFRegistration": lambda: pcl(a.pcl, out, step, v, crops),
            "open3d fpfh-ransac": lambda: open3d(out, v, crops),
        }
        runs = {name: f() for name, f in runners.items() if name in want}
        for name, rows in runs.items():
            ok, ms = 0, []
            for (_, gt), r in zip(crops, rows):
                if r is None:
                    continue
                ms.append(r[1])
                ok += add_s(mp, r[0], gt) < 0.1 * diameter
            ms.sort()
            n = len(crops)
            med = ms[len(ms) // 2] if ms else float("nan")
            p90 = ms[round((len(ms) - 1) * 0.9)] if ms else float("nan")
            print(f"| {part} | {name} | {ok}/{n} | {med:.1f} | {p90:.1f} |", flush=True)
            json.dump({"part": part, "method": name, "ok": int(ok), "n": n, "ms": ms},
                      open(os.path.join(out, f"{name.replace(' ', '_')}.json"), "w"))


if __name__ == "__main__":
    sys.exit(main())
