//! The whole pick: segment, choose the closest instance, crop, filter, register, verify, plan
//! grasps. This module only orchestrates; each step lives in its crate:
//!
//! | step | where |
//! |---|---|
//! | bin pass-through | [`binpick_grasp::Cell::bin_passthrough`] |
//! | segmenter plugins | [`binpick_seg2d::segment::SegmenterConfig`] |
//! | closeness ranking | [`binpick_cloud::instance::DepthRule`] |
//! | crop, SOR | [`binpick_cloud::instance::crop_instance`], [`binpick_cloud::filter`] |
//! | registration | [`binpick_pose::register`] |
//! | visibility score, half turns | [`binpick_pose::verify`] |
//! | grasp checks and cost | [`binpick_grasp::Planner`] |
//!
//! The files here: [`settings`] (the cell's `[pipeline]` table), [`frame`] (one frame's files),
//! [`models`] (the models' features, built once), [`attempt`] (one instance tried) and
//! [`result`] (what a pick returns).
//!
//! [`Pipeline::from_cell`] reads the models' meshes and precomputes their features once;
//! [`Pipeline::pick`] then turns one [`Frame`] into a [`PickResult`]. The closest instances are
//! tried nearest first (up to `max_attempts`): one whose pose scores `accept_pose_score` or more
//! against what the camera sees ([`binpick_pose::verify::visibility_score`]) and has a feasible
//! grasp is picked at once; otherwise the best-scoring feasible one of those tried (with PPF, a
//! quick pass over them by their PPF hypotheses alone comes first). When none of
//! them can be picked, the next ones are tried in turn (up to `fallback_attempts`) and the first
//! that can be is. An instance fails on too few points, a pose scoring below `min_pose_score`,
//! or no feasible grasp. An empty bin is a result ([`Status::NoInstances`]), not an error.

use std::path::{Path, PathBuf};
use std::time::Instant;

use binpick_cloud::camera::CameraIntrinsics;
use binpick_cloud::instance::{InstanceDepth, InstanceImage, instance_depths_by, rank_by_depth};
use binpick_grasp::Cell;
use binpick_pose::timing::{StageTimes, ms_since};
use binpick_seg2d::segment::{self, Segmenter, SegmenterConfig};

use attempt::Search;

pub mod attempt;
pub mod frame;
pub mod models;
pub mod result;
pub mod settings;
pub mod trace;

pub use attempt::{Attempt, Outcome};
pub use frame::{Frame, load_polar, segment_frame};
pub use models::PreparedModel;
pub use result::{Detection, GraspOut, PickResult, Picked, Status, aligned_cloud};
pub use settings::{PipelineSettings, PoseMethod, RankBy};
pub use trace::{Aligned, Trace, TracedTry};

