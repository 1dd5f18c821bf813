#!/usr/bin/env bash
# NLM denoising (template 7, search 21) against OpenCV's fastNlMeansDenoising, in one run,
# back to back on the same images, both on 2 threads. Prints each time and the ratio
# binpick / OpenCV, and how far the two outputs are apart.
#
#   python3 -m pip install opencv-python-headless   # once
#   bash benches/peers/compare_nlm.sh [REPS]
#
# Images (written to .peers/): a real 1224 x 1024 camera image (one polarizer channel of
# ../shared/data/polar/camera_IMX250MZR.png, the same sensor paper 2 uses), the same scaled
# to 16 bits (OpenCV has no 16-bit L2 path: there the floor is its 8-bit time), and the
# 130 x 98 test fixture.
set -euo pipefail
cd "$(dirname "$0")/../.."
REPS=${1:-7}
P=benches/peers
OUT=.peers
PY=${PYTHON:-python3}
mkdir -p "$OUT"
cargo build --release -q -p binpick-benches --bin peer_ops
B=target/release/peer_ops
"$PY" - "$OUT" <<'PY'
import sys, cv2, numpy as np
out = sys.argv[1]
a = cv2.imread("../shared/data/polar/camera_IMX250MZR.png", cv2.IMREAD_UNCHANGED)
c = a[0::2, 0::2].copy()          # the 0-degree channel of the 2x2 mosaic: 1224 x 1024
cv2.imwrite(f"{out}/camera8.png", c)
cv2.imwrite(f"{out}/camera16.png", c.astype(np.uint16) * 257)
PY
RES="$OUT/nlm.jsonl"
: > "$RES"
"$PY" $P/wait_quiet.py 0.25 120 >&2 || true
for round in 1 2; do
  for h in 10 3; do
    $B nlm "$OUT/camera8.png" $h "$REPS" "$OUT/nlm_binpick_h$h.png" >> "$RES"
    "$PY" $P/nlm_opencv.py "$OUT/camera8.png" $h "$REPS" "$OUT/nlm_opencv_h$h.png" >> "$RES"
  done
  $B nlm "$OUT/camera16.png" 2570 "$REPS" >> "$RES"
done
"$PY" - "$RES" "$OUT" <<'PY'
import json, sys, cv2, numpy as np
rows = [json.loads(l) for l in open(sys.argv[1])]
out = sys.argv[2]
def best(lib, op, h):
    r = [x["median_ms"] for x in rows if x["lib"].startswith(lib) and x["op"] == op and x["h"] == h]
    return min(r)
print("| image | h | binpick ms | OpenCV ms (8-bit) | ratio | pixels within 1 level | equal |")
print("|---|---|---|---|---|---|---|")
for h in (10.0, 3.0):
    b, o = best("binpick", "nlm8", h), best("opencv", "nlm8", h)
    x = cv2.imread(f"{out}/nlm_binpick_h{int(h)}.png", cv2.IMREAD_UNCHANGED).astype(int)
    y = cv2.imread(f"{out}/nlm_opencv_h{int(h)}.png", cv2.IMREAD_UNCHANGED).astype(int)
    d = np.abs(x - y)
    print(f"| camera 1224x1024 8-bit | {h:g} | {b:.0f} | {o:.0f} | {b / o:.2f}x | {100 * (d <= 1).mean():.2f} % | {100 * (d == 0).mean():.2f} % |")
b16, o10 = best("binpick", "nlm16", 2570.0), best("opencv", "nlm8", 10.0)
print(f"| camera 1224x1024 16-bit | 2570 (10 x 257) | {b16:.0f} | {o10:.0f} (8-bit, h 10) | {b16 / o10:.2f}x | | |")
PY
