//! `binpick synth`: a rendered data set of bins with ground truth.

use std::path::PathBuf;

use anyhow::Result;
use binpick::synth::{dataset, generate};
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
    /// Render frames F..F+count-1 of the data set (a shard), byte for byte as a single run of
    /// F+count frames writes them; `binpick dataset merge` joins shards.
    #[arg(long, default_value_t = 0, value_name = "F")]
    first_frame: usize,
    /// Objects dropped per frame.
    #[arg(long, default_value_t = 8)]
    objects: usize,
    /// Print-out spoofs per frame (default: the preset's).
    #[arg(long)]
    spoofs: Option<usize>,
    /// standard; novel: surroundings the standard frames never show (shiny checkered metal
    /// table, metal bin, harsh lights; paper 1's novel-environment test set); or random: domain
    /// randomisation for networks meant for photos (random table prints and colours, the bin
    /// shown or not, distractors, lights, viewpoint tilted up to 50 degrees, sensor effects);
    /// or tabletop: random's randomisation on a desk instead of a bin (parts and distractors
    /// close together on the table, 60 % standing upright, the camera 0.4-1.5 m away and 5-90
    /// degrees above the table); or clutter: tabletop's frames crowded as a real desk is (more
    /// and contrastier distractors among the parts, most often a marker board under them,
    /// 10-30 boxes and cups around, walls of random print behind).
    #[arg(long, default_value = "standard")]
    backdrop: String,
    /// Seed (the same seed writes the same bytes).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Image columns (default 640; with --cell, the cell's camera's).
    #[arg(long, conflicts_with = "cell")]
    width: Option<usize>,
    /// Image rows (default 480; with --cell, the cell's camera's).
    #[arg(long, conflicts_with = "cell")]
    height: Option<usize>,
    /// Render through this cell file's camera (intrinsics, resolution) and bin (size, pose in
    /// the camera frame) instead of the built-in 0.40 x 0.30 x 0.20 m bin under a camera 0.9 m
    /// above its floor. The data set's cell.toml keeps that camera and bin.
    #[arg(long, value_name = "CELL.toml")]
    cell: Option<PathBuf>,
    /// The camera's intrinsics, `FX,FY,CX,CY` in pixels (OpenCV's convention, as BOP's
    /// `cam_K`), instead of the built-in camera's or the cell's; the resolution stays. The
    /// randomised backdrops (random, tabletop, clutter) draw each frame's about them.
    #[arg(long, value_name = "FX,FY,CX,CY", value_parser = parse_intrinsics)]
    intrinsics: Option<Intrinsics>,
    /// No sensor noise on the images and no scanner noise, dropouts or outliers.
    #[arg(long)]
    no_noise: bool,
    /// With --backdrop random, tabletop or clutter: no distractors (an ablation; the view and
    /// the table stay as drawn; clutter adds nothing).
    #[arg(long)]
    no_distractors: bool,
    /// With --backdrop random, tabletop or clutter: no sensor effects on rgb.png (exposure, white
    /// balance, vignetting, blur, gamma; an ablation).
    #[arg(long)]
    no_sensor_effects: bool,
    /// With --backdrop tabletop or clutter: the share of the objects set down standing in
    /// their model's upright pose (z up, any turn about it), the rest lying as they fall
    /// (default 0.6).
    #[arg(long, value_name = "SHARE")]
    upright: Option<f64>,
    /// With --backdrop clutter: none of its objects (the distractors it adds among the parts,
    /// the boxes and cups around them), only its marker board and walls (an ablation).
    #[arg(long)]
    no_clutter_objects: bool,
    /// Also write each frame's depth.png (16-bit, 0.1 mm a unit) and camera.json (BOP's
    /// convention), as a depth camera gives them; cloud.pcd is then back-projected from that
    /// depth, so both hold the same points.
    #[arg(long)]
    depth_png: bool,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

/// `--intrinsics`' four numbers.
#[derive(Debug, Clone, Copy)]
struct Intrinsics([f64; 4]);

fn parse_intrinsics(s: &str) -> std::result::Result<Intrinsics, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|e| format!("`{s}`: {e}; give FX,FY,CX,CY, e.g. 572.41,573.57,325.26,242.05"))?;
    match v.as_slice() {
        &[fx, fy, cx, cy] if v.iter().all(|x| x.is_finite()) && fx > 0.0 && fy > 0.0 => {
            Ok(Intrinsics([fx, fy, cx, cy]))
        }
        _ => Err(format!(
            "`{s}`: four finite numbers FX,FY,CX,CY with FX and FY positive"
        )),
    }
}

impl SynthArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        let opts = generate::SynthOptions {
            meshes: self.mesh.clone(),
            mesh_scale: mesh_scale(self.mesh_scale, self.mesh_unit),
            preset: self.preset.clone(),
            objects: self.objects,
            spoofs: self.spoofs,
            backdrop: self.backdrop.clone(),
            seed: self.seed,
            width: self.width.unwrap_or(640),
            height: self.height.unwrap_or(480),
            no_noise: self.no_noise,
            depth_png: self.depth_png,
            cell: self.cell.clone(),
            intrinsics: self.intrinsics.map(|k| k.0),
            ablation: generate::Ablation {
                no_distractors: self.no_distractors,
                no_sensor_effects: self.no_sensor_effects,
                no_clutter_objects: self.no_clutter_objects,
            },
            upright: self.upright,
        };
        let preset = opts.preset()?;
        let cfg = opts.config()?;
        let mut bar = progress_bar("synth");
        let out = &self.out;
        let sum = dataset::write_frames(out, &cfg, self.first_frame, self.count, &mut bar)?;
        if self.json {
            let mut v = serde_json::to_value(&sum)?;
            v["out"] = serde_json::json!(out.display().to_string());
            v["preset"] = serde_json::to_value(preset)?;
            v["first_frame"] = serde_json::json!(self.first_frame);
            println!("{v}");
        } else {
            eprintln!(
                "synth: {} frames ({}..{}), {} objects, {} annotations in {} ({:.0} ms)",
                sum.frames,
                self.first_frame,
                self.first_frame + sum.frames - 1,
                sum.objects,
                sum.annotations,
                out.display(),
                sum.compute_ms
            );
        }
        Ok(())
    }
}
