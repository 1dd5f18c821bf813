//! `binpick.register`, `binpick.Model` and `binpick.Registration`.

use std::path::PathBuf;

use binpick::pose::keypoints::KeypointMethod;
use binpick::pose::register::{
    IcpMethod, Matching, RegisterParams, Registration as RustRegistration, RobustKernel,
    register as register_cloud, register_model,
};
use binpick::pose::{Model as RustModel, ModelParams};
use nalgebra::{Isometry3, Point3, Vector3};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyModule};

use crate::arrays::{pose_from, pose_to};
use crate::cloud::{Cloud, cloud_arg};
use crate::errors::{Classify, invalid, raise, to_py};

/// A reference model for registration: the cloud at full resolution and at the voxel size,
/// with normals and FPFH features, built once (`binpick model` on the command line) and saved
/// as a `.bpm` file.
#[pyclass(frozen, module = "binpick", name = "Model")]
pub(crate) struct Model {
    pub(crate) inner: RustModel,
}

fn keypoints(s: &str) -> PyResult<KeypointMethod> {
    s.parse().map_err(to_py)
}

/// Rotational symmetries given as `[((ax, ay, az), order), ...]` about the model origin.
fn symmetries(list: Vec<((f64, f64, f64), usize)>) -> PyResult<Vec<Isometry3<f64>>> {
    let mut out = Vec::new();
    for ((x, y, z), order) in list {
        out.extend(
            binpick::pose::rotational_symmetry(&Vector3::new(x, y, z), &Point3::origin(), order)
                .map_err(to_py)?,
        );
    }
    Ok(out)
}

#[pymethods]
impl Model {
    /// A model from a mesh (OBJ, STL, PLY with faces) scaled by `scale` (0.001 for
    /// millimetres) and sampled to `points` points (seed 1), or from a cloud file read as is;
    /// the same model as `binpick model PATH OUT --voxel V --mesh-scale S`.
    #[staticmethod]
    #[pyo3(signature = (path, voxel, scale=1.0, points=20000, keypoints="all", symmetries=vec![]))]
    fn from_mesh(
        py: Python<'_>,
        path: PathBuf,
        voxel: f32,
        scale: f32,
        points: usize,
        keypoints: &str,
        symmetries: Vec<((f64, f64, f64), usize)>,
    ) -> PyResult<Model> {
        let params = ModelParams {
            voxel,
            keypoints: self::keypoints(keypoints)?,
        };
        let syms = self::symmetries(symmetries)?;
        let src = py
            .detach(|| binpick::cloud::sample::read_or_sample(&path, scale, points))
            .map_err(to_py)?;
        let m = py
            .detach(|| RustModel::from_cloud(&src, &params))
            .map_err(|e| raise(e.kind(), format!("{}: {e}", path.display())))?;
        Ok(Model {
            inner: m.with_symmetries(syms),
        })
    }

    /// A model from a cloud (a `Cloud` or an `(N, 3)` array; normals used where present).
    #[staticmethod]
    #[pyo3(signature = (cloud, voxel, keypoints="all", symmetries=vec![]))]
    fn from_cloud(
        py: Python<'_>,
        cloud: &Bound<'_, PyAny>,
        voxel: f32,
        keypoints: &str,
        symmetries: Vec<((f64, f64, f64), usize)>,
    ) -> PyResult<Model> {
        let params = ModelParams {
            voxel,
            keypoints: self::keypoints(keypoints)?,
        };
        let syms = self::symmetries(symmetries)?;
        let c = cloud_arg(cloud, "cloud")?;
        let pc = c.cloud();
        py.detach(|| RustModel::from_cloud(pc, &params))
            .map(|m| Model {
                inner: m.with_symmetries(syms),
            })
            .map_err(to_py)
    }

    /// Reads a `.bpm` model file.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Model> {
        py.detach(|| RustModel::load(&path))
            .map(|inner| Model { inner })
            .map_err(to_py)
    }

    /// Writes the model as a `.bpm` file.
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        py.detach(|| self.inner.save(&path)).map_err(to_py)
    }

    /// The voxel size it was built at, metres.
    #[getter]
    fn voxel(&self) -> f32 {
        self.inner.params.voxel
    }

    /// The full-resolution points with normals (ICP's target), a copy.
    #[getter]
    fn dense(&self) -> Cloud {
        Cloud::new_unorganized(self.inner.dense.clone())
    }

    /// The voxel-grid points with normals (RANSAC's source), a copy.
    #[getter]
    fn sparse(&self) -> Cloud {
        Cloud::new_unorganized(self.inner.sparse.clone())
    }

    /// How many points carry features.
    #[getter]
    fn keypoints(&self) -> usize {
        self.inner.keypoints.len()
    }

    /// The symmetries, as `(4, 4)` arrays in the model frame.
    #[getter]
    fn symmetries<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyAny>>> {
        self.inner
            .symmetries
            .iter()
            .map(|s| pose_to(py, s))
            .collect()
    }

    fn __repr__(&self) -> String {
        format!(
            "Model({} dense points, {} at voxel {} m, {} keypoints, {} symmetries)",
            self.inner.dense.len(),
            self.inner.sparse.len(),
            self.inner.params.voxel,
            self.inner.keypoints.len(),
            self.inner.symmetries.len()
        )
    }
}

