#!/usr/bin/env python3
"""OpenCV's fastNlMeansDenoising (template 7, search 21) on an 8-bit grey PNG, timed like
peer_ops nlm: JSON line out with median/min/max ms over REPS runs (file IO excluded), on
the given number of threads (default 2: the machine's cores).

    python3 nlm_opencv.py IN.png H REPS [OUT.png] [THREADS]
"""
import json
import statistics
import sys
import time

import cv2

src, h, reps = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
out = sys.argv[4] if len(sys.argv) > 4 and sys.argv[4] != "-" else None
threads = int(sys.argv[5]) if len(sys.argv) > 5 else 2
cv2.setNumThreads(threads)
img = cv2.imread(src, cv2.IMREAD_UNCHANGED)
if img is None or img.ndim != 2 or img.dtype != "uint8":
    sys.exit(f"{src}: need an 8-bit grey PNG (OpenCV's NLM with the L2 norm is 8-bit only)")
ts = []
for _ in range(reps):
    t = time.perf_counter()
    res = cv2.fastNlMeansDenoising(img, None, h, 7, 21)
    ts.append((time.perf_counter() - t) * 1e3)
if out:
    cv2.imwrite(out, res)
print(json.dumps({"lib": "opencv " + cv2.__version__, "op": "nlm8", "median_ms": statistics.median(ts),
                  "min_ms": min(ts), "max_ms": max(ts), "reps": reps, "threads": threads, "file": src,
                  "width": img.shape[1], "height": img.shape[0], "h": h, "template": 7, "search": 21}))
