//! `binpick weights`: describe a Mask R-CNN weights file; rewrite it, in F16 with `--half`.

use std::path::PathBuf;

#[cfg(feature = "torch")]
use anyhow::Context;
use anyhow::Result;
use clap::Args;

/// `binpick weights`' options.
#[derive(Args, Debug)]
pub struct WeightsArgs {
    /// A weights file from `binpick train`.
    weights: PathBuf,
    /// Rewrite it here (F32, or F16 with --half).
    #[arg(long)]
    out: Option<PathBuf>,
    /// With --out: store the tensors in F16 (half the file).
    #[arg(long, requires = "out")]
    half: bool,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

impl WeightsArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        run(self)
    }
}

#[cfg(not(feature = "torch"))]
fn run(_a: WeightsArgs) -> Result<()> {
    Err(crate::commands::net::no_torch())
}

/// Describes a weights file and optionally rewrites it.
#[cfg(feature = "torch")]
fn run(a: WeightsArgs) -> Result<()> {
    use binpick::seg2d::net::weights::{self, Precision};
    let (net, train, stored) = weights::load_with_precision(&a.weights)?;
    let bytes = std::fs::metadata(&a.weights)
        .with_context(|| a.weights.display().to_string())?
        .len();
    let mut v = serde_json::json!({
        "weights": a.weights.display().to_string(),
        "arch": net.config().arch.name(),
        "parameters": net.parameter_count(),
        "precision": stored.name(),
        "bytes": bytes,
        "categories": net.config().categories.iter().map(|c| &c.name).collect::<Vec<_>>(),
        "train": train,
        "config": serde_json::to_value(net.config())?,
    });
    if let Some(out) = &a.out {
        let p = if a.half {
            Precision::F16
        } else {
            Precision::F32
        };
        weights::save_as(&net, out, train.as_ref(), p)?;
        let n = std::fs::metadata(out)
            .with_context(|| out.display().to_string())?
            .len();
        v["out"] = serde_json::json!({"path": out.display().to_string(), "precision": p.name(), "bytes": n});
    }
    if a.json {
        println!("{v}");
    } else {
        println!(
            "{}: {} network, {} parameters, {} ({} bytes)",
            a.weights.display(),
            v["arch"].as_str().unwrap_or("?"),
            net.parameter_count(),
            stored.name(),
            bytes
        );
        if let Some(o) = v.get("out") {
            println!(
                "wrote {} ({}, {} bytes)",
                o["path"].as_str().unwrap_or("?"),
                o["precision"].as_str().unwrap_or("?"),
                o["bytes"]
            );
        }
    }
    Ok(())
}
