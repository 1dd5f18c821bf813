//! The whole pick: segment, choose the closest instance, crop, filter, register, plan grasps.
//!
//! [`Pipeline::from_cell`] reads the models' meshes and precomputes their features once;
//! [`Pipeline::pick`] then turns one [`Frame`] into a [`PickResult`]. The closest instances are
//! tried nearest first (up to `max_attempts`): one that registers with fitness `accept_fitness`
//! or more and has a feasible grasp is picked at once; otherwise the best-registered feasible one
//! of those tried. An instance fails on too few points, a fitness below `min_fitness` or no
//! feasible grasp. An empty bin is a result (`instance_id: None`), not an error.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use binpick_cloud::filter::{StatisticalOutlier, statistical_outlier};
use binpick_cloud::instance::{
    ClosestInstance, InstanceImage, crop_instance, instance_depths, rank_by_depth,
};
use binpick_cloud::io::mesh::{MeshOptions, TriMesh};
use binpick_cloud::sample::{MeshSampling, SampleMethod, sample_mesh};
use binpick_cloud::{OrganizedCloud, Point, PointCloud};
use binpick_grasp::{Candidate, Cell, Planner, non_maximum_suppression, target_mask};
use binpick_pose::model::{Model, ModelParams};
use binpick_pose::register::icp::IcpMethod;
use binpick_pose::register::pipeline::{RegisterParams, register_model};
use binpick_pose::se3::to_rows as rows;
use binpick_seg2d::image::{Image, read_png};
use binpick_seg2d::polar::Channels;
use binpick_seg2d::segment::{self, PluginConfig, Segmenter};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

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
}

type Result<T> = std::result::Result<T, PipelineError>;

/// The `[pipeline]` table of a cell (all optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineSettings {
    /// The segmenter plugin (`depth`, `masks` to read each frame's `instances.png`, or
    /// `mask-rcnn` with `weights`).
    pub segmenter: String,
    /// `mask-rcnn`: the weights file, relative to the cell file (needs the `torch` feature).
    pub weights: Option<PathBuf>,
    /// Registration voxel, metres; 0 picks the model's diameter / 40. A registration below
    /// `min_fitness` is retried at 0.6 x the voxel.
    pub voxel: f32,
    /// RANSAC seed.
    pub seed: u64,
    /// Registrations below this fitness are rejected (the next instance is tried).
    pub min_fitness: f64,
    /// The closest instances tried, nearest first. The first whose registration reaches
    /// `accept_fitness` with a feasible grasp is picked at once; otherwise the best fitness
    /// among those that registered with a feasible grasp.
    pub max_attempts: usize,
    /// See `max_attempts`.
    pub accept_fitness: f64,
    /// A pose is rejected when more than this fraction of the posed model's points that fall
    /// inside the image lie in front of the surface the camera sees there (free space).
    pub max_violation: f64,
    /// Crops with fewer points are skipped.
    pub min_points: usize,
    /// Statistical outlier removal on the crop: neighbours (0 = off).
    pub sor_k: usize,
    /// ... and the standard-deviation multiplier.
    pub sor_std: f32,
    /// How instances are ranked by closeness: `window` (the mean depth of a window at the box
    /// centre, paper 2) or `mean` (the mean depth of all the instance's pixels; the default:
    /// a window at the centre of a fragment or a hollow part measures little of the object).
    pub rank_by: String,
    /// Half-size of the `window` ranking's window (paper 2: 8).
    pub window_radius: usize,
    /// Points sampled from each model's mesh.
    pub model_points: usize,
    /// Alternatives listed besides the chosen grasp.
    pub alternatives: usize,
    /// Instances scored below this are not picked from (the network segmenters score each
    /// detection; `depth` and `masks` give 1).
    pub min_score: f32,
}

