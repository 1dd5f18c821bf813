//! `binpick polar`: Stokes vector, DoLP and AoLP of a raw mosaic or of four channel images.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use binpick::image::{colormap, image, polar};
use clap::{Args, ValueEnum};
use serde_json::json;

use crate::common::ms_since;

/// How the mosaic is demosaiced, for `--demosaic`.
#[derive(Clone, Copy, ValueEnum)]
pub enum DemosaicArg {
    /// One pixel per 2x2 super-pixel (H/2 x W/2).
    Quarter,
    /// Every angle at full resolution, OpenCV-compatible rounding.
    Bilinear,
    /// Every angle at full resolution, unrounded.
    BilinearExact,
}

impl From<DemosaicArg> for polar::Demosaic {
    fn from(d: DemosaicArg) -> polar::Demosaic {
        match d {
            DemosaicArg::Quarter => polar::Demosaic::Quarter,
            DemosaicArg::Bilinear => polar::Demosaic::Bilinear,
            DemosaicArg::BilinearExact => polar::Demosaic::BilinearExact,
        }
    }
}

/// `binpick polar`.
#[derive(Args)]
pub struct PolarArgs {
    /// The raw mosaic: a single-channel 8- or 16-bit PNG.
    raw: Option<PathBuf>,
    /// Output folder (created).
    #[arg(long)]
    out: PathBuf,
    /// quarter (H/2 x W/2), bilinear (OpenCV-compatible, rounded) or bilinear-exact.
    #[arg(long, value_enum, default_value = "quarter")]
    demosaic: DemosaicArg,
    /// Super-pixel layout, row 0 then row 1 (default: the IMX250MZR's 90,45,135,0).
    #[arg(long, default_value = "90,45,135,0")]
    layout: String,
    /// The 0-degree channel, instead of RAW (with --i45, --i90, --i135).
    #[arg(long, conflicts_with = "raw")]
    i0: Option<PathBuf>,
    /// The 45-degree channel.
    #[arg(long, conflicts_with = "raw")]
    i45: Option<PathBuf>,
    /// The 90-degree channel.
    #[arg(long, conflicts_with = "raw")]
    i90: Option<PathBuf>,
    /// The 135-degree channel.
    #[arg(long, conflicts_with = "raw")]
    i135: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

impl PolarArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        let method: polar::Demosaic = self.demosaic.into();
        let out = &self.out;
        let (channels, depth, t) = self.channels(method)?;
        let p = polar::products(&channels)?;
        let ms = ms_since(t);
        std::fs::create_dir_all(out).with_context(|| format!("{}", out.display()))?;
        let planes = [
            ("i0", &channels.i0),
            ("i45", &channels.i45),
            ("i90", &channels.i90),
            ("i135", &channels.i135),
            ("s0", &p.s0),
            ("s1", &p.s1),
            ("s2", &p.s2),
            ("intensity", &p.intensity),
            ("dolp", &p.dolp),
            ("aolp", &p.aolp),
        ];
        for (name, img) in planes {
            image::write_npy(out.join(format!("{name}.npy")), img)?;
        }
        // Previews: intensity in grey, DoLP in viridis (0..1), AoLP around the hue circle.
        let full = if depth == 16 { 65535.0 } else { 255.0 };
        let grey = image::Image::new(
            p.intensity.width,
            p.intensity.height,
            p.intensity.data.iter().map(|v| v / full * 255.0).collect(),
        )?;
        image::write_gray_png(out.join("intensity.png"), &grey, 8)?;
        let rgb = |f: &dyn Fn(f32) -> [u8; 3], img: &image::Image| -> Vec<u8> {
            img.data.iter().flat_map(|&v| f(v)).collect()
        };
        let (w, h) = (p.dolp.width, p.dolp.height);
        image::write_rgb_png(
            out.join("dolp.png"),
            w,
            h,
            &rgb(&colormap::viridis, &p.dolp),
        )?;
        image::write_rgb_png(
            out.join("aolp.png"),
            w,
            h,
            &rgb(&|a| colormap::cyclic(a, std::f32::consts::PI), &p.aolp),
        )?;
        let mean = |img: &image::Image| {
            img.data.iter().map(|&v| v as f64).sum::<f64>() / img.data.len().max(1) as f64
        };
        let v = json!({"width": w, "height": h, "bit_depth": depth, "demosaic": format!("{method:?}").to_lowercase(),
                       "s0_mean": mean(&p.s0), "dolp_mean": mean(&p.dolp), "out": out.display().to_string(),
                       "compute_ms": ms});
        if self.json {
            println!("{v}");
        } else {
            eprintln!(
                "polar: {w} x {h}, mean DoLP {:.3}, {ms:.1} ms -> {}",
                mean(&p.dolp),
                out.display()
            );
        }
        Ok(())
    }

    /// The four channels, their bit depth and when the library's work began.
    fn channels(&self, method: polar::Demosaic) -> Result<(polar::Channels, u8, Instant)> {
        let layout = polar::Layout::parse(&self.layout)?;
        match (&self.raw, [&self.i0, &self.i45, &self.i90, &self.i135]) {
            (Some(r), [None, None, None, None]) => {
                let l = image::read_png(r)?;
                let t = Instant::now();
                Ok((polar::demosaic(&l.image, &layout, method)?, l.bit_depth, t))
            }
            (None, [Some(a), Some(b), Some(c), Some(d)]) => {
                let l: Vec<image::Loaded> = [a, b, c, d]
                    .iter()
                    .map(image::read_png)
                    .collect::<Result<_, _>>()?;
                if l.iter().any(|x| x.bit_depth != l[0].bit_depth) {
                    bail!(
                        "--i0/--i45/--i90/--i135 must share one bit depth (got {:?})",
                        l.iter().map(|x| x.bit_depth).collect::<Vec<_>>()
                    );
                }
                let depth = l[0].bit_depth;
                let mut it = l.into_iter().map(|x| x.image);
                let mut next = || {
                    it.next()
                        .ok_or_else(|| anyhow::anyhow!("four channels expected"))
                };
                let ch = polar::Channels {
                    i0: next()?,
                    i45: next()?,
                    i90: next()?,
                    i135: next()?,
                };
                Ok((ch, depth, Instant::now()))
            }
            _ => bail!("give a RAW mosaic, or all four of --i0 --i45 --i90 --i135"),
        }
    }
}
