//! Iterative closest point: correspondences by nearest neighbour within a maximum distance,
//! then a closed-form point-to-point step (`point_to_point.rs`), a Gauss-Newton point-to-plane
//! step (`point_to_plane.rs`) or a Gauss-Newton plane-to-plane step over local covariances
//! (generalized ICP, `generalized.rs`), until the transform stops changing. Any metric can weight
//! its residuals by a robust kernel (iteratively reweighted least squares).
//!
//! Correspondence search is parallel; the normal equations are summed in pair order, so the
//! result is bit-identical for any thread count.

mod generalized;
mod point_to_plane;
mod point_to_point;

use binpick_cloud::nearest::{NearestGrid, typical_spacing};
use binpick_cloud::{KdTree, PointCloud};
use nalgebra::{
    Isometry3, Matrix3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3, Vector6,
};
use rayon::prelude::*;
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
    /// Generalized ICP (Segal et al. 2009): plane-to-plane Mahalanobis distances under the sum of
    /// both points' local covariances, each regularised to a disc `diag(ε, 1, 1)` in its
    /// eigenbasis. Covariances come from [`Icp::covariance_neighbours`] nearest neighbours.
    #[serde(alias = "gicp")]
    Generalized,
}

/// A robust kernel: the weight of a residual `r` (metres) in each reweighted least-squares step.
/// Point-to-point and generalized ICP weight by the pair's distance, point-to-plane by the
/// distance along the normal.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case", tag = "kind", content = "k")]
pub enum RobustKernel {
    /// Plain least squares (weight 1).
    #[default]
    None,
    /// Huber: 1 up to `k`, then `k / |r|`.
    Huber(f64),
    /// Tukey's biweight: `(1 - (r/k)²)²` up to `k`, then 0.
    Tukey(f64),
}

impl std::str::FromStr for RobustKernel {
    type Err = PoseError;

    /// `none`, `huber:K` or `tukey:K` (K in metres), as `binpick register --kernel` and the
    /// Python `kernel=` spell it.
    fn from_str(s: &str) -> Result<RobustKernel> {
        let bad = |reason: &str| PoseError::InvalidParameter {
            name: "kernel",
            value: s.to_string(),
            reason: reason.to_string(),
        };
        let k = |v: &str| -> Result<f64> {
            v.trim()
                .parse::<f64>()
                .map_err(|_| bad("the number after the colon must be metres, e.g. huber:0.01"))
        };
        match s.trim().split_once(':') {
            None if s.trim() == "none" => Ok(RobustKernel::None),
            Some(("huber", v)) => Ok(RobustKernel::Huber(k(v)?)),
            Some(("tukey", v)) => Ok(RobustKernel::Tukey(k(v)?)),
            _ => Err(bad("expected none, huber:K or tukey:K")),
        }
    }
}

impl RobustKernel {
    /// The weight of residual `r`.
    pub fn weight(&self, r: f64) -> f64 {
        let a = r.abs();
        match *self {
            RobustKernel::None => 1.0,
            RobustKernel::Huber(k) => {
                if a <= k {
                    1.0
                } else {
                    k / a
                }
            }
            RobustKernel::Tukey(k) => {
                if a <= k {
                    let u = 1.0 - (a / k).powi(2);
                    u * u
                } else {
                    0.0
                }
            }
        }
    }

    fn check(&self) -> Result<()> {
        match *self {
            RobustKernel::None => Ok(()),
            RobustKernel::Huber(k) | RobustKernel::Tukey(k) if k.is_finite() && k > 0.0 => Ok(()),
            RobustKernel::Huber(k) | RobustKernel::Tukey(k) => Err(PoseError::InvalidParameter {
                name: "kernel",
                value: k.to_string(),
                reason: "a kernel's scale must be a positive finite number of metres".into(),
            }),
        }
    }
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
    /// Also converged when, between two iterations, the fitness changes by less than this ...
    pub fitness_change: f64,
    /// ... and the inlier RMSE by less than this many metres (Open3D's `relative_fitness` and
    /// `relative_rmse`, which are absolute differences too). Stops the limit cycles in which a
    /// few correspondences flip between equidistant neighbours.
    pub rmse_change: f64,
    /// Residual weighting.
    pub kernel: RobustKernel,
    /// Generalized ICP: neighbours per local covariance (at least 3).
    pub covariance_neighbours: usize,
    /// Generalized ICP: the disc's thickness relative to its radius.
    pub covariance_epsilon: f64,
}

