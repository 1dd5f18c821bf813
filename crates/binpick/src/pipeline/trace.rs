//! What a pick looked at and tried beyond its [`PickResult`](super::PickResult): each tried
//! instance's crop, the model as its best registration posed it, and every grasp candidate with
//! the checks it failed. [`Pipeline::pick_traced`](super::Pipeline::pick_traced) fills it;
//! recordings (`binpick pick --rerun`) and debugging read it. [`Pipeline::pick`] keeps none of
//! it, so a plain pick copies nothing.
//!
//! [`Pipeline::pick`]: super::Pipeline::pick

use binpick_cloud::Point;
use binpick_grasp::Candidate;
use nalgebra::Isometry3;

/// One pick's intermediate results, in the camera frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trace {
    /// The instances tried, in order (as [`PickResult::attempts`](super::PickResult::attempts)).
    pub tries: Vec<TracedTry>,
}

impl Trace {
    /// The try of `instance_id` (1-based, in segmenter order), if it was tried.
    pub fn of(&self, instance_id: u32) -> Option<&TracedTry> {
        self.tries.iter().find(|t| t.instance_id == instance_id)
    }
}

/// One tried instance.
#[derive(Debug, Clone, PartialEq)]
pub struct TracedTry {
    /// The instance (1-based, in segmenter order).
    pub instance_id: u32,
    /// Its crop after the filters: the points registration saw.
    pub crop: Vec<Point>,
    /// The best registration, also when it was rejected; `None` when none ran or all failed.
    pub aligned: Option<Aligned>,
    /// Every grasp candidate planned, cheapest first, feasible or not (each with its reasons);
    /// empty when the pose was rejected first.
    pub candidates: Vec<Candidate>,
}

impl TracedTry {
    pub(super) fn new(instance_id: u32) -> TracedTry {
        TracedTry {
            instance_id,
            crop: Vec::new(),
            aligned: None,
            candidates: Vec::new(),
        }
    }
}

/// A model posed in the camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Aligned {
    /// The model's name in the cell.
    pub model: String,
    /// Model to camera.
    pub pose: Isometry3<f64>,
    /// The model's reference points, so posed.
    pub points: Vec<Point>,
}
