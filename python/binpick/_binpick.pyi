"""Type stubs of the native module `binpick._binpick` (re-exported by `binpick`)."""

import os
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

PathLike = Union[str, os.PathLike]
ArrayLike = npt.ArrayLike
F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
CloudLike = Union["Cloud", ArrayLike]
Symmetry = Tuple[Tuple[float, float, float], int]

__version__: str
built_with_torch: bool

class Cloud:
    """A point cloud: positions in metres with optional normals, curvature, intensity and
    colours. `Cloud(points)` takes an (N, 3) array, or (H, W, 3) for an organized cloud (NaN
    where nothing was measured). Immutable; its arrays are read-only views, not copies.
    Clouds pickle (multiprocessing, Ray) with every attribute and the grid."""

    def __init__(
        self,
        points: ArrayLike,
        normals: Optional[ArrayLike] = None,
        curvature: Optional[ArrayLike] = None,
        intensity: Optional[ArrayLike] = None,
        colors: Optional[ArrayLike] = None,
    ) -> None: ...
    def __array__(self, dtype: Optional[object] = None, copy: Optional[bool] = None) -> F32:
        """`numpy.asarray(cloud)`: the (N, 3) points."""
    @property
    def points(self) -> F32:
        """(N, 3) float32, row by row for an organized cloud."""
    @property
    def normals(self) -> Optional[F32]:
        """(N, 3) float32 unit normals, or None."""
    @property
    def curvature(self) -> Optional[F32]:
        """(N,) float32 PCA curvature, or None."""
    @property
    def intensity(self) -> Optional[F32]:
        """(N,) float32, or None."""
    @property
    def colors(self) -> Optional[npt.NDArray[np.uint8]]:
        """(N, 3) uint8 RGB, or None."""
    @property
    def width(self) -> int:
        """Grid columns; N for an unorganized cloud."""
    @property
    def height(self) -> int:
        """Grid rows; 1 for an unorganized cloud."""
    @property
    def is_organized(self) -> bool: ...
    def grid(self) -> F32:
        """The (H, W, 3) grid of an organized cloud (a view)."""
    def finite_len(self) -> int:
        """How many points are finite."""
    def __len__(self) -> int: ...

def read_cloud(path: PathLike) -> Cloud:
    """Reads a PCD (ascii, binary, binary_compressed) or PLY file; organized files keep their grid."""

def write_cloud(path: PathLike, cloud: CloudLike, encoding: str = "binary") -> None:
    """Writes by extension (.pcd, .ply): "binary", "ascii", "binary_compressed" (PCD) or
    "binary_big_endian" (PLY)."""

def voxel_grid(cloud: CloudLike, leaf: float, min_points: int = 1) -> Cloud:
    """PCL's VoxelGrid: one centroid per occupied cube of edge `leaf` metres."""

def statistical_outlier(cloud: CloudLike, k: int = 50, std: float = 1.0, negative: bool = False) -> Cloud:
    """PCL's StatisticalOutlierRemoval."""

def radius_outlier(cloud: CloudLike, radius: float, min_neighbors: int, negative: bool = False) -> Cloud:
    """PCL's RadiusOutlierRemoval."""

def passthrough(cloud: CloudLike, axis: str, min: float, max: float, negative: bool = False) -> Cloud:
    """PCL's PassThrough on axis "x", "y" or "z"."""

