#!/usr/bin/env python3
"""The whole pick as a user would glue it together from Open3D (issue 16's peer for `binpick
eval`): crop the organized cloud to the cell's bin, DBSCAN clusters, the cluster nearest the
camera, then FPFH + RANSAC and point-to-plane ICP of the model's mesh samples. Scored like
`binpick eval`: ADD-S under 10 % of the diameter, against the object most of the cluster's
pixels belong to, and that object's closeness rank (the 10th percentile of its depths).

  python3 glue_open3d.py DATASET [--report binpick-report.json] [--seed 0] [--json OUT]

DATASET is a `binpick synth` folder (cell.toml, frames/*/cloud.pcd, instances.png, gt.json).
The voxel is the diameter / 40, as binpick's default. Times exclude file IO and the model's
preparation (mesh sampling, its FPFH), which a picker does once; Open3D uses every core.
"""
import argparse
import json
import os
import sys
import time
import tomllib

import numpy as np
import open3d as o3d

reg = o3d.pipelines.registration


def load_cell(ds):
    with open(os.path.join(ds, "cell.toml"), "rb") as f:
        cell = tomllib.load(f)
    (name, m), = cell["models"].items()
    mesh = o3d.io.read_triangle_mesh(os.path.join(ds, m["mesh"]))
    mesh.scale(float(m.get("mesh_scale", 1.0)), center=(0, 0, 0))
    b = cell["bin"]
    R = pose_rotation(b["pose"])
    t = np.array(b["pose"]["position"], dtype=float)
    return name, mesh, np.array(b["inner_size"], dtype=float), R, t


def pose_rotation(pose):
    """A cell pose's rotation: `rotation` (row by row), `rpy_deg` (R = Rz(yaw) Ry(pitch) Rx(roll),
    as the cell file reads it) or neither (none)."""
    if "rotation" in pose:
        return np.array(pose["rotation"], dtype=float)
    r, p, y = np.radians(pose.get("rpy_deg", [0.0, 0.0, 0.0]))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def model_cloud(mesh, n, seed):
    o3d.utility.random.seed(seed)
    pc = mesh.sample_points_uniformly(number_of_points=n)
    pts = np.asarray(pc.points)
    ext = pts.max(0) - pts.min(0)
    return pc, float(np.linalg.norm(ext))


def features(pc, voxel):
    down = pc.voxel_down_sample(voxel)
    down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
    f = reg.compute_fpfh_feature(down, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100))
    return down, f


def add_s(pts, est, gt):
    step = max(len(pts) // 1000, 1)
    s = pts[::step]
    a = s @ est[:3, :3].T + est[:3, 3]
    b = s @ gt[:3, :3].T + gt[:3, 3]
    tree = o3d.geometry.KDTreeFlann(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(b)))
    d = [np.sqrt(tree.search_knn_vector_3d(p, 1)[2][0]) for p in a]
    return float(np.mean(d))


