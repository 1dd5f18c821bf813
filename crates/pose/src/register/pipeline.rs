//! The whole registration of a model against a scene, as `binpick register` runs it:
//! voxel grid (v), normals (radius 2v), keypoints, FPFH (radius 5v), correspondences, RANSAC
//! (gate 1.5v), then ICP (gate v) of the full-resolution scene against the model's dense points
//! and normals, with per-stage times. ICP's fitness is therefore the fraction of scene points the
//! model explains, and its RMSE theirs. [`register_model`] takes a prebuilt [`Model`], so only the scene's side is
//! computed per frame; [`register`] builds the model from a cloud first.

use std::sync::Arc;
use std::time::Instant;

use binpick_cloud::PointCloud;
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use super::{
    Icp, IcpMethod, IcpResult, Matching, Ransac, RansacResult, RobustKernel, match_features, ransac,
};
use crate::error::{PoseError, Result};
use crate::features::{FpfhParams, compute_fpfh_at};
use crate::keypoints::KeypointMethod;
use crate::model::{Model, ModelParams, voxel_with_normals};
use crate::register::icp::{IcpTarget, icp_to};
use crate::register::ppf::{PpfMatch, PpfParams};
use crate::timing::{StageTimes, ms_since as ms};
use rayon::prelude::*;

/// How the initial pose is found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum GlobalMethod {
    /// FPFH correspondences and RANSAC.
    #[default]
    FpfhRansac,
    /// Point-pair features with voting ([`crate::register::ppf`]); the model needs its table
    /// ([`Model::with_ppf`]). Each hypothesis gets a coarse ICP; the best fitting are finished.
    Ppf,
}

impl std::str::FromStr for GlobalMethod {
    type Err = PoseError;

    fn from_str(s: &str) -> Result<GlobalMethod> {
        match s {
            "fpfh-ransac" => Ok(GlobalMethod::FpfhRansac),
            "ppf" => Ok(GlobalMethod::Ppf),
            _ => Err(PoseError::InvalidParameter {
                name: "method",
                value: s.to_string(),
                reason: "expected ppf or fpfh-ransac".into(),
            }),
        }
    }
}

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
    /// ICP's robust kernel.
    pub kernel: RobustKernel,
    /// RANSAC iteration cap.
    pub max_iterations: usize,
    /// RANSAC's confidence for its early exit.
    pub confidence: f64,
    /// Where features are computed (model and scene).
    pub keypoints: KeypointMethod,
    /// How features are matched.
    pub matching: Matching,
    /// How the initial pose is found.
    pub method: GlobalMethod,
}

impl Default for RegisterParams {
    fn default() -> Self {
        RegisterParams {
            voxel: 0.005,
            seed: 1,
            icp: IcpMethod::PointToPlane,
            kernel: RobustKernel::None,
            max_iterations: 100_000,
            confidence: 0.999,
            keypoints: KeypointMethod::All,
            matching: Matching::default(),
            method: GlobalMethod::FpfhRansac,
        }
    }
}

/// The outcome of [`register`].
#[derive(Debug, Clone, PartialEq)]
pub struct Registration {
    /// Model to scene.
    pub transform: Isometry3<f64>,
    /// RANSAC's result (`None` when an initial pose was given).
    pub ransac: Option<RansacResult>,
    /// ICP's result; its fitness and RMSE are the registration's.
    pub icp: IcpResult,
    /// Per-stage times: `preprocess` (voxel grids and normals), `features` (FPFH and
    /// correspondences), `ransac`, `icp`.
    pub stages_ms: StageTimes,
}

/// Registers `model` (source) to `scene` (target), building the [`Model`] from the cloud first
/// (its build time counts as preprocessing). With `init`, RANSAC is skipped and ICP starts there.
pub fn register(
    model: &PointCloud,
    scene: &PointCloud,
    params: &RegisterParams,
    init: Option<Isometry3<f64>>,
) -> Result<Registration> {
    let t = Instant::now();
    let mut m = Model::from_cloud(
        model,
        &ModelParams {
            voxel: params.voxel,
            keypoints: params.keypoints,
        },
    )?;
    if params.method == GlobalMethod::Ppf {
        m = m.with_ppf(&PpfParams::default())?;
    }
    let built = ms(t);
    let mut r = register_model(&m, scene, params, init)?;
    r.stages_ms.add("preprocess", built);
    Ok(r)
}

