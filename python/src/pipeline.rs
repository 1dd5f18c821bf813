//! `binpick.Pipeline` and `binpick.Frame`.

use std::path::PathBuf;

use binpick::cell::Cell;
use binpick::cloud::{OrganizedCloud, PointCloud};
use binpick::image::polar::Channels;
use binpick::pipeline::{Frame as RustFrame, Pipeline as RustPipeline};
use binpick::seg2d::segment::SegmenterKind;
use pyo3::prelude::*;
use pyo3::types::PyModule;

use crate::arrays::{image_from, image_to, points_from};
use crate::cloud::Cloud;
use crate::errors::{invalid, to_py};

/// The polarizer channels `(i0, i45, i90, i135)` as given.
type FourChannels<'py> = (
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
);

/// One frame: the intensity image and the organized cloud of the same size, with the
/// polarizer channels and an `instances.png` where a segmenter needs them.
///
/// `Frame(intensity, cloud, instances=None, polar=None)`: `intensity` an `(H, W)` array
/// (any real dtype, grey levels as they are), `cloud` an organized `Cloud` or an `(H, W, 3)`
/// array (metres, camera frame, NaN where nothing was measured), `instances` the path of an id
/// image for the `masks` segmenter, `polar` the four channels `(i0, i45, i90, i135)` as
/// `(H, W)` arrays for the polarized network. `Frame.load(folder)` reads a frame folder.
#[pyclass(frozen, module = "binpick", name = "Frame")]
pub(crate) struct Frame {
    inner: RustFrame,
}

#[pymethods]
impl Frame {
    #[new]
    #[pyo3(signature = (intensity, cloud, instances=None, polar=None))]
    fn py_new(
        intensity: &Bound<'_, PyAny>,
        cloud: &Bound<'_, PyAny>,
        instances: Option<PathBuf>,
        polar: Option<FourChannels<'_>>,
    ) -> PyResult<Frame> {
        let img = image_from(intensity, "intensity")?;
        let oc = if let Ok(c) = cloud.cast::<Cloud>() {
            let c = c.get();
            let Some((w, h)) = c.organized else {
                return Err(invalid(format!(
                    "cloud: a frame needs an organized cloud (width x height), not {} loose points",
                    c.inner.len()
                )));
            };
            OrganizedCloud::new(w, h, c.inner.clone()).map_err(to_py)?
        } else {
            let (pts, org) = points_from(cloud, "cloud")?;
            let Some((w, h)) = org else {
                return Err(invalid(
                    "cloud: a frame needs an (H, W, 3) array (an organized cloud), not (N, 3)",
                ));
            };
            OrganizedCloud::new(w, h, PointCloud::from_points(pts)).map_err(to_py)?
        };
        let polar = match polar {
            Some((a, b, c, d)) => Some(Channels {
                i0: image_from(&a, "polar[0] (i0)")?,
                i45: image_from(&b, "polar[1] (i45)")?,
                i90: image_from(&c, "polar[2] (i90)")?,
                i135: image_from(&d, "polar[3] (i135)")?,
            }),
            None => None,
        };
        RustFrame::new(img, oc, instances, polar)
            .map(|inner| Frame { inner })
            .map_err(to_py)
    }

    /// A frame from a depth camera: `depth` an `(H, W)` array of the sensor's 16-bit readings
    /// (0 = no reading), `camera` a dict in `camera.json`'s form (BOP's convention: `fx`, `fy`,
    /// `cx`, `cy` with pixel centres at integers, `depth_scale` in millimetres per unit),
    /// back-projected to the organized cloud as `Frame.load` does with `depth.png`.
    #[staticmethod]
    #[pyo3(signature = (intensity, depth, camera, instances=None))]
    fn from_depth(
        py: Python<'_>,
        intensity: &Bound<'_, PyAny>,
        depth: &Bound<'_, PyAny>,
        camera: &Bound<'_, PyAny>,
        instances: Option<PathBuf>,
    ) -> PyResult<Frame> {
        let img = image_from(intensity, "intensity")?;
        let d = image_from(depth, "depth")?;
        if let Some(v) = d
            .data
            .iter()
            .find(|v| !(v.is_finite() && **v >= 0.0 && **v <= 65535.0 && v.fract() == 0.0))
        {
            return Err(invalid(format!(
                "depth: {v} is not a 16-bit reading (whole numbers 0..65535; 0 = none)"
            )));
        }
        let raw: Vec<u16> = d.data.iter().map(|&v| v as u16).collect();
        let text: String = py
            .import("json")?
            .call_method1("dumps", (camera,))?
            .extract()?;
        let bop: binpick::cloud::camera::BopCamera = serde_json::from_str(&text).map_err(|e| {
            invalid(format!(
                "camera: {e} (a dict with fx, fy, cx, cy and depth_scale, as camera.json)"
            ))
        })?;
        let (cam, scale) = bop.intrinsics(d.width, d.height).map_err(to_py)?;
        py.detach(|| RustFrame::from_depth(img, &raw, scale, &cam, instances, None))
            .map(|inner| Frame { inner })
            .map_err(to_py)
    }

    /// Reads a frame folder: `intensity.png` and `cloud.pcd` (or a camera's `depth.png` with
    /// `camera.json`), with `instances.png` and `i0.png .. i135.png` when it holds them (the
    /// layout `binpick synth` writes).
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Frame> {
        py.detach(|| RustFrame::load(&path))
            .map(|inner| Frame { inner })
            .map_err(to_py)
    }

