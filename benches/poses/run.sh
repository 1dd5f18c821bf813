#!/usr/bin/env bash
# Issue 16's measurement: rendered piles of parts the tests do not tune on, each picked with
# PPF and with FPFH + RANSAC on the same frames, one run. Usage:
#   bash benches/poses/run.sh OUT [FRAMES] [OBJECTS] [PARTS...]
# PARTS are names below (default: all). Data is rendered once into OUT/<part>; reports go to
# OUT/<part>/report-<method>/; the table is printed by summarize.py. With Open3D importable by
# $PY (default python3; benches/peers/install.sh installs it), the same frames are picked by
# the Open3D glue too (benches/peers/glue_open3d.py), into OUT/<part>/glue.json. SIZE=WxH
# (e.g. SIZE=1920x1080) renders the frames at that resolution instead of 640 x 480, the
# camera's focal length scaled with it (the large parts, which need cell-large.toml's camera,
# are skipped then). METHODS (default "ppf fpfh-ransac") picks which of the two run.
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT=${1:?usage: run.sh OUT [FRAMES] [OBJECTS] [PARTS...]}
FRAMES=${2:-10}
OBJECTS=${3:-16}
shift $(( $# < 3 ? $# : 3 ))
B=target/release/binpick
[ -x $B ] || cargo build --release -q -p binpick-cli
SHARED=../shared/data/meshes
mkdir -p "$OUT/meshes"
python3 benches/poses/make_parts.py "$OUT/meshes"
# name mesh scale seed [size]: the issue asks for OBJECTS (16 or more) a frame of parts under
# 12 cm; `half` parts (over 12 cm) are piled half as many at a time, and `large` ones (over 30 cm
# across, wider than the built-in bin's floor) also in benches/poses/cell-large.toml's
# 60 x 45 cm bin, seen through LM-O's camera.
ALL="bracket:$OUT/meshes/bracket.obj:1:201 tpiece:$OUT/meshes/tpiece.obj:1:202 box:$OUT/meshes/box.obj:1:203:half
fandisk:$SHARED/fandisk.obj:0.02:8080 mustard:$SHARED/006_mustard_bottle_textured.obj:0.6:102
bunny:$SHARED/stanford-bunny.obj:0.5:103 ape:$SHARED/lmo/obj_000001.ply:0.001:211
cat:$SHARED/lmo/obj_000006.ply:0.001:212 duck:$SHARED/lmo/obj_000009.ply:0.001:213
glue:$SHARED/lmo/obj_000011.ply:0.001:214 holepuncher:$SHARED/lmo/obj_000012.ply:0.001:215
can:$SHARED/lmo/obj_000005.ply:0.001:216:large driller:$SHARED/lmo/obj_000008.ply:0.001:217:large
eggbox:$SHARED/lmo/obj_000010.ply:0.001:218"
WANT="$*"
for row in $ALL; do
  IFS=: read -r name mesh scale seed size <<<"$row"
  if [ -n "$WANT" ] && ! [[ " $WANT " == *" $name "* ]]; then continue; fi
  D="$OUT/$name"
  if [ ! -f "$D/coco.json" ]; then
    cell=(); objects=$OBJECTS
    if [ -n "${size:-}" ]; then objects=$(( (OBJECTS + 1) / 2 )); fi
    if [ "${size:-}" = large ]; then cell=(--cell benches/poses/cell-large.toml); fi
    if [ -n "${SIZE:-}" ]; then
      if [ "${size:-}" = large ]; then echo "$name: skipped at SIZE=$SIZE (needs cell-large.toml's camera)"; continue; fi
      cell=(--width "${SIZE%x*}" --height "${SIZE#*x}")
    fi
    $B synth --mesh "$mesh" --mesh-scale "$scale" --count "$FRAMES" --objects "$objects" \
      --seed "$seed" "${cell[@]}" --out "$D" >/dev/null
  fi
  for method in ${METHODS:-ppf fpfh-ransac}; do
    cp "$D/cell.toml" "$D/cell-$method.toml"
    printf '\n[pipeline]\nmethod = "%s"\n' "$method" >>"$D/cell-$method.toml"
    $B eval --cell "$D/cell-$method.toml" --dataset "$D" --report "$D/report-$method" >/dev/null
  done
  if "${PY:-python3}" -c "import open3d" 2>/dev/null; then
    "${PY:-python3}" benches/peers/glue_open3d.py "$D" --report "$D/report-ppf/report.json" \
      --json "$D/glue.json" >/dev/null
  fi
  python3 benches/poses/summarize.py "$OUT" "$name"
done
