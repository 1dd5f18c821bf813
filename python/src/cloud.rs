//! `binpick.Cloud`, cloud files, filters, normals and FPFH.

use std::path::PathBuf;

use binpick::cloud::filter::{self, PassThrough, RadiusOutlier, StatisticalOutlier, VoxelGrid};
use binpick::cloud::normals::{self, Neighbourhood, NormalEstimation};
use binpick::cloud::{Axis, PointCloud, io};
use binpick::pose::features::fpfh::{FpfhParams, compute_fpfh};
use pyo3::prelude::*;
use pyo3::types::PyModule;

use crate::arrays::{colors_from, optional_view, points_from, values_from, vectors_from, view};
use crate::errors::{invalid, to_py};

/// A point cloud: positions in metres, with optional normals, curvature, intensity and
/// colours; organized clouds keep their sensor grid (`width` x `height`, NaN where nothing was
/// measured).
///
/// `Cloud(points, normals=None, curvature=None, intensity=None, colors=None)` takes an
/// `(N, 3)` array, or an `(H, W, 3)` array for an organized cloud, and optional per-point
/// `(N, 3)` normals, `(N,)` curvature and intensity, `(N, 3)` uint8 colours. Clouds are
/// immutable: the arrays it gives back (`points`, `normals`, ...) are read-only views of its
/// memory, not copies. Clouds pickle (multiprocessing, Ray), every attribute and the grid.
#[pyclass(frozen, module = "binpick", name = "Cloud")]
pub(crate) struct Cloud {
    pub(crate) inner: PointCloud,
    /// `(width, height)` of an organized cloud.
    pub(crate) organized: Option<(usize, usize)>,
}

impl Cloud {
    pub(crate) fn new_unorganized(inner: PointCloud) -> Cloud {
        Cloud {
            inner,
            organized: None,
        }
    }
}

#[pymethods]
impl Cloud {
    #[new]
    #[pyo3(signature = (points, normals=None, curvature=None, intensity=None, colors=None))]
    fn py_new(
        points: &Bound<'_, PyAny>,
        normals: Option<&Bound<'_, PyAny>>,
        curvature: Option<&Bound<'_, PyAny>>,
        intensity: Option<&Bound<'_, PyAny>>,
        colors: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Cloud> {
        let (pts, organized) = points_from(points, "points")?;
        let mut inner = PointCloud::from_points(pts);
        let n = inner.len();
        if let Some(v) = normals {
            inner.normals = Some(vectors_from(v, n, "normals")?);
        }
        if let Some(v) = curvature {
            inner.curvature = Some(values_from(v, n, "curvature")?);
        }
        if let Some(v) = intensity {
            inner.intensity = Some(values_from(v, n, "intensity")?);
        }
        if let Some(v) = colors {
            inner.colors = Some(colors_from(v, n)?);
        }
        Ok(Cloud { inner, organized })
    }

    /// Pickling (multiprocessing, Ray): the points (as the grid when organized) and every
    /// attribute, copied.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyAny>> {
        let py = slf.py();
        let points = match slf.get().organized {
            Some(_) => Cloud::grid(slf)?,
            None => Cloud::points(slf)?,
        };
        let args = (
            points,
            Cloud::normals(slf)?,
            Cloud::curvature(slf)?,
            Cloud::intensity(slf)?,
            Cloud::colors(slf)?,
        );
        Ok((py.get_type::<Cloud>(), args).into_pyobject(py)?.into_any())
    }

