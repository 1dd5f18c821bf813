#!/usr/bin/env bash
# Everything CI checks, on a fresh clone: formatting, clippy with warnings as errors (without
# and with the `torch` feature), rustdoc's links, and every test (unit, integration, doc) with
# the networks on, then the recordings of the `rerun` feature (scripts/rerun-test.sh, which
# loads them with rerun-sdk from PyPI), then every cargo-fuzz target for 20 s (fuzz/run.sh;
# cargo-fuzz is installed from crates.io when missing).
# Needs the Rust toolchain and Python 3 with pip: libtorch 2.13 (CPU) comes from PyPI's torch
# wheel through scripts/setup-libtorch.sh (idempotent; ~540 MB download the first time).
# BINPICK_NO_TORCH=1 skips libtorch and tests the default build only. Both end with the Python
# package: built by `pip install ./python` into .venv-py and tested with pytest
# (scripts/python-test.sh).
# BINPICK_CI_LEAN=1 (.ci/run sets it) deletes what each stage built once no later stage needs
# it (the debug test binaries, the Python environments, target/debug before the fuzzers): a
# full run holds about 11 GB otherwise, and a CI machine ran out of disk at the recordings.
# pip keeps no wheel cache (PIP_NO_CACHE_DIR): the environments are reused instead.
set -euo pipefail
cd "$(dirname "$0")/.."
for c in rustfmt clippy; do
  if ! cargo "${c/rustfmt/fmt}" --version >/dev/null 2>&1; then
    rustup component add "$c" || { echo "scripts/test.sh: cargo $c is missing and could not be installed" >&2; exit 1; }
  fi
done
# libtorch's OpenMP threads spin when cores are shared; the network tests also pin one thread.
export OMP_WAIT_POLICY=PASSIVE
export CARGO_TERM_COLOR=never
# A clean clone builds once: incremental caches would only double the target folder on disk.
export CARGO_INCREMENTAL="${CARGO_INCREMENTAL:-0}"
export PIP_NO_CACHE_DIR=1
disk() { echo "== disk $1: $(df -h . | tail -1 | awk '{print $4}') free, this checkout $(du -sh . 2>/dev/null | cut -f1)"; }
lean() { [[ -n "${BINPICK_CI_LEAN:-}" ]]; }
# The debug test executables (~2 GB with and without torch; the proc-macro .so files stay);
# later stages rebuild what they run.
drop_test_binaries() {
  if lean && [[ -d target/debug/deps ]]; then
    find target/debug/deps -maxdepth 1 -type f -executable ! -name "*.*" -delete
    disk "after dropping the debug test binaries"
  fi
}
disk "before the build"
echo "== cargo fmt --check"
cargo fmt --all -- --check
cargo fmt --manifest-path fuzz/Cargo.toml -- --check
echo "== cargo clippy -D warnings (default features)"
cargo clippy --workspace --all-targets --locked -- -D warnings
echo "== cargo doc (broken intra-doc links are errors)"
RUSTDOCFLAGS="-D rustdoc::broken_intra_doc_links" cargo doc --workspace --no-deps --locked -q
if [[ -n "${BINPICK_NO_TORCH:-}" ]]; then
  echo "== cargo test (default features)"
  cargo test --workspace --exclude binpick-python --locked --no-fail-fast
  drop_test_binaries
  echo "== Python package"
  bash scripts/python-test.sh
  if lean; then rm -rf .venv-py; fi
  echo "== recordings (--features rerun), loaded by rerun-sdk"
  bash scripts/rerun-test.sh
  disk "at the end"
  exit 0
fi
echo "== libtorch"
eval "$(bash scripts/setup-libtorch.sh)"
TORCH=(--features binpick-seg2d/torch,binpick/torch,binpick-cli/torch,binpick-benches/torch)
echo "== cargo clippy -D warnings (--features torch)"
cargo clippy --workspace --all-targets --locked "${TORCH[@]}" -- -D warnings
echo "== cargo test (--features torch)"
# binpick-python is a cdylib over libpython: scripts/python-test.sh builds and tests it.
cargo test --workspace --exclude binpick-python --locked --no-fail-fast "${TORCH[@]}"
disk "after the Rust tests"
drop_test_binaries
echo "== Python package (default build, then with torch)"
BINPICK_PYTHON_TORCH=1 bash scripts/python-test.sh
disk "after the Python tests"
if lean; then rm -rf .venv-py .venv-py-torch; fi
echo "== recordings (--features rerun), loaded by rerun-sdk"
bash scripts/rerun-test.sh
disk "after the recordings"
# The fuzzers build into fuzz/target; the demo (after this script) needs only target/release.
if lean; then rm -rf .venv-rerun target/debug; disk "before the fuzzers"; fi
echo "== fuzz targets, 20 s each (cargo-fuzz on stable, --sanitizer none)"
cargo fuzz --version >/dev/null 2>&1 || cargo install cargo-fuzz --locked --quiet
bash fuzz/run.sh 20 1
