#!/usr/bin/env bash
# The viewer screenshots of docs/recordings.md: `binpick pick --rerun`, opened in the Rerun
# viewer of the matching version without a display (Xvfb and Mesa's software Vulkan), saved by
# the viewer's own --screenshot-to, and scaled down.
#   bash scripts/rerun-screenshot.sh            # the bundled frame -> docs/rerun_pick.jpg
#   bash scripts/rerun-screenshot.sh real       # PCL's Kinect scan -> docs/rerun_real_scan.jpg
# `real` makes a frame of fixtures/pcl/milk_cartoon_all_small_clorox.pcd (its colours as the
# intensity image) and picks it with the fandisk cell, without its [camera] and with the depth
# segmenter: a part that is not in the scene, to show what a wrong match looks like.
# Needs: a binpick built with `--features rerun` (target/release/binpick), .venv-rerun from
# scripts/rerun-test.sh, .venv-py (scripts/python-test.sh) for `real`, and
# `apt-get install xvfb xauth mesa-vulkan-drivers`.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BINPICK_CLI:-target/release/binpick}
PY=.venv-rerun/bin/python
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
if [[ "${1:-}" == real ]]; then
  OUT=docs/rerun_real_scan.jpg
  mkdir -p "$TMP/frame"
  cp fixtures/pcl/milk_cartoon_all_small_clorox.pcd "$TMP/frame/cloud.pcd"
  .venv-py/bin/python - "$TMP" <<'PY'
import sys, numpy as np, binpick
c = binpick.read_cloud(f"{sys.argv[1]}/frame/cloud.pcd")
rgb = np.asarray(c.colors, dtype=np.float32)
grey = (0.299 * rgb[:, 0] + 0.587 * rgb[:, 1] + 0.114 * rgb[:, 2]).reshape(c.height, c.width)
np.save(f"{sys.argv[1]}/grey.npy", np.clip(grey, 0, 255).astype(np.uint8))
PY
  "$PY" -c "import sys, numpy as np; from PIL import Image; Image.fromarray(np.load(sys.argv[1] + '/grey.npy')).save(sys.argv[1] + '/frame/intensity.png')" "$TMP"
  # The fandisk cell without its [camera] (256x192), meshes found from the fixtures.
  "$PY" - "$TMP" <<'PY'
import re, sys
s = open("fixtures/synth/fandisk/cell.toml").read()
s = re.sub(r"\n\[camera\][^\[]*", "\n", s)
s = s.replace('mesh = "../../meshes/', 'mesh = "' + __import__("os").path.abspath("fixtures/meshes") + "/")
open(sys.argv[1] + "/cell.toml", "w").write(s + '\n[pipeline]\nsegmenter = "depth"\n')
PY
  "$BIN" pick --cell "$TMP/cell.toml" --frame "$TMP/frame" --rerun "$TMP/pick.rrd"
else
  OUT=${1:-docs/rerun_pick.jpg}
  "$BIN" pick --cell fixtures/synth/fandisk/cell.toml --frame fixtures/synth/fandisk/frames/000000 \
    --rerun "$TMP/pick.rrd" >/dev/null
fi
# The screen is larger than the window, so that the pointer (at the screen's centre) hovers
# over nothing.
timeout 300 xvfb-run -a -s "-screen 0 8000x4000x24" "$PY" -m rerun "$TMP/pick.rrd" \
  --screenshot-to "$TMP/shot.png" --window-size 1600x900 --renderer vulkan >"$TMP/viewer.log" 2>&1 || true
if [[ ! -s "$TMP/shot.png" ]]; then
  tail -20 "$TMP/viewer.log" >&2
  echo "rerun-screenshot: the viewer saved no screenshot" >&2
  exit 1
fi
"$PY" - "$TMP/shot.png" "$OUT" <<'PY'
import sys
from PIL import Image
im = Image.open(sys.argv[1]).convert("RGB")
im.thumbnail((1600, 1600))
im.save(sys.argv[2], quality=88)
print(f"rerun-screenshot: {sys.argv[2]} ({im.width}x{im.height})")
PY
