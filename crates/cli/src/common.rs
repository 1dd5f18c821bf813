//! What several commands share: reading and writing clouds, the filters' JSON report, timing,
//! the mesh-unit flags, points and transforms from the command line, progress lines.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use binpick::cloud::{self, PointCloud, io};
use clap::{Args, ValueEnum};
use nalgebra::Point3;
use serde_json::json;

/// A mesh's unit, for `--mesh-unit`.
#[derive(Clone, Copy, ValueEnum)]
pub enum Unit {
    /// Metres.
    M,
    /// Millimetres.
    Mm,
}

/// A cell's `[pipeline]` settings with `--segmenter` and `--weights` applied (`--weights`
/// alone implies `mask-rcnn`), as `pick` and `serve` take them.
pub fn cell_settings(
    cell: &binpick::cell::Cell,
    segmenter: Option<&str>,
    weights: Option<&Path>,
) -> Result<binpick::pipeline::PipelineSettings> {
    use binpick::seg2d::segment::SegmenterKind;
    let settings = cell.pipeline.clone();
    let kind = match segmenter {
        Some(name) => Some(name.parse::<SegmenterKind>()?),
        None => weights.map(|_| SegmenterKind::MaskRcnn),
    };
    let Some(kind) = kind else {
        return Ok(settings);
    };
    // Relative to the working directory, not to the cell.
    let weights = match weights {
        Some(w) => Some(std::env::current_dir()?.join(w)),
        None => None,
    };
    Ok(settings.with_segmenter(kind, weights)?)
}

/// The scale that `--mesh-scale` or `--mesh-unit` asks for (1 when neither is given).
pub fn mesh_scale(scale: Option<f32>, unit: Option<Unit>) -> f32 {
    match (scale, unit) {
        (Some(s), _) => s,
        (None, Some(Unit::Mm)) => 0.001,
        _ => 1.0,
    }
}

/// A cloud file's encoding, for `--encoding`.
#[derive(Clone, Copy, ValueEnum)]
pub enum Encoding {
    /// Text.
    Ascii,
    /// Binary (little endian for PLY).
    Binary,
    /// PCD's LZF-compressed binary.
    BinaryCompressed,
    /// PLY's big-endian binary.
    BinaryBigEndian,
}

/// An input cloud, an output cloud and the output's options.
#[derive(Args)]
pub struct InOut {
    /// Input cloud (.pcd or .ply).
    pub input: std::path::PathBuf,
    /// Output cloud (.pcd or .ply), or - to write nothing.
    pub out: std::path::PathBuf,
    #[command(flatten)]
    pub out_opts: OutOpts,
}

