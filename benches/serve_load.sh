#!/usr/bin/env bash
# Load test of `binpick serve` against 127.0.0.1 only, next to the same frames through
# `binpick pick` processes. Renders a small data set (fandisk, 640x480, 8 objects a frame,
# seed 101 as in docs/pipeline.md) and starts the service. Then:
# - CLIENTS concurrent clients x PICKS picks each (benches/src/bin/serve_load.rs: errors,
#   p50/p90/p99, picks/s, resident memory after 100 picks and at the end);
# - one client alone (latency without a queue);
# - one `binpick pick --json` process per frame.
# Bounded: CLIENTS x PICKS + 2 x FRAMES picks, under a 20-minute timeout each.
#
#   bash benches/serve_load.sh [CLIENTS] [PICKS] [FRAMES]     # defaults 8 100 10
set -euo pipefail
cd "$(dirname "$0")/.."
CLIENTS=${1:-8}
PICKS=${2:-100}
FRAMES=${3:-10}
OUT=.peers/serve
mkdir -p "$OUT"
cargo build --release -q -p binpick-cli -p binpick-benches --bin binpick --bin serve_load
B=target/release/binpick
DATA="$OUT/fandisk-640-$FRAMES"
[ -f "$DATA/cell.toml" ] || $B synth --mesh fixtures/meshes/fandisk.obj --mesh-scale 0.02 \
  --count "$FRAMES" --objects 8 --width 640 --height 480 --seed 101 --out "$DATA" >/dev/null
$B serve --cell "$DATA/cell.toml" --listen 127.0.0.1:0 --workers 2 --queue 16 2>"$OUT/serve.err" &
PID=$!
trap 'kill $PID 2>/dev/null || true' EXIT
for _ in $(seq 100); do grep -q listening "$OUT/serve.err" 2>/dev/null && break; sleep 0.2; done
ADDR=$(grep -o '127.0.0.1:[0-9]*' "$OUT/serve.err" | head -1)
echo "service on $ADDR: $CLIENTS clients x $PICKS picks over $FRAMES frames"
timeout 1200 target/release/serve_load "$ADDR" "$DATA" "$CLIENTS" "$PICKS" | tee "$OUT/load.json"
echo "one client, 2 picks a frame (latency without queueing):"
timeout 600 target/release/serve_load "$ADDR" "$DATA" 1 $((2 * FRAMES)) | tee "$OUT/load1.json"
kill -TERM $PID
wait $PID && echo "service exited 0 on SIGTERM"
trap - EXIT
echo "the same frames through one binpick pick process each:"
python3 - "$B" "$DATA" <<'PY'
import json, subprocess, sys, time, pathlib
b, data = sys.argv[1], pathlib.Path(sys.argv[2])
ms, errors = [], 0
for f in sorted((data / "frames").iterdir()):
    t = time.perf_counter()
    r = subprocess.run([b, "pick", "--cell", str(data / "cell.toml"), "--frame", str(f), "--json"],
                       capture_output=True, text=True)
    ms.append((time.perf_counter() - t) * 1e3)
    errors += r.returncode != 0
ms.sort()
q = lambda p: ms[round((len(ms) - 1) * p)]
print(json.dumps({"processes": len(ms), "errors": errors, "p50_ms": q(0.5), "p90_ms": q(0.9),
                  "max_ms": ms[-1], "picks_per_s": len(ms) / (sum(ms) / 1e3)}))
PY
