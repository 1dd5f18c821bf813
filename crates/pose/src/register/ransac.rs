//! Global registration by RANSAC on feature correspondences (as Open3D's
//! `registration_ransac_based_on_feature_matching` and PCL's `SampleConsensusPrerejective`):
//! 3-point samples, Open3D's edge-length and distance pre-checks (and an optional normal check),
//! scoring by the number of correspondences the hypothesis explains (then their RMSE), as Open3D
//! does, early exit once an all-inlier sample has been drawn with the requested confidence. The
//! best few hypotheses are then re-fitted to all their inlier correspondences and re-ranked by
//! the geometric score over the whole source cloud (inlier points, then RMSE).
//!
//! Deterministic for a seed on any thread count: iteration `i` draws its sample from its own
//! generator seeded by `(seed, i)`; iterations run in fixed batches evaluated in parallel, and
//! the best is chosen by (inliers, then RMSE, then iteration index).

use binpick_cloud::{KdTree, PointCloud};
use nalgebra::{Isometry3, Point3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{PoseError, Result};
use crate::features::Fpfh;

/// RANSAC parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Ransac {
    /// A source point within this distance (metres) of a target point after the transform is an
    /// inlier (Open3D uses 1.5 x voxel).
    pub max_correspondence_distance: f64,
    /// Iteration cap.
    pub max_iterations: usize,
    /// Stop once a sample free of outliers has been drawn with this probability.
    pub confidence: f64,
    /// Edge-length check: corresponding sample edges must agree within this ratio (0.9).
    pub edge_length_ratio: f64,
    /// Normal check: with `Some(deg)`, a sample is rejected unless each source normal, rotated,
    /// is within `deg` degrees of its target's normal (both clouds then need normals).
    pub normal_angle_deg: Option<f64>,
    /// Seed.
    pub seed: u64,
}

impl Default for Ransac {
    fn default() -> Self {
        Ransac {
            max_correspondence_distance: 0.0075,
            max_iterations: 100_000,
            confidence: 0.999,
            edge_length_ratio: 0.9,
            normal_angle_deg: None,
            seed: 1,
        }
    }
}

/// What RANSAC found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacResult {
    /// Source to target.
    pub transform: Isometry3<f64>,
    /// Source points within the distance of a target point.
    pub inliers: usize,
    /// `inliers` over the source's size.
    pub fitness: f64,
    /// RMS distance of the inliers, metres.
    pub inlier_rmse: f64,
    /// Iterations run.
    pub iterations: usize,
}

/// How feature correspondences are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(default)]
pub struct Matching {
    /// Keep only pairs that are each other's nearest.
    pub mutual: bool,
    /// Lowe's ratio test: keep a pair only when its distance is below this fraction of the
    /// distance to the second-nearest target feature (e.g. 0.9). `None` keeps every pair.
    pub ratio: Option<f32>,
}

/// For each source feature, the nearest target feature (squared L2, exact search, ties to the
/// smaller index); with `mutual`, only pairs that are each other's nearest. Non-finite features
/// are skipped. Parallel and deterministic.
pub fn correspondences(source: &[Fpfh], target: &[Fpfh], mutual: bool) -> Vec<(usize, usize)> {
    match_features(
        source,
        target,
        &Matching {
            mutual,
            ratio: None,
        },
    )
}

/// The two nearest features of `set` to `f` (squared distance, index), ties to the smaller index.
fn nearest2(f: &Fpfh, set: &[Fpfh], ok: &[bool]) -> [Option<(f32, usize)>; 2] {
    let mut best: [Option<(f32, usize)>; 2] = [None, None];
    for (j, g) in set.iter().enumerate() {
        if !ok[j] {
            continue;
        }
        let d: f32 = f.iter().zip(g).map(|(a, b)| (a - b) * (a - b)).sum();
        if best[0].is_none_or(|(bd, _)| d < bd) {
            best[1] = best[0];
            best[0] = Some((d, j));
        } else if best[1].is_none_or(|(bd, _)| d < bd) {
            best[1] = Some((d, j));
        }
    }
    best
}

