//! `binpick register` and `binpick model`: a model (cloud, mesh or saved `.bpm`) to a scene by
//! FPFH and RANSAC or by point-pair features, then ICP; a model's features built once and saved.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use binpick::cloud;
use binpick::pose::keypoints::KeypointMethod;
use binpick::pose::register::{IcpMethod, Matching, RegisterParams, RobustKernel};
use clap::{Args, ValueEnum};
use serde_json::json;

use crate::common::{ms_since, read, read_transform, report};

/// The ICP metric, for `--icp`.
#[derive(Clone, Copy, ValueEnum)]
pub enum IcpArg {
    /// Point to plane.
    PointToPlane,
    /// Point to point.
    PointToPoint,
    /// Generalized ICP (plane-to-plane).
    Gicp,
}

impl From<IcpArg> for IcpMethod {
    fn from(a: IcpArg) -> IcpMethod {
        match a {
            IcpArg::PointToPlane => IcpMethod::PointToPlane,
            IcpArg::PointToPoint => IcpMethod::PointToPoint,
            IcpArg::Gicp => IcpMethod::Generalized,
        }
    }
}

/// How a model is made from its file: points sampled from a mesh, its scale, keypoints.
#[derive(Args)]
pub struct ModelOpts {
    /// Points sampled from a mesh model.
    #[arg(long, default_value_t = 20000)]
    model_points: usize,
    /// Multiply a mesh model's coordinates by this (0.001 for millimetres).
    #[arg(long, default_value_t = 1.0)]
    mesh_scale: f32,
    /// Where features are computed: all, voxel:LEAF (metres) or iss:RADIUS (metres).
    #[arg(long, default_value = "all")]
    keypoints: String,
}

/// `binpick register`.
#[derive(Args)]
pub struct RegisterArgs {
    /// Model: a saved model (.bpm, from `binpick model`), a cloud (.pcd, .ply) or a mesh
    /// (.obj, .stl, .ply with faces), sampled first.
    #[arg(long)]
    model: PathBuf,
    /// Scene cloud.
    #[arg(long)]
    scene: PathBuf,
    /// Voxel size, metres (normals 2v, FPFH 5v, RANSAC gate 1.5v, ICP gate v).
    #[arg(long, allow_negative_numbers = true)]
    voxel: f32,
    /// RANSAC seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// ICP metric.
    #[arg(long, value_enum, default_value = "point-to-plane")]
    icp: IcpArg,
    /// Start ICP here instead of running RANSAC: JSON with "transform" (4x4, row-major), e.g.
    /// an earlier `register --json` output.
    #[arg(long)]
    init: Option<PathBuf>,
    #[command(flatten)]
    model_opts: ModelOpts,
    /// ICP robust kernel: none, huber:K or tukey:K (K in metres).
    #[arg(long, default_value = "none")]
    kernel: String,
    /// Keep only mutually nearest feature pairs.
    #[arg(long)]
    mutual: bool,
    /// Lowe's ratio test on feature matches (e.g. 0.9).
    #[arg(long)]
    ratio: Option<f32>,
    /// RANSAC iteration cap.
    #[arg(long, default_value_t = 100_000)]
    max_iterations: usize,
    /// The initial pose: fpfh-ransac, or ppf (point-pair features with voting; a .bpm model
    /// needs its table, `binpick model --ppf`).
    #[arg(long, default_value = "fpfh-ransac")]
    method: String,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

impl RegisterArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        let is_bpm = self
            .model
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("bpm"));
        let params = RegisterParams {
            voxel: self.voxel,
            seed: self.seed,
            icp: self.icp.into(),
            kernel: parse_kernel(&self.kernel)?,
            max_iterations: self.max_iterations,
            method: self.method.parse()?,
            keypoints: parse_keypoints(&self.model_opts.keypoints)?,
            matching: Matching {
                mutual: self.mutual,
                ratio: self.ratio,
            },
            ..Default::default()
        };
        let scene_cloud = read(&self.scene)?.cloud;
        let init = self.init.as_deref().map(read_transform).transpose()?;
        // The model's ICP targets, prepared with a loaded `.bpm` (reported apart).
        let mut targets_ms = None;
        let (r, ms) = if is_bpm {
            let m = binpick::pose::Model::load(&self.model)?;
            // The model's side is built once, as a picker holding the model does: its ICP
            // targets (the dense points' and voxel cloud's trees) with the rest of the model.
            let t = Instant::now();
            let target = binpick::pose::register::model_targets(&m, &params)
                .with_context(|| format!("{}: ICP targets", self.model.display()))?;
            targets_ms = Some(ms_since(t));
            let t = Instant::now();
            let r = binpick::pose::register::register_model_to(
                &m,
                &target,
                &scene_cloud,
                &params,
                init,
            );
            (r, ms_since(t))
        } else {
            let m = model_source(&self.model, &self.model_opts)?;
            let t = Instant::now();
            let r = binpick::pose::register::register(&m, &scene_cloud, &params, init);
            (r, ms_since(t))
        };
        let r =
            r.with_context(|| format!("{} -> {}", self.model.display(), self.scene.display()))?;
        let rows = binpick::pose::se3::to_rows(&r.transform);
        let mut v = json!({
            "transform": rows, "fitness": r.icp.fitness, "inlier_rmse": r.icp.inlier_rmse,
            "ransac": match r.ransac { Some(x) => json!({"iterations": x.iterations, "inliers": x.inliers}), None => json!({"iterations": 0, "inliers": 0, "skipped": true}) },
            "icp": {"iterations": r.icp.iterations, "converged": r.icp.converged},
            "compute_ms": ms, "stages_ms": r.stages_ms,
        });
        if let Some(t) = targets_ms {
            // Once per model: not in compute_ms (a picker holding the model pays it once).
            v["model_targets_ms"] = json!(t);
        }
        if self.json {
            println!("{v}");
        } else {
            eprintln!(
                "register: fitness {:.3}, rmse {:.5} m, {ms:.1} ms",
                r.icp.fitness, r.icp.inlier_rmse
            );
            for row in &rows {
                println!("{:.6} {:.6} {:.6} {:.6}", row[0], row[1], row[2], row[3]);
            }
        }
        Ok(())
    }
}

