//! One instance tried: crop and filter its points, register every model (coarse and fine
//! voxels, several RANSAC seeds, the half-turn hypotheses), verify each pose against what the
//! camera sees, then plan the grasps. What happened is an [`Outcome`].

use std::time::Instant;

use binpick_cloud::camera::CameraIntrinsics;
use binpick_cloud::filter::{StatisticalOutlier, VoxelGrid, statistical_outlier, voxel_grid};
use binpick_cloud::instance::{InstanceDepth, InstanceImage, crop_instance};
use binpick_cloud::{OrganizedCloud, Point, PointCloud};
use binpick_grasp::{Planner, non_maximum_suppression, target_mask};
use binpick_pose::register::icp::IcpMethod;
use binpick_pose::register::pipeline::{RegisterParams, register_model_to};
use binpick_pose::register::{
    Icp, IcpResult, PpfMatch, PrincipalBox, icp_to, principal_hypotheses,
};
use binpick_pose::timing::{StageTimes, ms_since};
use binpick_pose::verify::{Visibility, explained_points, half_turns, visibility_score};
use nalgebra::Isometry3;
use serde::{Serialize, Serializer};

use super::frame::Frame;
use super::result::{GraspOut, Picked};
use super::trace::{Aligned, TracedTry};
use super::{Pipeline, PoseMethod, PreparedModel, Result};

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
    /// The best pose scores too little against what the camera sees.
    PoseRejected {
        /// Its visibility score and the score's parts.
        score: Visibility,
        /// The least accepted (`min_pose_score`).
        min_score: f64,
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
        /// The pose's visibility score.
        score: f64,
        /// Registration fitness.
        fitness: f64,
    },
    /// This instance was picked.
    Picked {
        /// The pose's visibility score.
        score: f64,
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
            Outcome::PoseRejected { score, min_score } => write!(
                f,
                "pose score {:.3} (at least {min_score}): {:.0} % of the crop explained, {:.0} % of the posed model in front of what the camera sees, {:.0} % where it sees nothing",
                score.score,
                100.0 * score.explained,
                100.0 * score.in_front,
                100.0 * score.unseen
            ),
            Outcome::NoFeasibleGrasp { candidates, best } => {
                write!(f, "no feasible grasp of {candidates} (best: {best})")
            }
            Outcome::Registered { score, fitness } => write!(
                f,
                "registered (score {score:.3}, fitness {fitness:.3}) with a feasible grasp"
            ),
            Outcome::Picked { score, fitness } => {
                write!(f, "picked (score {score:.3}, fitness {fitness:.3})")
            }
        }
    }
}

impl Serialize for Outcome {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// How hard an instance's pose is searched for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Search {
    /// The PPF hypotheses (and, on a flat crop, the principal box's) only: no FPFH and RANSAC,
    /// no half turns. The pick's first pass over the closest instances.
    Quick,
    /// Everything [`Pipeline::estimate_pose`] tries.
    Full,
}

/// What a pose is scored against: the frame and the camera it was taken with.
struct View<'a> {
    frame: &'a Frame,
    camera: Option<&'a CameraIntrinsics>,
}

/// The best pose of a crop: which model, the pose, ICP's fitness and RMSE, and its score.
#[derive(Clone)]
struct Posed {
    model: usize,
    pose: Isometry3<f64>,
    fitness: f64,
    rmse: f64,
    score: Visibility,
}

impl Pipeline {
    /// Tries one ranked instance; pushes what happened to `attempts` and returns the pick it
    /// would make (the caller keeps the best). With `traced`, also keeps the crop, the aligned
    /// model and the grasp candidates there. `camera` scores the poses (the cell's, or the one
    /// the organized cloud was taken with).
    #[allow(clippy::too_many_arguments)] // one pick's context, from one caller
    pub(super) fn attempt(
        &self,
        frame: &Frame,
        camera: Option<&CameraIntrinsics>,
        ids: &InstanceImage,
        cand: &InstanceDepth,
        search: Search,
        memo: &mut PpfMemo,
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
        let view = View { frame, camera };
        let posed = self
            .estimate_pose(&view, &crop, search, memo, stages, &mut log)
            .map(|p| self.split_shared(&view, &crop, p, stages, &mut log));
        stages.add_since("pose", t);
        let Some(Posed {
            model,
            pose,
            fitness,
            rmse,
            score,
        }) = posed
        else {
            return Ok(None);
        };
        if let Some(t) = traced.as_mut() {
            let m = &self.models[model];
            let p = pose.cast::<f32>();
            t.aligned = Some(Aligned {
                model: m.name.clone(),
                pose,
                points: m.points.iter().map(|x| p * x).collect(),
            });
        }
        if score.score < s.min_pose_score {
            log(Outcome::PoseRejected {
                score,
                min_score: s.min_pose_score,
            });
            return Ok(None);
        }
        let t = Instant::now();
        let m = &self.models[model];
        // Only scene points the candidates can look at matter (the bin's walls are checked
        // analytically): those in their reach ball.
        let (centre, radius) = self.cell.reach_ball(&m.name, &pose)?;
        // Read at the cell's scene spacing, so that `max_scene_points` counts the same at any
        // resolution (a 2-megapixel frame has 4-5 times the points of a VGA one in a reach ball).
        let stride = scene_stride(camera, centre.z, self.cell.file.checks.scene_spacing);
        let local = near_points(&frame.cloud, stride, &centre, radius);
        let cands = if local.is_empty() {
            Vec::new() // no grasps, or nothing near them: nothing to plan
        } else {
            let posed: Vec<Point> = m.points.iter().map(|p| pose.cast::<f32>() * p).collect();
            let mask = target_mask(&local, &posed, self.cell.file.checks.target_distance)?;
            Planner::new(&self.cell, &local, &mask)?.plan(&m.name, &pose)?
        };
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
        log(Outcome::Registered {
            score: score.score,
            fitness,
        });
        Ok(Some(Picked {
            instance_id: cand.id,
            model: m.name.clone(),
            pose,
            fitness,
            inlier_rmse: rmse,
            score,
            grasp: g.into(),
            alternatives: top.iter().skip(1).map(GraspOut::from).collect(),
        }))
    }

