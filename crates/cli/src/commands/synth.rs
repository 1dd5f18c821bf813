//! `binpick synth`: a rendered data set of bins with ground truth.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, Result};
use binpick::cloud::io::{self, MeshOptions};
use binpick::synth::{dataset, generate, model::Model};
use clap::Args;

use crate::common::{Unit, mesh_scale, progress_bar};

/// `binpick synth`.
#[derive(Args)]
pub struct SynthArgs {
    /// A model mesh (OBJ, PLY, STL); repeat for several models (one COCO category each).
    #[arg(long)]
    mesh: Vec<PathBuf>,
    /// Multiply the meshes' coordinates by this (0.001 for millimetres).
    #[arg(long)]
    mesh_scale: Option<f32>,
    /// The meshes' unit (m or mm); an alternative to --mesh-scale.
    #[arg(long, value_enum, conflicts_with = "mesh_scale")]
    mesh_unit: Option<Unit>,
    /// parts (the meshes, opaque), procedural (balls, cups, boxes) or transparent-spoofs
    /// (transparent balls and cups with print-out spoofs). Default: parts with --mesh,
    /// procedural without.
    #[arg(long)]
    preset: Option<String>,
    /// Frames.
    #[arg(long, default_value_t = 1)]
    count: usize,
    /// Objects dropped per frame.
    #[arg(long, default_value_t = 8)]
    objects: usize,
    /// Print-out spoofs per frame (default: the preset's).
    #[arg(long)]
    spoofs: Option<usize>,
    /// standard, or novel: surroundings the standard frames never show (shiny checkered
    /// metal table, metal bin, harsh lights; paper 1's novel-environment test set).
    #[arg(long, default_value = "standard")]
    backdrop: String,
    /// Seed (the same seed writes the same bytes).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Image columns.
    #[arg(long, default_value_t = 640)]
    width: usize,
    /// Image rows.
    #[arg(long, default_value_t = 480)]
    height: usize,
    /// No sensor noise on the images and no scanner noise, dropouts or outliers.
    #[arg(long)]
    no_noise: bool,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

impl SynthArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        let scale = mesh_scale(self.mesh_scale, self.mesh_unit);
        let preset = match &self.preset {
            Some(p) => generate::Preset::parse(p)?,
            None if self.mesh.is_empty() => generate::Preset::Procedural,
            None => generate::Preset::Parts,
        };
        let mut models = Vec::new();
        for m in &self.mesh {
            let tm = io::read_mesh(m, &MeshOptions { scale })?;
            let name: String = m
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "model".into())
                .chars()
                .map(|c| {
                    if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                        c
                    } else {
                        '_'
                    }
                })
                .collect();
            models.push(Arc::new(
                Model::from_mesh(&name, tm).with_context(|| m.display().to_string())?,
            ));
        }
        let mut cfg = generate::SynthConfig::new(preset, models)?;
        cfg.width = self.width;
        cfg.height = self.height;
        cfg.objects = self.objects;
        cfg.seed = self.seed;
        cfg.spoofs = self.spoofs;
        cfg.backdrop = generate::Backdrop::parse(&self.backdrop)?;
        if self.no_noise {
            cfg.render.image_noise = false;
            cfg.render.scanner_noise = false;
        }
        let mut bar = progress_bar("synth");
        let out = &self.out;
        let sum = dataset::write_dataset(out, &cfg, self.count, &mut bar)?;
        if self.json {
            let mut v = serde_json::to_value(&sum)?;
            v["out"] = serde_json::json!(out.display().to_string());
            v["preset"] = serde_json::to_value(preset)?;
            println!("{v}");
        } else {
            eprintln!(
                "synth: {} frames, {} objects, {} annotations in {} ({:.0} ms)",
                sum.frames,
                sum.objects,
                sum.annotations,
                out.display(),
                sum.compute_ms
            );
        }
        Ok(())
    }
}
