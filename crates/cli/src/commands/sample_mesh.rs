//! `binpick sample-mesh`: a reference cloud sampled from a CAD mesh.

use std::path::PathBuf;

use anyhow::{Context, Result};
use binpick::cloud::{
    self,
    io::{self, MeshOptions},
    sample::{MeshSampling, SampleMethod},
};
use clap::Args;
use serde_json::json;

use crate::common::{OutOpts, Unit, mesh_scale, timed, write};

/// `binpick sample-mesh`.
#[derive(Args)]
pub struct SampleMeshArgs {
    /// The mesh.
    mesh: PathBuf,
    /// Output cloud (.pcd or .ply), or - for none.
    out: PathBuf,
    /// Number of points.
    #[arg(long, default_value_t = 20000)]
    points: usize,
    /// Poisson-disk (blue-noise) sampling instead of independent uniform samples.
    #[arg(long)]
    poisson: bool,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Multiply the mesh's coordinates by this (0.001 for millimetres).
    #[arg(long)]
    mesh_scale: Option<f32>,
    /// The mesh's unit (m or mm); an alternative to --mesh-scale.
    #[arg(long, value_enum, conflicts_with = "mesh_scale")]
    mesh_unit: Option<Unit>,
    #[command(flatten)]
    out_opts: OutOpts,
}

impl SampleMeshArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        let scale = mesh_scale(self.mesh_scale, self.mesh_unit);
        let m = io::read_mesh(&self.mesh, &MeshOptions { scale })?;
        let p = MeshSampling {
            points: self.points,
            method: if self.poisson {
                SampleMethod::PoissonDisk
            } else {
                SampleMethod::Uniform
            },
            seed: self.seed,
            ..Default::default()
        };
        let (c, ms) = timed(|| cloud::sample::sample_mesh(&m, &p))
            .with_context(|| format!("{}", self.mesh.display()))?;
        write(&self.out, &c, None, self.out_opts.encoding)?;
        if self.out_opts.json {
            println!(
                "{}",
                json!({"faces": m.faces.len(), "vertices": m.vertices.len(), "output_points": c.len(), "seed": self.seed, "method": if self.poisson {"poisson"} else {"uniform"}, "compute_ms": ms})
            );
        } else {
            eprintln!(
                "sample-mesh: {} faces -> {} points in {ms:.2} ms",
                m.faces.len(),
                c.len()
            );
        }
        Ok(())
    }
}
