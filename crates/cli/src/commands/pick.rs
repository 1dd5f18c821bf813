//! `binpick pick`: the whole pick on one frame, with an overlay, the aligned model and the
//! result written on request.

use std::path::PathBuf;

use anyhow::{Context, Result};
use binpick::cell::Cell;
use binpick::pipeline::{Frame, PickResult, Pipeline, aligned_cloud};
use clap::Args;

use crate::common::{Recording, cell_settings, write};

/// `binpick pick`.
#[derive(Args)]
pub struct PickArgs {
    /// The cell (TOML; `binpick synth` writes one), with its models' meshes.
    #[arg(long)]
    cell: PathBuf,
    /// The frame folder (intensity.png, cloud.pcd; instances.png for the masks segmenter).
    #[arg(long)]
    frame: PathBuf,
    /// Also write overlay.png, aligned.ply and result.json here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Override the cell's segmenter (depth, masks or mask-rcnn).
    #[arg(long)]
    segmenter: Option<String>,
    /// mask-rcnn: the weights file (implies --segmenter mask-rcnn; needs the torch feature).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// Also write a recording for the Rerun viewer: the scene, the image with its instances,
    /// each try's crop and aligned model, every grasp candidate and the stage timings (needs
    /// the `rerun` feature).
    #[arg(long, value_name = "OUT.rrd")]
    rerun: Option<PathBuf>,
}

impl PickArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        let recording = self.rerun.as_deref().map(Recording::create).transpose()?;
        let c = Cell::load(&self.cell)?;
        let settings = cell_settings(&c, self.segmenter.as_deref(), self.weights.as_deref())?;
        let p = Pipeline::new(&c.grasp, settings)?;
        let f = Frame::load(&self.frame)?;
        let r = match &recording {
            None => p.pick(&f)?,
            Some(rec) => {
                let (r, logged) = rec.pick(&p, &f);
                if let Some(e) = logged {
                    return Err(e.into());
                }
                r?
            }
        };
        if let Some(dir) = &self.out {
            write_outputs(dir, &p, &f, &r)?;
        }
        if self.json {
            println!("{}", serde_json::to_string(&r)?);
        } else {
            print_summary(&r);
        }
        Ok(())
    }
}

/// overlay.png, aligned.ply (when something was posed) and result.json.
fn write_outputs(dir: &std::path::Path, p: &Pipeline, f: &Frame, r: &PickResult) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| dir.display().to_string())?;
    write_overlay(&dir.join("overlay.png"), f, r, &p.cell)?;
    let posed = r
        .picked
        .as_ref()
        .and_then(|c| Some((c.pose, p.models.iter().find(|m| m.name == c.model)?)));
    if let Some((pose, pm)) = posed {
        write(
            &dir.join("aligned.ply"),
            &aligned_cloud(f, pm, &pose),
            None,
            None,
        )?;
    }
    std::fs::write(dir.join("result.json"), serde_json::to_string_pretty(r)?)
        .with_context(|| dir.display().to_string())?;
    Ok(())
}

/// The human-readable result on stdout.
fn print_summary(r: &PickResult) {
    match &r.picked {
        Some(c) => {
            let t = c.pose.translation.vector;
            println!(
                "pick: instance {} ({}) at [{:.3}, {:.3}, {:.3}] m, fitness {:.3}, grasp {} cost {:.3}",
                c.instance_id, c.model, t.x, t.y, t.z, c.fitness, c.grasp.name, c.grasp.cost
            );
        }
        None => println!("pick: {}", r.status),
    }
    for a in &r.attempts {
        println!(
            "  instance {} at {:.3} m: {}",
            a.instance_id, a.depth, a.outcome
        );
    }
    let st: Vec<String> = r
        .stages_ms
        .iter()
        .map(|(k, v)| format!("{k} {v:.1}"))
        .collect();
    println!(
        "  {} instances; ms: {}; total {:.1}",
        r.detections.len(),
        st.join(", "),
        r.compute_ms
    );
}

/// The overlay: the intensity image with every mask tinted, the chosen instance in green, and the
/// grasp's contact point and approach drawn in red.
fn write_overlay(
    path: &std::path::Path,
    f: &Frame,
    r: &PickResult,
    cell: &binpick::grasp::Cell,
) -> Result<()> {
    let (w, h) = (f.intensity.width, f.intensity.height);
    let mut rgb: Vec<u8> = f
        .intensity
        .data
        .iter()
        .flat_map(|&v| {
            let g = v.clamp(0.0, 255.0) as u8;
            [g, g, g]
        })
        .collect();
    for (k, d) in r.detections.iter().enumerate() {
        let m = &d.mask;
        let chosen = r.instance_id() == Some((k + 1) as u32);
        let col = if chosen {
            [40u8, 220, 40]
        } else {
            [
                (60 + 53 * k % 190) as u8,
                (90 + 97 * k % 160) as u8,
                (200 - 31 * k % 150) as u8,
            ]
        };
        for (i, &b) in m.iter().enumerate() {
            if b {
                for c in 0..3 {
                    let v = rgb[3 * i + c] as u16;
                    rgb[3 * i + c] = ((v + 2 * col[c] as u16) / 3) as u8;
                }
            }
        }
    }
    if let (Some(g), Some(cam)) = (r.grasp(), &cell.file.camera) {
        let proj = |p: [f64; 3]| -> Option<(i64, i64)> {
            (p[2] > 1e-6).then(|| {
                (
                    (cam.fx * p[0] / p[2] + cam.cx) as i64,
                    (cam.fy * p[1] / p[2] + cam.cy) as i64,
                )
            })
        };
        let o = [g.pose[0][3], g.pose[1][3], g.pose[2][3]];
        let back = [
            o[0] - 0.05 * g.pose[0][2],
            o[1] - 0.05 * g.pose[1][2],
            o[2] - 0.05 * g.pose[2][2],
        ];
        let mut dot = |x: i64, y: i64| {
            if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                let i = 3 * (y as usize * w + x as usize);
                rgb[i..i + 3].copy_from_slice(&[255, 30, 30]);
            }
        };
        if let (Some(a), Some(b)) = (proj(o), proj(back)) {
            let n = (a.0 - b.0).abs().max((a.1 - b.1).abs()).max(1);
            for t in 0..=n {
                let x = b.0 + (a.0 - b.0) * t / n;
                let y = b.1 + (a.1 - b.1) * t / n;
                for d in -1..=1 {
                    dot(x + d, y);
                    dot(x, y + d);
                }
            }
            for d in -6..=6 {
                for e in -1..=1 {
                    dot(a.0 + d, a.1 + e);
                    dot(a.0 + e, a.1 + d);
                }
            }
        }
    }
    binpick::image::image::write_rgb_png(path, w, h, &rgb)?;
    Ok(())
}
