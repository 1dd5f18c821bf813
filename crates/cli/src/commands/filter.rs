//! `binpick passthrough`, `voxel`, `sor`, `radius-outlier`: the cloud filters, PCL's definitions.

use anyhow::{Context, Result};
use binpick::cloud::{
    self, Axis, PointCloud,
    filter::{self, PassThrough, RadiusOutlier, StatisticalOutlier, VoxelGrid},
};
use clap::Args;
use serde_json::json;

use crate::common::{InOut, read, report, timed, write};

/// `binpick passthrough`.
#[derive(Args)]
pub struct PassthroughArgs {
    #[command(flatten)]
    io: InOut,
    /// Axis to test.
    #[arg(long, default_value = "z")]
    axis: Axis,
    /// Lower limit, metres (inclusive).
    #[arg(long, allow_negative_numbers = true)]
    min: f32,
    /// Upper limit, metres (inclusive).
    #[arg(long, allow_negative_numbers = true)]
    max: f32,
    /// Keep the points outside the limits instead.
    #[arg(long)]
    negative: bool,
}

impl PassthroughArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        let p = PassThrough {
            axis: self.axis,
            min: self.min,
            max: self.max,
            negative: self.negative,
        };
        filter_cmd(&self.io, "passthrough", |c| filter::passthrough(c, &p))
    }
}

/// `binpick voxel`.
#[derive(Args)]
pub struct VoxelArgs {
    #[command(flatten)]
    io: InOut,
    /// Voxel edge, metres.
    #[arg(long, allow_negative_numbers = true)]
    leaf: f32,
    /// Drop voxels with fewer points.
    #[arg(long, default_value_t = 1)]
    min_points: usize,
}

impl VoxelArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        let p = VoxelGrid {
            leaf: self.leaf,
            min_points: self.min_points,
        };
        filter_cmd(&self.io, "voxel", |c| filter::voxel_grid(c, &p))
    }
}

/// `binpick sor`.
#[derive(Args)]
pub struct SorArgs {
    #[command(flatten)]
    io: InOut,
    /// Neighbours per point.
    #[arg(long, default_value_t = 50)]
    k: usize,
    /// Standard-deviation multiplier.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    std: f32,
    /// Keep the outliers instead.
    #[arg(long)]
    negative: bool,
}

impl SorArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        let p = StatisticalOutlier {
            k: self.k,
            std_mul: self.std,
            negative: self.negative,
        };
        filter_cmd(&self.io, "sor", |c| filter::statistical_outlier(c, &p))
    }
}

/// `binpick radius-outlier`.
#[derive(Args)]
pub struct RadiusOutlierArgs {
    #[command(flatten)]
    io: InOut,
    /// Search radius, metres.
    #[arg(long, allow_negative_numbers = true)]
    radius: f32,
    /// Other points needed within the radius.
    #[arg(long)]
    min_neighbors: usize,
    /// Keep the outliers instead.
    #[arg(long)]
    negative: bool,
}

impl RadiusOutlierArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        let p = RadiusOutlier {
            radius: self.radius,
            min_neighbors: self.min_neighbors,
            negative: self.negative,
        };
        filter_cmd(&self.io, "radius-outlier", |c| {
            filter::radius_outlier(c, &p)
        })
    }
}

/// Reads the input, runs one filter, writes and reports.
fn filter_cmd(
    io: &InOut,
    op: &str,
    f: impl FnOnce(&PointCloud) -> cloud::Result<PointCloud>,
) -> Result<()> {
    let src = read(&io.input)?;
    let (out, ms) = timed(|| f(&src.cloud)).with_context(|| format!("{}", io.input.display()))?;
    write(&io.out, &out, None, io.out_opts.encoding)?;
    report(
        io.out_opts.json,
        op,
        src.cloud.len(),
        out.len(),
        ms,
        json!({}),
    );
    Ok(())
}
