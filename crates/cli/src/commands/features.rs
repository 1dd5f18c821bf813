//! `binpick features`: FPFH (PCL's definition), one CSV row of 33 values per finite point.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use binpick::cloud::normals::{self, Neighbourhood, NormalEstimation};
use clap::Args;
use serde_json::json;

use crate::common::{ms_since, read, report};

/// `binpick features`.
#[derive(Args)]
pub struct FeaturesArgs {
    /// Input cloud (.pcd or .ply).
    input: PathBuf,
    /// Output CSV, or - for none.
    out: PathBuf,
    /// Normal estimation radius, metres.
    #[arg(long, allow_negative_numbers = true)]
    normal_radius: f32,
    /// FPFH radius, metres.
    #[arg(long, allow_negative_numbers = true)]
    fpfh_radius: f32,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

impl FeaturesArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        let input = &self.input;
        let src = read(input)?;
        let t = Instant::now();
        let n = normals::estimate_normals(
            &src.cloud,
            &NormalEstimation {
                neighbourhood: Neighbourhood::Radius(self.normal_radius),
                ..Default::default()
            },
        )
        .with_context(|| format!("{}", input.display()))?;
        let f = binpick::pose::features::compute_fpfh(
            &n,
            &binpick::pose::features::FpfhParams {
                radius: self.fpfh_radius,
            },
        )
        .with_context(|| format!("{}", input.display()))?;
        let ms = ms_since(t);
        if self.out.as_os_str() != "-" {
            let mut text = String::with_capacity(f.len() * 33 * 8);
            for h in &f {
                let row: Vec<String> = h.iter().map(|v| format!("{v}")).collect();
                text.push_str(&row.join(","));
                text.push('\n');
            }
            std::fs::write(&self.out, text).with_context(|| format!("{}", self.out.display()))?;
        }
        report(
            self.json,
            "features",
            src.cloud.len(),
            f.len(),
            ms,
            json!({}),
        );
        Ok(())
    }
}