impl Default for PipelineSettings {
    fn default() -> Self {
        PipelineSettings {
            segmenter: "depth".into(),
            weights: None,
            voxel: 0.0,
            seed: 1,
            min_fitness: 0.3,
            max_attempts: 3,
            accept_fitness: 0.9,
            max_violation: 0.05,
            min_points: 60,
            sor_k: 20,
            sor_std: 2.0,
            rank_by: "mean".into(),
            window_radius: 8,
            model_points: 20_000,
            alternatives: 4,
            min_score: 0.5,
        }
    }
}

/// One frame: the intensity image and the organized cloud, of the same size.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Intensity (or the mean of I0..I135).
    pub intensity: Image,
    /// The scanner's organized cloud, camera frame.
    pub cloud: OrganizedCloud,
    /// `instances.png` when the folder has one (the `masks` segmenter reads it).
    pub ids: Option<PathBuf>,
    /// `i0.png`, `i45.png`, `i90.png`, `i135.png` when the folder has them (the polarized
    /// networks need them).
    pub polar: Option<Channels>,
}

/// The polarizer channels of a frame folder (`i0.png .. i135.png`), when it has all four.
pub fn load_polar(dir: &Path) -> Result<Option<Channels>> {
    let f = |a: u32| dir.join(format!("i{a}.png"));
    if ![0, 45, 90, 135].iter().all(|&a| f(a).exists()) {
        return Ok(None);
    }
    let r = |a: u32| -> Result<Image> { Ok(read_png(f(a))?.image) };
    Ok(Some(Channels {
        i0: r(0)?,
        i45: r(45)?,
        i90: r(90)?,
        i135: r(135)?,
    }))
}

impl Frame {
    /// Reads `intensity.png` and `cloud.pcd` from a frame folder (the layout `binpick synth`
    /// writes).
    pub fn load(dir: impl AsRef<Path>) -> Result<Frame> {
        let dir = dir.as_ref();
        let bad = |msg: String| PipelineError::Frame {
            dir: dir.to_path_buf(),
            msg,
        };
        let ip = dir.join("intensity.png");
        if !ip.exists() {
            return Err(bad("has no intensity.png".into()));
        }
        let intensity = read_png(&ip)?.image;
        let cp = dir.join("cloud.pcd");
        if !cp.exists() {
            return Err(bad("has no cloud.pcd".into()));
        }
        let loaded = binpick_cloud::io::read_cloud(&cp)?;
        if !loaded.is_organized() {
            return Err(bad("cloud.pcd is not organized (width x height)".into()));
        }
        let cloud = loaded.into_organized()?;
        if (cloud.width(), cloud.height()) != (intensity.width, intensity.height) {
            return Err(bad(format!(
                "intensity.png is {}x{} but cloud.pcd is {}x{}",
                intensity.width,
                intensity.height,
                cloud.width(),
                cloud.height()
            )));
        }
        let ids = dir.join("instances.png");
        let polar = load_polar(dir)?;
        if let Some(p) = &polar
            && (p.i0.width, p.i0.height) != (intensity.width, intensity.height)
        {
            return Err(bad(format!(
                "i0.png is {}x{} but intensity.png is {}x{}",
                p.i0.width, p.i0.height, intensity.width, intensity.height
            )));
        }
        Ok(Frame {
            intensity,
            cloud,
            ids: ids.exists().then_some(ids),
            polar,
        })
    }

    /// The cloud's finite points (the scanner's readings, NaNs dropped).
    pub fn finite_points(&self) -> Vec<Point> {
        self.cloud
            .cloud()
            .points
            .iter()
            .copied()
            .filter(binpick_cloud::is_finite)
            .collect()
    }
}

/// A model ready to register.
#[derive(Debug, Clone)]
pub struct PreparedModel {
    /// Its name in the cell.
    pub name: String,
    /// Features, precomputed.
    pub model: Model,
    /// Points sampled from the mesh (model frame), to tell the target's scene points.
    pub points: Vec<Point>,
    /// Bounding-box diagonal, metres.
    pub diameter: f64,
    /// The registration voxel used.
    pub voxel: f32,
    /// The same model at 0.6 x the voxel, tried when the first registration is poor (small or
    /// featureless crops).
    pub fine: Model,
}