    /// The instance's points on a grid of a quarter of the finest model's voxel (nothing
    /// downstream looks finer: the votes sample at the model's step, ICP at its voxel; a
    /// 640 x 480 crop of a near part has 10-30 000 points, their normals and outlier statistics
    /// cost more than the pose), cleaned by statistical outlier removal.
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
        let leaf = self
            .models
            .iter()
            .map(|m| m.voxel)
            .fold(f32::INFINITY, f32::min)
            / 4.0;
        let crop = if leaf.is_finite() && leaf > 0.0 {
            subsample(&crop, leaf)?
        } else {
            crop
        };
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

    /// Every model against the crop; the best-scoring pose is kept. With PPF, each model's best
    /// hypotheses (clusters of votes, symmetric ones merged), each refined by ICP, and when none
    /// reaches `accept_pose_score`, the model's principal box laid on a flat crop's
    /// ([`principal_hypotheses`]) and FPFH and RANSAC's best as more; with
    /// FPFH-RANSAC, coarse then fine voxel and further seeds. Either stops as soon as a pose
    /// scores `accept_pose_score`. If the best still scores below it, it is tried
    /// turned half a turn about each principal axis of the crop's plane (a one-face crop fits
    /// a flange or a lid upside down as well). [`Search::Quick`] stops before FPFH and RANSAC
    /// and the half turns.
    fn estimate_pose(
        &self,
        view: &View<'_>,
        crop: &PointCloud,
        search: Search,
        memo: &mut PpfMemo,
        stages: &mut StageTimes,
        log: &mut dyn FnMut(Outcome),
    ) -> Option<Posed> {
        memo.0.resize(self.models.len(), None);
        let memo = &mut memo.0;
        let s = &self.settings;
        let mut best: Option<Posed> = None;
        let keep = |p: Posed, best: &mut Option<Posed>| {
            if best.as_ref().is_none_or(|b| {
                better(
                    &p.score,
                    &b.score,
                    s.accept_pose_score,
                    self.settings.max_out_of_view,
                )
            }) {
                *best = Some(p);
            }
        };
        let mut fail = |k: usize, e: binpick_pose::PoseError| {
            log(Outcome::RegistrationFailed {
                model: self.models[k].name.clone(),
                error: e.to_string(),
            })
        };
        'models: for (k, m) in self.models.iter().enumerate() {
            match (s.method, &m.ppf) {
                (PoseMethod::Ppf, Some(ppf)) => {
                    // The quick pass's PPF stage on this crop, when it ran without an error, is
                    // not run again: it is deterministic, and the full search resumes after it.
                    let kept = match memo.get(k).and_then(Option::as_ref) {
                        Some(kept) => kept.clone(),
                        None => {
                            let mut failed = false;
                            let kept = self.ppf_stage(view, k, ppf, crop, stages, &mut |k, e| {
                                failed = true;
                                fail(k, e)
                            });
                            if !failed && let Some(slot) = memo.get_mut(k) {
                                *slot = Some(kept.clone());
                            }
                            kept
                        }
                    };
                    for p in kept {
                        let done =
                            verified(&p.score, s.accept_pose_score, self.settings.max_out_of_view);
                        keep(p, &mut best);
                        if done {
                            break 'models;
                        }
                    }
                    // No PPF hypothesis verified: FPFH and RANSAC's best competes, ranked by
                    // the same score (on the bushing of the acceptance test this brings 7 of
                    // 10 frames to 8; called only below `min_pose_score`, it does not).
                    if search == Search::Quick {
                        continue;
                    }
                    let t = Instant::now();
                    let params = RegisterParams {
                        voxel: m.voxel,
                        seed: s.seed,
                        icp: IcpMethod::PointToPlane,
                        ..Default::default()
                    };
                    let reg = register_model_to(&m.model, &m.targets, crop, &params, None);
                    stages.add_since("pose_hypotheses", t);
                    match reg {
                        Ok(reg) => {
                            let p = self.posed(view, k, reg.icp, crop);
                            let done = verified(
                                &p.score,
                                s.accept_pose_score,
                                self.settings.max_out_of_view,
                            );
                            keep(p, &mut best);
                            if done {
                                break 'models;
                            }
                        }
                        Err(e) => fail(k, e),
                    }
                }
                _ => {
                    let tries = (0..4u64).flat_map(|i| {
                        [
                            (&m.model, &m.targets, m.voxel, s.seed.wrapping_add(i)),
                            (
                                &m.fine,
                                &m.fine_targets,
                                0.6 * m.voxel,
                                s.seed.wrapping_add(i),
                            ),
                        ]
                    });
                    for (model, target, voxel, seed) in tries {
                        let params = RegisterParams {
                            voxel,
                            seed,
                            icp: IcpMethod::PointToPlane,
                            ..Default::default()
                        };
                        match register_model_to(model, target, crop, &params, None) {
                            Ok(reg) => {
                                let p = self.posed(view, k, reg.icp, crop);
                                let (ok, done) = (
                                    p.score.score >= s.min_pose_score,
                                    verified(
                                        &p.score,
                                        s.accept_pose_score,
                                        self.settings.max_out_of_view,
                                    ),
                                );
                                keep(p, &mut best);
                                if done {
                                    break 'models;
                                }
                                if ok {
                                    break;
                                }
                            }
                            Err(e) => fail(k, e),
                        }
                    }
                }
            }
        }
        let flip_from = best
            .as_ref()
            .filter(|b| {
                search == Search::Full
                    && !verified(&b.score, s.accept_pose_score, self.settings.max_out_of_view)
            })
            .map(|b| (b.model, b.pose));
        if let Some((k, pose)) = flip_from
            && let Ok(small) = subsample(crop, self.models[k].voxel)
        {
            for flip in half_turns(crop) {
                if let Ok(r) = self.refine(k, &small, &(flip * pose), FULL) {
                    let p = self.posed(view, k, r, crop);
                    keep(p, &mut best);
                }
            }
        }
        if search == Search::Full
            && s.method == PoseMethod::Ppf
            && best.as_ref().is_none_or(|b| {
                !verified(&b.score, s.accept_pose_score, self.settings.max_out_of_view)
            })
        {
            self.deeper(view, crop, stages, &mut fail, &mut best);
        }
        best
    }

    /// The last resort of a full PPF search that verified nothing: the clusters after the
    /// first [`PpfMatch`]'s default count, up to [`DEEP_HYPOTHESES`], each given the coarse ICP
    /// and a score, the two best refined, as the first were. A flat part seen on its edge (a
    /// sheet bracket standing up, its mask on its top leg) votes its true pose below the 8th
    /// cluster; ranking them all from the start let a box's wrong pose verify before the half
    /// turns found its right one, so they come last.
    fn deeper(
        &self,
        view: &View<'_>,
        crop: &PointCloud,
        stages: &mut StageTimes,
        fail: &mut dyn FnMut(usize, binpick_pose::PoseError),
        best: &mut Option<Posed>,
    ) {
        let first = PpfMatch::default().max_hypotheses;
        for (k, m) in self.models.iter().enumerate() {
            let Some(ppf) = &m.ppf else {
                continue;
            };
            let Ok(small) = subsample(crop, m.voxel) else {
                continue;
            };
            let params = PpfMatch {
                max_hypotheses: DEEP_HYPOTHESES,
                ..PpfMatch::default()
            };
            let t = Instant::now();
            let found = ppf.match_scene(crop, &params, &m.model.symmetries);
            stages.add_since("pose_hypotheses", t);
            let Ok(hyps) = found else {
                continue;
            };
            let more: Vec<Isometry3<f64>> = hyps.iter().skip(first).map(|h| h.pose).collect();
            let mut coarse = Vec::new();
            if self.coarse(view, k, &small, crop, &more, stages, fail, &mut coarse) {
                coarse.drain(..coarse.len() - 1);
            }
            // A cluster this far down got few votes, so verifying it takes more: one that
            // clears `accept_pose_score` but not the stricter bar is dropped (it would outrank
            // a nearer part's unverified pose), one below both may still be the best
            // unverified pose.
            let (accept, oov) = (
                self.settings.accept_pose_score,
                self.settings.max_out_of_view,
            );
            let bar = accept + DEEP_MARGIN;
            coarse.sort_by_key(|b| std::cmp::Reverse(rank(&b.score, accept, oov)));
            for p in self.finish_two(view, k, &small, crop, coarse, stages) {
                if verified(&p.score, accept, oov) && !verified(&p.score, bar, oov) {
                    continue;
                }
                let done = verified(&p.score, bar, oov);
                if best
                    .as_ref()
                    .is_none_or(|b| better(&p.score, &b.score, accept, oov))
                {
                    *best = Some(p);
                }
                if done {
                    return;
                }
            }
        }
    }

    /// PPF's stage of a pose search on one model: the hypotheses voted on the crop, each given
    /// a coarse ICP and a score (when none verifies and the crop is flat, the model's principal
    /// box laid on the crop's too), and the two best refined to the voxel: what
    /// [`Pipeline::finish_two`] returns, best first.
    fn ppf_stage(
        &self,
        view: &View<'_>,
        k: usize,
        ppf: &binpick_pose::register::ppf::PpfModel,
        crop: &PointCloud,
        stages: &mut StageTimes,
        fail: &mut dyn FnMut(usize, binpick_pose::PoseError),
    ) -> Vec<Posed> {
        let m = &self.models[k];
        let small = match subsample(crop, m.voxel) {
            Ok(c) => c,
            Err(e) => {
                fail(k, e);
                return Vec::new();
            }
        };
        let t = Instant::now();
        let found = ppf.match_scene(crop, &PpfMatch::default(), &m.model.symmetries);
        stages.add_since("pose_hypotheses", t);
        let hyps = match found {
            Ok(h) => h,
            Err(e) => {
                fail(k, e);
                return Vec::new();
            }
        };
        // Every hypothesis gets a coarse ICP and a score; the two best are refined
        // to the voxel and scored again.
        // One that scores `accept_pose_score` already is finished at once. When
        // none does, the model's principal box laid on the crop's gives more (a
        // face seen alone, where every pair of points looks the same).
        let mut coarse: Vec<Posed> = Vec::new();
        let voted: Vec<Isometry3<f64>> = hyps.iter().map(|h| h.pose).collect();
        let mut accepted = self.coarse(view, k, &small, crop, &voted, stages, fail, &mut coarse);
        if !accepted
            && let (Some(mb), Some(cb)) = (&m.principal, PrincipalBox::of(&small.points))
            && cb.half.z <= FLAT * cb.half.y
        {
            let t = Instant::now();
            let laid = principal_hypotheses(mb, &cb, &m.model.symmetries);
            stages.add_since("pose_hypotheses", t);
            accepted = self.coarse(view, k, &small, crop, &laid, stages, fail, &mut coarse);
        }
        if accepted {
            coarse.drain(..coarse.len() - 1);
        }
        let (accept, oov) = (
            self.settings.accept_pose_score,
            self.settings.max_out_of_view,
        );
        coarse.sort_by_key(|b| std::cmp::Reverse(rank(&b.score, accept, oov)));
        self.finish_two(view, k, &small, crop, coarse, stages)
    }

    /// A crop touching parts share (the segmenter found no edge between them) scores the right
    /// pose of any one part low: the other parts' points are unexplained. So, with PPF, when
    /// the best pose is not verified and leaves at least [`SPLIT_REST`] of the crop (and
    /// `min_points`) unexplained, the rest is registered on its own (the quick search: tens of
    /// milliseconds, where FPFH and RANSAC's seeds would double a slow pick). If a pose
    /// explains it (scoring `min_pose_score` on it) without explaining another part's points
    /// too (then both are poses of one part), it is another part, and what none of the parts
    /// explains is registered next, up to [`SPLIT_PARTS`] parts. Each part is then scored
    /// again on the crop less what the others explain. The nearest verified part (none: the
    /// best scored) is kept if it beats `first`, its score's `set_aside` saying how much of the
    /// crop went to the others. Free space and missing readings count as before, so a pose
    /// standing where the camera sees through it stays low however much of the crop is set
    /// aside. Off with `split_shared = false`.
    fn split_shared(
        &self,
        view: &View<'_>,
        crop: &PointCloud,
        first: Posed,
        stages: &mut StageTimes,
        log: &mut dyn FnMut(Outcome),
    ) -> Posed {
        let s = &self.settings;
        let Some(cam) = view.camera else {
            return first;
        };
        if !s.split_shared
            || s.method != PoseMethod::Ppf
            || verified(
                &first.score,
                s.accept_pose_score,
                self.settings.max_out_of_view,
            )
            || first.score.explained > 1.0 - SPLIT_REST
        {
            return first;
        }
        let size = (view.frame.cloud.width(), view.frame.cloud.height());
        let explained = |p: &Posed| {
            let m = &self.models[p.model];
            explained_points(
                cam,
                size,
                &m.model.dense,
                &p.pose,
                &crop.points,
                m.spacing,
                score_tolerance(m),
            )
        };
        let rest_of = |by: &[bool]| -> Vec<Point> {
            crop.points
                .iter()
                .zip(by)
                .filter(|(_, e)| !**e)
                .map(|(p, _)| *p)
                .collect()
        };
        // Parts found so far, each with the crop points it explains. Each new part is
        // registered on what none of the others explains, up to SPLIT_PARTS.
        let mut parts: Vec<(Posed, Vec<bool>)> = Vec::new();
        let by_first = explained(&first);
        parts.push((first, by_first));
        while parts.len() < SPLIT_PARTS {
            let covered: Vec<bool> = (0..crop.len())
                .map(|i| parts.iter().any(|(_, by)| by[i]))
                .collect();
            let rest = PointCloud::from_points(rest_of(&covered));
            if rest.len() < s.min_points || (rest.len() as f64) < SPLIT_REST * crop.len() as f64 {
                break;
            }
            let Some(next) = self.estimate_pose(
                view,
                &rest,
                Search::Quick,
                &mut PpfMemo::default(),
                stages,
                log,
            ) else {
                break;
            };
            if next.score.score < s.min_pose_score {
                break;
            }
            let by_next = explained(&next);
            // Two poses of one part (the rest was a part's own unexplained end) explain the
            // same points: no new part.
            let same = parts.iter().any(|(_, by)| {
                let both = by.iter().zip(&by_next).filter(|(a, b)| **a && **b).count();
                let own = by.iter().filter(|e| **e).count();
                both as f64 > SPLIT_OVERLAP * own as f64
            });
            if same {
                break;
            }
            parts.push((next, by_next));
        }
        let first = parts[0].0.clone();
        if parts.len() == 1 {
            return first;
        }
        // Each part scored on the crop less what the others explain.
        let n = crop.len().max(1) as f64;
        let mut scored: Vec<(Posed, &[bool])> = Vec::with_capacity(parts.len());
        for (i, (p, by)) in parts.iter().enumerate() {
            let others: Vec<bool> = (0..crop.len())
                .map(|j| parts.iter().enumerate().any(|(k, (_, b))| k != i && b[j]))
                .collect();
            let own = rest_of(&others);
            let m = &self.models[p.model];
            let score = Visibility {
                set_aside: (crop.len() - own.len()) as f64 / n,
                ..visibility_score(
                    &view.frame.cloud,
                    cam,
                    &m.model.dense,
                    &p.pose,
                    &own,
                    m.spacing,
                    score_tolerance(m),
                )
            };
            scored.push((Posed { score, ..p.clone() }, by.as_slice()));
        }
        // Verified parts: the nearest (the top of what each explains, as instances are
        // ranked), so that a far part sharing the mask is not picked over a near one. Else
        // the best scored.
        let top = |by: &[bool]| {
            let mut z: Vec<f32> = crop
                .points
                .iter()
                .zip(by)
                .filter(|(_, e)| **e)
                .map(|(p, _)| p.z)
                .collect();
            z.sort_by(f32::total_cmp);
            z.get(z.len() / 10).copied().unwrap_or(f32::INFINITY)
        };
        let accept = s.accept_pose_score;
        let nearest_verified = scored
            .iter()
            .filter(|(p, _)| verified(&p.score, accept, self.settings.max_out_of_view))
            .min_by(|a, b| top(a.1).total_cmp(&top(b.1)));
        let best = scored.iter().max_by(|a, b| {
            rank(&a.0.score, accept, self.settings.max_out_of_view).cmp(&rank(
                &b.0.score,
                accept,
                self.settings.max_out_of_view,
            ))
        });
        let Some(pick) = nearest_verified.or(best).map(|(p, _)| p.clone()) else {
            return first;
        };
        if better(
            &pick.score,
            &first.score,
            accept,
            self.settings.max_out_of_view,
        ) {
            pick
        } else {
            first
        }
    }

    /// Each of `inits` (model to camera) refined by the coarse ICP and scored, as refined and
    /// as given (ICP on a crop that pins down few directions, a patch of a tube or a ring, can
    /// slide a right hypothesis away), the better kept, pushed to `out`; true, and stops, once
    /// one scores `accept_pose_score`.
    #[allow(clippy::too_many_arguments)] // the try's context, from one caller
    fn coarse(
        &self,
        view: &View<'_>,
        k: usize,
        small: &PointCloud,
        crop: &PointCloud,
        inits: &[Isometry3<f64>],
        stages: &mut StageTimes,
        fail: &mut dyn FnMut(usize, binpick_pose::PoseError),
        out: &mut Vec<Posed>,
    ) -> bool {
        let accept = self.settings.accept_pose_score;
        let thinned = thin(small, COARSE_POINTS);
        let small = thinned.as_ref().unwrap_or(small);
        // Two hypotheses at a time, one a core (a subsampled crop is too small for ICP's own
        // threads), taken in their order: the result is the one-by-one loop's, and a verified
        // first one's partner is dropped.
        for pair in inits.chunks(2) {
            let t = Instant::now();
            let done: Vec<Tried> = match pair {
                [a, b] => {
                    let (x, y) = rayon::join(
                        || self.coarse_one(view, k, small, crop, a),
                        || self.coarse_one(view, k, small, crop, b),
                    );
                    vec![x, y]
                }
                _ => pair
                    .iter()
                    .map(|i| self.coarse_one(view, k, small, crop, i))
                    .collect(),
            };
            share_wall(stages, t, &done);
            for tried in done {
                match tried.posed {
                    Ok(p) => {
                        let verified = verified(&p.score, accept, self.settings.max_out_of_view);
                        out.push(p);
                        if verified {
                            return true;
                        }
                    }
                    Err(e) => fail(k, e),
                }
            }
        }
        false
    }

    /// One hypothesis's coarse ICP and score ([`Pipeline::coarse`]).
    fn coarse_one(
        &self,
        view: &View<'_>,
        k: usize,
        small: &PointCloud,
        crop: &PointCloud,
        init: &Isometry3<f64>,
    ) -> Tried {
        let accept = self.settings.accept_pose_score;
        let t = Instant::now();
        let refined = self.refine(k, small, init, COARSE);
        let refine_ms = ms_since(t);
        let t = Instant::now();
        let posed = refined.map(|r| {
            let p = self.posed(view, k, r, crop);
            // The hypothesis as given only competes when its refinement is not verified and
            // moved it (by half a voxel or 2 degrees: less, and the two would score alike).
            let moved = (r.transform.translation.vector - init.translation.vector).norm()
                > 0.5 * self.models[k].voxel as f64
                || r.transform.rotation.angle_to(&init.rotation) > MOVED_RAD;
            if verified(&p.score, accept, self.settings.max_out_of_view) || !moved {
                return p;
            }
            let raw = self.posed(
                view,
                k,
                IcpResult {
                    transform: *init,
                    ..r
                },
                crop,
            );
            if raw.score.score > p.score.score {
                raw
            } else {
                p
            }
        });
        Tried {
            posed,
            refine_ms,
            score_ms: ms_since(t),
        }
    }

    /// The best two of `coarse` (sorted, best first) refined to the voxel and scored, both at
    /// once, one a core; each keeps its coarse pose when the refinement scores lower or fails.
    fn finish_two(
        &self,
        view: &View<'_>,
        k: usize,
        small: &PointCloud,
        crop: &PointCloud,
        coarse: Vec<Posed>,
        stages: &mut StageTimes,
    ) -> Vec<Posed> {
        let one = |c: Posed| -> Tried {
            let t = Instant::now();
            let refined = self.refine(k, small, &c.pose, FINE);
            let refine_ms = ms_since(t);
            let t = Instant::now();
            let p = match refined {
                Ok(r) => {
                    let p = self.posed(view, k, r, crop);
                    if p.score.score >= c.score.score { p } else { c }
                }
                Err(_) => c,
            };
            Tried {
                posed: Ok(p),
                refine_ms,
                score_ms: ms_since(t),
            }
        };
        let t = Instant::now();
        let mut best = coarse.into_iter().take(2);
        let done: Vec<Tried> = match (best.next(), best.next()) {
            (Some(a), Some(b)) => {
                let (x, y) = rayon::join(|| one(a), || one(b));
                vec![x, y]
            }
            (Some(a), None) => vec![one(a)],
            _ => Vec::new(),
        };
        share_wall(stages, t, &done);
        done.into_iter().filter_map(|d| d.posed.ok()).collect()
    }

    /// ICP of the (subsampled) crop against model `k`'s prepared dense points from `init`
    /// (model to camera), through `schedule`: correspondence gates in voxels, with their
    /// iteration caps.
    fn refine(
        &self,
        k: usize,
        crop: &PointCloud,
        init: &Isometry3<f64>,
        schedule: &[(f64, usize)],
    ) -> std::result::Result<IcpResult, binpick_pose::PoseError> {
        let m = &self.models[k];
        let v = m.voxel as f64;
        let mut back = init.inverse();
        let mut last = None;
        for &(gate, iterations) in schedule {
            let r = icp_to(
                crop,
                &m.targets.dense,
                &back,
                &Icp {
                    method: IcpMethod::PointToPlane,
                    max_correspondence_distance: gate * v,
                    max_iterations: iterations,
                    // A micrometre and a thousandth of a degree: far below what the score or a
                    // gripper can tell.
                    translation_epsilon: 1e-6,
                    rotation_epsilon: 2e-5,
                    fitness_change: 1e-4,
                    rmse_change: 1e-6,
                    ..Default::default()
                },
            )?;
            back = r.transform;
            last = Some(r);
        }
        let r = last.ok_or_else(|| binpick_pose::PoseError::BadInput {
            op: "refine",
            msg: "no ICP stage ran".into(),
        })?;
        Ok(IcpResult {
            transform: r.transform.inverse(),
            ..r
        })
    }

    /// A refined pose of model `k`, scored against what the camera sees (without a camera,
    /// the fraction of the crop ICP explains).
    fn posed(&self, view: &View<'_>, k: usize, r: IcpResult, crop: &PointCloud) -> Posed {
        let m = &self.models[k];
        let tol = score_tolerance(m);
        let score = match view.camera {
            Some(cam) => visibility_score(
                &view.frame.cloud,
                cam,
                &m.model.dense,
                &r.transform,
                &crop.points,
                m.spacing,
                tol,
            ),
            None => Visibility {
                score: r.fitness,
                explained: r.fitness,
                ..Default::default()
            },
        };
        Posed {
            model: k,
            pose: r.transform,
            fitness: r.fitness,
            rmse: r.inlier_rmse,
            score,
        }
    }
}

