//! `binpick.synth`, `binpick.polar` and `binpick.coco_eval`.

use std::path::PathBuf;

use binpick::image::polar::{Channels, Demosaic, Layout, demosaic as demosaic_mosaic, products};
use binpick::seg2d::{coco, metrics};
use binpick::synth::{dataset, generate::SynthOptions, shard};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyModule};

use crate::arrays::{image_from, image_to};
use crate::errors::{invalid, to_py};

/// Renders a data set, writing exactly the files `binpick synth` writes (frames, `coco.json`,
/// `models/`, `cell.toml`, `synth.json`) under `out`; the same seed writes the same bytes.
/// With `first_frame`, frames first_frame..first_frame+count-1 only (a shard, as `binpick
/// synth --first-frame`; `merge_datasets` joins shards). Returns the summary `binpick synth
/// --json` prints. With `cell`, frames are rendered through that cell file's camera and bin
/// (`binpick synth --cell`), and `width`/`height` are the camera's. `intrinsics` is
/// `(fx, fy, cx, cy)` (`--intrinsics`); `backdrop` is standard, novel, random, tabletop or
/// clutter, and `no_distractors` / `no_sensor_effects` / `no_clutter_objects` switch those
/// parts of the randomisation off; `upright` is the share of a desk's objects set down standing
/// (`--upright`, default 0.6).
#[pyfunction]
#[pyo3(signature = (out, meshes=vec![], count=1, seed=1, objects=8, width=640, height=480,
    mesh_scale=1.0, preset=None, spoofs=None, backdrop="standard", no_noise=false,
    first_frame=0, depth_png=false, cell=None, intrinsics=None, no_distractors=false,
    no_sensor_effects=false, no_clutter_objects=false, upright=None))]
#[allow(clippy::too_many_arguments)]
fn synth<'py>(
    py: Python<'py>,
    out: PathBuf,
    meshes: Vec<PathBuf>,
    count: usize,
    seed: u64,
    objects: usize,
    width: usize,
    height: usize,
    mesh_scale: f32,
    preset: Option<String>,
    spoofs: Option<usize>,
    backdrop: &str,
    no_noise: bool,
    first_frame: usize,
    depth_png: bool,
    cell: Option<PathBuf>,
    intrinsics: Option<[f64; 4]>,
    no_distractors: bool,
    no_sensor_effects: bool,
    no_clutter_objects: bool,
    upright: Option<f64>,
) -> PyResult<Bound<'py, PyAny>> {
    let opts = SynthOptions {
        meshes,
        mesh_scale,
        preset,
        objects,
        spoofs,
        backdrop: backdrop.to_string(),
        seed,
        width,
        height,
        no_noise,
        depth_png,
        cell,
        intrinsics,
        ablation: binpick::synth::generate::Ablation {
            no_distractors,
            no_sensor_effects,
            no_clutter_objects,
        },
        upright,
    };
    let json = py.detach(|| -> PyResult<String> {
        let preset = opts.preset().map_err(to_py)?;
        let cfg = opts.config().map_err(to_py)?;
        let sum =
            dataset::write_frames(&out, &cfg, first_frame, count, &mut |_, _| {}).map_err(to_py)?;
        let mut v = serde_json::to_value(&sum).map_err(|e| invalid(e.to_string()))?;
        v["out"] = serde_json::json!(out.display().to_string());
        v["first_frame"] = serde_json::json!(first_frame);
        v["preset"] = serde_json::to_value(preset).map_err(|e| invalid(e.to_string()))?;
        Ok(v.to_string())
    })?;
    py.import("json")?.call_method1("loads", (json,))
}

/// Polarization products, as `binpick polar`: from a raw 2x2 mosaic (`raw`, an `(H, W)` array
/// of an 8- or 16-bit sensor, `layout` its super-pixel, `demosaic` "quarter", "bilinear" or
/// "bilinear-exact"), or from the four channels `i0, i45, i90, i135`. Returns a dict of
/// `(H, W)` float32 arrays: i0, i45, i90, i135, s0, s1, s2, intensity, dolp, aolp (radians in
/// [0, pi)).
#[pyfunction]
#[pyo3(signature = (raw=None, *, i0=None, i45=None, i90=None, i135=None, layout="90,45,135,0",
    demosaic="quarter"))]
