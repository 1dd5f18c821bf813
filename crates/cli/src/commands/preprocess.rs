//! `binpick preprocess`: paper 2's non-local-means denoising, then CLAHE.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use binpick::image::{image, preprocess};
use clap::Args;
use serde_json::json;

use crate::common::ms_since;

/// `binpick preprocess`.
#[derive(Args)]
pub struct PreprocessArgs {
    /// Input PNG (8- or 16-bit grayscale).
    input: PathBuf,
    /// Output PNG (same bit depth).
    out: PathBuf,
    /// NLM strength in grey levels (0 skips denoising).
    #[arg(long, default_value_t = 3.0, allow_negative_numbers = true)]
    nlm_h: f64,
    /// CLAHE clip limit (0 skips CLAHE).
    #[arg(long, default_value_t = 40.0, allow_negative_numbers = true)]
    clahe_clip: f64,
    /// CLAHE tile grid, COLSxROWS.
    #[arg(long, default_value = "8x8")]
    clahe_tiles: String,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

impl PreprocessArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        let (nlm_h, clahe_clip, clahe_tiles) = (self.nlm_h, self.clahe_clip, &self.clahe_tiles);
        let tiles = clahe_tiles
            .split_once('x')
            .and_then(|(a, b)| {
                Some((
                    a.trim().parse::<usize>().ok()?,
                    b.trim().parse::<usize>().ok()?,
                ))
            })
            .ok_or_else(|| {
                anyhow::anyhow!("--clahe-tiles {clahe_tiles}: expected COLSxROWS, e.g. 8x8")
            })?;
        if !(nlm_h.is_finite() && nlm_h >= 0.0 && clahe_clip.is_finite() && clahe_clip >= 0.0) {
            bail!(
                "--nlm-h {nlm_h} and --clahe-clip {clahe_clip} must be finite and >= 0 (0 skips the step)"
            );
        }
        let input = &self.input;
        let l = image::read_png(input)?;
        let t = Instant::now();
        let mut img = l.image;
        if nlm_h > 0.0 {
            img = preprocess::nlm(
                &img,
                l.bit_depth,
                &preprocess::Nlm {
                    h: nlm_h,
                    ..Default::default()
                },
            )
            .with_context(|| format!("{}", input.display()))?;
        }
        if clahe_clip > 0.0 {
            img = preprocess::clahe(
                &img,
                l.bit_depth,
                &preprocess::Clahe {
                    clip_limit: clahe_clip,
                    tiles,
                },
            )
            .with_context(|| format!("{}", input.display()))?;
        }
        let ms = ms_since(t);
        if self.out.as_os_str() != "-" {
            image::write_gray_png(&self.out, &img, l.bit_depth)?;
        }
        let v = json!({"width": img.width, "height": img.height, "bit_depth": l.bit_depth, "compute_ms": ms});
        if self.json {
            println!("{v}");
        } else {
            eprintln!(
                "preprocess: {} x {} ({}-bit) in {ms:.1} ms",
                img.width, img.height, l.bit_depth
            );
        }
        Ok(())
    }
}