    /// `numpy.asarray(cloud)`: the `(N, 3)` points (a copy when a dtype or `copy=True` asks).
    #[pyo3(signature = (dtype=None, copy=None))]
    fn __array__<'py>(
        slf: &Bound<'py, Self>,
        dtype: Option<&Bound<'py, PyAny>>,
        copy: Option<bool>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let pts = Cloud::points(slf)?;
        match (dtype, copy) {
            (None, None | Some(false)) => Ok(pts),
            (d, _) => {
                let kw = pyo3::types::PyDict::new(slf.py());
                if let Some(d) = d {
                    kw.set_item("dtype", d)?;
                }
                slf.py()
                    .import("numpy")?
                    .call_method("array", (pts,), Some(&kw))
            }
        }
    }

    /// The positions, `(N, 3)` float32 (row by row for an organized cloud, NaN kept).
    #[getter]
    fn points<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyAny>> {
        let c = slf.get();
        let flat: &[f32] = bytemuck::cast_slice::<_, f32>(&c.inner.points);
        view(slf.clone().into_any(), flat, &[c.inner.len(), 3])
    }

    /// The normals, `(N, 3)` float32, or None.
    #[getter]
    fn normals<'py>(slf: &Bound<'py, Self>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let n = slf.get().inner.normals.as_deref();
        optional_view(slf.as_any(), n.map(bytemuck::cast_slice::<_, f32>), 3)
    }

    /// PCA curvature per point, `(N,)` float32, or None.
    #[getter]
    fn curvature<'py>(slf: &Bound<'py, Self>) -> PyResult<Option<Bound<'py, PyAny>>> {
        optional_view(slf.as_any(), slf.get().inner.curvature.as_deref(), 1)
    }

    /// Intensity per point, `(N,)` float32, or None.
    #[getter]
    fn intensity<'py>(slf: &Bound<'py, Self>) -> PyResult<Option<Bound<'py, PyAny>>> {
        optional_view(slf.as_any(), slf.get().inner.intensity.as_deref(), 1)
    }

    /// RGB colours, `(N, 3)` uint8, or None.
    #[getter]
    fn colors<'py>(slf: &Bound<'py, Self>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let c = slf.get().inner.colors.as_deref();
        optional_view(slf.as_any(), c.map(<[[u8; 3]]>::as_flattened), 3)
    }

    /// Columns of the sensor grid; the number of points for an unorganized cloud (PCL's
    /// convention).
    #[getter]
    fn width(&self) -> usize {
        self.organized.map_or(self.inner.len(), |(w, _)| w)
    }

    /// Rows of the sensor grid; 1 for an unorganized cloud.
    #[getter]
    fn height(&self) -> usize {
        self.organized.map_or(1, |(_, h)| h)
    }

    /// Whether the cloud keeps a sensor grid (height > 1 or read as organized).
    #[getter]
    fn is_organized(&self) -> bool {
        self.organized.is_some()
    }

    /// The positions as the `(H, W, 3)` grid of an organized cloud (a view, NaN kept).
    fn grid<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyAny>> {
        let c = slf.get();
        let Some((w, h)) = c.organized else {
            return Err(invalid(format!(
                "grid(): the cloud of {} points is not organized",
                c.inner.len()
            )));
        };
        view(
            slf.clone().into_any(),
            bytemuck::cast_slice::<_, f32>(&c.inner.points),
            &[h, w, 3],
        )
    }

    /// The number of finite points.
    fn finite_len(&self) -> usize {
        self.inner.finite_len()
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    fn __repr__(&self) -> String {
        let grid = self
            .organized
            .map(|(w, h)| format!(", organized {w}x{h}"))
            .unwrap_or_default();
        format!(
            "Cloud({} points{grid}, fields {})",
            self.inner.len(),
            self.inner.field_names().join(" ")
        )
    }
}

/// A `Cloud` argument, or a bare `(N, 3)` / `(H, W, 3)` array: a `Cloud` is lent as it is,
/// an array copied into a new cloud once.
pub(crate) enum CloudArg<'a> {
    Borrowed(&'a Cloud),
    Owned(Cloud),
}

impl CloudArg<'_> {
    pub(crate) fn get(&self) -> &Cloud {
        match self {
            CloudArg::Borrowed(c) => c,
            CloudArg::Owned(c) => c,
        }
    }

    pub(crate) fn cloud(&self) -> &PointCloud {
        &self.get().inner
    }
}