#[allow(clippy::too_many_arguments)]
fn polar<'py>(
    py: Python<'py>,
    raw: Option<&Bound<'py, PyAny>>,
    i0: Option<&Bound<'py, PyAny>>,
    i45: Option<&Bound<'py, PyAny>>,
    i90: Option<&Bound<'py, PyAny>>,
    i135: Option<&Bound<'py, PyAny>>,
    layout: &str,
    demosaic: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let method = match demosaic {
        "quarter" => Demosaic::Quarter,
        "bilinear" => Demosaic::Bilinear,
        "bilinear-exact" | "bilinear_exact" => Demosaic::BilinearExact,
        other => {
            return Err(invalid(format!(
                "demosaic {other:?}: expected \"quarter\", \"bilinear\" or \"bilinear-exact\""
            )));
        }
    };
    let channels = match (raw, i0, i45, i90, i135) {
        (Some(raw), None, None, None, None) => {
            let img = image_from(raw, "raw")?;
            let lay = Layout::parse(layout).map_err(to_py)?;
            py.detach(|| demosaic_mosaic(&img, &lay, method))
                .map_err(to_py)?
        }
        (None, Some(a), Some(b), Some(c), Some(d)) => Channels {
            i0: image_from(a, "i0")?,
            i45: image_from(b, "i45")?,
            i90: image_from(c, "i90")?,
            i135: image_from(d, "i135")?,
        },
        _ => {
            return Err(invalid(
                "polar: give either raw (a mosaic) or all four of i0, i45, i90, i135",
            ));
        }
    };
    let p = py.detach(|| products(&channels)).map_err(to_py)?;
    let d = PyDict::new(py);
    for (k, img) in [
        ("i0", channels.i0),
        ("i45", channels.i45),
        ("i90", channels.i90),
        ("i135", channels.i135),
        ("s0", p.s0),
        ("s1", p.s1),
        ("s2", p.s2),
        ("intensity", p.intensity),
        ("dolp", p.dolp),
        ("aolp", p.aolp),
    ] {
        d.set_item(k, image_to(py, img)?)?;
    }
    Ok(d)
}

/// COCO metrics of predictions against a data set, as pycocotools computes them (and
/// `binpick eval-seg`): the twelve summary numbers (AP, AP50, AP75, APs, APm, APl, AR1, AR10,
/// AR100, ARs, ARm, ARl; -1 where nothing was there to measure) as a dict. `gt` is a COCO
/// file or a folder holding `coco.json`; `pred` a COCO results file; `iou_type` "segm" or
/// "bbox"; `iou_thresholds` replaces COCO's 0.50:0.05:0.95.
#[pyfunction]
#[pyo3(signature = (gt, pred, iou_type="segm", iou_thresholds=None))]
fn coco_eval<'py>(
    py: Python<'py>,
    gt: PathBuf,
    pred: PathBuf,
    iou_type: &str,
    iou_thresholds: Option<Vec<f64>>,
) -> PyResult<Bound<'py, PyDict>> {
    let kind = match iou_type {
        "segm" => metrics::IouType::Segm,
        "bbox" => metrics::IouType::Bbox,
        other => {
            return Err(invalid(format!(
                "iou_type {other:?}: expected \"segm\" or \"bbox\""
            )));
        }
    };
    let params = match &iou_thresholds {
        Some(t) => {
            if t.is_empty() || t.iter().any(|x| !(x.is_finite() && *x > 0.0 && *x <= 1.0)) {
                return Err(invalid(format!(
                    "iou_thresholds {t:?}: give one or more IoUs in (0, 1]"
                )));
            }
            metrics::Params::with_thresholds(t)
        }
        None => metrics::Params::default(),
    };
    let gt_path = if gt.is_dir() {
        gt.join("coco.json")
    } else {
        gt
    };
    let stats = py
        .detach(|| -> binpick::seg2d::Result<[f64; 12]> {
            let g = coco::CocoDataset::load(&gt_path)?;
            let r = coco::load_results(&pred)?;
            Ok(metrics::evaluate(&g, &r, kind, &params)?.stats())
        })
        .map_err(to_py)?;
    let d = PyDict::new(py);
    for (k, v) in metrics::STAT_NAMES.iter().zip(stats) {
        d.set_item(k, v)?;
    }
    Ok(d)
}

