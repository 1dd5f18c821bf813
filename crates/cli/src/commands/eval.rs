//! `binpick eval`: the whole pick over a data set with ground truth.

use std::path::PathBuf;

use anyhow::Result;
use binpick::pipeline::Pipeline;
use clap::Args;

use crate::common::progress_bar;

/// `binpick eval`.
#[derive(Args)]
pub struct EvalArgs {
    /// The cell.
    #[arg(long)]
    cell: PathBuf,
    /// The data set folder (coco.json, frames/).
    #[arg(long)]
    dataset: PathBuf,
    /// Write report.md, report.json and add_s.png here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Evaluate only the first N frames.
    #[arg(long)]
    frames: Option<usize>,
    /// Print one JSON object (the report without per-frame rows).
    #[arg(long)]
    json: bool,
}

impl EvalArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        let c = binpick::cell::Cell::load(&self.cell)?;
        let p = Pipeline::from_cell(&c)?;
        let mut bar = progress_bar("eval");
        let r = binpick::eval::evaluate(&p, &self.dataset, self.frames, &mut bar)?;
        if let Some(dir) = &self.report {
            let d = p.models.first().map_or(0.1, |m| m.diameter);
            binpick::eval::write_report(dir, &r, d)?;
        }
        if self.json {
            let mut v = serde_json::to_value(&r)?;
            if let Some(o) = v.as_object_mut() {
                o.remove("per_frame");
            }
            println!("{v}");
            return Ok(());
        }
        println!(
            "detection: precision {:.3}, recall {:.3}, F1 {:.3}, mask IoU {:.3}, mAP.5:.7 {:.3}, mAP.75:.9 {:.3}, AP {:.3}",
            r.precision, r.recall, r.f1, r.mask_iou, r.mask_map_50_70, r.mask_map_75_90, r.mask_ap
        );
        println!(
            "pose success {:.0} %, pick success {:.0} % ({} of {} frames picked)",
            100.0 * r.pose_success,
            100.0 * r.pick_success,
            r.picked,
            r.frames
        );
        for (k, t) in &r.stages_ms {
            println!(
                "  {k:8} mean {:7.1} ms, median {:7.1}, p95 {:7.1}",
                t.mean, t.median, t.p95
            );
        }
        Ok(())
    }
}
