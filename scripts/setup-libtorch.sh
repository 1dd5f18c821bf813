#!/usr/bin/env bash
# Installs the CPU part of libtorch 2.13.0 (what tch 0.26 expects) from PyPI's torch wheel, without
# the CUDA libraries. Idempotent: a finished install is recognised by its marker and left alone.
#
#   bash scripts/setup-libtorch.sh            # installs into .libtorch/ (git-ignored)
#   BINPICK_LIBTORCH=/opt/libtorch bash scripts/setup-libtorch.sh
#
# Prints the two variables to export:
#   export LIBTORCH=...; export LD_LIBRARY_PATH=$LIBTORCH/lib:$LD_LIBRARY_PATH
# Needs Python 3 with pip (to download the wheels) and about 1.1 GB of disk while it runs.
set -euo pipefail
cd "$(dirname "$0")/.."
DEST="${BINPICK_LIBTORCH:-$PWD/.libtorch}"
MARKER="$DEST/.binpick-libtorch-2.13.0"
if [[ -f "$MARKER" ]]; then
  echo "libtorch 2.13.0 (CPU) already in $DEST" >&2
  echo "export LIBTORCH=$DEST; export LD_LIBRARY_PATH=$DEST/lib:\${LD_LIBRARY_PATH:-}"
  exit 0
fi
PY="${PYTHON:-python3}"
command -v "$PY" >/dev/null || { echo "setup-libtorch: $PY not found (set PYTHON=...)" >&2; exit 1; }
CACHE="${BINPICK_WHEEL_CACHE:-$DEST.wheels}"
mkdir -p "$CACHE"
echo "setup-libtorch: downloading torch==2.13.0 (527 MB) and two small CUDA runtime wheels into $CACHE" >&2
"$PY" -m pip download --quiet --no-deps --only-binary=:all: --python-version 3.11 \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_25_x86_64 --platform manylinux_2_17_x86_64 \
  -d "$CACHE" torch==2.13.0 nvidia-cuda-runtime==13.0.96 nvidia-cuda-cupti==13.0.85
TMP="$DEST.partial"
rm -rf "$TMP"
mkdir -p "$TMP/lib"
"$PY" - "$CACHE" "$TMP" <<'PYEOF'
import pathlib, shutil, sys, zipfile
cache, dest = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
libs = {"libtorch_cpu.so", "libc10.so", "libtorch.so", "libgomp.so.1"}
def wheel(prefix):
    found = sorted(cache.glob(prefix + "-*.whl"))
    if not found:
        sys.exit(f"setup-libtorch: no {prefix} wheel in {cache}")
    return found[-1]
with zipfile.ZipFile(wheel("torch-2.13.0")) as z:
    for info in z.infolist():
        name = info.filename
        if name.startswith("torch/include/") and not name.endswith("/"):
            out = dest / "include" / name[len("torch/include/"):]
        elif name.startswith("torch/lib/") and name.split("/")[-1] in libs:
            out = dest / "lib" / name.split("/")[-1]
        else:
            continue
        out.parent.mkdir(parents=True, exist_ok=True)
        with z.open(info) as src, open(out, "wb") as dst:
            shutil.copyfileobj(src, dst)
for prefix, so in [("nvidia_cuda_runtime", "libcudart.so.13"), ("nvidia_cuda_cupti", "libcupti.so.13")]:
    with zipfile.ZipFile(wheel(prefix)) as z:
        member = next((n for n in z.namelist() if n.endswith("/" + so)), None)
        if member is None:
            sys.exit(f"setup-libtorch: {so} not in the {prefix} wheel")
        with z.open(member) as src, open(dest / "lib" / so, "wb") as dst:
            shutil.copyfileobj(src, dst)
missing = [l for l in libs | {"libcudart.so.13", "libcupti.so.13"} if not (dest / "lib" / l).exists()]
if missing:
    sys.exit(f"setup-libtorch: missing after extraction: {missing}")
PYEOF
rm -rf "$DEST"
mv "$TMP" "$DEST"
touch "$MARKER"
if [[ -z "${BINPICK_KEEP_WHEELS:-}" ]]; then rm -rf "$CACHE"; fi
echo "setup-libtorch: installed in $DEST ($(du -sh "$DEST" | cut -f1))" >&2
echo "export LIBTORCH=$DEST; export LD_LIBRARY_PATH=$DEST/lib:\${LD_LIBRARY_PATH:-}"
