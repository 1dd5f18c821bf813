"""Python against the CLI on data this project did not make (../shared/data: a BOP CAD
model, a real polarization photo, PCL's real scans), one run, printed line by line.

    cargo build --release -p binpick-cli
    .venv-py/bin/python benches/python/shared_data.py      # after scripts/python-test.sh
"""
import json
import pathlib
import subprocess
import tempfile
import time

import numpy as np
from PIL import Image

import binpick

ROOT = pathlib.Path(__file__).resolve().parents[2]
B = ROOT / "target" / "release" / "binpick"
S = ROOT.parent / "shared" / "data"
tmp = pathlib.Path(tempfile.mkdtemp())

def cli(*a):
    return json.loads(subprocess.run([B, *map(str, a)], check=True, capture_output=True, text=True).stdout)

# 1. LM-O ape (a BOP CAD model in mm) as a model: same bytes.
ply = S / "meshes" / "lmo" / "obj_000001.ply"
j = cli("model", ply, tmp / "cli.bpm", "--voxel", "0.004", "--mesh-scale", "0.001", "--json")
t = time.perf_counter(); m = binpick.Model.from_mesh(ply, voxel=0.004, scale=0.001); dt = time.perf_counter() - t
m.save(tmp / "py.bpm")
print("lmo ape model: same bytes", (tmp / "py.bpm").read_bytes() == (tmp / "cli.bpm").read_bytes(),
      "keypoints", m.keypoints, j["keypoints"], f"python {dt*1e3:.0f} ms, cli compute {j['compute_ms']:.0f} ms")

# 2. The whole real polarization photo (2448 x 2048 mosaic): same planes as the CLI.
raw = S / "polar" / "camera_IMX250MZR.png"
jj = cli("polar", raw, "--out", tmp / "polar", "--json")
a = np.asarray(Image.open(raw))
ts = []
for _ in range(7):
    t = time.perf_counter(); p = binpick.polar(a); ts.append(time.perf_counter() - t)
dt = sorted(ts)[3]
same = all(np.array_equal(p[k], np.load(tmp / "polar" / f"{k}.npy")) for k in p)
print("real polar photo", a.shape, a.dtype, "all 10 planes equal:", same, f"python {dt*1e3:.0f} ms (median of 7), cli compute {jj['compute_ms']:.0f} ms (one run)")

# 3. PCL's milk carton in the whole cluttered scan: register, same transform.
milk, scene = S / "pcl" / "milk.pcd", S / "pcl" / "milk_cartoon_all_small_clorox.pcd"
jr = cli("register", "--model", milk, "--scene", scene, "--voxel", "0.005", "--json")
t = time.perf_counter()
r = binpick.register(model=binpick.read_cloud(milk), scene=binpick.read_cloud(scene), voxel=0.005)
dt = time.perf_counter() - t
print("milk in clutter: max |dT|", np.abs(r.transform - np.array(jr["transform"])).max(),
      f"fitness {r.fitness:.3f}; python {dt*1e3:.0f} ms (file reads included), cli compute {jr['compute_ms']:.0f} ms")

# 4. A colour scan: colours come out as a (N, 3) uint8 view.
c = binpick.read_cloud(S / "pcl" / "milk_color.pcd")
print("milk_color:", c, None if c.colors is None else (c.colors.shape, c.colors.dtype))

# 5. The stereo table scan: voxel 1 cm, same count as the CLI.
tab = S / "pcl" / "table_scene_mug_stereo_textured.pcd"
jv = cli("voxel", tab, "-", "--leaf", "0.01", "--json")
v = binpick.voxel_grid(binpick.read_cloud(tab), leaf=0.01)
print("table scan voxel 1 cm:", len(v), jv["output_points"])
