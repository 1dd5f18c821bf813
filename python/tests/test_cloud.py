"""Clouds, files, filters, normals and FPFH against the command line's results."""

import numpy as np
import pytest

import binpick
from conftest import FIX


BUN0 = FIX / "pcl" / "bun0.pcd"
MILK = FIX / "pcl" / "milk_cartoon_all_small_clorox.pcd"


def test_read_cloud_keeps_fields_and_grid():
    c = binpick.read_cloud(BUN0)
    assert c.points.shape == (len(c), 3) and c.points.dtype == np.float32
    assert c.normals is None or c.normals.shape == (len(c), 3)
    assert (c.width, c.height) == (len(c), 1) and not c.is_organized
    m = binpick.read_cloud(MILK)
    assert m.is_organized and m.width * m.height == len(m)
    g = m.grid()
    assert g.shape == (m.height, m.width, 3)
    # The grid is the same memory as the points, row by row, NaN kept.
    np.testing.assert_array_equal(g.reshape(-1, 3), m.points)
    assert np.isnan(m.points).any()


def test_arrays_are_read_only_views_not_copies():
    c = binpick.read_cloud(BUN0)
    a, b = c.points, c.points
    assert not a.flags.writeable
    assert np.shares_memory(a, b)  # both view the cloud's own buffer
    with pytest.raises(ValueError):
        a[0, 0] = 1.0


def test_voxel_grid_equals_the_cli(cli, tmp_path):
    out = tmp_path / "v.pcd"
    j = cli("voxel", MILK, out, "--leaf", "0.01", "--json")
    v = binpick.voxel_grid(binpick.read_cloud(MILK), leaf=0.01)
    assert len(v) == j["output_points"]
    np.testing.assert_array_equal(v.points, binpick.read_cloud(out).points)


def test_voxel_grid_takes_a_bare_array_and_keeps_float32_exact():
    pts = np.random.default_rng(7).random((5000, 3)).astype(np.float32)
    a = binpick.voxel_grid(pts, leaf=0.1)
    b = binpick.voxel_grid(binpick.Cloud(pts), leaf=0.1)
    np.testing.assert_array_equal(a.points, b.points)
    # float64 and lists are converted once.
    c = binpick.voxel_grid(pts.astype(np.float64), leaf=0.1)
    np.testing.assert_array_equal(a.points, c.points)
    # A brute-force voxel grid: the centroid of each occupied cube (grid anchored at 0).
    keys = np.floor(pts / 0.1).astype(np.int64)
    _, inv = np.unique(keys, axis=0, return_inverse=True)
    assert len(a) == inv.max() + 1


def test_statistical_outlier_equals_the_cli(cli, tmp_path):
    out = tmp_path / "s.pcd"
    j = cli("sor", BUN0, out, "--k", "50", "--std", "1.0", "--json")
    s = binpick.statistical_outlier(binpick.read_cloud(BUN0), k=50, std=1.0)
    assert len(s) == j["output_points"]
    np.testing.assert_array_equal(s.points, binpick.read_cloud(out).points)


def test_normals_equal_the_cli(cli, tmp_path):
    out = tmp_path / "n.pcd"
    cli("normals", BUN0, out, "--k", "30", "--json")
    n = binpick.estimate_normals(binpick.read_cloud(BUN0), k=30)
    r = binpick.read_cloud(out)
    assert n.normals.shape == (len(n), 3)
    np.testing.assert_allclose(n.normals, r.normals, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(n.normals, axis=1), 1.0, atol=1e-5)
    assert n.curvature.shape == (len(n),)


def test_fpfh_equals_the_cli(cli, tmp_path):
    out = tmp_path / "f.csv"
    j = cli("features", BUN0, out, "--normal-radius", "0.02", "--fpfh-radius", "0.05", "--json")
    n = binpick.estimate_normals(binpick.read_cloud(BUN0), k=None, radius=0.02)
    f = binpick.fpfh(n, radius=0.05)
    assert f.shape == (j["output_points"], 33) and f.dtype == np.float32
    np.testing.assert_allclose(f, np.loadtxt(out, delimiter=",", ndmin=2), rtol=1e-5, atol=1e-4)


@pytest.mark.parametrize("encoding", ["ascii", "binary", "binary_compressed"])
def test_write_read_round_trip(tmp_path, encoding):
    c = binpick.estimate_normals(binpick.read_cloud(BUN0), k=20)
    p = tmp_path / "c.pcd"
    binpick.write_cloud(p, c, encoding=encoding)
    r = binpick.read_cloud(p)
    np.testing.assert_allclose(r.points, c.points, atol=1e-6 if encoding == "ascii" else 0)
    np.testing.assert_allclose(r.normals, c.normals, atol=1e-6 if encoding == "ascii" else 0)


def test_organized_round_trip_keeps_the_grid(tmp_path):
    grid = np.full((4, 5, 3), np.nan, dtype=np.float32)
    grid[1:3, 1:4] = np.random.default_rng(1).random((2, 3, 3))
    c = binpick.Cloud(grid)
    assert c.is_organized and (c.width, c.height) == (5, 4) and c.finite_len() == 6
    p = tmp_path / "o.pcd"
    binpick.write_cloud(p, c)
    r = binpick.read_cloud(p)
    assert (r.width, r.height) == (5, 4)
    np.testing.assert_array_equal(r.grid(), grid)


def test_passthrough_and_radius_outlier_match_numpy():
    pts = np.random.default_rng(3).random((2000, 3)).astype(np.float32)
    p = binpick.passthrough(pts, axis="z", min=0.2, max=0.5)
    z = pts[:, 2]
    np.testing.assert_array_equal(p.points, pts[(z >= 0.2) & (z <= 0.5)])
    r = binpick.radius_outlier(pts, radius=0.05, min_neighbors=2)
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    keep = (d <= 0.05).sum(axis=1) - 1 >= 2
    np.testing.assert_array_equal(r.points, pts[keep])


def test_pickle_keeps_every_attribute_and_the_grid():
    import pickle

    for c in (binpick.read_cloud(FIX / "pcl" / "milk_cartoon_all_small_clorox.pcd"),
              binpick.estimate_normals(binpick.read_cloud(BUN0), k=20)):
        b = pickle.loads(pickle.dumps(c))
        assert (b.width, b.height, b.is_organized) == (c.width, c.height, c.is_organized)
        np.testing.assert_array_equal(b.points, c.points)
        for attr in ("normals", "curvature", "intensity", "colors"):
            x, y = getattr(c, attr), getattr(b, attr)
            assert (x is None) == (y is None), attr
            if x is not None:
                np.testing.assert_array_equal(x, y, err_msg=attr)
    assert binpick.read_cloud(MILK).colors is not None


def test_asarray_gives_the_points():
    c = binpick.read_cloud(BUN0)
    a = np.asarray(c)
    assert a.shape == (len(c), 3) and np.shares_memory(a, c.points)
    d = np.asarray(c, dtype=np.float64)
    assert d.dtype == np.float64 and np.array_equal(d, c.points)


def test_attribute_lengths_are_checked():
    pts = np.zeros((4, 3), np.float32)
    with pytest.raises(binpick.InvalidInput, match="curvature"):
        binpick.Cloud(pts, curvature=np.zeros(3))
    with pytest.raises(binpick.InvalidInput, match="colors"):
        binpick.Cloud(pts, colors=np.zeros((4, 4), np.uint8))