/// Feature correspondences (source index, target index) under `m`; see [`Matching`]. An exact
/// search: at the few thousand features per cloud that registration uses, a linear scan over
/// 33-D descriptors beats a kd-tree (whose pruning fails in 33 dimensions).
pub fn match_features(source: &[Fpfh], target: &[Fpfh], m: &Matching) -> Vec<(usize, usize)> {
    let finite = |set: &[Fpfh]| -> Vec<bool> {
        set.iter()
            .map(|f| f.iter().all(|v| v.is_finite()))
            .collect()
    };
    let (sok, tok) = (finite(source), finite(target));
    let fwd: Vec<Option<usize>> = source
        .par_iter()
        .zip(sok.par_iter())
        .with_min_len(64)
        .map(|(f, &ok)| {
            if !ok {
                return None;
            }
            let [first, second] = nearest2(f, target, &tok);
            let (d1, j) = first?;
            match (m.ratio, second) {
                // Squared distances: compare against ratio².
                (Some(r), Some((d2, _))) if d1 >= r * r * d2 => None,
                _ => Some(j),
            }
        })
        .collect();
    let back: Vec<Option<usize>> = if m.mutual {
        target
            .par_iter()
            .zip(tok.par_iter())
            .with_min_len(64)
            .map(|(g, &ok)| {
                if ok {
                    nearest2(g, source, &sok)[0].map(|b| b.1)
                } else {
                    None
                }
            })
            .collect()
    } else {
        Vec::new()
    };
    fwd.iter()
        .enumerate()
        .filter_map(|(i, j)| {
            let j = (*j)?;
            (!m.mutual || back[j] == Some(i)).then_some((i, j))
        })
        .collect()
}

/// A hypothesis: correspondence inliers, their RMSE, the iteration that drew it, the transform.
#[derive(Clone, Copy)]
struct Candidate {
    k: usize,
    rmse: f64,
    it: usize,
    t: Isometry3<f64>,
}

impl Candidate {
    /// More inliers, then lower RMSE, then the earlier iteration.
    fn better(&self, o: &Candidate) -> bool {
        self.k > o.k
            || (self.k == o.k && (self.rmse < o.rmse || (self.rmse == o.rmse && self.it < o.it)))
    }
}

/// The random bits of iteration `i` (a SplitMix64 key of seed and iteration, so iterations are
/// independent and any thread count draws the same samples).
fn splitmix(seed: u64, i: u64) -> u64 {
    use binpick_cloud::rng::{GOLDEN_GAMMA, fmix64};
    fmix64(
        seed ^ i
            .wrapping_mul(GOLDEN_GAMMA)
            .wrapping_add(0x6A09_E667_F3BC_C909),
    )
}