/// What `register` found: the model-to-scene transform and how well it fits.
#[pyclass(frozen, module = "binpick", name = "Registration")]
pub(crate) struct Registration {
    inner: RustRegistration,
}

#[pymethods]
impl Registration {
    /// Model to scene, `(4, 4)` float64.
    #[getter]
    fn transform<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        pose_to(py, &self.inner.transform)
    }

    /// The share of model points with a scene point within the ICP gate.
    #[getter]
    fn fitness(&self) -> f64 {
        self.inner.icp.fitness
    }

    /// RMS distance of those inliers, metres.
    #[getter]
    fn inlier_rmse(&self) -> f64 {
        self.inner.icp.inlier_rmse
    }

    /// RANSAC's iterations (0 when an initial pose was given).
    #[getter]
    fn ransac_iterations(&self) -> usize {
        self.inner.ransac.as_ref().map_or(0, |r| r.iterations)
    }

    /// RANSAC's inliers (0 when an initial pose was given).
    #[getter]
    fn ransac_inliers(&self) -> usize {
        self.inner.ransac.as_ref().map_or(0, |r| r.inliers)
    }

    /// ICP's iterations.
    #[getter]
    fn icp_iterations(&self) -> usize {
        self.inner.icp.iterations
    }

    /// Whether ICP converged.
    #[getter]
    fn converged(&self) -> bool {
        self.inner.icp.converged
    }

    /// Milliseconds per stage: preprocess, features, ransac, icp.
    #[getter]
    fn stages_ms<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (k, v) in self.inner.stages_ms.iter() {
            d.set_item(k, v)?;
        }
        Ok(d)
    }

    fn __repr__(&self) -> String {
        let t = self.inner.transform.translation.vector;
        format!(
            "Registration(fitness {:.4}, inlier_rmse {:.6} m, translation [{:.4}, {:.4}, {:.4}])",
            self.inner.icp.fitness, self.inner.icp.inlier_rmse, t.x, t.y, t.z
        )
    }
}

fn icp_method(s: &str) -> PyResult<IcpMethod> {
    match s.replace('_', "-").as_str() {
        "point-to-plane" => Ok(IcpMethod::PointToPlane),
        "point-to-point" => Ok(IcpMethod::PointToPoint),
        "gicp" | "generalized" => Ok(IcpMethod::Generalized),
        _ => Err(invalid(format!(
            "icp {s:?}: expected \"point-to-plane\", \"point-to-point\" or \"gicp\""
        ))),
    }
}

/// Registers `model` (a `Model`, a `Cloud` or an `(N, 3)` array) to `scene`: FPFH features,
/// RANSAC, then ICP, as `binpick register` (the same transform for the same seed). With
/// `init` (a `(4, 4)` array) RANSAC is skipped and ICP starts there.
#[pyfunction]
#[pyo3(signature = (model, scene, voxel, seed=1, icp="point-to-plane", init=None, kernel="none",
    keypoints="all", mutual=false, ratio=None, max_iterations=100_000))]
#[allow(clippy::too_many_arguments)]
fn register(
    py: Python<'_>,
    model: &Bound<'_, PyAny>,
    scene: &Bound<'_, PyAny>,
    voxel: f32,
    seed: u64,
    icp: &str,
    init: Option<&Bound<'_, PyAny>>,
    kernel: &str,
    keypoints: &str,
    mutual: bool,
    ratio: Option<f32>,
    max_iterations: usize,
) -> PyResult<Registration> {
    let params = RegisterParams {
        voxel,
        seed,
        icp: icp_method(icp)?,
        kernel: kernel.parse::<RobustKernel>().map_err(to_py)?,
        max_iterations,
        keypoints: self::keypoints(keypoints)?,
        matching: Matching { mutual, ratio },
        ..Default::default()
    };
    let init = init.map(|t| pose_from(t, "init")).transpose()?;
    let s = cloud_arg(scene, "scene")?;
    let sc = s.cloud();
    let r = if let Ok(m) = model.cast::<Model>() {
        let m = &m.get().inner;
        py.detach(|| register_model(m, sc, &params, init))
    } else {
        let c = cloud_arg(model, "model")?;
        let mc = c.cloud();
        py.detach(|| register_cloud(mc, sc, &params, init))
    };
    r.map(|inner| Registration { inner }).map_err(to_py)
}

pub(crate) fn register_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Model>()?;
    m.add_class::<Registration>()?;
    m.add_function(wrap_pyfunction!(register, m)?)?;
    Ok(())
}
