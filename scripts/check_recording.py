#!/usr/bin/env python3
"""Checks that a `binpick pick --rerun` / `serve --rerun` recording loads with the Rerun SDK of
the version binpick writes (rerun-sdk==0.36.3), and holds what a pick logs.

    python scripts/check_recording.py OUT.rrd [--picks N]

Exits 0 and prints one line per entity when the file loads, holds exactly N picks on the `pick`
timeline (default 1), and every pick has the scene, the image and its instances, a try's crop,
its stage timings and a summary; a picked frame also its aligned model, grasp candidates and the
chosen grasp. Exits 1 with the reason otherwise.
"""

from __future__ import annotations

import argparse
import collections
import sys

WANT_EVERY_PICK = [
    "/scene",
    "/camera/image",
    "/camera/image/instances",
    "/stages",
    "/summary",
]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rrd")
    ap.add_argument("--picks", type=int, default=1, help="picks the file must hold")
    args = ap.parse_args()
    try:
        import rerun as rr
        from rerun.experimental import RrdReader
    except ImportError as e:
        print(f"check_recording: {e}; pip install rerun-sdk==0.36.3", file=sys.stderr)
        return 1
    reader = RrdReader(args.rrd)
    recs = reader.recordings()
    if len(recs) != 1 or recs[0].application_id != "binpick":
        print(f"check_recording: {args.rrd}: expected one binpick recording, got {recs}", file=sys.stderr)
        return 1
    # entity -> the pick indices it was logged at, and its archetype columns.
    at: dict[str, set[int]] = collections.defaultdict(set)
    columns: dict[str, set[str]] = collections.defaultdict(set)
    for chunk in reader.stream().to_chunks():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        columns[chunk.entity_path].update(n for n in names if ":" in n)
        if "pick" in chunk.timeline_names:
            at[chunk.entity_path].update(v.as_py() for v in batch.column("pick"))
    picks = set().union(*at.values()) if at else set()
    problems = []
    if picks != set(range(args.picks)):
        problems.append(f"picks {sorted(picks)} on the pick timeline, expected 0..{args.picks - 1}")
    for e in WANT_EVERY_PICK:
        if at.get(e, set()) != picks:
            problems.append(f"{e} logged at picks {sorted(at.get(e, set()))}, not at every pick")
    crops = [e for e in at if e.startswith("/tries/") and e.endswith("/crop")]
    if not crops:
        problems.append("no /tries/<id>/crop")
    if "/pick/grasp" in at:
        if not any(e.endswith("/model") for e in at):
            problems.append("a pick without /tries/<id>/model")
        if not any("/grasps/" in e for e in at):
            problems.append("a pick without grasp candidates")
        if not any(c.startswith("Arrows3D:") for c in columns["/pick/grasp"]):
            problems.append("/pick/grasp has no tool frame arrows")
    if not any(c.startswith("Points3D:positions") for c in columns["/scene"]):
        problems.append("/scene has no Points3D positions")
    if not any(c.startswith("SegmentationImage:") for c in columns["/camera/image/instances"]):
        problems.append("/camera/image/instances has no SegmentationImage")
    for e in sorted(columns):
        print(f"{e}: {', '.join(sorted(columns[e]))}")
    if problems:
        for p in problems:
            print(f"check_recording: {args.rrd}: {p}", file=sys.stderr)
        return 1
    print(f"check_recording: {args.rrd}: {len(picks)} picks, {len(columns)} entities, rerun-sdk {rr.__version__}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