/// Why an instance was not picked.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Attempt {
    /// The instance (1-based, in segmenter order).
    pub instance_id: u32,
    /// Mean depth of its centre window, metres.
    pub depth: f32,
    /// What happened.
    pub outcome: String,
}

/// The pick.
#[derive(Debug, Clone, Serialize)]
pub struct PickResult {
    /// The chosen instance, `None` when nothing can be picked.
    pub instance_id: Option<u32>,
    /// Its model.
    pub model: Option<String>,
    /// Model to camera (row-major 4x4).
    pub pose: Option<[[f64; 4]; 4]>,
    /// Registration fitness and RMSE.
    pub fitness: Option<f64>,
    /// ... RMSE, metres.
    pub inlier_rmse: Option<f64>,
    /// The chosen grasp.
    pub grasp: Option<GraspOut>,
    /// The next best (feasible first), after suppression.
    pub alternatives: Vec<GraspOut>,
    /// Instances found.
    pub instances: usize,
    /// Every instance tried, in order.
    pub attempts: Vec<Attempt>,
    /// Milliseconds per stage.
    pub stages_ms: BTreeMap<String, f64>,
    /// Total milliseconds of library work.
    pub compute_ms: f64,
    /// "picked" or why nothing was.
    pub status: String,
    /// The instances' masks (not serialised).
    #[serde(skip)]
    pub masks: Vec<Vec<bool>>,
    /// The instances' scores, in the order of `masks` (not serialised).
    #[serde(skip)]
    pub scores: Vec<f32>,
    /// The pose as an isometry (not serialised).
    #[serde(skip)]
    pub transform: Option<Isometry3<f64>>,
}

/// A grasp in the result.
#[derive(Debug, Clone, Serialize)]
pub struct GraspOut {
    /// Its name.
    pub name: String,
    /// Tool frame in the camera frame, row-major 4x4.
    pub pose: [[f64; 4]; 4],
    /// Weighted cost.
    pub cost: f64,
    /// The cost's terms.
    pub terms: binpick_grasp::Terms,
    /// Feasible?
    pub feasible: bool,
    /// Failed checks.
    pub reasons: Vec<String>,
}

impl From<&Candidate> for GraspOut {
    fn from(c: &Candidate) -> GraspOut {
        GraspOut {
            name: c.name.clone(),
            pose: rows(&c.pose),
            cost: c.cost,
            terms: c.terms,
            feasible: c.feasible,
            reasons: c.reasons.clone(),
        }
    }
}