/// The output cloud's encoding and `--json`.
#[derive(Args)]
pub struct OutOpts {
    /// Output encoding (default: binary; PLY binary is little endian).
    #[arg(long, value_enum)]
    pub encoding: Option<Encoding>,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Reads a cloud (.pcd or .ply).
pub fn read(path: &Path) -> Result<io::LoadedCloud> {
    Ok(io::read_cloud(path)?)
}

/// Writes a cloud by its extension in the asked encoding; `-` writes nothing.
pub fn write(
    path: &Path,
    c: &PointCloud,
    organized: Option<(usize, usize)>,
    enc: Option<Encoding>,
) -> Result<()> {
    if path.as_os_str() == "-" {
        return Ok(());
    }
    let encoding = match enc {
        None | Some(Encoding::Binary) => io::Encoding::Binary,
        Some(Encoding::Ascii) => io::Encoding::Ascii,
        Some(Encoding::BinaryCompressed) => io::Encoding::BinaryCompressed,
        Some(Encoding::BinaryBigEndian) => io::Encoding::BinaryBigEndian,
    };
    Ok(io::write_cloud_encoded(path, c, organized, encoding)?)
}

/// The cloud commands' report: `{"input_points", "output_points", "compute_ms", ...extra}` with
/// `--json`, one line on stderr otherwise.
pub fn report(
    json: bool,
    op: &str,
    input: usize,
    output: usize,
    ms: f64,
    extra: serde_json::Value,
) {
    if json {
        let mut v = json!({"input_points": input, "output_points": output, "compute_ms": ms});
        if let (Some(m), serde_json::Value::Object(e)) = (v.as_object_mut(), extra) {
            m.extend(e);
        }
        println!("{v}");
    } else {
        eprintln!("{op}: {input} -> {output} points in {ms:.2} ms");
    }
}

/// Runs `f` and returns its value with the milliseconds it took.
pub fn timed<T>(f: impl FnOnce() -> cloud::Result<T>) -> Result<(T, f64)> {
    let t = Instant::now();
    let v = f()?;
    Ok((v, ms_since(t)))
}

/// Milliseconds since `t` (the library's own definition, so `compute_ms` means one thing).
pub use binpick::pose::timing::ms_since;

/// `x,y,z` in metres (for `--viewpoint`).
pub fn parse_point(s: &str) -> Result<Point3<f32>> {
    let v: Vec<f32> = s
        .split(',')
        .map(|t| t.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--viewpoint `{s}`: expected x,y,z"))?;
    match v.as_slice() {
        [x, y, z] => Ok(Point3::new(*x, *y, *z)),
        _ => bail!("--viewpoint `{s}`: expected three comma-separated numbers"),
    }
}

/// A 4x4 row-major transform from JSON: `{"transform": [[...], ...]}` or the bare array.
pub fn read_transform(path: &Path) -> Result<nalgebra::Isometry3<f64>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let m = v.get("transform").unwrap_or(&v);
    let rows: Vec<Vec<f64>> = serde_json::from_value(m.clone()).with_context(|| {
        format!(
            "{}: expected a 4x4 array under \"transform\"",
            path.display()
        )
    })?;
    if rows.len() != 4
        || rows.iter().any(|r| r.len() != 4)
        || rows.iter().flatten().any(|x| !x.is_finite())
    {
        bail!(
            "{}: the transform must be 4 rows of 4 finite numbers",
            path.display()
        );
    }
    let m: [[f64; 4]; 4] = std::array::from_fn(|i| std::array::from_fn(|j| rows[i][j]));
    binpick::pose::se3::from_rows(&m).with_context(|| format!("{}", path.display()))
}

/// A frame counter on stderr: redrawn in place on a terminal, a line every 10 frames otherwise.
pub fn progress_bar(label: &'static str) -> impl FnMut(usize, usize) {
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    move |done: usize, total: usize| {
        let line = format!("{label} {} {done}/{total} frames", bar(done, total));
        progress_line(tty, &line, done, total, 10);
    }
}

/// A 30-character bar, `[####    ]`.
pub fn bar(done: usize, total: usize) -> String {
    let w = (30 * done / total.max(1)).min(30);
    format!("[{}{}]", "#".repeat(w), " ".repeat(30 - w))
}

/// Shows a progress line on stderr: redrawn in place on a terminal, otherwise printed every
/// `every` steps and at the end.
pub fn progress_line(tty: bool, line: &str, done: usize, total: usize, every: usize) {
    if tty {
        eprint!("\r{line}");
        if done == total {
            eprintln!();
        }
    } else if done == total || done.is_multiple_of(every) {
        eprintln!("{line}");
    }
}

/// A `--rerun OUT.rrd` recording (`pick`, `serve`). Without the `rerun` feature, creating one
/// is an error saying how to build a binpick that has it.
pub struct Recording {
    #[cfg(feature = "rerun")]
    rec: binpick::record::Recorder,
}

impl Recording {
    /// Creates the `.rrd` file.
    pub fn create(path: &Path) -> Result<Recording> {
        #[cfg(feature = "rerun")]
        {
            Ok(Recording {
                rec: binpick::record::Recorder::create(path)?,
            })
        }
        #[cfg(not(feature = "rerun"))]
        bail!(
            "--rerun {}: this binpick was built without recordings; build it with \
             `cargo build --release -p binpick-cli --features rerun`",
            path.display()
        )
    }

    /// One traced pick, appended to the recording and flushed to the file. The pick's result
    /// comes first; a recording that fails is the second value.
    pub fn pick(
        &self,
        p: &binpick::pipeline::Pipeline,
        f: &binpick::pipeline::Frame,
    ) -> (
        std::result::Result<binpick::pipeline::PickResult, binpick::pipeline::PipelineError>,
        Option<binpick::pipeline::PipelineError>,
    ) {
        #[cfg(feature = "rerun")]
        {
            let mut trace = binpick::pipeline::Trace::default();
            let r = p.pick_traced(f, &mut trace);
            let logged = match &r {
                Ok(r) => self
                    .rec
                    .log_pick(p, f, r, &trace)
                    .and_then(|_| self.rec.flush())
                    .err(),
                Err(_) => None,
            };
            (r, logged)
        }
        #[cfg(not(feature = "rerun"))]
        (p.pick(f), None)
    }
}