def by_closeness(z, ids):
    """The objects of the instance image with more than 50 readings, nearest first (closeness:
    the 10th percentile of their depths), as `binpick eval` ranks them."""
    tops = []
    for t in np.unique(ids):
        if t == 0:
            continue
        zt = z[(ids == t) & np.isfinite(z)]
        if len(zt) > 50:
            zt = np.sort(zt)
            tops.append((zt[len(zt) // 10], int(t)))
    return [t for _, t in sorted(tops)]


def depth_rank(z, ids, obj):
    ranks = by_closeness(z, ids)
    return ranks.index(obj) if obj in ranks else None


def pick(xyz, valid, inner, R, t, voxel, model_down, model_f, seed):
    """One frame's glue; returns (pose or None, the chosen cluster's pixel indices)."""
    idx = np.flatnonzero(valid)
    p = xyz[idx]
    # Crop to the bin's inside (its frame: the floor at z = 0, inside up), a centimetre clear
    # of the walls and above the floor.
    q = (p - t) @ R
    half = inner / 2 - 0.01
    keep = (np.abs(q[:, 0]) < half[0]) & (np.abs(q[:, 1]) < half[1]) & (q[:, 2] > 0.005)
    idx, p = idx[keep], p[keep]
    if len(p) < 30:
        return None, None
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    # DBSCAN on the cloud at half the voxel (on every point it is slow: a user thins first).
    down, _, back = pc.voxel_down_sample_and_trace(voxel / 2, pc.get_min_bound(), pc.get_max_bound())
    labels = np.asarray(down.cluster_dbscan(eps=1.5 * voxel, min_points=10))
    if labels.max() < 0:
        return None, None
    dz = np.asarray(down.points)[:, 2]
    best = min((dz[labels == k].mean(), k) for k in range(labels.max() + 1) if (labels == k).sum() >= 30)[1]
    members = np.concatenate([np.asarray(back[i]) for i in np.flatnonzero(labels == best)])
    cluster = pc.select_by_index(members.tolist())
    scene_down, scene_f = features(cluster, voxel)
    res = reg.registration_ransac_based_on_feature_matching(
        model_down, scene_down, model_f, scene_f, True, 1.5 * voxel,
        reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(1.5 * voxel)],
        reg.RANSACConvergenceCriteria(100000, 0.999))
    cluster.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
    icp = reg.registration_icp(model_down, cluster, 1.0 * voxel, res.transformation,
                               reg.TransformationEstimationPointToPlane(),
                               reg.ICPConvergenceCriteria(max_iteration=30))
    return icp.transformation, idx[members]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset")
    ap.add_argument("--report", help="a binpick eval report.json, for its diameter (else the mesh box's diagonal)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="write the per-frame rows here")
    a = ap.parse_args()
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    name, mesh, inner, R, t = load_cell(a.dataset)
    model, diag = model_cloud(mesh, 20000, a.seed)
    diameter = json.load(open(a.report))["diameter"] if a.report else diag
    voxel = diameter / 40
    model_down, model_f = features(model, voxel)
    model_pts = np.asarray(model.points)
    rows = []
    frames = sorted(os.listdir(os.path.join(a.dataset, "frames")))
    for fr in frames:
        d = os.path.join(a.dataset, "frames", fr)
        cloud = o3d.io.read_point_cloud(os.path.join(d, "cloud.pcd"), remove_nan_points=False,
                                        remove_infinite_points=False)
        xyz = np.asarray(cloud.points)
        ids = np.asarray(o3d.io.read_image(os.path.join(d, "instances.png"))).reshape(-1)
        gt = {i["id"]: np.array(i["pose"]) for i in json.load(open(os.path.join(d, "gt.json")))["instances"]}
        valid = np.isfinite(xyz).all(1)
        o3d.utility.random.seed(a.seed)
        t0 = time.perf_counter()
        pose, members = pick(xyz, valid, inner, R, t, voxel, model_down, model_f, a.seed)
        ms = (time.perf_counter() - t0) * 1e3
        row = {"frame": fr, "ms": ms, "picked": pose is not None, "pose_ok": False}
        if pose is not None:
            lab = ids[members]
            lab = lab[lab > 0]
            if len(lab):
                obj = int(np.bincount(lab).argmax())
                e = add_s(model_pts, np.asarray(pose), gt[obj])
                row.update(object=obj, add_s=e, pose_ok=e < 0.1 * diameter,
                           depth_rank=depth_rank(xyz[:, 2], ids, obj))
        rows.append(row)
    n = len(rows)
    ms = sorted(r["ms"] for r in rows)
    ok = sum(r["pose_ok"] for r in rows)
    c3 = sum(1 for r in rows if r.get("depth_rank") is not None and r["depth_rank"] < 3)
    print(json.dumps({"lib": "open3d-glue", "part": name, "frames": n, "pose_ok": ok, "closest3": c3,
                      "nothing": n - sum(r["picked"] for r in rows), "median_ms": round(ms[n // 2], 1),
                      "p90_ms": round(ms[round((n - 1) * 0.9)], 1), "voxel": voxel}), flush=True)
    if a.json:
        json.dump(rows, open(a.json, "w"), indent=1)


if __name__ == "__main__":
    sys.exit(main())