/// `binpick model`.
#[derive(Args)]
pub struct ModelArgs {
    /// A cloud (.pcd, .ply) or a mesh (.obj, .stl, .ply with faces), sampled first.
    input: PathBuf,
    /// Output model file (.bpm).
    out: PathBuf,
    /// Voxel size, metres (register with the same).
    #[arg(long, allow_negative_numbers = true)]
    voxel: f32,
    #[command(flatten)]
    model_opts: ModelOpts,
    /// A rotational symmetry AXIS_X,AXIS_Y,AXIS_Z:ORDER about the model origin (e.g.
    /// 0,0,1:4 for a square box seen along z); repeatable.
    #[arg(long = "symmetry")]
    symmetries: Vec<String>,
    /// Also build the point-pair feature table (`register --method ppf`), sampled at 5 % of
    /// the model's diameter.
    #[arg(long)]
    ppf: bool,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

impl ModelArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        let src = model_source(&self.input, &self.model_opts)?;
        let mut syms = Vec::new();
        for s in &self.symmetries {
            syms.extend(parse_symmetry(s)?);
        }
        let t = Instant::now();
        let m = binpick::pose::Model::from_cloud(
            &src,
            &binpick::pose::ModelParams {
                voxel: self.voxel,
                keypoints: parse_keypoints(&self.model_opts.keypoints)?,
            },
        )
        .with_context(|| format!("{}", self.input.display()))?
        .with_symmetries(syms);
        let m = if self.ppf {
            m.with_ppf(&binpick::pose::register::PpfParams::default())
                .with_context(|| {
                    format!("{}: the point-pair feature table", self.input.display())
                })?
        } else {
            m
        };
        let ms = ms_since(t);
        m.save(&self.out)?;
        report(
            self.json,
            "model",
            src.len(),
            m.keypoints.len(),
            ms,
            json!({"dense_points": m.dense.len(), "voxel_points": m.sparse.len(),
                   "keypoints": m.keypoints.len(), "symmetries": m.symmetries.len(), "voxel": self.voxel,
                   "ppf_points": m.ppf.as_ref().map(|p| p.points.len()), "ppf_pairs": m.ppf.as_ref().map(|p| p.refs.len())}),
        );
        Ok(())
    }
}

fn parse_keypoints(s: &str) -> Result<KeypointMethod> {
    s.parse::<KeypointMethod>()
        .with_context(|| format!("--keypoints {s}"))
}

fn parse_kernel(s: &str) -> Result<RobustKernel> {
    s.parse::<RobustKernel>()
        .with_context(|| format!("--kernel {s}"))
}

fn parse_symmetry(s: &str) -> Result<Vec<nalgebra::Isometry3<f64>>> {
    let err =
        || anyhow::anyhow!("--symmetry {s}: expected AXIS_X,AXIS_Y,AXIS_Z:ORDER, e.g. 0,0,1:4");
    let (axis, order) = s.split_once(':').ok_or_else(err)?;
    let a: Vec<f64> = axis
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| err())?;
    if a.len() != 3 {
        return Err(err());
    }
    let order: usize = order.trim().parse().map_err(|_| err())?;
    Ok(binpick::pose::rotational_symmetry(
        &nalgebra::Vector3::new(a[0], a[1], a[2]),
        &nalgebra::Point3::origin(),
        order,
    )?)
}

/// A cloud to build a model from: a mesh is sampled (seed 1), a cloud read as is.
fn model_source(path: &Path, o: &ModelOpts) -> Result<cloud::PointCloud> {
    Ok(cloud::sample::read_or_sample(
        path,
        o.mesh_scale,
        o.model_points,
    )?)
}