/// Reads `obj` as a cloud: a `binpick.Cloud`, or an array of points.
pub(crate) fn cloud_arg<'a>(obj: &'a Bound<'_, PyAny>, what: &str) -> PyResult<CloudArg<'a>> {
    if let Ok(c) = obj.cast::<Cloud>() {
        return Ok(CloudArg::Borrowed(c.get()));
    }
    let (pts, organized) = points_from(obj, what)?;
    Ok(CloudArg::Owned(Cloud {
        inner: PointCloud::from_points(pts),
        organized,
    }))
}

/// Reads a cloud file (PCD: ascii, binary, binary_compressed; PLY: ascii, binary LE/BE). An
/// organized file keeps its grid.
#[pyfunction]
fn read_cloud(py: Python<'_>, path: PathBuf) -> PyResult<Cloud> {
    let loaded = py.detach(|| io::read_cloud(&path)).map_err(to_py)?;
    let organized = loaded.organization();
    Ok(Cloud {
        inner: loaded.cloud,
        organized,
    })
}

/// Writes a cloud by the extension (`.pcd`, `.ply`) in `encoding`: "binary" (default),
/// "ascii", "binary_compressed" (PCD) or "binary_big_endian" (PLY). An organized cloud keeps
/// its grid.
#[pyfunction]
#[pyo3(signature = (path, cloud, encoding="binary"))]
fn write_cloud(
    py: Python<'_>,
    path: PathBuf,
    cloud: &Bound<'_, PyAny>,
    encoding: &str,
) -> PyResult<()> {
    let enc: io::Encoding = encoding.parse().map_err(to_py)?;
    let c = cloud_arg(cloud, "cloud")?;
    let (pc, org) = (c.cloud(), c.get().organized);
    py.detach(|| io::write_cloud_encoded(&path, pc, org, enc))
        .map_err(to_py)
}

/// PCL's VoxelGrid: the centroid of the points in each cube of edge `leaf` metres (voxels with
/// fewer than `min_points` points dropped). Attributes are averaged; NaN points dropped.
#[pyfunction]
#[pyo3(signature = (cloud, leaf, min_points=1))]
fn voxel_grid(
    py: Python<'_>,
    cloud: &Bound<'_, PyAny>,
    leaf: f32,
    min_points: usize,
) -> PyResult<Cloud> {
    let c = cloud_arg(cloud, "cloud")?;
    let pc = c.cloud();
    let p = VoxelGrid { leaf, min_points };
    py.detach(|| filter::voxel_grid(pc, &p))
        .map(Cloud::new_unorganized)
        .map_err(to_py)
}

/// PCL's StatisticalOutlierRemoval: drops points whose mean distance to their `k` nearest
/// neighbours is more than `std` standard deviations above the mean (`negative` keeps only
/// those instead).
#[pyfunction]
#[pyo3(signature = (cloud, k=50, std=1.0, negative=false))]
fn statistical_outlier(
    py: Python<'_>,
    cloud: &Bound<'_, PyAny>,
    k: usize,
    std: f32,
    negative: bool,
) -> PyResult<Cloud> {
    let c = cloud_arg(cloud, "cloud")?;
    let pc = c.cloud();
    let p = StatisticalOutlier {
        k,
        std_mul: std,
        negative,
    };
    py.detach(|| filter::statistical_outlier(pc, &p))
        .map(Cloud::new_unorganized)
        .map_err(to_py)
}

/// PCL's RadiusOutlierRemoval: keeps points with at least `min_neighbors` others within
/// `radius` metres.
#[pyfunction]
#[pyo3(signature = (cloud, radius, min_neighbors, negative=false))]
fn radius_outlier(
    py: Python<'_>,
    cloud: &Bound<'_, PyAny>,
    radius: f32,
    min_neighbors: usize,
    negative: bool,
) -> PyResult<Cloud> {
    let c = cloud_arg(cloud, "cloud")?;
    let pc = c.cloud();
    let p = RadiusOutlier {
        radius,
        min_neighbors,
        negative,
    };
    py.detach(|| filter::radius_outlier(pc, &p))
        .map(Cloud::new_unorganized)
        .map_err(to_py)
}

