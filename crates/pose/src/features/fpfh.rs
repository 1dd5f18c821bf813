//! Fast Point Feature Histograms (Rusu et al. 2009) with PCL's definition (`FPFHEstimation`):
//! 33 bins, three sub-histograms of 11 (angle f1 = atan2, f2 and f3 = cosines), each summing to
//! 100; a point's FPFH is the sum of its neighbours' SPFHs weighted by 1 / squared distance and
//! normalised, its own SPFH left out.
//!
//! Open3D's `compute_fpfh_feature` differs: it adds the point's own SPFH to the normalised sum,
//! so its sub-histograms sum to 200, and it normalises each SPFH differently. Features from the
//! two libraries are not interchangeable; these match PCL 1.13 (tested on bunny.pcd).

use binpick_cloud::{KdTree, Point, PointCloud, is_finite};
use nalgebra::Vector3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{PoseError, Result};

/// Bins per sub-histogram.
pub const BINS: usize = 11;

/// One 33-bin FPFH descriptor: `[f1 (11), f2 (11), f3 (11)]`, each part summing to 100 (or all
/// NaN for a point whose neighbourhood gives no feature).
pub type Fpfh = [f32; 3 * BINS];

/// FPFH parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FpfhParams {
    /// Neighbourhood radius, metres (PCL's `setRadiusSearch`), positive. Typically 5 x voxel.
    pub radius: f32,
}

impl Default for FpfhParams {
    fn default() -> Self {
        FpfhParams { radius: 0.025 }
    }
}

/// PCL's `computePairFeatures`: `(f1, f2, f3, f4)` of the pair `(p1, n1)`, `(p2, n2)`, or `None`
/// for coincident points or a degenerate frame. f1 in `[-π, π]`, f2 and f3 in `[-1, 1]`, f4 the
/// distance.
pub fn pair_features(
    p1: &Vector3<f32>,
    n1: &Vector3<f32>,
    p2: &Vector3<f32>,
    n2: &Vector3<f32>,
) -> Option<[f32; 4]> {
    let mut dp = p2 - p1;
    let f4 = dp.norm();
    if f4 == 0.0 {
        return None;
    }
    let (mut a, mut b) = (*n1, *n2);
    let angle1 = a.dot(&dp) / f4;
    let angle2 = b.dot(&dp) / f4;
    // PCL swaps when acos(|angle1|) > acos(|angle2|). acos is decreasing with slope <= -1, so
    // cosines further apart than 1e-4 give angles that differ after rounding and the magnitudes
    // decide; only near-equal cosines (where rounding may tie the angles) need the acos.
    let (c1, c2) = (angle1.abs(), angle2.abs());
    let swap = if (c1 - c2).abs() > 1e-4 {
        c1 < c2
    } else {
        c1.acos() > c2.acos()
    };
    let f3 = if swap {
        std::mem::swap(&mut a, &mut b);
        dp = -dp;
        -angle2
    } else {
        angle1
    };
    let v = dp.cross(&a);
    let vn = v.norm();
    if vn == 0.0 {
        return None;
    }
    let v = v / vn;
    let w = a.cross(&v);
    let f2 = v.dot(&b);
    let f1 = w.dot(&b).atan2(a.dot(&b));
    Some([f1, f2, f3, f4])
}

fn bin(v: f32, lo: f32, bins_per_unit: f32) -> usize {
    // floor, then clamped to [0, BINS-1] as PCL does: after max(0) the cast truncates, which is floor.
    let h = (v - lo) * bins_per_unit;
    if h.is_nan() {
        0
    } else {
        (h.max(0.0) as usize).min(BINS - 1)
    }
}

/// Bins per radian of f1 and per unit of f2, f3.
const F1_SCALE: f32 = BINS as f32 / (2.0 * std::f32::consts::PI);
const F23_SCALE: f32 = BINS as f32 / 2.0;

/// FPFH of every point of `cloud` (which needs normals), in input order. Points that are not
/// finite, have a non-finite normal, or have no usable neighbour get an all-NaN descriptor.
/// Parallel and identical for any thread count.
pub fn compute_fpfh(cloud: &PointCloud, params: &FpfhParams) -> Result<Vec<Fpfh>> {
    fpfh(cloud, None, params)
}

/// FPFH at the given points of `cloud` only (indices into it, e.g. from
/// [`crate::keypoints`]), one descriptor per index, in the order given. The SPFHs are computed
/// only for the keypoints' neighbours, so this is cheaper than [`compute_fpfh`] when the
/// keypoints are few; each descriptor equals [`compute_fpfh`]'s at that point.
pub fn compute_fpfh_at(
    cloud: &PointCloud,
    keypoints: &[usize],
    params: &FpfhParams,
) -> Result<Vec<Fpfh>> {
    if let Some(&i) = keypoints.iter().find(|&&i| i >= cloud.len()) {
        return Err(PoseError::BadInput {
            op: "FPFH",
            msg: format!(
                "keypoint index {i} is past the cloud's {} points",
                cloud.len()
            ),
        });
    }
    fpfh(cloud, Some(keypoints), params)
}

