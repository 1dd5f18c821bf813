//! Global registration by RANSAC on feature correspondences (as Open3D's
//! `registration_ransac_based_on_feature_matching` and PCL's `SampleConsensusPrerejective`):
//! 3-point samples, Open3D's edge-length and distance pre-checks, scoring by inlier count then
//! RMSE, early exit by confidence.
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

/// For each source feature, the nearest target feature (squared L2, exact search, ties to the
/// smaller index); with `mutual`, only pairs that are each other's nearest. Non-finite features
/// are skipped. Parallel and deterministic.
pub fn correspondences(source: &[Fpfh], target: &[Fpfh], mutual: bool) -> Vec<(usize, usize)> {
    let ok = |f: &Fpfh| f.iter().all(|v| v.is_finite());
    let nearest = |f: &Fpfh, set: &[Fpfh]| -> Option<usize> {
        let mut best: Option<(f32, usize)> = None;
        for (j, g) in set.iter().enumerate() {
            if !ok(g) {
                continue;
            }
            let d: f32 = f.iter().zip(g).map(|(a, b)| (a - b) * (a - b)).sum();
            if best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, j));
            }
        }
        best.map(|b| b.1)
    };
    let fwd: Vec<Option<usize>> = source
        .par_iter()
        .map(|f| if ok(f) { nearest(f, target) } else { None })
        .collect();
    let back: Vec<Option<usize>> = if mutual {
        target
            .par_iter()
            .map(|g| if ok(g) { nearest(g, source) } else { None })
            .collect()
    } else {
        Vec::new()
    };
    fwd.iter()
        .enumerate()
        .filter_map(|(i, j)| {
            let j = (*j)?;
            (!mutual || back[j] == Some(i)).then_some((i, j))
        })
        .collect()
}

fn splitmix(seed: u64, i: u64) -> u64 {
    let mut z = seed
        ^ i.wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(0x6A09_E667_F3BC_C909);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The transform that best aligns `source` to `target` by RANSAC over `corr` (source index,
/// target index). Fewer than 3 correspondences is an error; no acceptable sample gives the
/// identity with 0 inliers (a failed result, never a silent pose).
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
    let sp: Vec<Point3<f64>> = source.points.iter().map(|p| p.cast::<f64>()).collect();
    let tp: Vec<Point3<f64>> = target.points.iter().map(|p| p.cast::<f64>()).collect();
    let tree = KdTree::build(&target.points)?;
    let d = params.max_correspondence_distance;
    let score = |t: &Isometry3<f64>| -> (usize, f64) {
        let (mut k, mut s2) = (0usize, 0.0f64);
        for p in &sp {
            let q = t * p;
            let nb = tree.nearest_one(&q.cast::<f32>());
            let d2 = (tp[nb.index as usize] - q).norm_squared();
            if d2 <= d * d {
                k += 1;
                s2 += d2;
            }
        }
        (k, if k > 0 { (s2 / k as f64).sqrt() } else { 0.0 })
    };
    let trial = |it: usize| -> Option<(usize, f64, usize, Isometry3<f64>)> {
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
        let dst: Vec<Point3<f64>> = sample.iter().map(|&(_, j)| tp[j]).collect();
        let t = crate::register::kabsch(&src, &dst, None)?;
        if src.iter().zip(&dst).any(|(p, q)| (t * p - q).norm() > d) {
            return None;
        }
        let (k, rmse) = score(&t);
        Some((k, rmse, it, t))
    };
    const BATCH: usize = 256;
    let better = |x: &(usize, f64, usize, Isometry3<f64>),
                  y: &(usize, f64, usize, Isometry3<f64>)| {
        x.0 > y.0 || (x.0 == y.0 && (x.1 < y.1 || (x.1 == y.1 && x.2 < y.2)))
    };
    let mut best: Option<(usize, f64, usize, Isometry3<f64>)> = None;
    let mut needed = params.max_iterations;
    let mut done = 0;
    while done < needed.min(params.max_iterations) {
        let end = (done + BATCH).min(params.max_iterations);
        let found: Vec<_> = (done..end).into_par_iter().filter_map(trial).collect();
        for f in found {
            if best.as_ref().is_none_or(|b| better(&f, b)) {
                best = Some(f);
            }
        }
        done = end;
        if let Some(b) = &best {
            // Open3D's estimate: the inlier ratio over the correspondences' source points.
            let w = (b.0 as f64 / n as f64).clamp(1e-9, 1.0);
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