/// The pipeline, built once per cell.
#[derive(Debug)]
pub struct Pipeline {
    /// The cell.
    pub cell: Cell,
    /// Its settings.
    pub settings: PipelineSettings,
    /// The models.
    pub models: Vec<PreparedModel>,
    segmenter_name: String,
    /// Every plugin but `masks` (which reads each frame's own ids) is built once.
    shared: Option<Box<dyn Segmenter>>,
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

impl Pipeline {
    /// Reads the models' meshes (relative to the cell file) and precomputes their features.
    pub fn from_cell(cell: &Cell) -> Result<Pipeline> {
        let settings: PipelineSettings = match &cell.file.pipeline {
            None => PipelineSettings::default(),
            Some(t) => toml::Value::Table(t.clone())
                .try_into()
                .map_err(|e: toml::de::Error| PipelineError::Settings {
                    path: cell.path.clone(),
                    msg: e.to_string(),
                })?,
        };
        let bad = |msg: String| PipelineError::Settings {
            path: cell.path.clone(),
            msg,
        };
        if settings.max_attempts == 0 || !(0.0..=1.0).contains(&settings.min_fitness) {
            return Err(bad(format!(
                "max_attempts {} must be at least 1 and min_fitness {} in [0, 1]",
                settings.max_attempts, settings.min_fitness
            )));
        }
        if !matches!(settings.rank_by.as_str(), "window" | "mean") {
            return Err(bad(format!(
                "rank_by `{}`; use window or mean",
                settings.rank_by
            )));
        }
        if !(settings.voxel.is_finite() && settings.voxel >= 0.0) {
            return Err(bad(format!(
                "voxel {} must be 0 (auto) or positive",
                settings.voxel
            )));
        }
        let dir = Path::new(&cell.path).parent().unwrap_or(Path::new("."));
        // Build the segmenter now (or check its name), not at the first frame.
        let plugin = PluginConfig {
            ids: Some(PathBuf::from("instances.png")),
            weights: settings.weights.as_ref().map(|w| dir.join(w)),
            ..Default::default()
        };
        let seg = segment::by_name(&settings.segmenter, &plugin)?;
        let shared = (settings.segmenter != "masks").then_some(seg);
        let mut models = Vec::new();
        for (name, entry) in &cell.file.models {
            let Some(mesh) = &entry.mesh else {
                return Err(bad(format!(
                    "model `{name}` names no mesh; the pipeline needs one"
                )));
            };
            let m: TriMesh = binpick_cloud::io::read_mesh(
                dir.join(mesh),
                &MeshOptions {
                    scale: entry.mesh_scale,
                },
            )?;
            let (lo, hi) = m
                .bounds()
                .ok_or_else(|| bad(format!("model `{name}`: the mesh has no vertices")))?;
            let diameter = (hi - lo).norm() as f64;
            let voxel = if settings.voxel > 0.0 {
                settings.voxel
            } else {
                (diameter / 40.0) as f32
            };
            let samples = sample_mesh(
                &m,
                &MeshSampling {
                    points: settings.model_points,
                    method: SampleMethod::Uniform,
                    seed: settings.seed,
                    ..Default::default()
                },
            )?;
            let model = Model::from_cloud(
                &samples,
                &ModelParams {
                    voxel,
                    ..Default::default()
                },
            )?;
            let fine = Model::from_cloud(
                &samples,
                &ModelParams {
                    voxel: 0.6 * voxel,
                    ..Default::default()
                },
            )?;
            models.push(PreparedModel {
                name: name.clone(),
                model,
                points: samples.points,
                diameter,
                voxel,
                fine,
            });
        }
        if models.is_empty() {
            return Err(bad("the cell has no models".into()));
        }
        Ok(Pipeline {
            cell: cell.clone(),
            segmenter_name: settings.segmenter.clone(),
            settings,
            models,
            shared,
        })
    }

    /// How far from its contact point the gripper, swept back along the approach, can reach.
    fn reach(&self) -> f64 {
        let sweep = self.cell.file.checks.approach_distance;
        sweep
            + match self.cell.file.gripper {
                binpick_grasp::cell::Gripper::Suction { radius, length, .. } => length + radius,
                binpick_grasp::cell::Gripper::ParallelJaw {
                    finger,
                    palm,
                    max_opening,
                    ..
                } => {
                    finger[2]
                        + palm[2]
                        + (max_opening / 2.0 + finger[0]).max(palm[0] / 2.0)
                        + finger[1]
                        + palm[1]
                }
            }
    }

    fn segment(&self, frame: &Frame) -> Result<Vec<segment::Instance>> {
        if let Some(s) = &self.shared {
            return segment_frame(&self.cell, s.as_ref(), frame);
        }
        let own = segment::by_name(
            &self.segmenter_name,
            &PluginConfig {
                ids: frame.ids.clone(),
                ..Default::default()
            },
        )?;
        segment_frame(&self.cell, own.as_ref(), frame)
    }

