//! Keypoints: the subset of a cloud's points at which features are computed, so that FPFH and
//! correspondence search need not run on every point.
//!
//! - [`voxel_keypoints`]: per voxel, the input point nearest to the voxel's centroid (an evenly
//!   spread subset of real points, unlike a voxel grid's synthetic centroids).
//! - [`iss_keypoints`]: Intrinsic Shape Signatures (Zhong 2009), as Open3D's
//!   `compute_iss_keypoints`: points whose neighbourhood scatter has well-separated eigenvalues,
//!   kept where the smallest eigenvalue is a local maximum.
//!
//! Both return sorted indices into the input cloud and are deterministic on any thread count.

use binpick_cloud::filter::{VoxelGrid, voxel_grid};
use binpick_cloud::normals::covariance_about;
use binpick_cloud::{KdTree, PointCloud};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{PoseError, Result};

fn finite_tree(cloud: &PointCloud, op: &'static str) -> Result<(PointCloud, Vec<usize>, KdTree)> {
    cloud.validate()?;
    let (pts, idx) = cloud.without_non_finite();
    if pts.is_empty() {
        return Err(PoseError::BadInput {
            op,
            msg: format!("no finite points among {}", cloud.len()),
        });
    }
    let tree = KdTree::build(&pts.points)?;
    Ok((pts, idx, tree))
}

/// Per voxel of edge `leaf`, the index of the input point nearest to the voxel's centroid (ties
/// to the smaller index).
pub fn voxel_keypoints(cloud: &PointCloud, leaf: f32) -> Result<Vec<usize>> {
    let (pts, idx, tree) = finite_tree(cloud, "voxel keypoints")?;
    let grid = voxel_grid(
        &PointCloud::from_points(pts.points.clone()),
        &VoxelGrid {
            leaf,
            min_points: 1,
        },
    )?;
    let mut out: Vec<usize> = grid
        .points
        .par_iter()
        .map(|c| {
            // Sorted by (distance, index): among equidistant points the smaller index wins.
            let nb = tree.nearest_k(c, 4);
            idx[nb.first().map_or(0, |n| n.index as usize)]
        })
        .collect();
    out.sort_unstable();
    out.dedup();
    Ok(out)
}

/// ISS parameters (Open3D's names and defaults where it has them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct IssParams {
    /// Neighbourhood radius of the scatter matrix, metres (typically 3-6 x the point spacing).
    pub salient_radius: f32,
    /// Non-maximum suppression radius, metres.
    pub non_max_radius: f32,
    /// Keep a point only if `λ2 / λ1` is below this.
    pub gamma_21: f64,
    /// ... and `λ3 / λ2` is below this.
    pub gamma_32: f64,
    /// Fewer neighbours than this and the point is no keypoint.
    pub min_neighbours: usize,
}

impl Default for IssParams {
    fn default() -> Self {
        IssParams {
            salient_radius: 0.015,
            non_max_radius: 0.015,
            gamma_21: 0.975,
            gamma_32: 0.975,
            min_neighbours: 5,
        }
    }
}

/// ISS keypoints of `cloud`; see the module doc. Ties in saliency go to the smaller index.
pub fn iss_keypoints(cloud: &PointCloud, params: &IssParams) -> Result<Vec<usize>> {
    for (name, r) in [
        ("salient_radius", params.salient_radius),
        ("non_max_radius", params.non_max_radius),
    ] {
        if !(r.is_finite() && r > 0.0) {
            return Err(PoseError::InvalidParameter {
                name,
                value: r.to_string(),
                reason: "must be a positive finite number of metres".into(),
            });
        }
    }
    for (name, g) in [("gamma_21", params.gamma_21), ("gamma_32", params.gamma_32)] {
        if !(g.is_finite() && g > 0.0 && g <= 1.0) {
            return Err(PoseError::InvalidParameter {
                name,
                value: g.to_string(),
                reason: "must be in (0, 1]".into(),
            });
        }
    }
    let (pts, idx, tree) = finite_tree(cloud, "ISS keypoints")?;
    let p = &pts.points;
    // Saliency (the smallest eigenvalue) of each candidate, or None.
    let saliency: Vec<Option<f64>> = p
        .par_iter()
        .with_min_len(256)
        .map(|q| {
            let nb = tree.within_radius_unsorted(q, params.salient_radius);
            if nb.len() < params.min_neighbours.max(3) {
                return None;
            }
            let cov = covariance_about(q, nb.iter().map(|n| p[n.index as usize]))?;
            let mut e: Vec<f64> = cov.symmetric_eigenvalues().iter().copied().collect();
            e.sort_by(|a, b| b.total_cmp(a));
            let (l1, l2, l3) = (e[0], e[1], e[2]);
            (l1 > 0.0 && l2 > 0.0 && l2 / l1 < params.gamma_21 && l3 / l2 < params.gamma_32)
                .then_some(l3)
        })
        .collect();
    let mut out: Vec<usize> = (0..p.len())
        .into_par_iter()
        .with_min_len(256)
        .filter(|&i| {
            let Some(s) = saliency[i] else { return false };
            tree.within_radius_unsorted(&p[i], params.non_max_radius)
                .iter()
                .all(|n| {
                    let j = n.index as usize;
                    match saliency[j] {
                        Some(t) if j != i => s > t || (s == t && i < j),
                        _ => true,
                    }
                })
        })
        .map(|i| idx[i])
        .collect();
    out.sort_unstable();
    Ok(out)
}

/// Which points get features.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum KeypointMethod {
    /// Every point (of the voxel-grid cloud registration works on).
    #[default]
    All,
    /// [`voxel_keypoints`] with this leaf, metres.
    Voxel {
        /// Voxel edge, metres.
        leaf: f32,
    },
    /// [`iss_keypoints`].
    Iss(IssParams),
}

impl std::str::FromStr for KeypointMethod {
    type Err = PoseError;

    /// `all`, `voxel:LEAF` or `iss:RADIUS` (metres; ISS with the salient and non-maximum radii
    /// both `RADIUS`), as `binpick register --keypoints` and the Python `keypoints=` spell it.
    fn from_str(s: &str) -> Result<KeypointMethod> {
        let bad = |reason: &str| PoseError::InvalidParameter {
            name: "keypoints",
            value: s.to_string(),
            reason: reason.to_string(),
        };
        let metres = |v: &str| -> Result<f32> {
            v.trim()
                .parse::<f32>()
                .map_err(|_| bad("the number after the colon must be metres, e.g. voxel:0.005"))
        };
        match s.trim().split_once(':') {
            None if s.trim() == "all" => Ok(KeypointMethod::All),
            Some(("voxel", v)) => Ok(KeypointMethod::Voxel { leaf: metres(v)? }),
            Some(("iss", v)) => {
                let r = metres(v)?;
                Ok(KeypointMethod::Iss(IssParams {
                    salient_radius: r,
                    non_max_radius: r,
                    ..Default::default()
                }))
            }
            _ => Err(bad("expected all, voxel:LEAF or iss:RADIUS")),
        }
    }
}

impl KeypointMethod {
    /// The keypoints of `cloud` (sorted indices); every index for [`KeypointMethod::All`].
    pub fn select(&self, cloud: &PointCloud) -> Result<Vec<usize>> {
        match self {
            KeypointMethod::All => Ok((0..cloud.len()).collect()),
            KeypointMethod::Voxel { leaf } => voxel_keypoints(cloud, *leaf),
            KeypointMethod::Iss(p) => iss_keypoints(cloud, p),
        }
    }
}