/// A crop is one face seen alone, for the principal-axes hypotheses, when its third principal
/// extent is at most this fraction of its second (on curved parts the votes do better, and
/// the 24 more hypotheses only cost time).
const FLAT: f64 = 0.25;

/// How far, in metres, an observed depth may be from the posed model's to agree with it: the
/// model's voxel, at least 3 mm.
fn score_tolerance(m: &PreparedModel) -> f32 {
    m.voxel.max(0.003)
}

/// The share of a crop its best pose must leave unexplained for the rest to be registered as
/// another part's ([`Pipeline::split_shared`]).
const SPLIT_REST: f64 = 0.2;

/// The most of an earlier part's explained points a new part may explain too for the two to
/// be taken as two parts.
const SPLIT_OVERLAP: f64 = 0.1;

/// The most PPF clusters the last resort of a full search ranks ([`Pipeline::deeper`]).
const DEEP_HYPOTHESES: usize = 24;

/// How much more than `accept_pose_score` a pose from [`Pipeline::deeper`]'s clusters must
/// score to verify. On a pile of 16 boxes (`benches/poses`, frame 9), a box 9 cm off and
/// turned over, its visible end fitted and the rest hidden behind other parts, scored 0.88
/// from a cluster after the 8th in the third-nearest crop, and was picked over the nearest
/// box's right pose, unverified at 0.78; the bracket's true pose that these clusters are for
/// scores 0.93 (frame 11 of its piles).
const DEEP_MARGIN: f64 = 0.1;

