//! `binpick serve`: the pick as a long-running HTTP service (binpick-serve), the cell and its
//! models loaded once.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Result, bail};
use binpick::cell::Cell;
use binpick::cloud::camera::CameraIntrinsics;
use binpick::pipeline::{Frame, PickResult, Pipeline, PipelineError};
use binpick_serve::{Config, Picker, Server, run_until_signal};
use clap::Args;

use crate::common::{Recording, cell_settings};

/// `binpick serve`.
#[derive(Args)]
pub struct ServeArgs {
    /// The cell (TOML), with its models' meshes.
    #[arg(long)]
    cell: PathBuf,
    /// Address to listen on (port 0: any free port; the address is printed on stderr).
    #[arg(long, default_value = "127.0.0.1:7878")]
    listen: SocketAddr,
    /// Picks run at once.
    #[arg(long, default_value_t = 2)]
    workers: usize,
    /// Picks that may wait for a worker; one more is answered 429.
    #[arg(long, default_value_t = 8)]
    queue: usize,
    /// The largest request body: bytes, or with K, M or G (powers of 1024).
    #[arg(long, default_value = "64M", value_parser = parse_size)]
    body_limit: usize,
    /// Seconds a request's body may take to arrive once its headers have (408 beyond).
    #[arg(long, default_value_t = 30.0)]
    read_timeout: f64,
    /// Seconds a connection may wait before sending a request's headers (closed beyond).
    #[arg(long, default_value_t = 60.0)]
    idle_timeout: f64,
    /// On SIGTERM, seconds the picks in flight may take to finish.
    #[arg(long, default_value_t = 60.0)]
    drain_timeout: f64,
    /// Override the cell's segmenter (depth, masks or mask-rcnn).
    #[arg(long)]
    segmenter: Option<String>,
    /// mask-rcnn: the weights file (implies --segmenter mask-rcnn; needs the torch feature).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Append every pick to a recording for the Rerun viewer (needs the `rerun` feature). A
    /// pick whose recording fails is still answered; the failure is printed.
    #[arg(long, value_name = "OUT.rrd")]
    rerun: Option<PathBuf>,
}

impl ServeArgs {
    /// Runs the command until SIGTERM or Ctrl-C.
    pub fn run(self) -> Result<()> {
        let recording = self.rerun.as_deref().map(Recording::create).transpose()?;
        let c = Cell::load(&self.cell)?;
        let settings = cell_settings(&c, self.segmenter.as_deref(), self.weights.as_deref())?;
        let config = Config {
            listen: self.listen,
            workers: self.workers,
            queue: self.queue,
            body_limit: self.body_limit,
            read_timeout: seconds("--read-timeout", self.read_timeout)?,
            idle_timeout: seconds("--idle-timeout", self.idle_timeout)?,
            drain_timeout: seconds("--drain-timeout", self.drain_timeout)?,
        };
        let p = Pipeline::new(&c.grasp, settings)?;
        let models: Vec<String> = p.models.iter().map(|m| m.name.clone()).collect();
        let server = match recording {
            None => Server::new(p, config.clone())?,
            Some(rec) => Server::new(Recorded { p, rec }, config.clone())?,
        };
        let left = run_until_signal(server, |addr| {
            eprintln!(
                "binpick serve: listening on http://{addr} (models: {}; {} workers, queue {})",
                models.join(", "),
                config.workers,
                config.queue
            );
        })?;
        if left > 0 {
            bail!(
                "stopped with {left} picks unfinished after the {} s drain timeout",
                config.drain_timeout.as_secs_f64()
            );
        }
        eprintln!("binpick serve: stopped");
        Ok(())
    }
}

/// The pipeline, each pick also appended to a recording.
struct Recorded {
    p: Pipeline,
    rec: Recording,
}

impl Picker for Recorded {
    fn pick(&self, frame: &Frame) -> std::result::Result<PickResult, PipelineError> {
        let (r, logged) = self.rec.pick(&self.p, frame);
        if let Some(e) = logged {
            eprintln!("binpick serve: {e}");
        }
        r
    }
    fn models(&self) -> Vec<String> {
        Picker::models(&self.p)
    }
    fn camera(&self) -> Option<CameraIntrinsics> {
        Picker::camera(&self.p)
    }
}

fn seconds(flag: &str, v: f64) -> Result<Duration> {
    if !(v.is_finite() && v > 0.0 && v <= 86_400.0) {
        bail!("{flag} {v}: seconds in (0, 86400]");
    }
    Ok(Duration::from_secs_f64(v))
}

/// `65536`, `64K`, `64M`, `1G`.
fn parse_size(s: &str) -> std::result::Result<usize, String> {
    let t = s.trim();
    let (num, mul) = match t.chars().last().map(|c| c.to_ascii_uppercase()) {
        Some('K') => (&t[..t.len() - 1], 1u64 << 10),
        Some('M') => (&t[..t.len() - 1], 1 << 20),
        Some('G') => (&t[..t.len() - 1], 1 << 30),
        _ => (t, 1),
    };
    num.trim()
        .parse::<u64>()
        .ok()
        .and_then(|n| n.checked_mul(mul))
        .and_then(|n| usize::try_from(n).ok())
        .ok_or_else(|| format!("`{s}` is not a size (bytes, or a number with K, M or G)"))
}
