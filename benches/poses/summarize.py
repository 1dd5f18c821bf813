"""The table of benches/poses/run.sh: per part and method, pose success, picked among the 3
closest, "nothing to pick" frames, and the whole pick's median and 90th percentile time.
Usage: python3 summarize.py OUT [PART...] (default: every part with reports)."""
import json
import os
import sys


def pct(v, q):
    v = sorted(v)
    return v[round((len(v) - 1) * q)] if v else float("nan")


def row(out, part, method):
    path = os.path.join(out, part, f"report-{method}", "report.json")
    if not os.path.exists(path):
        return None
    r = json.load(open(path))
    f = r["per_frame"]
    n = len(f)
    ms = [x["compute_ms"] for x in f]
    pose = [x["stages_ms"].get("pose", 0.0) for x in f]
    return (f"| {part} | {method} | {sum(x['pose_ok'] for x in f)}/{n} | "
            f"{sum(1 for x in f if x.get('depth_rank') is not None and x['depth_rank'] < 3)}/{n} | "
            f"{n - sum(x['picked'] for x in f)} | {pct(ms, 0.5):.0f} | {pct(ms, 0.9):.0f} | "
            f"{pct(pose, 0.5):.0f} |")


def glue_row(out, part):
    path = os.path.join(out, part, "glue.json")
    if not os.path.exists(path):
        return None
    f = json.load(open(path))
    n = len(f)
    ms = [x["ms"] for x in f]
    return (f"| {part} | open3d glue | {sum(x['pose_ok'] for x in f)}/{n} | "
            f"{sum(1 for x in f if x.get('depth_rank') is not None and x['depth_rank'] < 3)}/{n} | "
            f"{n - sum(x['picked'] for x in f)} | {pct(ms, 0.5):.0f} | {pct(ms, 0.9):.0f} | |")


def main():
    out = sys.argv[1]
    parts = sys.argv[2:] or sorted(d for d in os.listdir(out) if os.path.isdir(os.path.join(out, d, "report-ppf")))
    print("| part | method | pose (ADD-S < 10 %) | among 3 closest | nothing picked | median ms | p90 ms | pose median ms |")
    print("|---|---|---|---|---|---|---|---|")
    for p in parts:
        for m in ["ppf", "fpfh-ransac"]:
            r = row(out, p, m)
            if r:
                print(r)
        g = glue_row(out, p)
        if g:
            print(g)


if __name__ == "__main__":
    main()
