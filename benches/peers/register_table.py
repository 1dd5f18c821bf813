#!/usr/bin/env python3
"""Table of compare_register.sh's results: per case and library, the success rate, the median
time, the worst error among successes, and binpick's time over Open3D's (medians, one run)."""
import json
import sys
from collections import defaultdict

rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
by = defaultdict(list)
for r in rows:
    by[(r["case"], r["lib"])].append(r)


def med(v):
    v = sorted(v)
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


print("| case | library | success | median ms | worst ok rot / trans | time vs Open3D |")
print("|---|---|---|---|---|---|")
for case in dict.fromkeys(r["case"] for r in rows):
    o3d = med([r["ms"] for r in by[(case, "open3d")]]) if by[(case, "open3d")] else None
    for lib in ("binpick", "binpick .bpm", "open3d"):
        rs = by.get((case, lib))
        if not rs:
            continue
        ok = [r for r in rs if r["ok"]]
        m = med([r["ms"] for r in rs])
        worst = (f"{max(r['rot_err_deg'] for r in ok):.2f} deg / {1e3 * max(r['trans_err'] for r in ok):.2f} mm"
                 if ok else "-")
        ratio = f"{m / o3d:.2f}x" if o3d and lib != "open3d" else ""
        print(f"| {case} | {lib} | {len(ok)}/{len(rs)} | {m:.1f} | {worst} | {ratio} |")
