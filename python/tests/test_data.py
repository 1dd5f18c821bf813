"""Rendered data sets, polarization and COCO metrics against the command line and the
oracles in fixtures/ (polanalyser, pycocotools)."""

import hashlib
import json

import numpy as np
import pytest

import binpick
from conftest import FIX, FRAME

POLAR = FIX / "polar"


def _tree(root):
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_synth_writes_the_same_bytes_as_the_cli(cli, tmp_path):
    mesh = FIX / "meshes" / "fandisk.obj"
    args = dict(count=2, seed=3, objects=4, width=128, height=96, mesh_scale=0.02)
    cli("synth", "--mesh", mesh, "--mesh-scale", "0.02", "--count", "2", "--seed", "3",
        "--objects", "4", "--width", "128", "--height", "96", "--out", tmp_path / "cli", "--json")
    s = binpick.synth(meshes=[mesh], out=tmp_path / "py", **args)
    assert s["frames"] == 2 and s["preset"] == "parts"
    a, b = _tree(tmp_path / "cli"), _tree(tmp_path / "py")
    assert len(a) > 10
    assert a == b


def test_synth_depth_png_writes_the_cli_bytes_and_the_depth_files(cli, tmp_path):
    mesh = FIX / "meshes" / "fandisk.obj"
    cli("synth", "--mesh", mesh, "--mesh-scale", "0.02", "--count", "1", "--seed", "4",
        "--objects", "3", "--width", "96", "--height", "72", "--depth-png", "--out",
        tmp_path / "cli", "--json")
    binpick.synth(meshes=[mesh], out=tmp_path / "py", count=1, seed=4, objects=3, width=96,
                  height=72, mesh_scale=0.02, depth_png=True)
    assert _tree(tmp_path / "cli") == _tree(tmp_path / "py")
    frame = tmp_path / "py" / "frames" / "000000"
    cam = json.loads((frame / "camera.json").read_text())
    assert cam["depth_scale"] == 0.1 and cam["width"] == 96 and (frame / "depth.png").exists()


def test_synth_tabletop_intrinsics_and_ablations_write_the_cli_bytes(cli, tmp_path):
    mesh = FIX / "meshes" / "fandisk.obj"
    cli("synth", "--mesh", mesh, "--mesh-scale", "0.02", "--count", "1", "--seed", "6",
        "--objects", "3", "--width", "96", "--height", "72", "--backdrop", "tabletop",
        "--intrinsics", "90,91,47.5,35.5", "--no-distractors", "--no-sensor-effects",
        "--out", tmp_path / "cli", "--json")
    binpick.synth(meshes=[mesh], out=tmp_path / "py", count=1, seed=6, objects=3, width=96,
                  height=72, mesh_scale=0.02, backdrop="tabletop",
                  intrinsics=(90, 91, 47.5, 35.5), no_distractors=True, no_sensor_effects=True)
    assert _tree(tmp_path / "cli") == _tree(tmp_path / "py")
    # The desk draws each frame's intrinsics about the ones given; the manifest keeps those.
    gt = json.loads((tmp_path / "py" / "frames" / "000000" / "gt.json").read_text())
    assert 0.85 * 0.99 * 91 <= gt["camera"]["fy"] <= 1.15 * 1.01 * 91
    assert gt["camera"]["fy"] != 91.0
    manifest = json.loads((tmp_path / "py" / "synth.json").read_text())
    assert manifest["settings"]["intrinsics"] == [90, 91, 47.5, 35.5]


def test_synth_clutter_and_its_switch_write_the_cli_bytes(cli, tmp_path):
    mesh = FIX / "meshes" / "fandisk.obj"
    cli("synth", "--mesh", mesh, "--mesh-scale", "0.02", "--count", "1", "--seed", "7",
        "--objects", "3", "--width", "96", "--height", "72", "--backdrop", "clutter",
        "--no-clutter-objects", "--out", tmp_path / "cli", "--json")
    binpick.synth(meshes=[mesh], out=tmp_path / "py", count=1, seed=7, objects=3, width=96,
                  height=72, mesh_scale=0.02, backdrop="clutter", no_clutter_objects=True)
    assert _tree(tmp_path / "cli") == _tree(tmp_path / "py")
    manifest = json.loads((tmp_path / "py" / "synth.json").read_text())
    assert manifest["settings"]["backdrop"] == "clutter"
    assert manifest["settings"]["ablation"]["no_clutter_objects"] is True