/// Registers a prebuilt `model` to `scene`. `params.voxel` must be the model's voxel (its
/// features were computed at that scale). The model's dense points are prepared as ICP's
/// targets first (kd-trees, counted in `preprocess`); to register one model frame after
/// frame, prepare them once ([`model_targets`]) and call [`register_model_to`].
pub fn register_model(
    model: &Model,
    scene: &PointCloud,
    params: &RegisterParams,
    init: Option<Isometry3<f64>>,
) -> Result<Registration> {
    let t = Instant::now();
    let target = model_targets(model, params)?;
    let built = ms(t);
    let mut r = register_model_to(model, &target, scene, params, init)?;
    r.stages_ms.add("preprocess", built);
    Ok(r)
}

/// A model's ICP targets for [`register_model_to`], prepared once ([`model_targets`]).
#[derive(Debug, Clone)]
pub struct ModelTargets {
    /// The dense points with normals: every refinement's target.
    pub dense: Arc<IcpTarget>,
    /// The voxel cloud with normals ([`Model::sparse`]): the coarse runs that rank the
    /// point-pair hypotheses (a tenth of the points: each query costs about half).
    pub sparse: Arc<IcpTarget>,
}

/// `model`'s dense points and voxel cloud prepared as ICP's targets for `params.icp`.
pub fn model_targets(model: &Model, params: &RegisterParams) -> Result<ModelTargets> {
    let icp = Icp {
        method: params.icp,
        kernel: params.kernel,
        ..Default::default()
    };
    Ok(ModelTargets {
        dense: Arc::new(IcpTarget::new(&model.dense, &icp)?),
        sparse: Arc::new(IcpTarget::new(&model.sparse, &icp)?),
    })
}

/// [`register_model`] against `targets`, `model`'s prepared once ([`model_targets`]; targets
/// prepared from another model give poses against that one).
pub fn register_model_to(
    model: &Model,
    targets: &ModelTargets,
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
    if v != model.params.voxel {
        return Err(PoseError::InvalidParameter {
            name: "voxel",
            value: v.to_string(),
            reason: format!(
                "the model was built at voxel {}: register at that voxel or rebuild the model",
                model.params.voxel
            ),
        });
    }
    let scene = PointCloud::from_points(scene.without_non_finite().0.points);
    if scene.len() < 3 {
        return Err(PoseError::BadInput {
            op: "register",
            msg: format!(
                "the scene has {} finite points; at least 3 are needed",
                scene.len()
            ),
        });
    }
    if init.is_none() && params.method == GlobalMethod::Ppf {
        return register_ppf(model, targets, &scene, params);
    }
    let mut stages = StageTimes::zeroed(&["preprocess", "features", "ransac", "icp"]);
    let t = Instant::now();
    let (ransac_result, start) = match init {
        Some(i) => {
            stages.add("preprocess", ms(t));
            (None, i)
        }
        None => {
            let ss = voxel_with_normals(&scene, v)?;
            let skp = params.keypoints.select(&ss)?;
            stages.add("preprocess", ms(t));
            let t = Instant::now();
            let sf = compute_fpfh_at(&ss, &skp, &FpfhParams { radius: 5.0 * v })?;
            let corr: Vec<(usize, usize)> = match_features(&model.features, &sf, &params.matching)
                .into_iter()
                .map(|(i, j)| (model.keypoints[i], skp[j]))
                .collect();
            stages.add("features", ms(t));
            let t = Instant::now();
            let rp = Ransac {
                max_correspondence_distance: 1.5 * v as f64,
                seed: params.seed,
                max_iterations: params.max_iterations,
                confidence: params.confidence,
                ..Default::default()
            };
            let bare = |c: &PointCloud| PointCloud::from_points(c.points.clone());
            let r = ransac(&bare(&model.sparse), &bare(&ss), &corr, &rp)?;
            stages.add("ransac", ms(t));
            (Some(r), r.transform)
        }
    };
    let t = Instant::now();
    let ip = Icp {
        method: params.icp,
        max_correspondence_distance: v as f64,
        max_iterations: 100,
        kernel: params.kernel,
        ..Default::default()
    };
    // Scene to model: every scene point of the object has its counterpart on the complete
    // model, while most model points have none in a partial view. Only the scene near the
    // posed model can correspond: a whole scan is not queried point by point each iteration.
    let near = near_model(&scene, bounding_sphere(model), &start, 4.0 * v as f64);
    let back = icp_to(&near, &targets.dense, &start.inverse(), &ip)?;
    let fine = IcpResult {
        transform: back.transform.inverse(),
        ..back
    };
    stages.add("icp", ms(t));
    Ok(Registration {
        transform: fine.transform,
        ransac: ransac_result,
        icp: fine,
        stages_ms: stages,
    })
}