def estimate_normals(
    cloud: CloudLike,
    k: Optional[int] = 30,
    radius: Optional[float] = None,
    viewpoint: Tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> Cloud:
    """PCA normals toward the viewpoint, with curvature: k nearest (default 30); with radius
    too, at most k within it (hybrid); k=None with a radius, every point within it."""

def fpfh(cloud: CloudLike, radius: float) -> F32:
    """(N, 33) float32 FPFH descriptors of a cloud with normals (NaN rows where undefined)."""

class Model:
    """A registration model (points, normals, FPFH), built once and saved as .bpm."""

    @staticmethod
    def from_mesh(
        path: PathLike,
        voxel: float,
        scale: float = 1.0,
        points: int = 20000,
        keypoints: str = "all",
        symmetries: Sequence[Symmetry] = ...,
    ) -> "Model":
        """From a mesh (sampled) or a cloud file, as `binpick model`."""
    @staticmethod
    def from_cloud(
        cloud: CloudLike, voxel: float, keypoints: str = "all", symmetries: Sequence[Symmetry] = ...
    ) -> "Model": ...
    @staticmethod
    def load(path: PathLike) -> "Model": ...
    def save(self, path: PathLike) -> None: ...
    @property
    def voxel(self) -> float: ...
    @property
    def dense(self) -> Cloud: ...
    @property
    def sparse(self) -> Cloud: ...
    @property
    def keypoints(self) -> int: ...
    @property
    def symmetries(self) -> List[F64]: ...

class Registration:
    """The result of `register`."""

    @property
    def transform(self) -> F64:
        """(4, 4) float64, model to scene."""
    @property
    def fitness(self) -> float: ...
    @property
    def inlier_rmse(self) -> float: ...
    @property
    def ransac_iterations(self) -> int: ...
    @property
    def ransac_inliers(self) -> int: ...
    @property
    def icp_iterations(self) -> int: ...
    @property
    def converged(self) -> bool: ...
    @property
    def stages_ms(self) -> Dict[str, float]: ...

def register(
    model: Union[Model, CloudLike],
    scene: CloudLike,
    voxel: float,
    seed: int = 1,
    icp: str = "point-to-plane",
    init: Optional[ArrayLike] = None,
    kernel: str = "none",
    keypoints: str = "all",
    mutual: bool = False,
    ratio: Optional[float] = None,
    max_iterations: int = 100000,
) -> Registration:
    """FPFH + RANSAC + ICP, as `binpick register` (same transform for the same seed)."""

class Frame:
    """One frame: an (H, W) intensity image and an organized cloud of the same size."""

    def __init__(
        self,
        intensity: ArrayLike,
        cloud: Union[Cloud, ArrayLike],
        instances: Optional[PathLike] = None,
        polar: Optional[Tuple[ArrayLike, ArrayLike, ArrayLike, ArrayLike]] = None,
    ) -> None: ...
    @staticmethod
    def load(path: PathLike) -> "Frame": ...
    @property
    def intensity(self) -> F32: ...
    @property
    def cloud(self) -> Cloud: ...
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...

class Pipeline:
    """The whole pick of a cell, built once; `pick` is safe from several threads."""

    @staticmethod
    def from_cell(
        path: PathLike, segmenter: Optional[str] = None, weights: Optional[PathLike] = None
    ) -> "Pipeline": ...
    def pick(self, frame: Union[PathLike, Frame]) -> Dict[str, Any]:
        """The keys of `binpick pick --json`."""
    def evaluate(
        self, dataset: PathLike, frames: Optional[Tuple[int, int]] = None
    ) -> Dict[str, Any]:
        """`binpick eval` over a data set (or frames start..stop-1): the report as a dict."""
    @property
    def models(self) -> List[str]: ...

def synth(
    out: PathLike,
    meshes: Sequence[PathLike] = ...,
    count: int = 1,
    seed: int = 1,
    objects: int = 8,
    width: int = 640,
    height: int = 480,
    mesh_scale: float = 1.0,
    preset: Optional[str] = None,
    spoofs: Optional[int] = None,
    backdrop: str = "standard",
    no_noise: bool = False,
    first_frame: int = 0,
    depth_png: bool = False,
    cell: Optional[PathLike] = None,
    intrinsics: Optional[Tuple[float, float, float, float]] = None,
    no_distractors: bool = False,
    no_sensor_effects: bool = False,
    no_clutter_objects: bool = False,
    upright: Optional[float] = None,
) -> Dict[str, Any]:
    """Renders a data set (or, with `first_frame`, the shard of frames first_frame..
    first_frame+count-1): the same files as `binpick synth`; returns its --json summary.
    `depth_png` also writes each frame's depth.png and camera.json (BOP's convention), with
    cloud.pcd back-projected from that depth. `cell` renders through that cell file's camera
    and bin (`binpick synth --cell`); the image size is then the camera's. `backdrop` is
    "standard", "novel", "random" (domain randomisation for networks meant for photos) or
    "tabletop" (the same on a desk, no bin) or "clutter" (the desk crowded: more distractors, a
    marker board, boxes and cups around, walls); `no_distractors`, `no_sensor_effects` and
    `no_clutter_objects` (clutter's board and walls only) switch those parts of it off. `intrinsics` is (fx, fy, cx, cy) in pixels (`--intrinsics`).
    `upright` is the share of a desk's objects set down standing (`--upright`, default 0.6).
    Every frame has rgb.png beside intensity.png."""

def merge_datasets(
    shards: Sequence[PathLike], out: PathLike, move: bool = False
) -> Dict[str, int]:
    """Joins shards into the bytes of one run, as `binpick dataset merge`."""

def evaluate(
    cell: PathLike, dataset: PathLike, frames: Optional[Tuple[int, int]] = None
) -> Dict[str, Any]:
    """`binpick eval` of a cell over a data set (or frames start..stop-1): the report."""

def merge_reports(
    dataset: PathLike,
    reports: Sequence[Union[PathLike, Dict[str, Any]]],
    names: Optional[Sequence[str]] = None,
) -> Dict[str, Any]:
    """Joins reports of frame ranges into one run's report, as `binpick eval merge`."""

def polar(
    raw: Optional[ArrayLike] = None,
    *,
    i0: Optional[ArrayLike] = None,
    i45: Optional[ArrayLike] = None,
    i90: Optional[ArrayLike] = None,
    i135: Optional[ArrayLike] = None,
    layout: str = "90,45,135,0",
    demosaic: str = "quarter",
) -> Dict[str, F32]:
    """i0, i45, i90, i135, s0, s1, s2, intensity, dolp, aolp of a mosaic or four channels."""

def coco_eval(
    gt: PathLike,
    pred: PathLike,
    iou_type: str = "segm",
    iou_thresholds: Optional[Sequence[float]] = None,
) -> Dict[str, float]:
    """pycocotools' twelve summary numbers (AP ... ARl)."""
