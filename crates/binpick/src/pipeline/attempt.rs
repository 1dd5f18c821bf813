//! One instance tried: crop and filter its points, register every model (coarse and fine
//! voxels, several RANSAC seeds, the half-turn hypotheses), verify each pose against what the
//! camera sees, then plan the grasps. What happened is an [`Outcome`].

use std::time::Instant;

use binpick_cloud::filter::{StatisticalOutlier, statistical_outlier};
use binpick_cloud::instance::{InstanceDepth, InstanceImage, crop_instance};
use binpick_cloud::{Point, PointCloud};
use binpick_grasp::{Planner, non_maximum_suppression, target_mask};
use binpick_pose::register::icp::IcpMethod;
use binpick_pose::register::pipeline::{RegisterParams, Registration, register_model};
use binpick_pose::timing::StageTimes;
use binpick_pose::verify::{free_space_violation, half_turns};
use nalgebra::Isometry3;
use serde::{Serialize, Serializer};

use super::frame::Frame;
use super::result::{GraspOut, Picked};
use super::trace::{Aligned, TracedTry};
use super::{Pipeline, Result};

/// One step of trying an instance, in the order it happened.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Attempt {
    /// The instance (1-based, in segmenter order).
    pub instance_id: u32,
    /// Its depth by the ranking rule, metres.
    pub depth: f32,
    /// What happened.
    pub outcome: Outcome,
}

/// What trying an instance came to. Displays (and serialises) as one line.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Too few points left after the crop's filters.
    TooFewPoints {
        /// Points left.
        points: usize,
        /// The least accepted (`min_points`).
        min: usize,
    },
    /// A model's registration returned an error.
    RegistrationFailed {
        /// The model.
        model: String,
        /// The error's message.
        error: String,
    },
    /// The best registration fits too little, or the camera contradicts it.
    PoseRejected {
        /// Its fitness.
        fitness: f64,
        /// The least accepted.
        min_fitness: f64,
        /// The fraction of the posed model in front of what the camera sees.
        violation: f64,
        /// The most accepted.
        max_violation: f64,
    },
    /// Registered, but no grasp passes the checks.
    NoFeasibleGrasp {
        /// Candidates evaluated.
        candidates: usize,
        /// Why the cheapest failed, its reasons joined by `; `.
        best: String,
    },
    /// Registered with a feasible grasp (another instance was picked, or more are tried).
    Registered {
        /// Registration fitness.
        fitness: f64,
    },
    /// This instance was picked.
    Picked {
        /// Registration fitness.
        fitness: f64,
    },
}

impl std::fmt::Display for Outcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Outcome::TooFewPoints { points, min } => {
                write!(f, "{points} points after filtering, fewer than {min}")
            }
            Outcome::RegistrationFailed { model, error } => {
                write!(f, "{model}: registration failed: {error}")
            }
            Outcome::PoseRejected {
                fitness,
                min_fitness,
                violation,
                max_violation,
            } => write!(
                f,
                "registration fitness {fitness:.3} (at least {min_fitness}), {:.0} % of the posed model in front of what the camera sees (at most {:.0} %)",
                100.0 * violation,
                100.0 * max_violation
            ),
            Outcome::NoFeasibleGrasp { candidates, best } => {
                write!(f, "no feasible grasp of {candidates} (best: {best})")
            }
            Outcome::Registered { fitness } => {
                write!(f, "registered (fitness {fitness:.3}) with a feasible grasp")
            }
            Outcome::Picked { fitness } => write!(f, "picked (fitness {fitness:.3})"),
        }
    }
}

impl Serialize for Outcome {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// The best registration of a crop: which model, the result, its score and violation.
struct Posed {
    model: usize,
    reg: Registration,
    score: f64,
    violation: f64,
}

impl Pipeline {
    /// Tries one ranked instance; pushes what happened to `attempts` and returns the pick it
    /// would make (the caller keeps the best). With `traced`, also keeps the crop, the aligned
    /// model and the grasp candidates there.
    #[allow(clippy::too_many_arguments)] // one pick's context, from one caller
    pub(super) fn attempt(
        &self,
        frame: &Frame,
        ids: &InstanceImage,
        cand: &InstanceDepth,
        scene: &[Point],
        stages: &mut StageTimes,
        attempts: &mut Vec<Attempt>,
        traced: &mut Option<TracedTry>,
    ) -> Result<Option<Picked>> {
        let s = &self.settings;
        let mut log = |outcome: Outcome| {
            attempts.push(Attempt {
                instance_id: cand.id,
                depth: cand.mean_z.unwrap_or(f32::NAN),
                outcome,
            })
        };
        let crop = self.crop(frame, ids, cand.id, stages)?;
        if let Some(t) = traced.as_mut() {
            t.crop.clone_from(&crop.points);
        }
        if crop.len() < s.min_points {
            log(Outcome::TooFewPoints {
                points: crop.len(),
                min: s.min_points,
            });
            return Ok(None);
        }
        let t = Instant::now();
        let posed = self.estimate_pose(frame, &crop, &mut log);
        stages.add_since("pose", t);
        let Some(Posed {
            model,
            reg,
            violation,
            ..
        }) = posed
        else {
            return Ok(None);
        };
        if let Some(t) = traced.as_mut() {
            let m = &self.models[model];
            let pose = reg.transform.cast::<f32>();
            t.aligned = Some(Aligned {
                model: m.name.clone(),
                pose: reg.transform,
                points: m.points.iter().map(|p| pose * p).collect(),
            });
        }
        if reg.icp.fitness < s.min_fitness || violation > s.max_violation {
            log(Outcome::PoseRejected {
                fitness: reg.icp.fitness,
                min_fitness: s.min_fitness,
                violation,
                max_violation: s.max_violation,
            });
            return Ok(None);
        }
        let t = Instant::now();
        let m = &self.models[model];
        let pose = reg.transform;
        let posed: Vec<Point> = m.points.iter().map(|p| pose.cast::<f32>() * p).collect();
        // Only scene points the gripper can reach matter (the bin's walls are checked
        // analytically): those within the object's radius plus the gripper's reach and the
        // approach sweep of its centre.
        let reach = self.cell.file.checks.approach_distance + self.cell.file.gripper.reach();
        let local = near_points(scene, &posed, m.diameter / 2.0 + reach);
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
        stages.add_since("grasp", t);
        if let Some(t) = traced.as_mut() {
            t.candidates.clone_from(&cands);
        }
        let Some(g) = top.first().filter(|c| c.feasible) else {
            let best = cands.first().map(|c| {
                c.reasons
                    .iter()
                    .map(ToString::to_string)
                    .collect::<Vec<_>>()
                    .join("; ")
            });
            log(Outcome::NoFeasibleGrasp {
                candidates: cands.len(),
                best: best.unwrap_or_default(),
            });
            return Ok(None);
        };
        let fitness = reg.icp.fitness;
        log(Outcome::Registered { fitness });
        Ok(Some(Picked {
            instance_id: cand.id,
            model: m.name.clone(),
            pose,
            fitness,
            inlier_rmse: reg.icp.inlier_rmse,
            grasp: g.into(),
            alternatives: top.iter().skip(1).map(GraspOut::from).collect(),
        }))
    }

