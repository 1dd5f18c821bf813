//! `binpick grasp`: the taught grasps of a posed object, checked and ranked.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Result, bail};
use binpick::cloud::{
    self,
    io::{self, MeshOptions},
    sample::MeshSampling,
};
use binpick::grasp::{Cell, Planner, non_maximum_suppression, target_mask};
use clap::Args;
use serde_json::json;

use crate::common::{ms_since, read, read_transform};

/// `binpick grasp`.
#[derive(Args)]
pub struct GraspArgs {
    /// The cell description (TOML; see fixtures/cells/example.toml).
    #[arg(long)]
    cell: PathBuf,
    /// The object model's name in the cell.
    #[arg(long)]
    model: String,
    /// The object's pose: JSON with "transform" (4x4 row-major, model to camera), e.g. the
    /// output of `binpick register --json`.
    #[arg(long)]
    pose: PathBuf,
    /// The scene cloud (camera frame).
    #[arg(long)]
    scene: PathBuf,
    /// The target's own points (e.g. its segmented crop); without it the model's mesh named
    /// in the cell, moved by the pose, tells them.
    #[arg(long)]
    target: Option<PathBuf>,
    /// List at most this many candidates (feasible first, after suppression).
    #[arg(long)]
    top: Option<usize>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

impl GraspArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        let model = &self.model;
        let c = Cell::load(&self.cell)?;
        let entry = c.model_grasps(model).map(|_| &c.file.models[model])?;
        let pose_t = read_transform(&self.pose)?;
        let sc = read(&self.scene)?.cloud;
        let dist = c.file.checks.target_distance;
        let t0 = Instant::now();
        let own: Vec<cloud::Point> = match (&self.target, &entry.mesh) {
            (Some(t), _) => read(t)?.cloud.points,
            (None, Some(mesh)) => {
                let dir = self.cell.parent().unwrap_or(Path::new("."));
                let m = io::read_mesh(
                    dir.join(mesh),
                    &MeshOptions {
                        scale: entry.mesh_scale,
                    },
                )?;
                let s = cloud::sample::sample_mesh(
                    &m,
                    &MeshSampling {
                        points: 20_000,
                        seed: 1,
                        ..Default::default()
                    },
                )?;
                s.points
                    .iter()
                    .map(|p| (pose_t * p.cast::<f64>()).cast::<f32>())
                    .collect()
            }
            (None, None) => bail!(
                "{}: model `{model}` names no mesh, so the target's points are unknown: pass --target CROP.pcd",
                self.cell.display()
            ),
        };
        let mask = target_mask(&sc.points, &own, dist)?;
        let planner = Planner::new(&c, &sc.points, &mask)?;
        let ranked = planner.plan(model, &pose_t)?;
        let ch = &c.file.checks;
        let list = non_maximum_suppression(
            &ranked,
            ch.nms_translation,
            ch.nms_rotation_deg,
            self.top.unwrap_or(usize::MAX),
        );
        let ms = ms_since(t0);
        let best = ranked
            .first()
            .filter(|x| x.feasible)
            .map(|x| x.name.clone());
        let feasible = ranked.iter().filter(|x| x.feasible).count();
        if self.json {
            let cands: Vec<serde_json::Value> = list
                .iter()
                .map(|x| {
                    json!({"name": x.name, "pose": binpick::pose::se3::to_rows(&x.pose), "cost": x.cost,
                           "terms": x.terms, "raw": x.raw, "feasible": x.feasible, "reasons": x.reasons,
                           "width": x.width})
                })
                .collect();
            println!(
                "{}",
                json!({"model": model, "best": best, "candidates": cands, "evaluated": ranked.len(),
                       "feasible": feasible,
                       "scene_points": sc.len(), "target_points": mask.iter().filter(|&&m| m).count(),
                       "compute_ms": ms})
            );
        } else {
            for x in &list {
                let status = if x.feasible {
                    "ok".to_string()
                } else {
                    x.reasons
                        .iter()
                        .map(ToString::to_string)
                        .collect::<Vec<_>>()
                        .join("; ")
                };
                println!("{:<16} cost {:>8.4}  {status}", x.name, x.cost);
            }
            eprintln!(
                "grasp: {feasible} of {} feasible, best {}, {ms:.1} ms",
                ranked.len(),
                best.as_deref().unwrap_or("none")
            );
        }
        Ok(())
    }
}