/// [`register_model`] by point-pair features: every hypothesis of the model's table gets a
/// coarse ICP (gate 3v, 10 iterations) of the scene at twice the voxel against the model's
/// voxel cloud, the two that explain most of
/// it get another (gate 1.5v), and the better one is finished on the whole scene (gate v), as
/// [`register_model`]'s ICP. Stages: `preprocess`
/// (the scene's grid), `features` (the voting), `icp`.
fn register_ppf(
    model: &Model,
    targets: &ModelTargets,
    scene: &PointCloud,
    params: &RegisterParams,
) -> Result<Registration> {
    let Some(ppf) = &model.ppf else {
        return Err(PoseError::BadInput {
            op: "register",
            msg: "the model has no point-pair feature table: build it with `binpick model --ppf` \
                  (or register from the mesh or cloud)"
                .into(),
        });
    };
    let v = params.voxel as f64;
    let mut stages = StageTimes::zeroed(&["preprocess", "features", "ransac", "icp"]);
    let t = Instant::now();
    let base = Icp {
        method: params.icp,
        kernel: params.kernel,
        ..Default::default()
    };
    // Nothing below looks finer than a quarter of the voxel: the votes sample at the model's
    // step, ICP at the voxel (a camera's crop of 15 000 points costs more in normals and
    // neighbours than the pose).
    let grid = |cloud: &PointCloud, leaf: f32| {
        binpick_cloud::filter::voxel_grid(
            cloud,
            &binpick_cloud::filter::VoxelGrid {
                leaf,
                min_points: 1,
            },
        )
    };
    let fine_scene = grid(
        &PointCloud::from_points(scene.points.clone()),
        params.voxel / 4.0,
    )?;
    stages.add("preprocess", ms(t));
    let scene = &fine_scene;
    let t = Instant::now();
    let hyps = ppf.match_scene(scene, &PpfMatch::default(), &model.symmetries)?;
    stages.add("features", ms(t));
    let t = Instant::now();
    // Hypotheses are sorted out on the scene at the voxel; the winner finishes on all of it.
    let small = grid(scene, params.voxel)?;
    // The coarse runs only rank the hypotheses: twice the voxel is enough for that, and a
    // quarter of the points (the nearest-neighbour queries into the model's dense tree are
    // most of a registration's time).
    let coarse_scene = grid(&small, 2.0 * params.voxel)?;
    // Each run on the scene near its start only (a whole scan holds many parts).
    let sphere = bounding_sphere(model);
    let run = |cloud: &PointCloud,
               target: &IcpTarget,
               init: &Isometry3<f64>,
               gate: f64,
               iterations: usize| {
        let near = near_model(cloud, sphere, &init.inverse(), (gate + 3.0) * v);
        icp_to(
            &near,
            target,
            init,
            &Icp {
                max_correspondence_distance: gate * v,
                max_iterations: iterations,
                // A micrometre and a thousandth of a degree a step: finer than a voxel's noise
                // tells, where the defaults run every iteration out.
                translation_epsilon: 1e-6,
                rotation_epsilon: 2e-5,
                fitness_change: 1e-4,
                ..base
            },
        )
    };
    // Scene to model throughout, as `register_model`'s ICP.
    // In parallel over the hypotheses (each small run is serial), collected in their order.
    let mut coarse: Vec<IcpResult> = hyps
        .par_iter()
        .map(|h| run(&coarse_scene, &targets.sparse, &h.pose.inverse(), 3.0, 10).ok())
        .collect::<Vec<_>>()
        .into_iter()
        .flatten()
        .collect();
    coarse.sort_by(|a, b| b.fitness.total_cmp(&a.fitness));
    // The two best side by side; the first wins a tie, as one after the other.
    let mid = |c: Option<&IcpResult>| {
        c.and_then(|c| run(&small, &targets.dense, &c.transform, 1.5, 20).ok())
    };
    let best = match rayon::join(|| mid(coarse.first()), || mid(coarse.get(1))) {
        (Some(a), Some(b)) if b.fitness > a.fitness => Some(b),
        (Some(a), _) => Some(a),
        (None, b) => b,
    };
    let best = match best {
        Some(b) => run(scene, &targets.dense, &b.transform, 1.0, 30)
            .ok()
            .or(Some(b)),
        None => None,
    };
    stages.add("icp", ms(t));
    let Some(back) = best else {
        return Err(PoseError::BadInput {
            op: "register",
            msg: format!(
                "point-pair features gave {} hypotheses and none refined (a scene of {} points)",
                hyps.len(),
                scene.len()
            ),
        });
    };
    let fine = IcpResult {
        transform: back.transform.inverse(),
        ..back
    };
    Ok(Registration {
        transform: fine.transform,
        ransac: None,
        icp: fine,
        stages_ms: stages,
    })
}

