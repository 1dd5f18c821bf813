//! `binpick dataset`: operations on whole data sets (today: joining shards).

use std::path::PathBuf;

use anyhow::Result;
use binpick::synth::shard::{Transfer, merge};
use clap::{Args, Subcommand};

/// `binpick dataset`.
#[derive(Args)]
pub struct DatasetArgs {
    #[command(subcommand)]
    cmd: DatasetCmd,
}

#[derive(Subcommand)]
enum DatasetCmd {
    /// Join shards (`binpick synth --first-frame F --count N` folders, in any order) into the
    /// data set one run over all their frames writes, byte for byte: frames, coco.json (the
    /// single run's ids), synth.json, cell.toml and models/. The shards must be of one data set
    /// (same settings, meshes and cell) and tile frames 0..N with no gap or overlap; an error
    /// names the shard.
    Merge(MergeArgs),
}

/// `binpick dataset merge`.
#[derive(Args)]
pub struct MergeArgs {
    /// The shard folders.
    #[arg(required = true)]
    shards: Vec<PathBuf>,
    /// The merged data set (a new or empty folder).
    #[arg(long)]
    out: PathBuf,
    /// Move the frame folders out of the shards instead of copying them.
    #[arg(long = "move")]
    move_frames: bool,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

impl DatasetArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        match self.cmd {
            DatasetCmd::Merge(a) => a.run(),
        }
    }
}

impl MergeArgs {
    fn run(self) -> Result<()> {
        let t0 = std::time::Instant::now();
        let transfer = if self.move_frames {
            Transfer::Move
        } else {
            Transfer::Copy
        };
        let sum = merge(&self.shards, &self.out, transfer)?;
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        if self.json {
            let mut v = serde_json::to_value(&sum)?;
            v["out"] = serde_json::json!(self.out.display().to_string());
            v["elapsed_ms"] = serde_json::json!(ms);
            println!("{v}");
        } else {
            eprintln!(
                "dataset merge: {} shards, {} frames, {} annotations in {} ({ms:.0} ms)",
                sum.shards,
                sum.frames,
                sum.annotations,
                self.out.display()
            );
        }
        Ok(())
    }
}
