//! The whole registration of a model against a scene, as `binpick register` runs it:
//! voxel grid (v), normals (radius 2v), FPFH (radius 5v), correspondences, RANSAC (gate 1.5v),
//! then ICP on the full-resolution clouds (target normals at radius 2v), with per-stage times.

use std::time::Instant;

use binpick_cloud::PointCloud;
use binpick_cloud::filter::{VoxelGrid, voxel_grid};
use binpick_cloud::normals::{Neighbourhood, NormalEstimation, estimate_normals};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use super::{Icp, IcpMethod, IcpResult, Ransac, RansacResult, correspondences, icp, ransac};
use crate::error::{PoseError, Result};
use crate::features::{FpfhParams, compute_fpfh};

/// Parameters of [`register`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RegisterParams {
    /// Voxel size, metres; the other radii derive from it.
    pub voxel: f32,
    /// RANSAC seed.
    pub seed: u64,
    /// The ICP metric.
    pub icp: IcpMethod,
    /// RANSAC iteration cap.
    pub max_iterations: usize,
}

impl Default for RegisterParams {
    fn default() -> Self {
        RegisterParams {
            voxel: 0.005,
            seed: 1,
            icp: IcpMethod::PointToPlane,
            max_iterations: 100_000,
        }
    }
}

/// Wall-clock milliseconds of each stage.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct StagesMs {
    /// Voxel grids and normals.
    pub preprocess: f64,
    /// FPFH and correspondences.
    pub features: f64,
    /// RANSAC.
    pub ransac: f64,
    /// ICP.
    pub icp: f64,
}

/// The outcome of [`register`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Registration {
    /// Model to scene.
    pub transform: Isometry3<f64>,
    /// RANSAC's result (`None` when an initial pose was given).
    pub ransac: Option<RansacResult>,
    /// ICP's result; its fitness and RMSE are the registration's.
    pub icp: IcpResult,
    /// Per-stage times.
    pub stages_ms: StagesMs,
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Registers `model` (source) to `scene` (target). With `init`, RANSAC is skipped and ICP starts
/// there.
pub fn register(
    model: &PointCloud,
    scene: &PointCloud,
    params: &RegisterParams,
    init: Option<Isometry3<f64>>,
) -> Result<Registration> {
    let v = params.voxel;
    if !(v.is_finite() && v > 0.0) {
        return Err(PoseError::InvalidParameter {
            name: "voxel",
            value: v.to_string(),
            reason: "must be a positive finite number of metres".into(),
        });
    }
    let bare = |c: &PointCloud| PointCloud::from_points(c.without_non_finite().0.points);
    let (model, scene) = (bare(model), bare(scene));
    let normals = |c: &PointCloud| {
        estimate_normals(
            c,
            &NormalEstimation {
                neighbourhood: Neighbourhood::Radius(2.0 * v),
                ..Default::default()
            },
        )
    };
    let mut stages = StagesMs::default();
    let t = Instant::now();
    let scene_n = normals(&scene)?;
    let (ransac_result, start) = match init {
        Some(i) => {
            stages.preprocess = ms(t);
            (None, i)
        }
        None => {
            let vg = VoxelGrid {
                leaf: v,
                min_points: 1,
            };
            let (ms_, ss) = (
                normals(&voxel_grid(&model, &vg)?)?,
                normals(&voxel_grid(&scene, &vg)?)?,
            );
            stages.preprocess = ms(t);
            let t = Instant::now();
            let fp = FpfhParams { radius: 5.0 * v };
            let corr = correspondences(&compute_fpfh(&ms_, &fp)?, &compute_fpfh(&ss, &fp)?, false);
            stages.features = ms(t);
            let t = Instant::now();
            let rp = Ransac {
                max_correspondence_distance: 1.5 * v as f64,
                seed: params.seed,
                max_iterations: params.max_iterations,
                ..Default::default()
            };
            let r = ransac(&bare(&ms_), &bare(&ss), &corr, &rp)?;
            stages.ransac = ms(t);
            (Some(r), r.transform)
        }
    };
    let t = Instant::now();
    let ip = Icp {
        method: params.icp,
        max_correspondence_distance: v as f64,
        max_iterations: 100,
        ..Default::default()
    };
    let fine = icp(&model, &scene_n, &start, &ip)?;
    stages.icp = ms(t);
    Ok(Registration {
        transform: fine.transform,
        ransac: ransac_result,
        icp: fine,
        stages_ms: stages,
    })
}
