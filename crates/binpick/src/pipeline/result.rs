//! What a pick returns: the chosen instance, its pose and grasp (or why nothing was picked),
//! every instance tried, and the time each stage took. Serialised as `binpick pick --json`'s
//! object (the keys are a contract, see `docs/cli.md`).

use binpick_cloud::PointCloud;
use binpick_grasp::{Candidate, Motion, Rejection, Terms};
use binpick_pose::se3::to_rows;
use binpick_pose::timing::StageTimes;
use binpick_pose::verify::Visibility;
use nalgebra::Isometry3;
use serde::{Serialize, Serializer};

use super::attempt::Attempt;
use super::frame::Frame;
use super::models::PreparedModel;

/// The pick.
#[derive(Debug, Clone)]
pub struct PickResult {
    /// The chosen instance, its pose and grasp; `None` when nothing can be picked.
    pub picked: Option<Picked>,
    /// The segmenter's instances (scored at least `min_score`), best first; instance ids are
    /// 1-based indices into it.
    pub detections: Vec<Detection>,
    /// Every instance tried, in order.
    pub attempts: Vec<Attempt>,
    /// Milliseconds per stage: `segment`, `choose`, `crop`, `filter`, `pose`, `grasp`.
    pub stages_ms: StageTimes,
    /// Total milliseconds of library work.
    pub compute_ms: f64,
    /// Picked, or why nothing was.
    pub status: Status,
}

/// The chosen instance.
#[derive(Debug, Clone, PartialEq)]
pub struct Picked {
    /// The instance (1-based, in segmenter order).
    pub instance_id: u32,
    /// Its model's name in the cell.
    pub model: String,
    /// Model to camera.
    pub pose: Isometry3<f64>,
    /// Registration fitness.
    pub fitness: f64,
    /// Registration RMSE, metres.
    pub inlier_rmse: f64,
    /// The pose's visibility score and its parts (what the pick was judged by).
    pub score: Visibility,
    /// The chosen grasp.
    pub grasp: GraspOut,
    /// The next best (feasible first), after suppression.
    pub alternatives: Vec<GraspOut>,
}

/// One instance the segmenter found (not serialised; the overlay and the evaluation use it).
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// Row-major pixel mask.
    pub mask: Vec<bool>,
    /// The segmenter's score.
    pub score: f32,
}

/// Whether something was picked, displayed as the result's `status` string.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// An instance was registered and has a feasible grasp.
    Picked,
    /// The segmenter found nothing (an empty bin).
    NoInstances,
    /// Instances were found, but none tried could be registered and grasped.
    NothingGraspable,
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Status::Picked => "picked",
            Status::NoInstances => "nothing to pick: no instances found",
            Status::NothingGraspable => {
                "nothing to pick: no instance could be registered and grasped"
            }
        })
    }
}

impl Serialize for Status {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// A grasp in the result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GraspOut {
    /// Its name.
    pub name: String,
    /// Tool frame in the camera frame, row-major 4x4.
    pub pose: [[f64; 4]; 4],
    /// Pre-grasp, grasp and retreat in the robot's base frame (the cell's `robot.base`), each a
    /// row-major 4x4: what a controller moves to, with no transform of its own.
    pub in_base: Motion,
    /// Weighted cost.
    pub cost: f64,
    /// The cost's terms.
    pub terms: Terms,
    /// Feasible?
    pub feasible: bool,
    /// Failed checks.
    pub reasons: Vec<Rejection>,
}

impl From<&Candidate> for GraspOut {
    fn from(c: &Candidate) -> GraspOut {
        GraspOut {
            name: c.name.clone(),
            pose: to_rows(&c.pose),
            in_base: c.motion,
            cost: c.cost,
            terms: c.terms,
            feasible: c.feasible,
            reasons: c.reasons.clone(),
        }
    }
}

impl PickResult {
    /// The chosen instance's id.
    pub fn instance_id(&self) -> Option<u32> {
        self.picked.as_ref().map(|p| p.instance_id)
    }

    /// The chosen grasp.
    pub fn grasp(&self) -> Option<&GraspOut> {
        self.picked.as_ref().map(|p| &p.grasp)
    }

    /// The chosen instance's pose, model to camera.
    pub fn pose(&self) -> Option<Isometry3<f64>> {
        self.picked.as_ref().map(|p| p.pose)
    }
}

/// The JSON form: every key present, `null` when nothing was picked.
#[derive(Serialize)]
struct PickJson<'a> {
    instance_id: Option<u32>,
    model: Option<&'a str>,
    pose: Option<[[f64; 4]; 4]>,
    fitness: Option<f64>,
    inlier_rmse: Option<f64>,
    score: Option<&'a Visibility>,
    grasp: Option<&'a GraspOut>,
    alternatives: &'a [GraspOut],
    instances: usize,
    attempts: &'a [Attempt],
    stages_ms: &'a StageTimes,
    compute_ms: f64,
    status: Status,
}

impl Serialize for PickResult {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let p = self.picked.as_ref();
        PickJson {
            instance_id: p.map(|p| p.instance_id),
            model: p.map(|p| p.model.as_str()),
            pose: p.map(|p| to_rows(&p.pose)),
            fitness: p.map(|p| p.fitness),
            inlier_rmse: p.map(|p| p.inlier_rmse),
            score: p.map(|p| &p.score),
            grasp: p.map(|p| &p.grasp),
            alternatives: p.map_or(&[], |p| &p.alternatives),
            instances: self.detections.len(),
            attempts: &self.attempts,
            stages_ms: &self.stages_ms,
            compute_ms: self.compute_ms,
            status: self.status,
        }
        .serialize(s)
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