/// The transform that best aligns `source` to `target` by RANSAC over `corr` (source index,
/// target index). Fewer than 3 correspondences is an error; no acceptable sample gives the
/// identity with 0 inliers (a failed result, never a silent pose).
// Long on purpose: Open3D's RANSAC loop (sample, edge-length and distance checks, score,
// early exit) and the re-fit of the best hypotheses, in one parallel pass whose per-iteration
// state (seeds, the shared best) would otherwise be threaded through several functions.
pub fn ransac(
    source: &PointCloud,
    target: &PointCloud,
    corr: &[(usize, usize)],
    params: &Ransac,
) -> Result<RansacResult> {
    if !(params.max_correspondence_distance.is_finite() && params.max_correspondence_distance > 0.0)
    {
        return Err(PoseError::InvalidParameter {
            name: "max_correspondence_distance",
            value: params.max_correspondence_distance.to_string(),
            reason: "must be a positive finite number of metres".into(),
        });
    }
    let conf_ok = params.confidence > 0.0 && params.confidence < 1.0;
    let ratio_ok = params.edge_length_ratio > 0.0 && params.edge_length_ratio <= 1.0;
    if !conf_ok || !ratio_ok || params.max_iterations == 0 {
        return Err(PoseError::InvalidParameter {
            name: "confidence/edge_length_ratio/max_iterations",
            value: format!(
                "{}/{}/{}",
                params.confidence, params.edge_length_ratio, params.max_iterations
            ),
            reason: "confidence in (0,1), ratio in (0,1], at least 1 iteration".into(),
        });
    }
    if corr.len() < 3 {
        return Err(PoseError::BadInput {
            op: "RANSAC",
            msg: format!("needs at least 3 correspondences, got {}", corr.len()),
        });
    }
    let n = source.len();
    if corr.iter().any(|&(i, j)| i >= n || j >= target.len()) {
        return Err(PoseError::BadInput {
            op: "RANSAC",
            msg: "a correspondence indexes past a cloud".into(),
        });
    }
    if !source.is_dense() || !target.is_dense() {
        return Err(PoseError::BadInput {
            op: "RANSAC",
            msg: "clouds must be finite (filter NaN points first)".into(),
        });
    }
    let normal_cos = match params.normal_angle_deg {
        None => None,
        Some(a) if a.is_finite() && a > 0.0 && a <= 180.0 => {
            let (Some(sn), Some(tn)) = (source.normals.as_ref(), target.normals.as_ref()) else {
                return Err(PoseError::BadInput {
                    op: "RANSAC",
                    msg: "the normal-angle check needs normals on both clouds".into(),
                });
            };
            Some((a.to_radians().cos(), sn, tn))
        }
        Some(a) => {
            return Err(PoseError::InvalidParameter {
                name: "normal_angle_deg",
                value: a.to_string(),
                reason: "must be in (0, 180] degrees".into(),
            });
        }
    };
    let sp: Vec<Point3<f64>> = source.points.iter().map(|p| p.cast::<f64>()).collect();
    let tp: Vec<Point3<f64>> = target.points.iter().map(|p| p.cast::<f64>()).collect();
    let tree = KdTree::build(&target.points)?;
    let d = params.max_correspondence_distance;
    // Geometric score: source points within `d` of a target point (count, RMSE).
    let score = |t: &Isometry3<f64>| -> (usize, f64) {
        let (k, s2) = sp
            .par_iter()
            .with_min_len(1024)
            .map(|p| {
                let q = t * p;
                let nb = tree.nearest_one(&q.cast::<f32>());
                let d2 = (tp[nb.index as usize] - q).norm_squared();
                if d2 <= d * d { (1usize, d2) } else { (0, 0.0) }
            })
            .collect::<Vec<_>>()
            .into_iter()
            .fold((0usize, 0.0f64), |a, b| (a.0 + b.0, a.1 + b.1));
        (k, if k > 0 { (s2 / k as f64).sqrt() } else { 0.0 })
    };
    // Correspondence score (Open3D's): correspondences within `d` after the transform.
    let corr_inliers = |t: &Isometry3<f64>| -> (usize, f64) {
        let (mut k, mut s2) = (0usize, 0.0f64);
        for &(i, j) in corr {
            let d2 = (t * sp[i] - tp[j]).norm_squared();
            if d2 <= d * d {
                k += 1;
                s2 += d2;
            }
        }
        (k, if k > 0 { (s2 / k as f64).sqrt() } else { 0.0 })
    };
    let trial = |it: usize| -> Option<Candidate> {
        let mut s = splitmix(params.seed, it as u64);
        let mut pick = || {
            s = splitmix(s, 1);
            (s % corr.len() as u64) as usize
        };
        let (a, b, c) = (pick(), pick(), pick());
        if a == b || b == c || a == c {
            return None;
        }
        let sample = [corr[a], corr[b], corr[c]];
        for x in 0..3 {
            for y in x + 1..3 {
                let ds = (sp[sample[x].0] - sp[sample[y].0]).norm();
                let dt = (tp[sample[x].1] - tp[sample[y].1]).norm();
                if ds < params.edge_length_ratio * dt || dt < params.edge_length_ratio * ds {
                    return None;
                }
            }
        }
        let src: Vec<Point3<f64>> = sample.iter().map(|&(i, _)| sp[i]).collect();
        // Degenerate samples (coincident or collinear points) do not fix a rotation.
        let (e1, e2) = (src[1] - src[0], src[2] - src[0]);
        let longest = e1
            .norm_squared()
            .max(e2.norm_squared())
            .max((src[2] - src[1]).norm_squared());
        if e1.cross(&e2).norm().partial_cmp(&(1e-3 * longest)) != Some(std::cmp::Ordering::Greater)
        {
            return None;
        }
        let dst: Vec<Point3<f64>> = sample.iter().map(|&(_, j)| tp[j]).collect();
        let t = crate::register::kabsch(&src, &dst, None)?;
        if src.iter().zip(&dst).any(|(p, q)| (t * p - q).norm() > d) {
            return None;
        }
        if let Some((cos, sn, tn)) = &normal_cos {
            let bad = sample.iter().any(|&(i, j)| {
                let a = t.rotation * sn[i].cast::<f64>();
                let b = tn[j].cast::<f64>();
                a.dot(&b) < *cos * a.norm() * b.norm() || !a.dot(&b).is_finite()
            });
            if bad {
                return None;
            }
        }
        let (k, rmse) = corr_inliers(&t);
        Some(Candidate { k, rmse, it, t })
    };
    const BATCH: usize = 256;
    // The best few by correspondence score, re-ranked geometrically at the end.
    const KEEP: usize = 16;
    let mut top: Vec<Candidate> = Vec::with_capacity(KEEP + 1);
    let mut needed = params.max_iterations;
    let mut done = 0;
    while done < needed.min(params.max_iterations) {
        let end = (done + BATCH).min(params.max_iterations);
        let found: Vec<Candidate> = (done..end).into_par_iter().filter_map(trial).collect();
        for f in found {
            if top.len() < KEEP || f.better(&top[top.len() - 1]) {
                let at = top.iter().position(|b| f.better(b)).unwrap_or(top.len());
                top.insert(at, f);
                top.truncate(KEEP);
            }
        }
        done = end;
        if let Some(b) = top.first() {
            // The probability that a sample is all inliers: (inlier correspondences / all)^3.
            let w = (b.k as f64 / corr.len() as f64).clamp(1e-9, 1.0);
            let p3 = w.powi(3);
            if p3 >= 1.0 - 1e-12 {
                break;
            }
            let k = ((1.0 - params.confidence).ln() / (1.0 - p3).ln()).ceil();
            if k.is_finite() && k >= 0.0 {
                needed = needed.min(k as usize);
            }
        }
    }
    // Local optimisation: re-fit each kept candidate to all its inlier correspondences (twice),
    // then choose by the geometric score over the whole source cloud.
    let refine = |c: &Candidate| -> Isometry3<f64> {
        let mut t = c.t;
        for _ in 0..2 {
            let (a, b): (Vec<Point3<f64>>, Vec<Point3<f64>>) = corr
                .iter()
                .filter(|&&(i, j)| (t * sp[i] - tp[j]).norm_squared() <= d * d)
                .map(|&(i, j)| (sp[i], tp[j]))
                .unzip();
            match crate::register::kabsch(&a, &b, None) {
                Some(n) if corr_inliers(&n).0 >= corr_inliers(&t).0 => t = n,
                _ => break,
            }
        }
        t
    };
    // Both directions count: source points near the target, and target points near the
    // source (what tells a partial view's right pose from one that explains only part of it).
    let stree = KdTree::build(&source.points)?;
    let back = |t: &Isometry3<f64>| -> usize {
        let inv = t.inverse();
        tp.par_iter()
            .with_min_len(1024)
            .filter(|q| {
                let p = inv * *q;
                let nb = stree.nearest_one(&p.cast::<f32>());
                (sp[nb.index as usize] - p).norm_squared() <= d * d
            })
            .count()
    };
    let mut best: Option<(usize, f64, usize, Isometry3<f64>)> = None;
    let mut chosen: Option<(usize, f64, usize, Isometry3<f64>)> = None;
    for c in &top {
        let t = refine(c);
        let (k, rmse) = score(&t);
        let f = (k + back(&t), rmse, c.it, t);
        let better = |x: &(usize, f64, usize, Isometry3<f64>),
                      y: &(usize, f64, usize, Isometry3<f64>)| {
            x.0 > y.0 || (x.0 == y.0 && (x.1 < y.1 || (x.1 == y.1 && x.2 < y.2)))
        };
        if best.as_ref().is_none_or(|b| better(&f, b)) {
            best = Some(f);
            chosen = Some((k, rmse, c.it, t));
        }
    }
    let best = chosen;
    Ok(match best {
        Some((k, rmse, _, t)) => RansacResult {
            transform: t,
            inliers: k,
            fitness: k as f64 / n as f64,
            inlier_rmse: rmse,
            iterations: done,
        },
        None => RansacResult {
            transform: Isometry3::identity(),
            inliers: 0,
            fitness: 0.0,
            inlier_rmse: 0.0,
            iterations: done,
        },
    })
}
