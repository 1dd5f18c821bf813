"""The Mask R-CNN segmenters from Python: with the `torch` feature, the same pick as the
command line built with it; without it, a clear error."""

import pytest

import binpick
from conftest import FANDISK, FIX, FRAME, strip_timing

WEIGHTS = FIX / "models" / "parts-intensity.safetensors"
CELL = FANDISK / "cell.toml"


@pytest.mark.skipif(not binpick.built_with_torch, reason="built without the torch feature")
def test_mask_rcnn_pick_equals_the_cli(cli):
    j = cli("pick", "--cell", CELL, "--frame", FRAME, "--weights", WEIGHTS, "--json")
    p = binpick.Pipeline.from_cell(CELL, weights=WEIGHTS)
    r = p.pick(FRAME)
    assert strip_timing(r) == strip_timing(j)
    assert r["status"] == "picked" and r["instances"] > 0


@pytest.mark.skipif(binpick.built_with_torch, reason="built with the torch feature")
def test_mask_rcnn_without_torch_says_how_to_get_it():
    with pytest.raises(binpick.InvalidInput, match="torch"):
        binpick.Pipeline.from_cell(CELL, weights=WEIGHTS)