/// What can go wrong building or running the pipeline.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The cell's `[pipeline]` table is wrong.
    #[error("{path}: [pipeline]: {msg}")]
    Settings {
        /// The cell file.
        path: String,
        /// What is wrong.
        msg: String,
    },
    /// A frame's files are missing or do not fit together.
    #[error("frame {}: {msg}", dir.display())]
    Frame {
        /// The frame folder.
        dir: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// A frame built in memory ([`Frame::new`]) whose parts do not fit together.
    #[error("frame: {msg}")]
    BadFrame {
        /// What is wrong.
        msg: String,
    },
    /// An evaluation report cannot be merged with the others.
    #[error("report {name}: {msg}")]
    Report {
        /// The report (its file, or its place in the list).
        name: String,
        /// What is wrong (and, where another report is involved, which).
        msg: String,
    },
    /// From the cloud crate.
    #[error(transparent)]
    Cloud(#[from] binpick_cloud::CloudError),
    /// From the pose crate.
    #[error(transparent)]
    Pose(#[from] binpick_pose::PoseError),
    /// From the grasp crate.
    #[error(transparent)]
    Grasp(#[from] binpick_grasp::GraspError),
    /// From seg2d.
    #[error(transparent)]
    Seg2d(#[from] binpick_seg2d::Seg2dError),
    /// From the image crate (image files).
    #[error(transparent)]
    Image(#[from] binpick_image::ImageError),
    /// A recording (`binpick::record`, feature `rerun`) could not be written.
    #[error("recording {}: {msg}", path.display())]
    Recording {
        /// The `.rrd` file.
        path: PathBuf,
        /// What went wrong.
        msg: String,
    },
}

type Result<T> = std::result::Result<T, PipelineError>;

/// The pipeline, built once per cell.
#[derive(Debug)]
pub struct Pipeline {
    /// The cell.
    pub cell: Cell,
    /// Its settings (paths resolved against the cell's folder).
    pub settings: PipelineSettings,
    /// The models.
    pub models: Vec<PreparedModel>,
    /// Every plugin but `masks` (which reads each frame's own ids) is built once.
    shared: Option<Box<dyn Segmenter>>,
}

impl Pipeline {
    /// The pipeline of a cell with the settings of its `[pipeline]` table.
    pub fn from_cell(cell: &crate::cell::Cell) -> Result<Pipeline> {
        Pipeline::new(&cell.grasp, cell.pipeline.clone())
    }

    /// The pipeline of a cell's grasp tables with `settings`: reads the models' meshes (relative to the cell
    /// file), precomputes their features and builds the segmenter (a network's weights are
    /// relative to the cell file too).
    pub fn new(cell: &Cell, mut settings: PipelineSettings) -> Result<Pipeline> {
        let dir = Path::new(&cell.path).parent().unwrap_or(Path::new("."));
        if let SegmenterConfig::MaskRcnn { weights } = &mut settings.segmenter {
            *weights = dir.join(&*weights);
        }
        // Build the segmenter now (or check its settings), not at the first frame.
        let shared = match &settings.segmenter {
            SegmenterConfig::Masks { .. } => None,
            other => Some(other.build()?),
        };
        let models = cell
            .file
            .models
            .iter()
            .map(|(name, entry)| {
                let given = cell.symmetries.get(name).map(Vec::as_slice);
                PreparedModel::prepare(name, entry, given, dir, &settings, &cell.path)
            })
            .collect::<Result<Vec<_>>>()?;
        if models.is_empty() {
            return Err(PipelineError::Settings {
                path: cell.path.clone(),
                msg: "the cell has no models".into(),
            });
        }
        Ok(Pipeline {
            cell: cell.clone(),
            settings,
            models,
            shared,
        })
    }

    fn segment(&self, frame: &Frame) -> Result<Vec<segment::Instance>> {
        if let Some(s) = &self.shared {
            return segment_frame(&self.cell, s.as_ref(), frame);
        }
        if let Some(ids) = &frame.instances {
            let own = segment::IdImage::new(ids.clone(), 1)?;
            return segment_frame(&self.cell, &own, frame);
        }
        let own = SegmenterConfig::Masks {
            ids: frame.ids.clone(),
            class: 1,
        }
        .build()?;
        segment_frame(&self.cell, own.as_ref(), frame)
    }

    /// One frame to one pick.
    pub fn pick(&self, frame: &Frame) -> Result<PickResult> {
        self.pick_inner(frame, None)
    }

    /// [`Pipeline::pick`], also filling `trace` (cleared first) with each tried instance's crop,
    /// aligned model and grasp candidates. The result is the same as `pick`'s.
    pub fn pick_traced(&self, frame: &Frame, trace: &mut Trace) -> Result<PickResult> {
        trace.tries.clear();
        self.pick_inner(frame, Some(trace))
    }

    fn pick_inner(&self, frame: &Frame, mut trace: Option<&mut Trace>) -> Result<PickResult> {
        let t0 = Instant::now();
        let s = &self.settings;
        let mut stages = StageTimes::zeroed(&["crop", "filter", "pose", "grasp"]);
        let (w, h) = (frame.cloud.width(), frame.cloud.height());
        if let Some(c) = self
            .cell
            .file
            .camera
            .filter(|c| (c.width, c.height) != (w, h))
        {
            return Err(PipelineError::Frame {
                dir: PathBuf::from("<frame>"),
                msg: format!(
                    "is {w}x{h} but the cell's camera is {}x{}",
                    c.width, c.height
                ),
            });
        }
        let t = Instant::now();
        let mut inst = self.segment(frame)?;
        inst.retain(|i| i.score >= s.min_score);
        stages.add_since("segment", t);
        // Choose: rank by closeness. Segmenters list the best first: where masks overlap, the
        // better instance keeps the pixel.
        let t = Instant::now();
        let masks: Vec<&[bool]> = inst.iter().map(|i| i.mask.bits.as_slice()).collect();
        let ids = InstanceImage::from_masks(w, h, &masks)?;
        let ranked = rank_by_depth(instance_depths_by(&frame.cloud, &ids, &s.depth_rule())?);
        stages.add_since("choose", t);
        // Poses are scored against what the camera sees: the cell's camera, else the pinhole
        // the organized cloud itself was taken with (none for a cloud from elsewhere).
        let camera = self
            .cell
            .file
            .camera
            .or_else(|| CameraIntrinsics::fit_organized(&frame.cloud, 0.5));
        let mut attempts = Vec::new();
        let mut picked: Option<Picked> = None;
        let first = s.max_attempts.min(ranked.len());
        // What the quick pass's PPF stage found on each crop, for the full search to resume from.
        let mut memos: std::collections::HashMap<u32, attempt::PpfMemo> =
            std::collections::HashMap::new();
        let mut try_one = |cand: &InstanceDepth,
                           search: Search,
                           log: &mut Vec<Attempt>,
                           traced: &mut Option<TracedTry>| {
            self.attempt(
                frame,
                camera.as_ref(),
                &ids,
                cand,
                search,
                memos.entry(cand.id).or_default(),
                &mut stages,
                log,
                traced,
            )
        };
        // A quick pass first: the closest `max_attempts`, each by its PPF hypotheses only (no
        // FPFH and RANSAC, no half turns). The first verified one is picked; when none is, its
        // tries are set aside and the full search below runs. (With one instance to try, the
        // quick pass would only repeat the start of its full search.)
        if s.method == PoseMethod::Ppf && first > 1 {
            let (mut quick, mut quick_traces) = (Vec::new(), Vec::new());
            for cand in ranked.iter().take(first) {
                let mut traced = trace.is_some().then(|| TracedTry::new(cand.id));
                let tried = try_one(cand, Search::Quick, &mut quick, &mut traced);
                quick_traces.extend(traced);
                let p = tried?.filter(|p| {
                    attempt::verified(&p.score, s.accept_pose_score, self.settings.max_out_of_view)
                });
                if p.is_some() {
                    if let Some(tr) = trace.as_deref_mut() {
                        tr.tries.append(&mut quick_traces);
                    }
                    attempts = quick;
                    picked = p;
                    break;
                }
            }
        }
        // The closest `max_attempts` compete; when none can be picked, the next ones are
        // tried in turn (up to `fallback_attempts`) and the first that can is.
        let todo = if picked.is_some() {
            0
        } else {
            s.max_attempts.saturating_add(s.fallback_attempts)
        };
        for (k, cand) in ranked.iter().take(todo).enumerate() {
            if k >= first && picked.is_some() {
                break;
            }
            let mut traced = trace.is_some().then(|| TracedTry::new(cand.id));
            let tried = try_one(cand, Search::Full, &mut attempts, &mut traced);
            if let (Some(t), Some(tr)) = (traced, trace.as_deref_mut()) {
                tr.tries.push(t);
            }
            let Some(p) = tried? else {
                continue;
            };
            let done =
                attempt::verified(&p.score, s.accept_pose_score, self.settings.max_out_of_view);
            if picked.as_ref().is_none_or(|c| {
                attempt::better(
                    &p.score,
                    &c.score,
                    s.accept_pose_score,
                    self.settings.max_out_of_view,
                )
            }) {
                picked = Some(p);
            }
            if done {
                break;
            }
        }
        if let Some(c) = &picked {
            for a in attempts
                .iter_mut()
                .filter(|a| a.instance_id == c.instance_id)
            {
                if let Outcome::Registered { score, fitness } = a.outcome {
                    a.outcome = Outcome::Picked { score, fitness };
                }
            }
        }
        let status = match (&picked, inst.is_empty()) {
            (Some(_), _) => Status::Picked,
            (None, true) => Status::NoInstances,
            (None, false) => Status::NothingGraspable,
        };
        Ok(PickResult {
            picked,
            detections: inst
                .into_iter()
                .map(|i| Detection {
                    mask: i.mask.bits,
                    score: i.score,
                })
                .collect(),
            attempts,
            stages_ms: stages,
            compute_ms: ms_since(t0),
            status,
        })
    }
}