/// Joins shards (folders `synth(first_frame=...)` or `binpick synth --first-frame` wrote, in
/// any order) into `out`, byte for byte the data set one run over all their frames writes, as
/// `binpick dataset merge`. `move=True` moves the frame folders instead of copying them.
/// Raises `InvalidInput` naming the shard when shards overlap, leave a gap, or differ in
/// settings, meshes or cell. Returns `{"shards", "frames", "annotations"}`.
#[pyfunction]
#[pyo3(signature = (shards, out, r#move=false))]
fn merge_datasets<'py>(
    py: Python<'py>,
    shards: Vec<PathBuf>,
    out: PathBuf,
    r#move: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let transfer = if r#move {
        shard::Transfer::Move
    } else {
        shard::Transfer::Copy
    };
    let sum = py
        .detach(|| shard::merge(&shards, &out, transfer))
        .map_err(to_py)?;
    let d = PyDict::new(py);
    d.set_item("shards", sum.shards)?;
    d.set_item("frames", sum.frames)?;
    d.set_item("annotations", sum.annotations)?;
    Ok(d)
}

/// Joins the reports of frame ranges of `dataset` (dicts from `Pipeline.evaluate(dataset,
/// frames=...)` or `evaluate`, or paths of `eval --report` report.json files) into the report
/// one run over all their frames gives, as `binpick eval merge`. `names` (default: `shard 0`,
/// `shard 1`, ... or the paths) name them in errors.
#[pyfunction]
#[pyo3(signature = (dataset, reports, names=None))]
fn merge_reports<'py>(
    py: Python<'py>,
    dataset: PathBuf,
    reports: Vec<Bound<'py, PyAny>>,
    names: Option<Vec<String>>,
) -> PyResult<Bound<'py, PyAny>> {
    let json = py.import("json")?;
    if let Some(n) = &names
        && n.len() != reports.len()
    {
        return Err(invalid(format!(
            "names: {} names for {} reports",
            n.len(),
            reports.len()
        )));
    }
    let mut texts = Vec::with_capacity(reports.len());
    for (k, r) in reports.iter().enumerate() {
        let (name, text) = if let Ok(p) = r.extract::<PathBuf>() {
            let text = std::fs::read_to_string(&p).map_err(|e| {
                to_py(binpick::synth::SynthError::Io {
                    path: p.clone(),
                    source: e,
                })
            })?;
            (p.display().to_string(), text)
        } else {
            let t: String = json.call_method1("dumps", (r,))?.extract()?;
            (format!("shard {k}"), t)
        };
        let name = names.as_ref().map_or(name, |n| n[k].clone());
        texts.push((name, text));
    }
    let out = py.detach(|| -> PyResult<String> {
        let mut parts = Vec::with_capacity(texts.len());
        for (name, text) in texts {
            let r: binpick::eval::Report = serde_json::from_str(&text).map_err(|e| {
                invalid(format!(
                    "report {name}: not a binpick evaluation report: {e}"
                ))
            })?;
            parts.push((name, r));
        }
        let r = binpick::eval::merge_reports(&dataset, &parts).map_err(to_py)?;
        serde_json::to_string(&r).map_err(|e| invalid(format!("internal: the report as JSON: {e}")))
    })?;
    json.call_method1("loads", (out,))
}

/// `binpick eval` of a cell over a data set: `Pipeline.from_cell(cell).evaluate(dataset,
/// frames)`.
#[pyfunction]
#[pyo3(signature = (cell, dataset, frames=None))]
fn evaluate<'py>(
    py: Python<'py>,
    cell: PathBuf,
    dataset: PathBuf,
    frames: Option<(usize, usize)>,
) -> PyResult<Bound<'py, PyAny>> {
    let json = py.detach(|| -> PyResult<String> {
        let c = binpick::cell::Cell::load(&cell).map_err(to_py)?;
        let p = binpick::pipeline::Pipeline::from_cell(&c).map_err(to_py)?;
        let r = binpick::eval::evaluate(&p, &dataset, frames.map(|(a, b)| a..b), &mut |_, _| {})
            .map_err(to_py)?;
        serde_json::to_string(&r).map_err(|e| invalid(format!("internal: the report as JSON: {e}")))
    })?;
    py.import("json")?.call_method1("loads", (json,))
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(merge_datasets, m)?)?;
    m.add_function(wrap_pyfunction!(merge_reports, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(synth, m)?)?;
    m.add_function(wrap_pyfunction!(polar, m)?)?;
    m.add_function(wrap_pyfunction!(coco_eval, m)?)?;
    Ok(())
}