/// Whether a pose's score verifies it: at least `accept`, with at most `max_out_of_view` of
/// the model's camera-facing surface outside the image (the score judges only what is in
/// view; `PipelineSettings::max_out_of_view`).
pub(super) fn verified(v: &Visibility, accept: f64, max_out_of_view: f64) -> bool {
    v.score >= accept && v.out_of_view <= max_out_of_view
}

/// Verified first, then by score.
pub(super) fn rank(v: &Visibility, accept: f64, max_out_of_view: f64) -> (bool, OrderedScore) {
    (verified(v, accept, max_out_of_view), OrderedScore(v.score))
}

/// Whether `a` ranks above `b` ([`rank`]).
pub(super) fn better(a: &Visibility, b: &Visibility, accept: f64, max_out_of_view: f64) -> bool {
    rank(a, accept, max_out_of_view) > rank(b, accept, max_out_of_view)
}

/// A score ordered by `total_cmp`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct OrderedScore(f64);

impl Eq for OrderedScore {}

impl PartialOrd for OrderedScore {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}

impl Ord for OrderedScore {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&o.0)
    }
}

/// What PPF's stage of a search found on one instance's crop, per model
/// ([`Pipeline::ppf_stage`]'s poses; `None`: not run, or it failed): the full search on a crop
/// the quick pass tried resumes after it instead of voting and refining again.
#[derive(Default)]
pub(super) struct PpfMemo(Vec<Option<Vec<Posed>>>);