impl Default for Icp {
    fn default() -> Self {
        Icp {
            method: IcpMethod::PointToPlane,
            max_correspondence_distance: 0.01,
            max_iterations: 50,
            rotation_epsilon: 1e-7,
            translation_epsilon: 1e-7,
            fitness_change: 1e-6,
            rmse_change: 1e-6,
            kernel: RobustKernel::None,
            covariance_neighbours: 20,
            covariance_epsilon: 1e-3,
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
    /// `true` when, before the iteration cap, the step fell below the epsilons or fitness and
    /// RMSE stopped changing.
    pub converged: bool,
}

/// The increment `(ω, v)` solving the normal equations `h x = g` of a linearised step, as a
/// rigid motion (rotation by the scaled axis ω, then translation v); `None` when `h` is not
/// positive definite or the solution is not finite.
pub(crate) fn solve_increment(h: Matrix6<f64>, g: Vector6<f64>) -> Option<Isometry3<f64>> {
    let x = h.cholesky()?.solve(&g);
    if !x.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some(Isometry3::from_parts(
        Translation3::new(x[3], x[4], x[5]),
        UnitQuaternion::from_scaled_axis(Vector3::new(x[0], x[1], x[2])),
    ))
}

/// One correspondence: source index, target index, squared distance.
pub(crate) type Pair = (usize, usize, f64);

fn check(params: &Icp) -> Result<()> {
    let bad = |name: &'static str, v: f64, reason: &str| PoseError::InvalidParameter {
        name,
        value: v.to_string(),
        reason: reason.into(),
    };
    let d = params.max_correspondence_distance;
    if !(d.is_finite() && d > 0.0) {
        return Err(bad(
            "max_correspondence_distance",
            d,
            "must be a positive finite number of metres",
        ));
    }
    if params.max_iterations == 0 {
        return Err(bad("max_iterations", 0.0, "must be at least 1"));
    }
    for (name, e) in [
        ("rotation_epsilon", params.rotation_epsilon),
        ("translation_epsilon", params.translation_epsilon),
        ("fitness_change", params.fitness_change),
        ("rmse_change", params.rmse_change),
    ] {
        if !(e.is_finite() && e >= 0.0) {
            return Err(bad(name, e, "must be a finite number >= 0"));
        }
    }
    if params.method == IcpMethod::Generalized {
        if params.covariance_neighbours < 3 {
            return Err(bad(
                "covariance_neighbours",
                params.covariance_neighbours as f64,
                "needs at least 3 neighbours for a covariance",
            ));
        }
        let e = params.covariance_epsilon;
        if !(e.is_finite() && e > 0.0 && e <= 1.0) {
            return Err(bad("covariance_epsilon", e, "must be in (0, 1]"));
        }
    }
    params.kernel.check()
}

/// Regularised local covariances (generalized ICP): for each point, the covariance of its `k`
/// nearest neighbours with its eigenvalues replaced by `(ε, 1, 1)`; the identity where the
/// neighbourhood is degenerate.
pub(crate) fn disc_covariances(
    points: &[binpick_cloud::Point],
    tree: &KdTree,
    k: usize,
    eps: f64,
) -> Vec<Matrix3<f64>> {
    tree.map_nearest_k(points, k, |i, nb| {
        let cov = binpick_cloud::normals::covariance_about(
            &points[i],
            nb.iter().map(|n| points[n.index as usize]),
        );
        let Some(cov) = cov.filter(|c| c.iter().all(|v| v.is_finite())) else {
            return Matrix3::identity();
        };
        let e = cov.symmetric_eigen();
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| e.eigenvalues[a].total_cmp(&e.eigenvalues[b]));
        let u = e.eigenvectors;
        let mut c = Matrix3::zeros();
        for (rank, &col) in order.iter().enumerate() {
            let v = u.column(col);
            let l = if rank == 0 { eps } else { 1.0 };
            c += v * v.transpose() * l;
        }
        if c.iter().all(|v| v.is_finite()) {
            c
        } else {
            Matrix3::identity()
        }
    })
}

