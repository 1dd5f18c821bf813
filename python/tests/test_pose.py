"""Registration and models against `binpick register` and `binpick model`."""

import numpy as np
import pytest

import binpick
from conftest import FIX

BUN0 = FIX / "pcl" / "bun0.pcd"
BUN4 = FIX / "pcl" / "bun4.pcd"
FANDISK = FIX / "meshes" / "fandisk.obj"


def test_register_equals_the_cli(cli):
    j = cli("register", "--model", BUN0, "--scene", BUN4, "--voxel", "0.01", "--seed", "1", "--json")
    r = binpick.register(model=binpick.read_cloud(BUN0), scene=binpick.read_cloud(BUN4),
                         voxel=0.01, seed=1)
    assert r.transform.shape == (4, 4) and r.transform.dtype == np.float64
    np.testing.assert_allclose(r.transform, np.array(j["transform"]), atol=1e-6)
    assert r.fitness == pytest.approx(j["fitness"], abs=1e-9)
    assert r.inlier_rmse == pytest.approx(j["inlier_rmse"], abs=1e-9)
    assert r.ransac_iterations == j["ransac"]["iterations"]
    assert set(r.stages_ms) == set(j["stages_ms"])


def test_register_against_pcl_ground_truth():
    # PCL's real bunny scans and the transform PCL's tutorial gives for them.
    gt = np.loadtxt(FIX / "pcl" / "gt_bun0_to_bun4_pcl.txt")
    r = binpick.register(model=binpick.read_cloud(BUN0), scene=binpick.read_cloud(BUN4),
                         voxel=0.01, seed=1)
    dr = r.transform[:3, :3] @ gt[:3, :3].T
    angle = np.degrees(np.arccos(np.clip((np.trace(dr) - 1) / 2, -1, 1)))
    assert angle < 2.5 and np.linalg.norm(r.transform[:3, 3] - gt[:3, 3]) < 0.005


def test_register_with_init_skips_ransac(cli):
    r0 = binpick.register(model=binpick.read_cloud(BUN0), scene=binpick.read_cloud(BUN4),
                          voxel=0.01, seed=1)
    r1 = binpick.register(model=binpick.read_cloud(BUN0), scene=binpick.read_cloud(BUN4),
                          voxel=0.01, init=r0.transform)
    assert r1.ransac_iterations == 0
    np.testing.assert_allclose(r1.transform, r0.transform, atol=2e-3)


def test_model_from_mesh_equals_the_cli_and_round_trips(cli, tmp_path):
    j = cli("model", FANDISK, tmp_path / "cli.bpm", "--voxel", "0.004", "--mesh-scale", "0.02",
            "--json")
    m = binpick.Model.from_mesh(FANDISK, voxel=0.004, scale=0.02)
    assert len(m.dense) == j["dense_points"] and len(m.sparse) == j["voxel_points"]
    assert m.keypoints == j["keypoints"]
    m.save(tmp_path / "py.bpm")
    # The same model, byte for byte, as the command line's.
    assert (tmp_path / "py.bpm").read_bytes() == (tmp_path / "cli.bpm").read_bytes()
    back = binpick.Model.load(tmp_path / "py.bpm")
    np.testing.assert_array_equal(back.sparse.points, m.sparse.points)


def test_register_with_a_saved_model_equals_the_cli(cli, tmp_path):
    bpm = tmp_path / "bun0.bpm"
    cli("model", BUN0, bpm, "--voxel", "0.01", "--json")
    j = cli("register", "--model", bpm, "--scene", BUN4, "--voxel", "0.01", "--json")
    r = binpick.register(model=binpick.Model.load(bpm), scene=binpick.read_cloud(BUN4), voxel=0.01)
    np.testing.assert_allclose(r.transform, np.array(j["transform"]), atol=1e-6)


def test_symmetries():
    m = binpick.Model.from_mesh(FANDISK, voxel=0.004, scale=0.02, symmetries=[((0, 0, 1), 4)])
    syms = m.symmetries
    assert len(syms) == 3  # the three non-identity quarter turns
    for s in syms:
        np.testing.assert_allclose(s[:3, :3] @ s[:3, :3].T, np.eye(3), atol=1e-12)


def test_same_seed_same_pose_on_every_call():
    a = binpick.register(model=binpick.read_cloud(BUN0), scene=binpick.read_cloud(BUN4), voxel=0.01, seed=5)
    b = binpick.register(model=binpick.read_cloud(BUN0), scene=binpick.read_cloud(BUN4), voxel=0.01, seed=5)
    np.testing.assert_array_equal(a.transform, b.transform)