/// One hypothesis tried on a core of its own: its pose (or why it failed) and its times.
struct Tried {
    posed: std::result::Result<Posed, binpick_pose::PoseError>,
    refine_ms: f64,
    score_ms: f64,
}

/// Adds the wall time since `t` to `pose_refine` and `pose_score`, shared as the tries' own
/// times are (run side by side, their sum would exceed the wall time).
fn share_wall(stages: &mut StageTimes, t: Instant, tried: &[Tried]) {
    let wall = ms_since(t);
    let refine: f64 = tried.iter().map(|d| d.refine_ms).sum();
    let total = refine + tried.iter().map(|d| d.score_ms).sum::<f64>();
    let share = if total > 0.0 { refine / total } else { 0.5 };
    stages.add("pose_refine", wall * share);
    stages.add("pose_score", wall * (1.0 - share));
}

/// The most parts one crop is split into ([`Pipeline::split_shared`]): three flat T-pieces
/// in one depth mask are common in their piles.
const SPLIT_PARTS: usize = 4;

/// How far, in radians (2 degrees), the coarse ICP must turn a hypothesis for the hypothesis
/// as given to be scored too.
const MOVED_RAD: f64 = 0.035;

/// ICP schedules (gate in voxels, iterations): a PPF hypothesis's first alignment (its
/// rotation is within an angle bin, 12 degrees), the finish of the best ones, and both at once.
const COARSE: &[(f64, usize)] = &[(3.0, 8)];
const FINE: &[(f64, usize)] = &[(1.5, 10), (1.0, 30)];
const FULL: &[(f64, usize)] = &[(3.0, 10), (1.5, 10), (1.0, 30)];

