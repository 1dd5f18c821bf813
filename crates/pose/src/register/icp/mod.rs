//! Iterative closest point: correspondences by nearest neighbour within a maximum distance,
//! then a closed-form point-to-point step (`point_to_point.rs`) or a Gauss-Newton point-to-plane
//! step (`point_to_plane.rs`), until the transform stops changing.

mod point_to_plane;
mod point_to_point;

use binpick_cloud::{KdTree, PointCloud};
use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{PoseError, Result};

/// The ICP error metric.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum IcpMethod {
    /// Point-to-point distances, closed-form (Kabsch) steps.
    PointToPoint,
    /// Distances along the target's normals, linearised Gauss-Newton steps. Needs target normals.
    #[default]
    PointToPlane,
}

/// ICP parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Icp {
    /// The metric.
    pub method: IcpMethod,
    /// Pairs farther apart than this (metres) are not correspondences.
    pub max_correspondence_distance: f64,
    /// Iteration cap.
    pub max_iterations: usize,
    /// Converged when an iteration moves the source by less than this rotation (radians) ...
    pub rotation_epsilon: f64,
    /// ... and this translation (metres).
    pub translation_epsilon: f64,
}

impl Default for Icp {
    fn default() -> Self {
        Icp {
            method: IcpMethod::PointToPlane,
            max_correspondence_distance: 0.01,
            max_iterations: 50,
            rotation_epsilon: 1e-7,
            translation_epsilon: 1e-7,
        }
    }
}

/// What ICP found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpResult {
    /// Source (model) to target (scene).
    pub transform: Isometry3<f64>,
    /// Fraction of source points with a correspondence at the end.
    pub fitness: f64,
    /// RMS distance of those correspondences, metres.
    pub inlier_rmse: f64,
    /// Iterations run.
    pub iterations: usize,
    /// `true` when the step fell below the epsilons before the iteration cap.
    pub converged: bool,
}

/// Refines `init` (source to target) by ICP. `target` needs normals for point-to-plane.
/// Fewer than 3 correspondences at any iteration stops with `converged: false`.
pub fn icp(
    source: &PointCloud,
    target: &PointCloud,
    init: &Isometry3<f64>,
    params: &Icp,
) -> Result<IcpResult> {
    let bad = |name: &'static str, v: f64| PoseError::InvalidParameter {
        name,
        value: v.to_string(),
        reason: "must be a positive finite number".into(),
    };
    if !(params.max_correspondence_distance.is_finite() && params.max_correspondence_distance > 0.0)
    {
        return Err(bad(
            "max_correspondence_distance",
            params.max_correspondence_distance,
        ));
    }
    if params.max_iterations == 0 {
        return Err(bad("max_iterations", 0.0));
    }
    let (src, _) = source.without_non_finite();
    let (tgt, tidx) = target.without_non_finite();
    if src.len() < 3 || tgt.len() < 3 {
        return Err(PoseError::BadInput {
            op: "ICP",
            msg: format!(
                "needs at least 3 finite points in each cloud (source {}, target {})",
                src.len(),
                tgt.len()
            ),
        });
    }
    let normals: Option<Vec<Vector3<f64>>> = match params.method {
        IcpMethod::PointToPoint => None,
        IcpMethod::PointToPlane => {
            let Some(n) = target.normals.as_ref() else {
                return Err(PoseError::BadInput {
                    op: "point-to-plane ICP",
                    msg: "the target has no normals; estimate them first".into(),
                });
            };
            Some(tidx.iter().map(|&i| n[i].cast::<f64>()).collect())
        }
    };
    let tree = KdTree::build(&tgt.points)?;
    let sp: Vec<Point3<f64>> = src.points.iter().map(|p| p.cast::<f64>()).collect();
    let tp: Vec<Point3<f64>> = tgt.points.iter().map(|p| p.cast::<f64>()).collect();
    let maxd2 = params.max_correspondence_distance.powi(2);
    let pairs = |t: &Isometry3<f64>| -> Vec<(usize, usize, f64)> {
        sp.iter()
            .enumerate()
            .filter_map(|(i, p)| {
                let q = t * p;
                let j = tree.nearest_one(&q.cast::<f32>()).index as usize;
                let d2 = (tp[j] - q).norm_squared();
                (d2 <= maxd2).then_some((i, j, d2))
            })
            .collect()
    };
    let mut t = *init;
    let mut converged = false;
    let mut iterations = 0;
    for _ in 0..params.max_iterations {
        iterations += 1;
        let c = pairs(&t);
        if c.len() < 3 {
            break;
        }
        let step = match &normals {
            None => point_to_point::step(&sp, &tp, &c, &t),
            Some(n) => point_to_plane::step(&sp, &tp, n, &c, &t),
        };
        let Some(step) = step else { break };
        t = step * t;
        if step.rotation.angle() < params.rotation_epsilon
            && step.translation.vector.norm() < params.translation_epsilon
        {
            converged = true;
            break;
        }
    }
    let c = pairs(&t);
    let fitness = c.len() as f64 / sp.len() as f64;
    let inlier_rmse = if c.is_empty() {
        0.0
    } else {
        (c.iter().map(|x| x.2).sum::<f64>() / c.len() as f64).sqrt()
    };
    Ok(IcpResult {
        transform: t,
        fitness,
        inlier_rmse,
        iterations,
        converged,
    })
}