// Long on purpose: PCL's two passes (SPFH of every needed point, then the weighted sum over
// neighbours) share one kd-tree and one neighbour cache; each pass reads best next to the other.
fn fpfh(cloud: &PointCloud, keypoints: Option<&[usize]>, params: &FpfhParams) -> Result<Vec<Fpfh>> {
    if !(params.radius.is_finite() && params.radius > 0.0) {
        return Err(PoseError::InvalidParameter {
            name: "radius",
            value: params.radius.to_string(),
            reason: "must be a positive finite number of metres".into(),
        });
    }
    cloud.validate()?;
    let Some(normals) = cloud.normals.as_ref() else {
        return Err(PoseError::BadInput {
            op: "FPFH",
            msg: "the cloud has no normals; estimate them first".into(),
        });
    };
    let (pts, idx) = cloud.without_non_finite();
    let nrm: Vec<Vector3<f32>> = idx.iter().map(|&i| normals[i]).collect();
    if pts.is_empty() {
        return Err(PoseError::BadInput {
            op: "FPFH",
            msg: format!("no finite points among {}", cloud.len()),
        });
    }
    let p: &[Point] = &pts.points;
    let tree = KdTree::build(p)?;
    let ok: Vec<bool> = nrm
        .iter()
        .map(|n| n.iter().all(|v| v.is_finite()))
        .collect();
    let valid = |i: usize| ok[i];
    let radius = |q: &Point| tree.within_radius_unsorted(q, params.radius);
    // Compact index of each input point (usize::MAX for non-finite ones).
    let mut compact = vec![usize::MAX; cloud.len()];
    for (k, &i) in idx.iter().enumerate() {
        compact[i] = k;
    }
    // The query points (compact indices) and their neighbourhoods (the point itself included,
    // as PCL's radius search returns it).
    let queries: Vec<usize> = match keypoints {
        None => (0..p.len()).collect(),
        Some(k) => k
            .iter()
            .map(|&i| compact[i])
            .filter(|&c| c != usize::MAX)
            .collect(),
    };
    let qnbrs: Vec<Vec<binpick_cloud::Neighbour>> = queries
        .par_iter()
        .with_min_len(256)
        .map(|&q| radius(&p[q]))
        .collect();
    // Neighbourhoods of every point whose SPFH is needed: all points, or the queries' neighbours.
    let spfh_of = |i: usize, nb: &[binpick_cloud::Neighbour]| -> Option<Fpfh> {
        if !valid(i) || nb.len() < 2 {
            return None;
        }
        // Each pair adds 100 / (n - 1), n counting the point itself.
        let incr = 100.0 / (nb.len() - 1) as f32;
        let mut h = [0.0f32; 3 * BINS];
        for n in nb {
            let j = n.index as usize;
            if j == i || !valid(j) {
                continue;
            }
            if let Some([f1, f2, f3, _]) =
                pair_features(&p[i].coords, &nrm[i], &p[j].coords, &nrm[j])
            {
                h[bin(f1, -std::f32::consts::PI, F1_SCALE)] += incr;
                h[BINS + bin(f2, -1.0, F23_SCALE)] += incr;
                h[2 * BINS + bin(f3, -1.0, F23_SCALE)] += incr;
            }
        }
        Some(h)
    };
    let spfh: Vec<Option<Fpfh>> = match keypoints {
        None => (0..p.len())
            .into_par_iter()
            .with_min_len(256)
            .map(|i| spfh_of(i, &qnbrs[i]))
            .collect(),
        Some(_) => {
            let mut needed = vec![false; p.len()];
            for nb in &qnbrs {
                for n in nb {
                    needed[n.index as usize] = true;
                }
            }
            needed
                .par_iter()
                .enumerate()
                .with_min_len(256)
                .map(|(i, &need)| {
                    if need {
                        spfh_of(i, &radius(&p[i]))
                    } else {
                        None
                    }
                })
                .collect()
        }
    };
    let fpfh: Vec<Fpfh> = queries
        .par_iter()
        .zip(qnbrs.par_iter())
        .with_min_len(256)
        .map(|(&i, nb)| {
            let mut out = [0.0f32; 3 * BINS];
            if !is_finite(&p[i]) || !valid(i) {
                return [f32::NAN; 3 * BINS];
            }
            let mut sums = [0.0f32; 3];
            for n in nb {
                if n.dist2 == 0.0 {
                    continue; // the point itself (and exact duplicates), as in PCL
                }
                let Some(h) = &spfh[n.index as usize] else {
                    continue;
                };
                let w = 1.0 / n.dist2;
                for (part, s) in sums.iter_mut().enumerate() {
                    let (o, hp) = (
                        &mut out[part * BINS..(part + 1) * BINS],
                        &h[part * BINS..(part + 1) * BINS],
                    );
                    let mut acc = 0.0f32;
                    for (o, &v) in o.iter_mut().zip(hp) {
                        let x = v * w;
                        *o += x;
                        acc += x;
                    }
                    *s += acc;
                }
            }
            if sums.iter().all(|&s| s == 0.0) {
                return [f32::NAN; 3 * BINS];
            }
            for b in 0..3 * BINS {
                let s = sums[b / BINS];
                if s != 0.0 {
                    out[b] *= 100.0 / s;
                }
            }
            out
        })
        .collect();
    // Back to the requested positions: non-finite points get NaN.
    Ok(match keypoints {
        None => {
            let mut all = vec![[f32::NAN; 3 * BINS]; cloud.len()];
            for (k, &i) in idx.iter().enumerate() {
                all[i] = fpfh[k];
            }
            all
        }
        Some(k) => {
            let mut it = fpfh.into_iter();
            k.iter()
                .map(|&i| {
                    if compact[i] == usize::MAX {
                        [f32::NAN; 3 * BINS]
                    } else {
                        it.next().unwrap_or([f32::NAN; 3 * BINS])
                    }
                })
                .collect()
        }
    })
}