/// The bounding sphere of `model`'s dense points about their centroid (model frame): centre
/// and radius, metres; `None` for a model without points.
fn bounding_sphere(model: &Model) -> Option<(nalgebra::Point3<f64>, f64)> {
    let pts = &model.dense.points;
    if pts.is_empty() {
        return None;
    }
    let c = pts.iter().fold(nalgebra::Vector3::<f64>::zeros(), |a, p| {
        a + p.coords.cast::<f64>()
    }) / pts.len() as f64;
    let r = pts
        .iter()
        .map(|p| (p.coords.cast::<f64>() - c).norm())
        .fold(0.0, f64::max);
    Some((nalgebra::Point3::from(c), r))
}

/// The scene's points within `margin` metres of the model's bounding `sphere`
/// ([`bounding_sphere`]) posed by `model_to_scene`: the only ones ICP's correspondence gate
/// can pair while the pose moves by less than the margin. The whole scene when the model has
/// no points or fewer than 3 are near.
fn near_model(
    scene: &PointCloud,
    sphere: Option<(nalgebra::Point3<f64>, f64)>,
    model_to_scene: &Isometry3<f64>,
    margin: f64,
) -> PointCloud {
    let Some((c, r)) = sphere else {
        return PointCloud::from_points(scene.points.clone());
    };
    let centre = (model_to_scene * c).cast::<f32>();
    let reach = (r + margin) as f32;
    let near: Vec<_> = scene
        .points
        .iter()
        .filter(|p| (*p - centre).norm_squared() <= reach * reach)
        .copied()
        .collect();
    if near.len() < 3 {
        PointCloud::from_points(scene.points.clone())
    } else {
        PointCloud::from_points(near)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use binpick_cloud::Point;

    /// A 4 cm cube's surface sampled every 2 mm (model frame, centred at the origin).
    fn cube() -> PointCloud {
        let mut pts = Vec::new();
        for i in 0..=20 {
            for j in 0..=20 {
                let (a, b) = (i as f32 * 0.002 - 0.02, j as f32 * 0.002 - 0.02);
                for p in [
                    [a, b, -0.02],
                    [a, b, 0.02],
                    [a, -0.02, b],
                    [a, 0.02, b],
                    [-0.02, a, b],
                    [0.02, a, b],
                ] {
                    pts.push(Point::new(p[0], p[1], p[2]));
                }
            }
        }
        PointCloud::from_points(pts)
    }

    /// A target prepared once gives what `register_model` (which prepares it each call)
    /// gives, by either method.
    #[test]
    fn a_target_prepared_once_registers_as_one_prepared_per_call() -> Result<()> {
        let model = Model::from_cloud(
            &cube(),
            &ModelParams {
                voxel: 0.004,
                ..Default::default()
            },
        )
        .and_then(|m| m.with_ppf(&PpfParams::default()))?;
        let pose = Isometry3::new(
            nalgebra::Vector3::new(0.01, -0.02, 0.5),
            nalgebra::Vector3::new(0.3, -0.2, 0.1),
        );
        let scene = PointCloud::from_points(
            cube()
                .points
                .iter()
                .map(|p| pose.cast::<f32>() * p)
                .collect(),
        );
        for method in [GlobalMethod::Ppf, GlobalMethod::FpfhRansac] {
            let params = RegisterParams {
                voxel: 0.004,
                method,
                ..Default::default()
            };
            let target = model_targets(&model, &params)?;
            let once = register_model_to(&model, &target, &scene, &params, None)?;
            let each = register_model(&model, &scene, &params, None)?;
            assert_eq!(once.transform, each.transform, "{method:?}");
            assert_eq!(once.icp.fitness, each.icp.fitness, "{method:?}");
        }
        Ok(())
    }

    #[test]
    fn icp_sees_only_the_scene_near_the_posed_model_and_all_of_a_scene_with_nothing_near() {
        let model = Model::from_cloud(
            &cube(),
            &ModelParams {
                voxel: 0.004,
                ..Default::default()
            },
        )
        .unwrap(); // ok: a 4 mm voxel on a 4 cm cube
        let pose = Isometry3::translation(0.3, -0.1, 1.0);
        // The cube's half diagonal is 3.46 cm, so with a 1 cm margin the reach is 4.46 cm.
        let at = |d: f32| Point::new(0.3 + d, -0.1, 1.0);
        let scene = PointCloud::from_points(vec![at(0.0), at(0.02), at(0.044), at(0.046), at(0.5)]);
        let sphere = bounding_sphere(&model);
        let near = near_model(&scene, sphere, &pose, 0.01);
        assert_eq!(near.points, vec![at(0.0), at(0.02), at(0.044)]);
        // Nothing near the pose (a wrong hypothesis far off): the whole scene, so that ICP
        // still has something to reject.
        let far = Isometry3::translation(5.0, 0.0, 1.0);
        assert_eq!(near_model(&scene, sphere, &far, 0.01).points, scene.points);
    }
}
