//! `binpick normals`: PCA normals over k nearest, a radius, or an organized window.

use anyhow::{Context, Result, bail};
use binpick::cloud::normals::{self, Neighbourhood, NormalEstimation, OrganizedNormalEstimation};
use clap::Args;
use serde_json::json;

use crate::common::{InOut, parse_point, read, report, timed, write};

/// `binpick normals`.
#[derive(Args)]
pub struct NormalsArgs {
    #[command(flatten)]
    io: InOut,
    /// k nearest neighbours (the point included).
    #[arg(long, conflicts_with = "window")]
    k: Option<usize>,
    /// Neighbourhood radius, metres (with --k: at most k within the radius).
    #[arg(long, allow_negative_numbers = true, conflicts_with = "window")]
    radius: Option<f32>,
    /// Organized input only: integral-image normals over a (2R+1)^2 pixel window.
    #[arg(long)]
    window: Option<usize>,
    /// Normals point toward this point, "x,y,z" in metres.
    #[arg(long, default_value = "0,0,0", allow_hyphen_values = true)]
    viewpoint: String,
}

impl NormalsArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        let io = &self.io;
        let viewpoint = parse_point(&self.viewpoint)?;
        let src = read(&io.input)?;
        let n_in = src.cloud.len();
        if let Some(r) = self.window {
            if !src.is_organized() {
                bail!(
                    "{}: --window needs an organized cloud (height > 1); use --k or --radius",
                    io.input.display()
                );
            }
            let org = src.into_organized()?;
            let p = OrganizedNormalEstimation {
                window_radius: r,
                viewpoint,
                ..Default::default()
            };
            let (out, ms) = timed(|| normals::estimate_normals_organized(&org, &p))?;
            let (w, h) = (out.width(), out.height());
            let valid = out
                .cloud()
                .normals
                .as_ref()
                .map_or(0, |n| n.iter().filter(|v| v.x.is_finite()).count());
            write(&io.out, out.cloud(), Some((w, h)), io.out_opts.encoding)?;
            report(
                io.out_opts.json,
                "normals",
                n_in,
                out.cloud().len(),
                ms,
                json!({"valid_normals": valid, "organized": true}),
            );
            return Ok(());
        }
        let neighbourhood = match (self.k, self.radius) {
            (Some(k), None) => Neighbourhood::Knn(k),
            (None, Some(r)) => Neighbourhood::Radius(r),
            (Some(k), Some(r)) => Neighbourhood::Hybrid { k, radius: r },
            (None, None) => bail!(
                "normals: give --k N, --radius R (metres), or --window R for an organized cloud"
            ),
        };
        let p = NormalEstimation {
            neighbourhood,
            viewpoint,
        };
        let (out, ms) = timed(|| normals::estimate_normals(&src.cloud, &p))
            .with_context(|| format!("{}", io.input.display()))?;
        let valid = out
            .normals
            .as_ref()
            .map_or(0, |n| n.iter().filter(|v| v.x.is_finite()).count());
        write(&io.out, &out, None, io.out_opts.encoding)?;
        report(
            io.out_opts.json,
            "normals",
            n_in,
            out.len(),
            ms,
            json!({"valid_normals": valid}),
        );
        Ok(())
    }
}