/// The crop on a voxel grid of `leaf` metres (ICP's source: the model's resolution, whatever
/// the camera's).
fn subsample(
    crop: &PointCloud,
    leaf: f32,
) -> std::result::Result<PointCloud, binpick_pose::PoseError> {
    let bare = PointCloud::from_points(crop.points.clone());
    Ok(voxel_grid(
        &bare,
        &VoxelGrid {
            leaf,
            min_points: 1,
        },
    )?)
}

/// The most crop points a hypothesis's coarse ICP aligns ([`Pipeline::coarse`]): a crop on
/// the voxel grid above this is thinned by a stride. The coarse pass only has to bring a
/// hypothesis within the fine gates and rank it; the fine ICP of the best two takes every
/// point.
const COARSE_POINTS: usize = 400;

/// Every `ceil(n / most)`-th point of `cloud` when it has more than `most`; `None` otherwise.
fn thin(cloud: &PointCloud, most: usize) -> Option<PointCloud> {
    let n = cloud.len();
    (n > most && most > 0).then(|| {
        PointCloud::from_points(
            cloud
                .points
                .iter()
                .step_by(n.div_ceil(most))
                .copied()
                .collect(),
        )
    })
}

/// The organized cloud's finite points within `radius` of `centre`, read every `stride`-th row
/// and column.
fn near_points(
    cloud: &OrganizedCloud,
    stride: usize,
    centre: &nalgebra::Point3<f64>,
    radius: f64,
) -> Vec<Point> {
    let c = centre.coords.cast::<f32>();
    let r2 = (radius * radius) as f32;
    let (w, s) = (cloud.width(), stride.max(1));
    let pts = &cloud.cloud().points;
    (0..cloud.height())
        .step_by(s)
        .flat_map(|y| pts[y * w..(y + 1) * w].iter().step_by(s))
        .copied()
        .filter(|p| binpick_cloud::is_finite(p) && (p.coords - c).norm_squared() <= r2)
        .collect()
}