    /// The intensity image, `(H, W)` float32 (a copy).
    #[getter]
    fn intensity<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        image_to(py, self.inner.intensity.clone())
    }

    /// The organized cloud (a copy; read it once and keep it).
    #[getter]
    fn cloud(&self) -> Cloud {
        let c = &self.inner.cloud;
        Cloud {
            inner: c.cloud().clone(),
            organized: Some((c.width(), c.height())),
        }
    }

    /// Image columns.
    #[getter]
    fn width(&self) -> usize {
        self.inner.intensity.width
    }

    /// Image rows.
    #[getter]
    fn height(&self) -> usize {
        self.inner.intensity.height
    }

    fn __repr__(&self) -> String {
        format!(
            "Frame({}x{}{}{})",
            self.inner.intensity.width,
            self.inner.intensity.height,
            if self.inner.polar.is_some() {
                ", polarized"
            } else {
                ""
            },
            if self.inner.ids.is_some() {
                ", instances"
            } else {
                ""
            },
        )
    }
}

/// The whole pick for one cell, built once (models read and their features precomputed, the
/// segmenter loaded), then `pick(frame)` per frame; safe to call from several threads at once.
#[pyclass(frozen, module = "binpick", name = "Pipeline")]
pub(crate) struct Pipeline {
    inner: RustPipeline,
}

#[pymethods]
impl Pipeline {
    /// The pipeline of a cell file (TOML; `binpick synth` writes one), as `binpick pick
    /// --cell`. `segmenter` ("depth", "masks" or "mask-rcnn") and `weights` override the
    /// cell's `[pipeline]` choice; `weights` is relative to the working directory.
    #[staticmethod]
    #[pyo3(signature = (path, segmenter=None, weights=None))]
    fn from_cell(
        py: Python<'_>,
        path: PathBuf,
        segmenter: Option<&str>,
        weights: Option<PathBuf>,
    ) -> PyResult<Pipeline> {
        let kind = match segmenter {
            Some(name) => Some(name.parse::<SegmenterKind>().map_err(to_py)?),
            None => weights.as_ref().map(|_| SegmenterKind::MaskRcnn),
        };
        let weights = match weights {
            Some(w) => Some(
                std::env::current_dir()
                    .map_err(|e| invalid(format!("the working directory: {e}")))?
                    .join(w),
            ),
            None => None,
        };
        py.detach(|| {
            let c = Cell::load(&path)?;
            let mut settings = c.pipeline.clone();
            if let Some(kind) = kind {
                settings = settings.with_segmenter(kind, weights)?;
            }
            RustPipeline::new(&c.grasp, settings)
        })
        .map(|inner| Pipeline { inner })
        .map_err(to_py)
    }

    /// The pick on one frame (a frame folder or a `Frame`): a dict with exactly the keys of
    /// `binpick pick --json` (`status`, `pose`, `grasp`, `detections`, `attempts`,
    /// `stages_ms`, `compute_ms`, ...).
    fn pick<'py>(&self, py: Python<'py>, frame: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let json = if let Ok(f) = frame.cast::<Frame>() {
            let f = &f.get().inner;
            py.detach(|| self.pick_json(f))?
        } else {
            let dir: PathBuf = frame.extract().map_err(|_| {
                invalid("frame: expected a frame folder (str or os.PathLike) or a binpick.Frame")
            })?;
            py.detach(|| {
                let f = RustFrame::load(&dir).map_err(to_py)?;
                self.pick_json(&f)
            })?
        };
        py.import("json")?.call_method1("loads", (json,))
    }

    /// `binpick eval` over a data set with ground truth (`binpick synth`'s layout): all its
    /// frames, or `frames=(start, stop)` (positions in its coco.json, frames start..stop-1).
    /// Returns the report as a dict (the keys of `eval --report`'s report.json, with
    /// `per_frame`); reports of ranges join with `binpick.merge_reports`.
    #[pyo3(signature = (dataset, frames=None))]
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        dataset: PathBuf,
        frames: Option<(usize, usize)>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let json = py.detach(|| -> PyResult<String> {
            let r = binpick::eval::evaluate(
                &self.inner,
                &dataset,
                frames.map(|(a, b)| a..b),
                &mut |_, _| {},
            )
            .map_err(to_py)?;
            serde_json::to_string(&r)
                .map_err(|e| invalid(format!("internal: the report as JSON: {e}")))
        })?;
        py.import("json")?.call_method1("loads", (json,))
    }

    /// The models' names, in the cell's order.
    #[getter]
    fn models(&self) -> Vec<String> {
        self.inner.models.iter().map(|m| m.name.clone()).collect()
    }

    fn __repr__(&self) -> String {
        format!(
            "Pipeline({}, models {:?})",
            self.inner.cell.path,
            self.models()
        )
    }
}

impl Pipeline {
    fn pick_json(&self, f: &RustFrame) -> PyResult<String> {
        let r = self.inner.pick(f).map_err(to_py)?;
        serde_json::to_string(&r).map_err(|e| invalid(format!("internal: the pick as JSON: {e}")))
    }
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Frame>()?;
    m.add_class::<Pipeline>()?;
    Ok(())
}
