#!/usr/bin/env bash
# Builds the Python package the way a user does (`pip install ./python`, maturin from PyPI)
# into a virtual environment (.venv-py, reused), and runs its pytest suite against the
# `binpick` command line of this checkout. Needs the Rust toolchain and Python >= 3.9.
# Open3D (for the round-trip tests) needs libusb-1.0, installed from Debian when missing.
# Ray (binpick.ray) is installed too, and its tests must run (BINPICK_TEST_RAY=1): they start
# a two-node Ray cluster on 127.0.0.1 and stop it.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${BINPICK_VENV:-.venv-py}
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
PY="$VENV/bin/python"
"$PY" -m pip install -q --upgrade pip >/dev/null
"$PY" -m pip install -q "maturin>=1.9,<2" numpy pytest pillow "open3d>=0.17" "ray>=2.9"
if ! "$PY" -c "import ctypes; ctypes.CDLL('libusb-1.0.so.0')" 2>/dev/null; then
  echo "python-test: installing libusb-1.0-0 (Open3D needs it)" >&2
  (apt-get update -qq && apt-get install -y -qq libusb-1.0-0 >/dev/null) ||
    { echo "python-test: could not install libusb-1.0-0; Open3D will not import" >&2; exit 1; }
fi
echo "== pip install ./python"
"$PY" -m pip install -q --force-reinstall --no-deps ./python
echo "== the command line the tests compare with"
cargo build --release --locked -q -p binpick-cli
echo "== pytest python/tests"
# Run from outside python/ so that `import binpick` is the installed package.
BINPICK_TEST_RAY=1 BINPICK_CLI="$PWD/target/release/binpick" "$PY" -m pytest -q python/tests "$@"
# With libtorch set up (LIBTORCH, as scripts/test.sh's torch half does): the torch build too,
# as docs/python.md tells users to make it, tested against the CLI built with the feature.
if [[ -n "${BINPICK_PYTHON_TORCH:-}" ]]; then
  TV=${BINPICK_VENV_TORCH:-.venv-py-torch}
  [ -x "$TV/bin/python" ] || python3 -m venv "$TV"
  "$TV/bin/python" -m pip install -q numpy pytest pillow
  echo "== pip install ./python (--features torch)"
  MATURIN_PEP517_ARGS="--features torch --auditwheel skip" \
    "$TV/bin/python" -m pip install -q --force-reinstall --no-deps ./python
  cargo build --release --locked -q -p binpick-cli --features torch
  echo "== pytest (torch build): the Mask R-CNN pick and the pipeline"
  BINPICK_CLI="$PWD/target/release/binpick" "$TV/bin/python" -m pytest -q \
    python/tests/test_torch.py python/tests/test_pipeline.py
fi
