#!/usr/bin/env python3
"""One `binpick register --json` output on stdin -> one result line (error against the truth)."""
import json
import sys

import numpy as np

case, gt_p, max_rot, max_trans, seed, lib = sys.argv[1:7]
v = json.loads(sys.stdin.read())
T, G = np.array(v["transform"]), np.loadtxt(gt_p)
R = T[:3, :3].T @ G[:3, :3]
rot = float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))
tr = float(np.linalg.norm(T[:3, 3] - G[:3, 3]))
print(json.dumps({"case": case, "lib": lib, "op": "pipeline", "seed": int(seed), "ms": v["compute_ms"],
                  "ok": rot < float(max_rot) and tr < float(max_trans), "fitness": v["fitness"],
                  "rot_err_deg": rot, "trans_err": tr, "stages_ms": v["stages_ms"]}))
