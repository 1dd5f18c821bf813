#!/usr/bin/env python3
"""binpick polar against polanalyser 3.0 (PyPI) on the full shared IMX250MZR mosaics
(../shared/data/polar/*.png, 2048 x 2448): quarter-resolution products, and bilinear ones in the
interior (>= 2 px from the border), with polanalyser's own calls; and both tools' times.

  python3 -m pip install polanalyser opencv-python-headless matplotlib   # once
  python3 benches/peers/polar_parity.py [binpick binary]
"""
import json
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np
import polanalyser as pa

B = sys.argv[1] if len(sys.argv) > 1 else "target/release/binpick"
PI = np.pi


def products(i0, i45, i90, i135):
    i0, i45, i90, i135 = (x.astype(np.float64) for x in (i0, i45, i90, i135))
    stokes = pa.calcLinearStokes([i0, i45, i90, i135], np.deg2rad([0, 45, 90, 135]))
    s0, s1, s2 = stokes[..., 0], stokes[..., 1], stokes[..., 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        dolp = np.where(s0 > 0, np.sqrt(s1 ** 2 + s2 ** 2) / s0, 0.0)
    aolp = np.mod(0.5 * np.arctan2(s2, s1), PI)
    return {"s0": s0, "s1": s1, "s2": s2, "intensity": s0 / 2, "dolp": dolp, "aolp": aolp}


def circ(a, b):
    d = np.mod(a - b, PI)
    return np.minimum(d, PI - d)


for name in ("camera", "fruits"):
    path = f"../shared/data/polar/{name}_IMX250MZR.png"
    raw = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    t = time.perf_counter()
    q = {0: raw[1::2, 1::2], 45: raw[0::2, 1::2], 90: raw[0::2, 0::2], 135: raw[1::2, 0::2]}
    ref_q = products(q[0], q[45], q[90], q[135])
    tq = (time.perf_counter() - t) * 1e3
    t = time.perf_counter()
    b = pa.demosaicing(raw, pa.COLOR_PolarMono)
    ref_b = products(*b)
    tb = (time.perf_counter() - t) * 1e3
    for mode, ref, tref in (("quarter", ref_q, tq), ("bilinear", ref_b, tb)):
        with tempfile.TemporaryDirectory() as d:
            out = json.loads(subprocess.check_output([B, "polar", path, "--out", d, "--demosaic", mode, "--json"]))
            worst = {}
            for k in ("s0", "s1", "s2", "intensity", "dolp", "aolp"):
                ours = np.load(f"{d}/{k}.npy").astype(np.float64)
                ref_k = ref[k]
                if mode == "bilinear":
                    ours, ref_k = ours[2:-2, 2:-2], ref_k[2:-2, 2:-2]
                if k == "aolp":
                    e = circ(ours, ref_k)
                    e = e[(ref["dolp"][2:-2, 2:-2] if mode == "bilinear" else ref["dolp"]) > 1e-3]
                else:
                    e = np.abs(ours - ref_k) / np.maximum(np.abs(ref_k), 1.0)
                worst[k] = float(e.max())
        print(json.dumps({"image": name, "demosaic": mode, "max_rel_err": worst,
                          "binpick_ms": round(out["compute_ms"], 1), "polanalyser_ms": round(tref, 1)}))