/// PCL's PassThrough: keeps the points with `min <= axis <= max` (`negative` keeps the rest).
#[pyfunction]
#[pyo3(signature = (cloud, axis, min, max, negative=false))]
fn passthrough(
    py: Python<'_>,
    cloud: &Bound<'_, PyAny>,
    axis: &str,
    min: f32,
    max: f32,
    negative: bool,
) -> PyResult<Cloud> {
    let axis: Axis = axis
        .parse()
        .map_err(|_| invalid(format!("axis {axis:?}: expected \"x\", \"y\" or \"z\"")))?;
    let c = cloud_arg(cloud, "cloud")?;
    let pc = c.cloud();
    let p = PassThrough {
        axis,
        min,
        max,
        negative,
    };
    py.detach(|| filter::passthrough(pc, &p))
        .map(Cloud::new_unorganized)
        .map_err(to_py)
}

/// PCA normals toward `viewpoint`, with curvature, over the `k` nearest points (default 30);
/// with `radius` too, at most `k` within `radius` metres (Open3D's hybrid search); with
/// `k=None, radius=r`, every point within `r`. An organized cloud keeps its grid.
#[pyfunction]
#[pyo3(signature = (cloud, k=Some(30), radius=None, viewpoint=(0.0, 0.0, 0.0)))]
fn estimate_normals(
    py: Python<'_>,
    cloud: &Bound<'_, PyAny>,
    k: Option<usize>,
    radius: Option<f32>,
    viewpoint: (f32, f32, f32),
) -> PyResult<Cloud> {
    let neighbourhood = match (k, radius) {
        (Some(k), None) => Neighbourhood::Knn(k),
        (None, Some(r)) => Neighbourhood::Radius(r),
        (Some(k), Some(radius)) => Neighbourhood::Hybrid { k, radius },
        (None, None) => return Err(invalid("estimate_normals: give k, radius or both")),
    };
    let c = cloud_arg(cloud, "cloud")?;
    let (pc, organized) = (c.cloud(), c.get().organized);
    let p = NormalEstimation {
        neighbourhood,
        viewpoint: nalgebra::Point3::new(viewpoint.0, viewpoint.1, viewpoint.2),
    };
    py.detach(|| normals::estimate_normals(pc, &p))
        .map(|inner| {
            // Normals keep every input point in order, so the grid stays.
            let organized = organized.filter(|(w, h)| w * h == inner.len());
            Cloud { inner, organized }
        })
        .map_err(to_py)
}

/// Owns a buffer that NumPy views (FPFH descriptors).
#[pyclass(frozen, module = "binpick")]
struct Descriptors(Vec<binpick::pose::features::fpfh::Fpfh>);

/// FPFH descriptors (Rusu 2009, as PCL's FPFHEstimation) of every point of a cloud with
/// normals, `(N, 33)` float32; NaN rows where a point has no usable neighbour.
#[pyfunction]
fn fpfh<'py>(
    py: Python<'py>,
    cloud: &Bound<'py, PyAny>,
    radius: f32,
) -> PyResult<Bound<'py, PyAny>> {
    let c = cloud_arg(cloud, "cloud")?;
    let pc = c.cloud();
    let p = FpfhParams { radius };
    let f = py.detach(|| compute_fpfh(pc, &p)).map_err(to_py)?;
    let owner = Bound::new(py, Descriptors(f))?;
    let d = &owner.get().0;
    view(owner.clone().into_any(), d.as_flattened(), &[d.len(), 33])
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Cloud>()?;
    m.add_function(wrap_pyfunction!(read_cloud, m)?)?;
    m.add_function(wrap_pyfunction!(write_cloud, m)?)?;
    m.add_function(wrap_pyfunction!(voxel_grid, m)?)?;
    m.add_function(wrap_pyfunction!(statistical_outlier, m)?)?;
    m.add_function(wrap_pyfunction!(radius_outlier, m)?)?;
    m.add_function(wrap_pyfunction!(passthrough, m)?)?;
    m.add_function(wrap_pyfunction!(estimate_normals, m)?)?;
    m.add_function(wrap_pyfunction!(fpfh, m)?)?;
    Ok(())
}