    /// One frame to one pick.
    pub fn pick(&self, frame: &Frame) -> Result<PickResult> {
        let t0 = Instant::now();
        let s = &self.settings;
        let mut stages: BTreeMap<String, f64> = BTreeMap::new();
        let (w, h) = (frame.cloud.width(), frame.cloud.height());
        if let Some(c) = self
            .cell
            .file
            .camera
            .filter(|c| (c.width, c.height) != (w, h))
        {
            {
                return Err(PipelineError::Frame {
                    dir: PathBuf::from("<frame>"),
                    msg: format!(
                        "is {w}x{h} but the cell's camera is {}x{}",
                        c.width, c.height
                    ),
                });
            }
        }
        // Segment.
        let t = Instant::now();
        let mut inst = self.segment(frame)?;
        inst.retain(|i| i.score >= s.min_score);
        stages.insert("segment".into(), ms(t));
        // Choose: rank by the mean depth of a window at each box centre.
        let t = Instant::now();
        let mut ids = vec![0u32; w * h];
        // Segmenters list the best first: where masks overlap, the better instance keeps the
        // pixel.
        for (k, i) in inst.iter().enumerate().rev() {
            for (v, &b) in ids.iter_mut().zip(&i.mask.bits) {
                if b {
                    *v = (k + 1) as u32;
                }
            }
        }
        let idimg = InstanceImage::new(w, h, ids)?;
        let mut depths = instance_depths(
            &frame.cloud,
            &idimg,
            &ClosestInstance {
                window_radius: s.window_radius,
                same_instance_only: true,
            },
        )?;
        if s.rank_by == "mean" {
            // The mean depth of each instance's own valid pixels.
            let mut acc = vec![(0.0f64, 0usize); inst.len() + 1];
            for (i, &id) in idimg.ids().iter().enumerate() {
                let p = frame.cloud.cloud().points[i];
                if id > 0 && binpick_cloud::is_finite(&p) {
                    acc[id as usize].0 += p.z as f64;
                    acc[id as usize].1 += 1;
                }
            }
            for d in &mut depths {
                let (sum, n) = acc[d.id as usize];
                d.mean_z = (n > 0).then(|| (sum / n as f64) as f32);
                d.valid = n;
            }
        }
        let ranked = rank_by_depth(depths);
        stages.insert("choose".into(), ms(t));
        let scene_pts = frame.finite_points();
        let mut result = PickResult {
            instance_id: None,
            model: None,
            pose: None,
            fitness: None,
            inlier_rmse: None,
            grasp: None,
            alternatives: vec![],
            instances: inst.len(),
            attempts: vec![],
            stages_ms: BTreeMap::new(),
            compute_ms: 0.0,
            status: if inst.is_empty() {
                "nothing to pick: no instances found".into()
            } else {
                "nothing to pick: no instance could be registered and grasped".into()
            },
            masks: inst.iter().map(|i| i.mask.bits.clone()).collect(),
            scores: inst.iter().map(|i| i.score).collect(),
            transform: None,
        };
        let add = |st: &mut BTreeMap<String, f64>, k: &str, v: f64| {
            *st.entry(k.to_string()).or_insert(0.0) += v;
        };
        struct Chosen {
            id: u32,
            model: String,
            pose: Isometry3<f64>,
            fitness: f64,
            rmse: f64,
            grasp: GraspOut,
            alternatives: Vec<GraspOut>,
        }
        let mut chosen: Option<Chosen> = None;
        for cand in ranked.iter().take(s.max_attempts) {
            let depth = cand.mean_z.unwrap_or(f32::NAN);
            let attempt = |outcome: String, r: &mut PickResult| {
                r.attempts.push(Attempt {
                    instance_id: cand.id,
                    depth,
                    outcome,
                })
            };
            // Crop and filter.
            let t = Instant::now();
            let (crop, _) = crop_instance(&frame.cloud, &idimg, cand.id)?;
            add(&mut stages, "crop", ms(t));
            let t = Instant::now();
            let crop = if s.sor_k > 0 && crop.len() > s.sor_k + 1 {
                statistical_outlier(
                    &crop,
                    &StatisticalOutlier {
                        k: s.sor_k,
                        std_mul: s.sor_std,
                        negative: false,
                    },
                )?
            } else {
                crop
            };
            add(&mut stages, "filter", ms(t));
            if crop.len() < s.min_points {
                attempt(
                    format!(
                        "{} points after filtering, fewer than {}",
                        crop.len(),
                        s.min_points
                    ),
                    &mut result,
                );
                continue;
            }
            // Pose: every model, best fitness.
            let t = Instant::now();
            let mut best: Option<(
                usize,
                binpick_pose::register::pipeline::Registration,
                f64,
                f64,
            )> = None;
            for (k, m) in self.models.iter().enumerate() {
                // Coarse then fine voxel, then another RANSAC seed: until a registration fits
                // and does not contradict the camera (see `free_space_violation`).
                let tries = (0..4u64).flat_map(|k| {
                    [
                        (&m.model, m.voxel, s.seed.wrapping_add(k)),
                        (&m.fine, 0.6 * m.voxel, s.seed.wrapping_add(k)),
                    ]
                });
                for (model, voxel, seed) in tries {
                    let params = RegisterParams {
                        voxel,
                        seed,
                        icp: IcpMethod::PointToPlane,
                        ..Default::default()
                    };
                    match register_model(model, &crop, &params, None) {
                        Ok(r) => {
                            let viol = free_space_violation(
                                frame,
                                self.cell.file.camera.as_ref(),
                                &m.points,
                                &r.transform,
                                (2.0 * voxel).max(0.003),
                            );
                            let score = r.icp.fitness - viol;
                            let ok = r.icp.fitness >= s.min_fitness && viol <= s.max_violation;
                            if best.as_ref().is_none_or(|b| score > b.2) {
                                best = Some((k, r, score, viol));
                            }
                            if ok {
                                break;
                            }
                        }
                        Err(e) => {
                            attempt(format!("{}: registration failed: {e}", m.name), &mut result)
                        }
                    }
                }
            }
            // A crop that shows one face of a part (a flange, a lid) fits the model flipped over
            // as well: when the camera contradicts the pose, try it turned half a turn about each
            // principal axis of the crop's plane, refined by ICP alone.
            let flip_from = best
                .as_ref()
                .filter(|b| b.3 > s.max_violation)
                .map(|b| (b.0, b.1.transform));
            if let Some((k, pose)) = flip_from {
                let m = &self.models[k];
                for flip in half_turns(&crop) {
                    let params = RegisterParams {
                        voxel: 0.6 * m.voxel,
                        seed: s.seed,
                        icp: IcpMethod::PointToPlane,
                        ..Default::default()
                    };
                    if let Ok(r2) = register_model(&m.fine, &crop, &params, Some(flip * pose)) {
                        let v2 = free_space_violation(
                            frame,
                            self.cell.file.camera.as_ref(),
                            &m.points,
                            &r2.transform,
                            (1.2 * m.voxel).max(0.003),
                        );
                        let score = r2.icp.fitness - v2;
                        if best.as_ref().is_none_or(|b| score > b.2) {
                            best = Some((k, r2, score, v2));
                        }
                    }
                }
            }
            add(&mut stages, "pose", ms(t));
            let Some((mk, reg, _, viol)) = best else {
                continue;
            };
            if reg.icp.fitness < s.min_fitness || viol > s.max_violation {
                attempt(
                    format!(
                        "registration fitness {:.3} (at least {}), {:.0} % of the posed model in front of what the camera sees (at most {:.0} %)",
                        reg.icp.fitness,
                        s.min_fitness,
                        100.0 * viol,
                        100.0 * s.max_violation
                    ),
                    &mut result,
                );
                continue;
            }
            // Grasp.
            let t = Instant::now();
            let m = &self.models[mk];
            let pose = reg.transform;
            let posed: Vec<Point> = m.points.iter().map(|p| pose.cast::<f32>() * p).collect();
            // Only scene points the gripper can reach matter (the bin's walls are checked
            // analytically): those within the object's radius plus the gripper's reach and the
            // approach sweep of its centre.
            let local = near_points(&scene_pts, &posed, m.diameter / 2.0 + self.reach());
            let mask = target_mask(&local, &posed, self.cell.file.checks.target_distance)?;
            let planner = Planner::new(&self.cell, &local, &mask)?;
            let cands = planner.plan(&m.name, &pose)?;
            let chk = &self.cell.file.checks;
            let top = non_maximum_suppression(
                &cands,
                chk.nms_translation,
                chk.nms_rotation_deg,
                s.alternatives + 1,
            );
            add(&mut stages, "grasp", ms(t));
            let Some(g) = top.first().filter(|c| c.feasible) else {
                let why = cands
                    .first()
                    .map(|c| c.reasons.join("; "))
                    .unwrap_or_default();
                attempt(
                    format!("no feasible grasp of {} (best: {why})", cands.len()),
                    &mut result,
                );
                continue;
            };
            let fit = reg.icp.fitness;
            attempt(
                format!("registered (fitness {fit:.3}) with a feasible grasp"),
                &mut result,
            );
            if chosen.as_ref().is_none_or(|c: &Chosen| fit > c.fitness) {
                chosen = Some(Chosen {
                    id: cand.id,
                    model: m.name.clone(),
                    pose,
                    fitness: fit,
                    rmse: reg.icp.inlier_rmse,
                    grasp: g.into(),
                    alternatives: top.iter().skip(1).map(GraspOut::from).collect(),
                });
            }
            if fit >= s.accept_fitness {
                break;
            }
        }
        if let Some(c) = chosen {
            for a in result.attempts.iter_mut().filter(|a| a.instance_id == c.id) {
                if a.outcome.starts_with("registered") {
                    a.outcome = format!("picked (fitness {:.3})", c.fitness);
                }
            }
            result.instance_id = Some(c.id);
            result.model = Some(c.model);
            result.pose = Some(rows(&c.pose));
            result.transform = Some(c.pose);
            result.fitness = Some(c.fitness);
            result.inlier_rmse = Some(c.rmse);
            result.grasp = Some(c.grasp);
            result.alternatives = c.alternatives;
            result.status = "picked".into();
        }
        for k in ["crop", "filter", "pose", "grasp"] {
            stages.entry(k.to_string()).or_insert(0.0);
        }
        result.stages_ms = stages;
        result.compute_ms = ms(t0);
        Ok(result)
    }
}

/// The scene with the posed model's points added (for `aligned.ply`): scene points grey, model
/// points red.
pub fn aligned_cloud(frame: &Frame, model: &PreparedModel, pose: &Isometry3<f64>) -> PointCloud {
    let mut points = frame.finite_points();
    let mut colors = vec![[160u8, 160, 160]; points.len()];
    let p32 = pose.cast::<f32>();
    points.extend(model.points.iter().map(|p| p32 * p));
    colors.resize(points.len(), [230, 40, 40]);
    PointCloud {
        points,
        colors: Some(colors),
        ..Default::default()
    }
}

/// The fraction of the posed model's points (every 10th sample) that project into the image onto
/// a pixel whose observed point is more than `tol` farther than the model point: the camera sees
/// through where the model would be, so the pose is wrong. 0 without a camera in the cell.
pub fn free_space_violation(
    frame: &Frame,
    cam: Option<&binpick_grasp::cell::CameraIntrinsics>,
    points: &[Point],
    pose: &Isometry3<f64>,
    tol: f32,
) -> f64 {
    let Some(cam) = cam else {
        return 0.0;
    };
    let (w, h) = (frame.cloud.width(), frame.cloud.height());
    let p32 = pose.cast::<f32>();
    let (mut seen, mut bad) = (0usize, 0usize);
    for p in points.iter().step_by(10) {
        let q = p32 * p;
        if q.z <= 1e-6 {
            continue;
        }
        let u = (cam.fx as f32 * q.x / q.z + cam.cx as f32).floor();
        let v = (cam.fy as f32 * q.y / q.z + cam.cy as f32).floor();
        if u < 0.0 || v < 0.0 || u >= w as f32 || v >= h as f32 {
            continue;
        }
        let o = frame.cloud.cloud().points[v as usize * w + u as usize];
        if !binpick_cloud::is_finite(&o) {
            continue;
        }
        seen += 1;
        if o.z > q.z + tol {
            bad += 1;
        }
    }
    if seen == 0 {
        0.0
    } else {
        bad as f64 / seen as f64
    }
}

/// Half turns about the two in-plane principal axes of a crop, through its centroid.
fn half_turns(crop: &PointCloud) -> Vec<Isometry3<f64>> {
    let pts: Vec<nalgebra::Vector3<f64>> = crop
        .points
        .iter()
        .filter(|p| binpick_cloud::is_finite(p))
        .map(|p| p.coords.cast::<f64>())
        .collect();
    if pts.len() < 3 {
        return vec![];
    }
    let c = pts.iter().sum::<nalgebra::Vector3<f64>>() / pts.len() as f64;
    let cov = pts
        .iter()
        .map(|p| (p - c) * (p - c).transpose())
        .sum::<nalgebra::Matrix3<f64>>();
    let eig = nalgebra::SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    order[..2]
        .iter()
        .filter_map(|&i| {
            let axis = nalgebra::Unit::try_new(eig.eigenvectors.column(i).into_owned(), 1e-9)?;
            let rot = nalgebra::UnitQuaternion::from_axis_angle(&axis, std::f64::consts::PI);
            // Rotate about the axis through c: x -> R (x - c) + c.
            Some(Isometry3::from_parts(
                nalgebra::Translation3::from(c - rot * c),
                rot,
            ))
        })
        .collect()
}

/// The organized cloud with everything outside the bin's inner volume (bin frame: inside the
/// walls and above the floor, 3 mm margins) set to NaN: walls, rim, floor and table.
pub fn bin_passthrough(cell: &Cell, cloud: &OrganizedCloud) -> Vec<[f32; 3]> {
    let inv = cell.bin_pose.inverse().cast::<f32>();
    let [lx, ly, _] = cell.file.bin.inner_size.map(|v| v as f32);
    let margin = 0.003f32;
    cloud
        .cloud()
        .points
        .iter()
        .map(|p| {
            let b = inv * p;
            let inside =
                b.x.abs() < lx / 2.0 - margin && b.y.abs() < ly / 2.0 - margin && b.z > margin;
            if inside {
                [p.x, p.y, p.z]
            } else {
                [f32::NAN; 3]
            }
        })
        .collect()
}

/// Segments a frame after [`bin_passthrough`].
pub fn segment_frame(
    cell: &Cell,
    seg: &dyn Segmenter,
    frame: &Frame,
) -> Result<Vec<segment::Instance>> {
    let xyz = bin_passthrough(cell, &frame.cloud);
    Ok(seg.segment(&segment::Frame {
        intensity: &frame.intensity,
        polar: frame.polar.as_ref(),
        cloud: Some(segment::Points {
            width: frame.cloud.width(),
            height: frame.cloud.height(),
            xyz: &xyz,
        }),
    })?)
}

/// The points within `radius` of the centroid of `object`.
fn near_points(scene: &[Point], object: &[Point], radius: f64) -> Vec<Point> {
    let n = object.len().max(1) as f32;
    let c = object
        .iter()
        .fold(nalgebra::Vector3::zeros(), |a, p| a + p.coords)
        / n;
    let r2 = (radius * radius) as f32;
    scene
        .iter()
        .copied()
        .filter(|p| (p.coords - c).norm_squared() <= r2)
        .collect()
}