def test_synth_upright_share_writes_the_cli_bytes_and_is_refused_for_a_bin(cli, tmp_path):
    mesh = FIX / "meshes" / "fandisk.obj"
    cli("synth", "--mesh", mesh, "--mesh-scale", "0.02", "--count", "1", "--seed", "7",
        "--objects", "3", "--width", "96", "--height", "72", "--backdrop", "tabletop",
        "--upright", "0.9", "--out", tmp_path / "cli", "--json")
    binpick.synth(meshes=[mesh], out=tmp_path / "py", count=1, seed=7, objects=3, width=96,
                  height=72, mesh_scale=0.02, backdrop="tabletop", upright=0.9)
    assert _tree(tmp_path / "cli") == _tree(tmp_path / "py")
    manifest = json.loads((tmp_path / "py" / "synth.json").read_text())
    assert manifest["settings"]["upright"] == 0.9
    with pytest.raises(ValueError, match="tabletop"):
        binpick.synth(meshes=[mesh], out=tmp_path / "bin", count=1, objects=3, width=96,
                      height=72, mesh_scale=0.02, upright=0.9)

def test_synth_procedural_without_meshes(tmp_path):
    s = binpick.synth(out=tmp_path / "d", count=1, seed=1, width=96, height=64, objects=3)
    assert s["preset"] == "procedural" and (tmp_path / "d" / "coco.json").exists()


def _planes(crop, prefix):
    return {k: np.load(POLAR / crop / f"{prefix}_{k}.npy")
            for k in ("i0", "i45", "i90", "i135", "s0", "s1", "s2", "intensity", "dolp", "aolp")}


@pytest.mark.parametrize("crop", ["oracle_camera_crop", "oracle_fruits_crop"])
def test_polar_quarter_matches_polanalyser(crop):
    # Real polarization-camera crops, and polanalyser's products of them.
    raw = np.load(POLAR / crop / "raw.npy")
    p = binpick.polar(raw)
    want = _planes(crop, "quarter")
    for k in ("i0", "i45", "i90", "i135", "s0", "s1", "s2", "dolp"):
        w = np.nan_to_num(want[k])
        assert p[k].shape == w.shape and p[k].dtype == np.float32
        np.testing.assert_allclose(p[k], w, rtol=1e-4, atol=1e-4, err_msg=k)
    # polanalyser's intensity is s0; binpick's is s0 / 2.
    np.testing.assert_allclose(2 * p["intensity"], want["intensity"], rtol=1e-4, atol=1e-4)
    d = np.abs(p["aolp"] - want["aolp"]) % np.pi
    assert np.minimum(d, np.pi - d).max() < 1e-4
    assert ((p["aolp"] >= 0) & (p["aolp"] < np.pi)).all()


def test_polar_from_four_channels_equals_the_cli(cli, tmp_path):
    from PIL import Image

    files = {a: FRAME / f"i{a}.png" for a in (0, 45, 90, 135)}
    cli("polar", "--i0", files[0], "--i45", files[45], "--i90", files[90], "--i135", files[135],
        "--out", tmp_path, "--json")
    ch = {f"i{a}": np.asarray(Image.open(f)) for a, f in files.items()}
    p = binpick.polar(**ch)
    for k in ("s0", "s1", "s2", "intensity", "dolp", "aolp"):
        np.testing.assert_array_equal(p[k], np.load(tmp_path / f"{k}.npy"), err_msg=k)


def test_coco_eval_matches_pycocotools():
    oracle = json.loads((FIX / "coco" / "eval_oracle.json").read_text())["stats"]["good"]
    for kind in ("segm", "bbox"):
        s = binpick.coco_eval(FIX / "coco" / "gt.json", FIX / "coco" / "pred_good.json",
                              iou_type=kind)
        assert list(s) == ["AP", "AP50", "AP75", "APs", "APm", "APl",
                           "AR1", "AR10", "AR100", "ARs", "ARm", "ARl"]
        np.testing.assert_allclose(list(s.values()), oracle[kind], atol=1e-9)


def test_coco_eval_equals_the_cli_with_thresholds(cli):
    j = cli("eval-seg", "--dataset", FIX / "coco" / "gt.json", "--pred",
            FIX / "coco" / "pred_noisy.json", "--json")
    s = binpick.coco_eval(FIX / "coco" / "gt.json", FIX / "coco" / "pred_noisy.json")
    assert s == {k: j["segm"][k] for k in s}
    lo = binpick.coco_eval(FIX / "coco" / "gt.json", FIX / "coco" / "pred_noisy.json",
                           iou_thresholds=[0.5, 0.55, 0.6, 0.65, 0.7])
    assert lo["AP"] == pytest.approx(j["segm"]["mAP_50_70"], abs=1e-12)
