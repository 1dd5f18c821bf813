//! `binpick eval`: the whole pick over a data set with ground truth, on all its frames or a
//! range; `binpick eval merge` joins the reports of ranges into the report of all of them.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use binpick::eval::Report;
use binpick::pipeline::Pipeline;
use clap::{Args, Subcommand};

use crate::common::progress_bar;

/// `binpick eval`.
#[derive(Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct EvalArgs {
    #[command(subcommand)]
    cmd: Option<EvalCmd>,
    /// The cell.
    #[arg(long, required = true)]
    cell: Option<PathBuf>,
    /// The data set folder (coco.json, frames/).
    #[arg(long, required = true)]
    dataset: Option<PathBuf>,
    /// Write report.md, report.json and add_s.png here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Which frames: N (the first N) or A..B (frames A to B-1, positions in coco.json's image
    /// list; a `binpick synth` data set's frame indices). Default: all.
    #[arg(long, value_parser = parse_frames, conflicts_with_all = ["first_frame", "count"])]
    frames: Option<std::ops::Range<usize>>,
    /// The first frame to evaluate (with --count: frames F..F+count-1).
    #[arg(long, value_name = "F")]
    first_frame: Option<usize>,
    /// How many frames from --first-frame (default: to the end).
    #[arg(long, value_name = "N")]
    count: Option<usize>,
    /// Print one JSON object (the report without per-frame rows).
    #[arg(long)]
    json: bool,
}

#[derive(Subcommand)]
enum EvalCmd {
    /// Join the reports of frame ranges of one data set (`eval --frames A..B --report R` per
    /// shard) into the report of one run over all their frames: the same counts, rates and
    /// APs, timings over all the frames. The ranges must tile with no gap or overlap.
    Merge(MergeArgs),
}

/// `binpick eval merge`.
#[derive(Args)]
pub struct MergeArgs {
    /// The reports: report.json files, or the folders `eval --report` wrote.
    #[arg(required = true)]
    reports: Vec<PathBuf>,
    /// The data set they were evaluated on (its coco.json is the ground truth).
    #[arg(long)]
    dataset: PathBuf,
    /// Write the merged report.md, report.json and add_s.png here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Print one JSON object (the report without per-frame rows).
    #[arg(long)]
    json: bool,
}

/// `N` (frames 0..N) or `A..B`.
fn parse_frames(s: &str) -> std::result::Result<std::ops::Range<usize>, String> {
    let num = |t: &str| {
        t.trim()
            .parse::<usize>()
            .map_err(|_| format!("`{s}`: use N (the first N frames) or A..B (frames A to B-1)"))
    };
    let r = match s.split_once("..") {
        Some((a, b)) => num(a)?..num(b)?,
        None => 0..num(s)?,
    };
    if r.start >= r.end {
        return Err(format!("`{s}` holds no frame: use A..B with A < B"));
    }
    Ok(r)
}

impl EvalArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        if let Some(EvalCmd::Merge(m)) = self.cmd {
            return m.run();
        }
        let (Some(cell), Some(dataset)) = (&self.cell, &self.dataset) else {
            bail!("eval needs --cell and --dataset");
        };
        let frames = match (self.frames.clone(), self.first_frame, self.count) {
            (Some(r), _, _) => Some(r),
            (None, None, None) => None,
            (None, f, c) => {
                let f = f.unwrap_or(0);
                let n = match c {
                    Some(0) => bail!("--count 0 holds no frame"),
                    Some(n) => n,
                    None => {
                        let total = binpick::seg2d::coco::CocoDataset::load(
                            binpick::synth::layout::DatasetFiles::new(dataset).coco(),
                        )?
                        .images
                        .len();
                        if f >= total {
                            bail!(
                                "--first-frame {f}: {} lists {total} frames (0-{})",
                                dataset.display(),
                                total.saturating_sub(1)
                            );
                        }
                        total - f
                    }
                };
                Some(f..f + n)
            }
        };
        let c = binpick::cell::Cell::load(cell)?;
        let p = Pipeline::from_cell(&c)?;
        let mut bar = progress_bar("eval");
        let r = binpick::eval::evaluate(&p, dataset, frames, &mut bar)?;
        finish(&r, self.report.as_deref(), self.json)
    }
}

impl MergeArgs {
    fn run(self) -> Result<()> {
        let mut parts = Vec::new();
        for p in &self.reports {
            let file = if p.is_dir() {
                p.join("report.json")
            } else {
                p.clone()
            };
            let text = std::fs::read_to_string(&file)
                .with_context(|| format!("report {}", file.display()))?;
            let r: Report = serde_json::from_str(&text).with_context(|| {
                format!(
                    "report {}: not an `eval --report` report.json",
                    file.display()
                )
            })?;
            parts.push((file.display().to_string(), r));
        }
        let r = binpick::eval::merge_reports(&self.dataset, &parts)?;
        finish(&r, self.report.as_deref(), self.json)
    }
}

/// Writes the report folder if asked, and prints the report (JSON or lines).
fn finish(r: &Report, report: Option<&Path>, json: bool) -> Result<()> {
    if let Some(dir) = report {
        binpick::eval::write_report(dir, r, r.diameter)?;
    }
    if json {
        let mut v = serde_json::to_value(r)?;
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
        "pose success {:.0} %, pick success {:.0} %, among the 3 closest {:.0} % ({} of {} frames picked)",
        100.0 * r.pose_success,
        100.0 * r.pick_success,
        100.0 * r.closest3,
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

#[cfg(test)]
mod tests {
    use super::parse_frames;

    #[test]
    fn frames_are_a_count_or_a_half_open_range() {
        assert_eq!(parse_frames("5"), Ok(0..5));
        assert_eq!(parse_frames("3..7"), Ok(3..7));
        for bad in ["", "a", "7..3", "4..4", "0", "1..x", "-1..2"] {
            assert!(parse_frames(bad).is_err(), "{bad}");
        }
    }
}
