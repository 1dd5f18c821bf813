"""The whole pick, from a frame folder and from arrays, against `binpick pick --json`."""

import numpy as np
import pytest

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


def test_a_frame_from_depth_lies_on_the_pcd_frames_rays_and_picks_the_same():
    import tomllib

    f = binpick.Frame.load(FRAME)
    grid = f.cloud.grid()
    cam = tomllib.load(open(CELL, "rb"))["camera"]
    scale_m = 1e-4
    z = grid[:, :, 2]
    depth = np.where(np.isfinite(z), np.round(z / scale_m), 0).astype(np.uint16)
    camera = {"fx": cam["fx"], "fy": cam["fy"], "cx": cam["cx"] - 0.5, "cy": cam["cy"] - 0.5,
              "depth_scale": scale_m * 1000}
    d = binpick.Frame.from_depth(f.intensity, depth, camera)
    back = d.cloud.grid()
    assert np.array_equal(np.isfinite(back[:, :, 2]), np.isfinite(z))
    ok = np.isfinite(z)
    err = np.linalg.norm(back[ok] - grid[ok], axis=1)
    assert err.max() < 0.5 * scale_m * 1.5 + 2e-6
    p = binpick.Pipeline.from_cell(CELL)
    a, b = p.pick(d), p.pick(FRAME)
    assert a["instance_id"] == b["instance_id"]
    assert a["grasp"]["name"] == b["grasp"]["name"]
    with pytest.raises(ValueError, match="depth_scale"):
        binpick.Frame.from_depth(f.intensity, depth, {"fx": 1, "fy": 1, "cx": 0, "cy": 0})
    with pytest.raises(ValueError, match="16-bit"):
        binpick.Frame.from_depth(f.intensity, depth.astype(np.float32) + 0.5, camera)
