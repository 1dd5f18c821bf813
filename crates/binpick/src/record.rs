//! Recordings of picks for the [Rerun](https://rerun.io) viewer (cargo feature `rerun`).
//!
//! [`Recorder::create`] opens an `.rrd` file; [`Recorder::log_pick`] appends one pick, on the
//! `pick` timeline (0, 1, ...), in the camera frame (x right, y down, z forward):
//!
//! | entity | what |
//! |---|---|
//! | `scene` | the frame's cloud, grey by intensity |
//! | `camera` | the cell's pinhole (when the cell has a `[camera]`) |
//! | `camera/image` | the intensity image |
//! | `camera/image/instances` | the segmenter's instances, labelled with score and outcome |
//! | `tries/<id>/crop` | each tried instance's crop after the filters |
//! | `tries/<id>/model` | the model as that try's best registration posed it |
//! | `tries/<id>/grasps/feasible`, `.../rejected` | every grasp candidate, as its approach (green, or red labelled with the failed checks) |
//! | `pick/grasp` | the chosen grasp's tool frame (x, y, z = approach arrows), and `pick/motion` its pre-grasp, grasp, retreat path |
//! | `stages` | milliseconds per stage and the total, one series each |
//! | `summary` | the status, the pick and every attempt, as text |
//!
//! Open it with `rerun out.rrd` (`pip install rerun-sdk==0.36.3`, the SDK version this crate
//! writes).

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use binpick_cloud::Point;
use nalgebra::{Isometry3, Vector3};
use re_sdk::RecordingStream;
use re_sdk_types::archetypes as ar;
use re_sdk_types::datatypes::{ChannelDatatype, ImageFormat, Rgba32};

use crate::pipeline::{Frame, PickResult, Pipeline, PipelineError, Trace};

/// The Rerun SDK version the recordings are written with: open them with the viewer of this
/// version (`pip install rerun-sdk==RERUN_VERSION`).
pub const RERUN_VERSION: &str = "0.36.3";

type Result<T> = std::result::Result<T, PipelineError>;

/// An `.rrd` file that picks are appended to. Safe to share between threads: picks are logged
/// one at a time, each under its own `pick` index.
pub struct Recorder {
    stream: RecordingStream,
    path: PathBuf,
    picks: Mutex<i64>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.path)
            .finish()
    }
}

