"""Round trips with Open3D: in memory and through files."""

import numpy as np
import pytest

import binpick
from conftest import FIX

o3d = pytest.importorskip("open3d")


def test_in_memory_round_trip():
    src = o3d.io.read_point_cloud(str(FIX / "pcl" / "bun0.pcd"))
    src.estimate_normals()
    c = binpick.from_open3d(src)
    assert len(c) == len(src.points)
    np.testing.assert_allclose(c.points, np.asarray(src.points), atol=1e-6)
    np.testing.assert_allclose(c.normals, np.asarray(src.normals), atol=1e-6)
    back = binpick.to_open3d(c)
    np.testing.assert_allclose(np.asarray(back.points), np.asarray(src.points), atol=1e-6)
    np.testing.assert_allclose(np.asarray(back.normals), np.asarray(src.normals), atol=1e-6)


def test_files_written_by_either_are_read_by_the_other(tmp_path):
    c = binpick.estimate_normals(binpick.read_cloud(FIX / "pcl" / "bun0.pcd"), k=20)
    for enc in ("ascii", "binary", "binary_compressed"):
        p = tmp_path / f"b_{enc}.pcd"
        binpick.write_cloud(p, c, encoding=enc)
        o = o3d.io.read_point_cloud(str(p))
        np.testing.assert_allclose(np.asarray(o.points), c.points, atol=1e-6)
    o = o3d.io.read_point_cloud(str(FIX / "pcl" / "bun4.pcd"))
    for enc, kw in (("ascii", dict(write_ascii=True)), ("compressed", dict(compressed=True))):
        p = tmp_path / f"o_{enc}.pcd"
        o3d.io.write_point_cloud(str(p), o, **kw)
        np.testing.assert_allclose(binpick.read_cloud(p).points, np.asarray(o.points), atol=1e-6)
    p = tmp_path / "o.ply"
    o3d.io.write_point_cloud(str(p), o)
    np.testing.assert_allclose(binpick.read_cloud(p).points, np.asarray(o.points), atol=1e-6)


def test_register_an_open3d_cloud():
    a = o3d.io.read_point_cloud(str(FIX / "pcl" / "bun0.pcd"))
    b = o3d.io.read_point_cloud(str(FIX / "pcl" / "bun4.pcd"))
    r = binpick.register(model=binpick.from_open3d(a), scene=binpick.from_open3d(b), voxel=0.01)
    gt = np.loadtxt(FIX / "pcl" / "gt_bun0_to_bun4_pcl.txt")
    assert np.linalg.norm(r.transform[:3, 3] - gt[:3, 3]) < 0.005