    /// The instance's points, cleaned by statistical outlier removal.
    fn crop(
        &self,
        frame: &Frame,
        ids: &InstanceImage,
        id: u32,
        stages: &mut StageTimes,
    ) -> Result<PointCloud> {
        let s = &self.settings;
        let t = Instant::now();
        let (crop, _) = crop_instance(&frame.cloud, ids, id)?;
        stages.add_since("crop", t);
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
        stages.add_since("filter", t);
        Ok(crop)
    }

    /// Every model against the crop, best score (fitness less violation) kept: coarse then
    /// fine voxel, then another RANSAC seed, until a registration fits and the camera does not
    /// contradict it; then, if the camera still contradicts the best, the half-turn hypotheses.
    fn estimate_pose(
        &self,
        frame: &Frame,
        crop: &PointCloud,
        log: &mut dyn FnMut(Outcome),
    ) -> Option<Posed> {
        let s = &self.settings;
        let mut best: Option<Posed> = None;
        let keep = |p: Posed, best: &mut Option<Posed>| {
            if best.as_ref().is_none_or(|b| p.score > b.score) {
                *best = Some(p);
            }
        };
        for (k, m) in self.models.iter().enumerate() {
            let tries = (0..4u64).flat_map(|i| {
                [
                    (&m.model, m.voxel, s.seed.wrapping_add(i)),
                    (&m.fine, 0.6 * m.voxel, s.seed.wrapping_add(i)),
                ]
            });
            for (model, voxel, seed) in tries {
                let tol = (2.0 * voxel).max(0.003);
                match self.register(frame, k, model, crop, voxel, seed, None, tol) {
                    Ok(p) => {
                        let ok =
                            p.reg.icp.fitness >= s.min_fitness && p.violation <= s.max_violation;
                        keep(p, &mut best);
                        if ok {
                            break;
                        }
                    }
                    Err(e) => log(Outcome::RegistrationFailed {
                        model: m.name.clone(),
                        error: e.to_string(),
                    }),
                }
            }
        }
        // A crop that shows one face of a part (a flange, a lid) fits the model flipped over as
        // well: when the camera contradicts the pose, try it turned half a turn about each
        // principal axis of the crop's plane, refined by ICP alone.
        let flip_from = best
            .as_ref()
            .filter(|b| b.violation > s.max_violation)
            .map(|b| (b.model, b.reg.transform));
        if let Some((k, pose)) = flip_from {
            let m = &self.models[k];
            let (voxel, tol) = (0.6 * m.voxel, (1.2 * m.voxel).max(0.003));
            for flip in half_turns(crop) {
                let init = Some(flip * pose);
                if let Ok(p) = self.register(frame, k, &m.fine, crop, voxel, s.seed, init, tol) {
                    keep(p, &mut best);
                }
            }
        }
        best
    }

    /// One point-to-plane registration of model `k` (its `model` at `voxel`) to the crop, from
    /// RANSAC or from `init`, scored by fitness less its free-space violation (tolerance `tol`).
    #[allow(clippy::too_many_arguments)] // the pose stage's whole context, from one caller
    fn register(
        &self,
        frame: &Frame,
        k: usize,
        model: &binpick_pose::Model,
        crop: &PointCloud,
        voxel: f32,
        seed: u64,
        init: Option<Isometry3<f64>>,
        tol: f32,
    ) -> std::result::Result<Posed, binpick_pose::PoseError> {
        let params = RegisterParams {
            voxel,
            seed,
            icp: IcpMethod::PointToPlane,
            ..Default::default()
        };
        let reg = register_model(model, crop, &params, init)?;
        let violation = self.violation(frame, k, &reg.transform, tol);
        Ok(Posed {
            model: k,
            score: reg.icp.fitness - violation,
            reg,
            violation,
        })
    }

    /// Model `k` posed by `pose` against the frame ([`free_space_violation`]); 0 without a
    /// camera in the cell.
    fn violation(&self, frame: &Frame, k: usize, pose: &Isometry3<f64>, tol: f32) -> f64 {
        self.cell.file.camera.as_ref().map_or(0.0, |cam| {
            free_space_violation(&frame.cloud, cam, &self.models[k].points, pose, tol)
        })
    }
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
