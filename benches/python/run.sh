#!/usr/bin/env bash
# The binding-overhead benchmark (benches/python/overhead.py) in one run: builds peer_ops and
# the 2 M point scene if missing, installs the package into .venv-py (scripts/python-test.sh's
# environment) and runs the comparison.
#
#   bash benches/python/run.sh [ROUNDS]
set -euo pipefail
cd "$(dirname "$0")/../.."
VENV=${BINPICK_VENV:-.venv-py}
[ -x "$VENV/bin/python" ] || { python3 -m venv "$VENV"; "$VENV/bin/pip" -q install numpy "maturin>=1.9,<2"; }
"$VENV/bin/python" -c "import binpick" 2>/dev/null || "$VENV/bin/pip" install -q --no-deps ./python
cargo build --release -q -p binpick-benches --bin peer_ops
mkdir -p .peers
[ -f .peers/scene_2m.pcd ] || target/release/peer_ops gen-scene .peers/scene_2m.pcd 1920 1080 1
python3 benches/peers/wait_quiet.py 0.25 120 >&2 || true
"$VENV/bin/python" benches/python/overhead.py --peer-ops target/release/peer_ops \
  --scene .peers/scene_2m.pcd --rounds "${1:-5}"
