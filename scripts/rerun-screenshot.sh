#!/usr/bin/env bash
# The README's viewer screenshot: `binpick pick --rerun` on the bundled frame, opened in the Rerun
# viewer of the matching version without a display (Xvfb and Mesa's software Vulkan), saved by
# the viewer's own --screenshot-to, and scaled to docs/rerun_pick.jpg.
#   bash scripts/rerun-screenshot.sh [OUT.jpg]
# Needs: a binpick built with `--features rerun` (target/release/binpick), .venv-rerun from
# scripts/rerun-test.sh, and `apt-get install xvfb xauth mesa-vulkan-drivers`.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-docs/rerun_pick.jpg}
BIN=${BINPICK_CLI:-target/release/binpick}
PY=.venv-rerun/bin/python
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
"$BIN" pick --cell fixtures/synth/fandisk/cell.toml --frame fixtures/synth/fandisk/frames/000000 \
  --rerun "$TMP/pick.rrd" >/dev/null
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
