"""Shared fixtures: the repository's paths and the `binpick` command line, whose results the
Python calls are checked against (same counts, same transforms, same files)."""

import json
import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
FIX = ROOT / "fixtures"
FANDISK = FIX / "synth" / "fandisk"
FRAME = FANDISK / "frames" / "000000"


def _cli_path():
    env = os.environ.get("BINPICK_CLI")
    if env:
        return pathlib.Path(env)
    for profile in ("release", "debug"):
        p = ROOT / "target" / profile / "binpick"
        if p.exists():
            return p
    return None


@pytest.fixture(scope="session")
def cli():
    """Runs `binpick ARGS...` and returns its parsed `--json` output (or stdout)."""
    path = _cli_path()
    if path is None:
        pytest.fail("no binpick binary: build it with `cargo build --release -p binpick-cli` "
                    "or set BINPICK_CLI")

    def run(*args, parse=True):
        out = subprocess.run([str(path), *map(str, args)], check=True, capture_output=True,
                             text=True, cwd=ROOT).stdout
        return json.loads(out) if parse else out

    return run


def strip_timing(v):
    """A JSON value without its timing fields (`compute_ms`, `stages_ms`), which differ run to
    run."""
    if isinstance(v, dict):
        return {k: strip_timing(x) for k, x in v.items() if k not in ("compute_ms", "stages_ms")}
    if isinstance(v, list):
        return [strip_timing(x) for x in v]
    return v
