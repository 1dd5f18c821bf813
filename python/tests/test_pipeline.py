"""The whole pick, from a frame folder and from arrays, against `binpick pick --json`."""

import numpy as np

import binpick
from conftest import FANDISK, FRAME, strip_timing

CELL = FANDISK / "cell.toml"


def test_pick_equals_the_cli(cli):
    j = cli("pick", "--cell", CELL, "--frame", FRAME, "--json")
    p = binpick.Pipeline.from_cell(CELL)
    r = p.pick(FRAME)
    assert set(r) == set(j)
    assert strip_timing(r) == strip_timing(j)
    assert r["status"] == "picked"
    assert set(r["stages_ms"]) == set(j["stages_ms"])
    assert p.models == ["fandisk"]


def test_pick_from_arrays_equals_the_folder():
    p = binpick.Pipeline.from_cell(CELL)
    f = binpick.Frame.load(FRAME)
    img = f.intensity
    grid = f.cloud.grid()
    assert img.shape == grid.shape[:2] == (f.height, f.width)
    mem = binpick.Frame(intensity=img.astype(np.uint8), cloud=grid)
    assert strip_timing(p.pick(mem)) == strip_timing(p.pick(FRAME))
