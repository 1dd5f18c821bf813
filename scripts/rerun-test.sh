#!/usr/bin/env bash
# The `rerun` feature (recordings for the Rerun viewer): clippy with warnings as errors, the
# recording tests, and every recording they write loaded back by the viewer's own SDK of the
# version binpick writes (rerun-sdk==0.36.3, installed into .venv-rerun; idempotent, ~250 MB of
# wheels the first time). Called by scripts/test.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
RERUN_SDK=0.36.3
cargo clippy -p binpick -p binpick-cli --all-targets --locked --features binpick/rerun,binpick-cli/rerun -- -D warnings
VENV=.venv-rerun
if ! "$VENV/bin/python" -c "import sys, rerun; sys.exit(rerun.__version__ != '$RERUN_SDK')" 2>/dev/null; then
  python3 -m venv "$VENV"
  "$VENV/bin/python" -m pip install -q --disable-pip-version-check "rerun-sdk==$RERUN_SDK"
fi
export BINPICK_RERUN_PYTHON="$PWD/$VENV/bin/python"
cargo test -p binpick --locked --features rerun --test record
cargo test -p binpick-cli --locked --features rerun --test cli_rerun --test cli_serve
