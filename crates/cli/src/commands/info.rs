//! `binpick info`: what a cloud file holds.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use serde_json::json;

use crate::common::read;

/// `binpick info`.
#[derive(Args)]
pub struct InfoArgs {
    /// Cloud (.pcd or .ply).
    input: PathBuf,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

impl InfoArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        let c = read(&self.input)?;
        let finite = c.cloud.finite_len();
        let bounds = c
            .cloud
            .bounds()
            .map(|(lo, hi)| json!({"min": [lo.x, lo.y, lo.z], "max": [hi.x, hi.y, hi.z]}));
        let v = json!({
            "points": c.cloud.len(), "width": c.width, "height": c.height, "organized": c.is_organized(),
            "fields": c.fields, "finite_points": finite, "bounds": bounds,
        });
        if self.json {
            println!("{v}");
        } else {
            println!(
                "{}: {} points ({} finite), {} x {}{}, fields: {}",
                self.input.display(),
                c.cloud.len(),
                finite,
                c.width,
                c.height,
                if c.is_organized() { " organized" } else { "" },
                c.fields.join(" ")
            );
        }
        Ok(())
    }
}