/// The pixel stride at which the grasp checks read the scene: the largest whose pitch at depth
/// `z` (`stride x z / fx`) stays within `spacing`; 1 without a camera, a usable depth or a
/// spacing.
fn scene_stride(camera: Option<&CameraIntrinsics>, z: f64, spacing: f64) -> usize {
    match camera {
        Some(cam) if z > 0.0 && cam.fx > 0.0 && spacing > 0.0 => {
            let k = spacing * cam.fx.max(cam.fy) / z;
            if k.is_finite() {
                (k.floor() as usize).clamp(1, 64)
            } else {
                1
            }
        }
        _ => 1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plane `z` metres away, facing the camera, as the camera's organized cloud.
    fn plane(cam: &CameraIntrinsics, z: f64) -> std::result::Result<OrganizedCloud, String> {
        let pts = (0..cam.height)
            .flat_map(|y| (0..cam.width).map(move |x| (x, y)))
            .map(|(x, y)| {
                let d = cam.ray_dir(x, y);
                (d * (z / d.z)).cast::<f32>().into()
            })
            .collect();
        OrganizedCloud::new(cam.width, cam.height, PointCloud::from_points(pts))
            .map_err(|e| e.to_string())
    }

    fn camera(scale: f64) -> CameraIntrinsics {
        CameraIntrinsics {
            fx: 952.2 * scale,
            fy: 952.2 * scale,
            cx: 320.0 * scale,
            cy: 240.0 * scale,
            width: (640.0 * scale) as usize,
            height: (480.0 * scale) as usize,
        }
    }

    #[test]
    fn the_grasp_checks_count_about_the_same_points_at_any_resolution()
    -> std::result::Result<(), String> {
        let (z, spacing, r) = (0.8, 0.001, 0.02);
        let centre = nalgebra::Point3::new(0.0, 0.0, z);
        let count = |scale: f64, spacing: f64| -> std::result::Result<(usize, usize), String> {
            let cam = camera(scale);
            let stride = scene_stride(Some(&cam), z, spacing);
            Ok((
                near_points(&plane(&cam, z)?, stride, &centre, r).len(),
                stride,
            ))
        };
        let (vga, s_vga) = count(1.0, spacing)?;
        let (hd, s_hd) = count(2.25, spacing)?; // 1440 x 1080
        let (hd_all, s_all) = count(2.25, 0.0)?;
        // VGA's pitch at 0.8 m is 0.84 mm: every pixel; 2.25 times the focal length: every 2nd.
        assert_eq!((s_vga, s_hd, s_all), (1, 2, 1));
        let ratio = hd as f64 / vga as f64;
        assert!(
            (0.7..1.45).contains(&ratio),
            "{hd} points at 1080 rows against {vga} at 480"
        );
        assert!(hd_all > 3 * vga, "every pixel: {hd_all} against {vga}");
        Ok(())
    }

    #[test]
    fn the_scene_is_read_at_every_pixel_without_a_camera_or_a_depth() {
        let cam = camera(3.0);
        assert_eq!(scene_stride(None, 0.8, 0.001), 1);
        assert_eq!(scene_stride(Some(&cam), 0.0, 0.001), 1);
        assert_eq!(scene_stride(Some(&cam), f64::NAN, 0.001), 1);
        assert_eq!(scene_stride(Some(&cam), 1e-12, 0.001), 64, "clamped");
        assert_eq!(scene_stride(Some(&cam), 0.8, 0.0), 1);
    }
}