/// An ICP target prepared once: its finite points, correspondence grid, normals
/// (point-to-plane) and covariances (generalized), so that many sources or initial poses
/// refine against it without rebuilding them ([`icp_to`]).
#[derive(Debug)]
pub struct IcpTarget {
    method: IcpMethod,
    tp: Vec<Point3<f64>>,
    normals: Option<Vec<Vector3<f64>>>,
    covs: Option<Vec<Matrix3<f64>>>,
    /// The correspondence search: the nearest target point within the gate.
    grid: NearestGrid,
}

impl IcpTarget {
    /// Prepares `target` for `params`' metric (point-to-plane needs its normals).
    pub fn new(target: &PointCloud, params: &Icp) -> Result<IcpTarget> {
        check(params)?;
        let (tgt, tidx) = target.without_non_finite();
        if tgt.len() < 3 {
            return Err(PoseError::BadInput {
                op: "ICP",
                msg: format!(
                    "needs at least 3 finite points in the target, got {}",
                    tgt.len()
                ),
            });
        }
        let normals: Option<Vec<Vector3<f64>>> = match params.method {
            IcpMethod::PointToPoint | IcpMethod::Generalized => None,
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
        let spacing = typical_spacing(&tgt.points).unwrap_or(1e-6);
        let grid = NearestGrid::build(&tgt.points, GRID_SPACINGS * spacing)?;
        let covs = match params.method {
            IcpMethod::Generalized => Some(disc_covariances(
                &tgt.points,
                &KdTree::build(&tgt.points)?,
                params.covariance_neighbours,
                params.covariance_epsilon,
            )),
            _ => None,
        };
        Ok(IcpTarget {
            method: params.method,
            tp: tgt.points.iter().map(|p| p.cast::<f64>()).collect(),
            normals,
            covs,
            grid,
        })
    }

    /// Its finite points.
    pub fn len(&self) -> usize {
        self.tp.len()
    }

    /// Never: a target has at least 3 points.
    pub fn is_empty(&self) -> bool {
        self.tp.is_empty()
    }
}

/// The correspondence grid's cell in point spacings (`sqrt(area / points)`, see
/// [`typical_spacing`]): a cell holds about nine points of a surface, and a query near it
/// resolves in the 27 cells around its own (criterion `nearest_gated_20k`: 2.5-4 spacings
/// were fastest, 1.5 and 6 slower).
const GRID_SPACINGS: f32 = 3.0;

/// Refines `init` (source to target) by ICP. `target` needs normals for point-to-plane.
/// Fewer than 3 correspondences at any iteration stops with `converged: false`.
pub fn icp(
    source: &PointCloud,
    target: &PointCloud,
    init: &Isometry3<f64>,
    params: &Icp,
) -> Result<IcpResult> {
    check(params)?;
    let (src, _) = source.without_non_finite();
    if src.len() < 3 {
        let tgt = target.without_non_finite().0.len();
        return Err(PoseError::BadInput {
            op: "ICP",
            msg: format!(
                "needs at least 3 finite points in each cloud (source {}, target {tgt})",
                src.len(),
            ),
        });
    }
    icp_to(&src, &IcpTarget::new(target, params)?, init, params)
}

/// [`icp`] against a prepared target (its metric must be `params.method`'s).
pub fn icp_to(
    source: &PointCloud,
    target: &IcpTarget,
    init: &Isometry3<f64>,
    params: &Icp,
) -> Result<IcpResult> {
    check(params)?;
    if target.method != params.method {
        return Err(PoseError::InvalidParameter {
            name: "method",
            value: format!("{:?}", params.method),
            reason: format!("the target was prepared for {:?}", target.method),
        });
    }
    if !init.to_homogeneous().iter().all(|v| v.is_finite()) {
        return Err(PoseError::BadInput {
            op: "ICP",
            msg: "the initial transform is not finite".into(),
        });
    }
    let (src, _) = source.without_non_finite();
    if src.len() < 3 {
        return Err(PoseError::BadInput {
            op: "ICP",
            msg: format!(
                "needs at least 3 finite points in each cloud (source {}, target {})",
                src.len(),
                target.len()
            ),
        });
    }
    let (grid, tp, normals) = (&target.grid, &target.tp, &target.normals);
    let covs = match params.method {
        IcpMethod::Generalized => {
            let k = params.covariance_neighbours;
            let e = params.covariance_epsilon;
            let stree = KdTree::build(&src.points)?;
            match &target.covs {
                Some(ct) => Some((disc_covariances(&src.points, &stree, k, e), ct)),
                None => None,
            }
        }
        _ => None,
    };
    let sp: Vec<Point3<f64>> = src.points.iter().map(|p| p.cast::<f64>()).collect();
    let maxd2 = params.max_correspondence_distance.powi(2);
    let search_radius = (params.max_correspondence_distance * (1.0 + 1e-4) + 1e-9) as f32;
    let pairs = |t: &Isometry3<f64>| -> Vec<Pair> {
        sp.par_iter()
            .with_min_len(512)
            .enumerate()
            .filter_map(|(i, p)| {
                let q = t * p;
                // The f32 search a little wider than the gate, so that the f64 test below
                // decides as it would after an unbounded search.
                let j = grid.nearest_within(&q.cast::<f32>(), search_radius)?.index as usize;
                let d2 = (tp[j] - q).norm_squared();
                (d2 <= maxd2).then_some((i, j, d2))
            })
            .collect()
    };
    let k = &params.kernel;
    let mut t = *init;
    let mut converged = false;
    let mut iterations = 0;
    let stats = |c: &[Pair]| -> (f64, f64) {
        let rmse = if c.is_empty() {
            0.0
        } else {
            (c.iter().map(|x| x.2).sum::<f64>() / c.len() as f64).sqrt()
        };
        (c.len() as f64 / sp.len() as f64, rmse)
    };
    let mut prev: Option<(f64, f64)> = None;
    for _ in 0..params.max_iterations {
        let c = pairs(&t);
        if c.len() < 3 {
            break;
        }
        let (fit, rmse) = stats(&c);
        if prev.is_some_and(|(pf, pr)| {
            (fit - pf).abs() < params.fitness_change && (rmse - pr).abs() < params.rmse_change
        }) {
            converged = true;
            break;
        }
        prev = Some((fit, rmse));
        iterations += 1;
        let step = match (&normals, &covs) {
            (Some(n), _) => point_to_plane::step(&sp, tp, n, &c, &t, k),
            (None, Some((cs, ct))) => generalized::step(&sp, tp, cs, ct, &c, &t, k),
            (None, None) => point_to_point::step(&sp, tp, &c, &t, k),
        };
        let Some(step) = step else { break };
        t = step * t;
        if step.rotation.angle() <= params.rotation_epsilon
            && step.translation.vector.norm() <= params.translation_epsilon
        {
            converged = true;
            break;
        }
    }
    let (fitness, inlier_rmse) = stats(&pairs(&t));
    Ok(IcpResult {
        transform: t,
        fitness,
        inlier_rmse,
        iterations,
        converged,
    })
}
