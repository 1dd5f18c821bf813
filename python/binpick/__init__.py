"""binpick: from what a bin-picking cell sees to the next pick, in Rust, with NumPy in and out.

Clouds (``read_cloud``, ``voxel_grid``, ``statistical_outlier``, ``estimate_normals``,
``fpfh``), registration (``register``, ``Model``), the whole pick (``Pipeline``, ``Frame``),
rendered data sets (``synth``, shards joined by ``merge_datasets``), evaluation
(``evaluate``, ``merge_reports``), polarization (``polar``) and COCO metrics (``coco_eval``);
:mod:`binpick.ray` runs rendering and evaluation as shards on a Ray cluster.
Every call releases the GIL while it computes; arrays come back as read-only views of the
library's memory. Errors are the classes of :mod:`binpick.errors`.

>>> import binpick, numpy as np
>>> c = binpick.voxel_grid(np.random.default_rng(1).random((1000, 3), dtype=np.float32), leaf=0.5)
>>> c.points.shape
(8, 3)
"""

from . import errors
from ._binpick import (
    Cloud,
    Frame,
    Model,
    Pipeline,
    Registration,
    __version__,
    built_with_torch,
    coco_eval,
    estimate_normals,
    evaluate,
    fpfh,
    merge_datasets,
    merge_reports,
    passthrough,
    polar,
    radius_outlier,
    read_cloud,
    register,
    statistical_outlier,
    synth,
    voxel_grid,
    write_cloud,
)
from .errors import Error, FileError, FormatError, InvalidInput


def from_open3d(pcd):
    """A :class:`Cloud` from an ``open3d.geometry.PointCloud`` (points, and normals if it has
    them; float64 converted to float32)."""
    import numpy as np

    normals = np.asarray(pcd.normals) if pcd.has_normals() else None
    return Cloud(np.asarray(pcd.points), normals=normals)


def to_open3d(cloud):
    """An ``open3d.geometry.PointCloud`` of a :class:`Cloud` (points and normals; non-finite
    points dropped, since Open3D's filters mishandle NaN)."""
    import numpy as np
    import open3d as o3d

    pts = np.asarray(cloud.points, dtype=np.float64)
    keep = np.isfinite(pts).all(axis=1)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts[keep]))
    if cloud.normals is not None:
        pcd.normals = o3d.utility.Vector3dVector(np.asarray(cloud.normals, dtype=np.float64)[keep])
    return pcd


__all__ = [
    "Cloud",
    "Error",
    "FileError",
    "FormatError",
    "Frame",
    "InvalidInput",
    "Model",
    "Pipeline",
    "Registration",
    "__version__",
    "built_with_torch",
    "coco_eval",
    "errors",
    "estimate_normals",
    "evaluate",
    "fpfh",
    "from_open3d",
    "merge_datasets",
    "merge_reports",
    "passthrough",
    "polar",
    "radius_outlier",
    "read_cloud",
    "register",
    "statistical_outlier",
    "synth",
    "to_open3d",
    "voxel_grid",
    "write_cloud",
]
