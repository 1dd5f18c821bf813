#!/usr/bin/env bash
# Everything CI checks, on a fresh clone: formatting, clippy with warnings as errors, and every
# test (unit, integration, doc). Needs only the Rust toolchain; no ../shared, no network beyond
# crates.io for the first build.
set -euo pipefail
cd "$(dirname "$0")/.."
for c in rustfmt clippy; do
  if ! cargo "${c/rustfmt/fmt}" --version >/dev/null 2>&1; then
    rustup component add "$c" || { echo "scripts/test.sh: cargo $c is missing and could not be installed" >&2; exit 1; }
  fi
done
# libtorch (a later, optional feature) spins when cores are shared.
export OMP_WAIT_POLICY=PASSIVE
export CARGO_TERM_COLOR=never
echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy -D warnings"
cargo clippy --workspace --all-targets --locked -- -D warnings
echo "== cargo test"
cargo test --workspace --locked