impl Recorder {
    /// Creates (or truncates) `path` and writes the recording's header.
    pub fn create(path: impl AsRef<Path>) -> Result<Recorder> {
        let path = path.as_ref().to_path_buf();
        let err = |msg: String| PipelineError::Recording {
            path: path.clone(),
            msg,
        };
        let stream = re_sdk::RecordingStreamBuilder::new("binpick")
            .with_default_blueprint(layout())
            .save(&path)
            .map_err(|e| err(e.to_string()))?;
        let names: Vec<String> = STAGES
            .iter()
            .chain(["total"].iter())
            .map(|s| s.to_string())
            .collect();
        let statics = || -> re_sdk::RecordingStreamResult<()> {
            stream.log_static("/", &ar::ViewCoordinates::RDF())?;
            stream.log_static("stages", &ar::SeriesLines::new().with_names(names.clone()))?;
            stream.log_static("stages", &ar::SeriesPoints::new().with_names(names.clone()))?;
            Ok(())
        };
        statics().map_err(|e| err(e.to_string()))?;
        Ok(Recorder {
            stream,
            path,
            picks: Mutex::new(0),
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one pick: the frame it was made on, its result and its trace
    /// ([`Pipeline::pick_traced`]). Returns the pick's index on the `pick` timeline.
    pub fn log_pick(
        &self,
        pipeline: &Pipeline,
        frame: &Frame,
        result: &PickResult,
        trace: &Trace,
    ) -> Result<i64> {
        // One pick at a time, so that a pick's entities all carry its index.
        let mut n = self.picks.lock().unwrap_or_else(|p| p.into_inner());
        let index = *n;
        self.stream.set_time_sequence("pick", index);
        self.log_all(pipeline, frame, result, trace)
            .map_err(|e| PipelineError::Recording {
                path: self.path.clone(),
                msg: e.to_string(),
            })?;
        *n += 1;
        Ok(index)
    }

    /// Writes everything logged so far to the file.
    pub fn flush(&self) -> Result<()> {
        self.stream
            .flush_blocking()
            .map_err(|e| PipelineError::Recording {
                path: self.path.clone(),
                msg: e.to_string(),
            })
    }

    fn log_all(
        &self,
        pipeline: &Pipeline,
        frame: &Frame,
        result: &PickResult,
        trace: &Trace,
    ) -> re_sdk::RecordingStreamResult<()> {
        let rec = &self.stream;
        let (w, h) = (frame.cloud.width(), frame.cloud.height());
        // The scene, grey by intensity.
        let grey = grey_bytes(&frame.intensity.data);
        let (mut pts, mut cols) = (Vec::new(), Vec::new());
        for (i, p) in frame.cloud.cloud().points.iter().enumerate() {
            if p.coords.iter().all(|v| v.is_finite()) {
                pts.push(xyz(p));
                let g = grey.get(i).copied().unwrap_or(128);
                cols.push([g, g, g]);
            }
        }
        rec.log(
            "scene",
            &ar::Points3D::new(pts)
                .with_colors(cols)
                .with_radii([0.0008f32]),
        )?;
        // The camera and what it saw.
        if let Some(c) = pipeline.cell.file.camera {
            rec.log(
                "camera",
                &ar::Pinhole::from_focal_length_and_resolution(
                    [c.fx as f32, c.fy as f32],
                    [c.width as f32, c.height as f32],
                )
                .with_principal_point([c.cx as f32, c.cy as f32]),
            )?;
        }
        rec.log(
            "camera/image",
            &ar::Image::from_l8(grey, [w as u32, h as u32]),
        )?;
        let mut ids = vec![0u16; w * h];
        // Segmenters list the best first: where masks overlap, the better keeps the pixel.
        for (k, d) in result.detections.iter().enumerate().rev() {
            for (px, _) in d.mask.iter().enumerate().filter(|(_, m)| **m) {
                if let Some(v) = ids.get_mut(px) {
                    *v = (k + 1).min(u16::MAX as usize) as u16;
                }
            }
        }
        let picked_id = result.picked.as_ref().map(|p| p.instance_id);
        let background = (
            0u16,
            "background".to_string(),
            Rgba32::from_unmultiplied_rgba(0, 0, 0, 0),
        );
        let classes: Vec<(u16, String, Rgba32)> = std::iter::once(background)
            .chain(result.detections.iter().enumerate().map(|(k, d)| {
                let id = k as u32 + 1;
                let outcome = result
                    .attempts
                    .iter()
                    .find(|a| a.instance_id == id)
                    .map_or("not tried".to_string(), |a| a.outcome.to_string());
                let colour = if Some(id) == picked_id {
                    Rgba32::from_rgb(255, 160, 0)
                } else {
                    palette(k)
                };
                (
                    id.min(u16::MAX as u32) as u16,
                    format!("instance {id} (score {:.2}): {outcome}", d.score),
                    colour,
                )
            }))
            .collect();
        rec.log(
            "camera/image/instances",
            &ar::AnnotationContext::new(
                classes
                    .iter()
                    .map(|(id, label, c)| (*id, label.as_str(), *c)),
            ),
        )?;
        let bytes: Vec<u8> = ids.iter().flat_map(|v| v.to_le_bytes()).collect();
        rec.log(
            "camera/image/instances",
            &ar::SegmentationImage::new(
                bytes,
                ImageFormat::segmentation([w as u32, h as u32], ChannelDatatype::U16),
            )
            .with_opacity(0.5),
        )?;
        // Each try: crop, aligned model, grasp candidates. Entities of earlier picks' tries
        // are cleared, so that the viewer shows this pick's alone.
        rec.log("tries", &ar::Clear::recursive())?;
        rec.log("pick", &ar::Clear::recursive())?;
        let d = pipeline.cell.file.checks.approach_distance.max(0.02);
        for t in &trace.tries {
            let base = format!("tries/{}", t.instance_id);
            let chosen = Some(t.instance_id) == picked_id;
            let crop_colour = if chosen {
                [255u8, 160, 0]
            } else {
                [120, 120, 200]
            };
            rec.log(
                format!("{base}/crop"),
                &ar::Points3D::new(t.crop.iter().map(xyz))
                    .with_colors([crop_colour])
                    .with_radii([0.0012f32]),
            )?;
            if let Some(a) = &t.aligned {
                rec.log(
                    format!("{base}/model"),
                    &ar::Points3D::new(a.points.iter().map(xyz))
                        .with_colors([[40u8, 200, 255]])
                        .with_radii([0.001f32])
                        .with_labels([a.model.as_str()])
                        .with_show_labels(false),
                )?;
            }
            for feasible in [true, false] {
                let cands: Vec<_> = t
                    .candidates
                    .iter()
                    .filter(|c| c.feasible == feasible)
                    .collect();
                if cands.is_empty() {
                    continue;
                }
                let (origins, vectors): (Vec<[f32; 3]>, Vec<[f32; 3]>) = cands
                    .iter()
                    .map(|c| {
                        let z = c.pose.rotation * Vector3::z() * d;
                        let g = c.pose.translation.vector;
                        (to_f32(g - z), to_f32(z))
                    })
                    .unzip();
                let labels: Vec<String> = cands
                    .iter()
                    .map(|c| {
                        if feasible {
                            format!("{} (cost {:.3})", c.name, c.cost)
                        } else {
                            let why: Vec<String> =
                                c.reasons.iter().map(|r| r.to_string()).collect();
                            format!("{}: {}", c.name, why.join("; "))
                        }
                    })
                    .collect();
                let (path, colour) = if feasible {
                    ("feasible", [40u8, 220, 60])
                } else {
                    ("rejected", [230u8, 40, 40])
                };
                rec.log(
                    format!("{base}/grasps/{path}"),
                    &ar::Arrows3D::from_vectors(vectors)
                        .with_origins(origins)
                        .with_colors([colour])
                        .with_radii([0.0008f32])
                        .with_labels(labels)
                        .with_show_labels(false),
                )?;
            }
        }
        // The chosen grasp's tool frame and its motion.
        let chosen = result.picked.as_ref().and_then(|p| {
            trace
                .of(p.instance_id)?
                .candidates
                .iter()
                .find(|c| c.name == p.grasp.name)
        });
        if let Some(c) = chosen {
            // The tool frame as three arrows (x red, y green, z = approach blue).
            let o = to_f32(c.pose.translation.vector);
            let axes: Vec<[f32; 3]> = [Vector3::x(), Vector3::y(), Vector3::z()]
                .iter()
                .map(|a| to_f32(c.pose.rotation * a * 0.04))
                .collect();
            rec.log(
                "pick/grasp",
                &ar::Arrows3D::from_vectors(axes)
                    .with_origins([o; 3])
                    .with_colors([[255u8, 60, 60], [60, 255, 60], [80, 120, 255]])
                    .with_radii([0.0015f32]),
            )?;
            let along = |s: f64| to_f32(along_approach(&c.pose, s));
            rec.log(
                "pick/motion",
                &ar::LineStrips3D::new([[along(-d), along(0.0), along(-d)]])
                    .with_colors([[255u8, 255, 255]])
                    .with_labels([format!("{}: pre-grasp, grasp, retreat", c.name)]),
            )?;
        }
        // Timings (one series per stage, and the total) and a summary.
        let ms: Vec<f64> = STAGES
            .iter()
            .map(|s| result.stages_ms.get(s))
            .chain([result.compute_ms])
            .collect();
        rec.log("stages", &ar::Scalars::new(ms))?;
        rec.log("summary", &ar::TextDocument::from_markdown(summary(result)))?;
        Ok(())
    }
}

/// The stages a pick times, in pipeline order ([`PickResult::stages_ms`]).
const STAGES: [&str; 6] = ["segment", "choose", "crop", "filter", "pose", "grasp"];

/// The viewer's layout: the 3D scene beside the image with its instances, the stage timings and
/// the summary.
fn layout() -> re_sdk::blueprint::Blueprint {
    use re_sdk::blueprint::{
        Blueprint, BlueprintPanel, Horizontal, SelectionPanel, Spatial2DView, Spatial3DView, Tabs,
        TextDocumentView, TimePanel, TimeSeriesView, Vertical,
    };
    use re_sdk_types::blueprint::components::PanelState;
    let right = Vertical::new([
        Spatial2DView::new("image and instances")
            .with_origin("/camera/image")
            .into(),
        Tabs::new([
            TextDocumentView::new("summary")
                .with_origin("/summary")
                .into(),
            TimeSeriesView::new("stage ms")
                .with_origin("/stages")
                .into(),
        ])
        .into(),
    ]);
    // The camera's frustum left out, so that the views frame the bin and the tries.
    let left = Vertical::new([
        Spatial3DView::new("scene (camera frame)")
            .with_origin("/")
            .with_contents(["/scene", "/tries/**", "/pick/**"])
            .into(),
        Spatial3DView::new("tries: crop, aligned model, grasp candidates")
            .with_origin("/tries")
            .with_contents(["/tries/**", "/pick/**"])
            .into(),
    ]);
    Blueprint::new(Horizontal::new([left.into(), right.into()]).with_column_shares([3.0, 2.0]))
        .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
        .with_time_panel(
            TimePanel::new()
                .with_state(PanelState::Collapsed)
                .with_timeline("pick"),
        )
}

/// The tool frame's origin moved `s` metres along its approach axis (z).
fn along_approach(pose: &Isometry3<f64>, s: f64) -> Vector3<f64> {
    pose.translation.vector + pose.rotation * Vector3::z() * s
}

fn xyz(p: &Point) -> [f32; 3] {
    [p.x, p.y, p.z]
}

fn to_f32(v: Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// Intensity as 8-bit grey: frames hold 0-255 (16-bit PNGs are read /257); an image whose
/// values all lie in [0, 1] is scaled up.
fn grey_bytes(data: &[f32]) -> Vec<u8> {
    let max = data
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0f32, f32::max);
    let scale = if max > 1.0 { 1.0 } else { 255.0 };
    data.iter()
        .map(|v| {
            if v.is_finite() {
                (v * scale).round().clamp(0.0, 255.0) as u8
            } else {
                0
            }
        })
        .collect()
}

fn palette(k: usize) -> Rgba32 {
    const P: [[u8; 3]; 8] = [
        [31, 119, 180],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [127, 127, 127],
        [23, 190, 207],
    ];
    let [r, g, b] = P[k % P.len()];
    Rgba32::from_rgb(r, g, b)
}

fn summary(r: &PickResult) -> String {
    let mut s = format!("# {}\n\n", r.status);
    if let Some(p) = &r.picked {
        s.push_str(&format!(
            "Instance {} ({}), fitness {:.3}, RMSE {:.1} mm; grasp `{}`, cost {:.3}.\n\n",
            p.instance_id,
            p.model,
            p.fitness,
            1000.0 * p.inlier_rmse,
            p.grasp.name,
            p.grasp.cost
        ));
    }
    s.push_str("| instance | depth (m) | outcome |\n|---|---|---|\n");
    for a in &r.attempts {
        s.push_str(&format!(
            "| {} | {:.3} | {} |\n",
            a.instance_id, a.depth, a.outcome
        ));
    }
    s.push_str("\n| stage | ms |\n|---|---|\n");
    for stage in STAGES {
        s.push_str(&format!("| {stage} | {:.1} |\n", r.stages_ms.get(stage)));
    }
    s.push_str(&format!("| total | {:.1} |\n", r.compute_ms));
    s
}
