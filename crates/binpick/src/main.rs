//! The `binpick` command line. The subcommands and JSON keys are a contract (see the README):
//! `--json` prints exactly one JSON object on stdout; errors print one line on stderr and exit
//! non-zero; `compute_ms` is the library's own work, file IO excluded.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use binpick::cloud::{
    self, Axis, PointCloud,
    filter::{self, PassThrough, RadiusOutlier, StatisticalOutlier, VoxelGrid},
    io::{self, MeshOptions, PcdEncoding, PlyEncoding},
    normals::{self, Neighbourhood, NormalEstimation, OrganizedNormalEstimation},
    sample::{MeshSampling, SampleMethod},
};
use clap::{Args, Parser, Subcommand, ValueEnum};
use nalgebra::Point3;
use serde_json::json;

#[derive(Parser)]
#[command(
    name = "binpick",
    version,
    about = "From what a bin-picking cell sees to the next pick."
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Keep points whose coordinate on an axis lies in [min, max] (PCL PassThrough).
    Passthrough {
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
    },
    /// Voxel-grid down-sampling, grid anchored at the origin, centroid per voxel (PCL VoxelGrid).
    Voxel {
        #[command(flatten)]
        io: InOut,
        /// Voxel edge, metres.
        #[arg(long, allow_negative_numbers = true)]
        leaf: f32,
        /// Drop voxels with fewer points.
        #[arg(long, default_value_t = 1)]
        min_points: usize,
    },
    /// Statistical outlier removal (PCL StatisticalOutlierRemoval).
    Sor {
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
    },
    /// Radius outlier removal (PCL RadiusOutlierRemoval).
    RadiusOutlier {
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
    },
    /// Estimate normals and curvature (PCA over k nearest or a radius).
    Normals {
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
    },
    /// Sample a reference cloud (with face normals) from a mesh (.obj, .ply, .stl).
    SampleMesh {
        /// The mesh.
        mesh: PathBuf,
        /// Output cloud (.pcd or .ply), or - for none.
        out: PathBuf,
        /// Number of points.
        #[arg(long, default_value_t = 20000)]
        points: usize,
        /// Poisson-disk (blue-noise) sampling instead of independent uniform samples.
        #[arg(long)]
        poisson: bool,
        /// Seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Multiply the mesh's coordinates by this (0.001 for millimetres).
        #[arg(long)]
        mesh_scale: Option<f32>,
        /// The mesh's unit (m or mm); an alternative to --mesh-scale.
        #[arg(long, value_enum, conflicts_with = "mesh_scale")]
        mesh_unit: Option<Unit>,
        #[command(flatten)]
        out_opts: OutOpts,
    },
    /// Describe a cloud file.
    Info {
        /// Cloud (.pcd or .ply).
        input: PathBuf,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum Unit {
    M,
    Mm,
}

#[derive(Clone, Copy, ValueEnum)]
enum Encoding {
    Ascii,
    Binary,
    BinaryCompressed,
    BinaryBigEndian,
}

#[derive(Args)]
struct InOut {
    /// Input cloud (.pcd or .ply).
    input: PathBuf,
    /// Output cloud (.pcd or .ply), or - to write nothing.
    out: PathBuf,
    #[command(flatten)]
    out_opts: OutOpts,
}

#[derive(Args)]
struct OutOpts {
    /// Output encoding (default: binary; PLY binary is little endian).
    #[arg(long, value_enum)]
    encoding: Option<Encoding>,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        // One line, whatever a dependency's message looks like.
        let msg = format!("{e:#}");
        eprintln!(
            "binpick: {}",
            msg.split_whitespace().collect::<Vec<_>>().join(" ")
        );
        std::process::exit(1);
    }
}

fn read(path: &Path) -> Result<io::LoadedCloud> {
    Ok(io::read_cloud(path)?)
}

fn write(
    path: &Path,
    c: &PointCloud,
    organized: Option<(usize, usize)>,
    enc: Option<Encoding>,
) -> Result<()> {
    if path.as_os_str() == "-" {
        return Ok(());
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    match (ext.as_str(), enc) {
        ("pcd", Some(Encoding::BinaryBigEndian)) => {
            bail!("{}: PCD has no big-endian encoding", path.display())
        }
        ("pcd", e) => io::write_pcd(
            path,
            c,
            match e {
                Some(Encoding::Ascii) => PcdEncoding::Ascii,
                Some(Encoding::BinaryCompressed) => PcdEncoding::BinaryCompressed,
                _ => PcdEncoding::Binary,
            },
            organized,
        )?,
        ("ply", Some(Encoding::BinaryCompressed)) => {
            bail!("{}: PLY has no compressed encoding", path.display())
        }
        ("ply", e) => io::write_ply(
            path,
            c,
            match e {
                Some(Encoding::Ascii) => PlyEncoding::Ascii,
                Some(Encoding::BinaryBigEndian) => PlyEncoding::BinaryBigEndian,
                _ => PlyEncoding::BinaryLittleEndian,
            },
            organized,
        )?,
        _ => io::write_cloud(path, c, organized)?,
    }
    Ok(())
}

fn report(json: bool, op: &str, input: usize, output: usize, ms: f64, extra: serde_json::Value) {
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

fn timed<T>(f: impl FnOnce() -> cloud::Result<T>) -> Result<(T, f64)> {
    let t = Instant::now();
    let v = f()?;
    Ok((v, t.elapsed().as_secs_f64() * 1e3))
}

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

fn parse_point(s: &str) -> Result<Point3<f32>> {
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

fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Passthrough {
            io,
            axis,
            min,
            max,
            negative,
        } => {
            let p = PassThrough {
                axis,
                min,
                max,
                negative,
            };
            filter_cmd(&io, "passthrough", |c| filter::passthrough(c, &p))
        }
        Cmd::Voxel {
            io,
            leaf,
            min_points,
        } => {
            let p = VoxelGrid { leaf, min_points };
            filter_cmd(&io, "voxel", |c| filter::voxel_grid(c, &p))
        }
        Cmd::Sor {
            io,
            k,
            std,
            negative,
        } => {
            let p = StatisticalOutlier {
                k,
                std_mul: std,
                negative,
            };
            filter_cmd(&io, "sor", |c| filter::statistical_outlier(c, &p))
        }
        Cmd::RadiusOutlier {
            io,
            radius,
            min_neighbors,
            negative,
        } => {
            let p = RadiusOutlier {
                radius,
                min_neighbors,
                negative,
            };
            filter_cmd(&io, "radius-outlier", |c| filter::radius_outlier(c, &p))
        }
        Cmd::Normals {
            io,
            k,
            radius,
            window,
            viewpoint,
        } => {
            let viewpoint = parse_point(&viewpoint)?;
            let src = read(&io.input)?;
            let n_in = src.cloud.len();
            if let Some(r) = window {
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
            let neighbourhood = match (k, radius) {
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
        Cmd::SampleMesh {
            mesh,
            out,
            points,
            poisson,
            seed,
            mesh_scale,
            mesh_unit,
            out_opts,
        } => {
            let scale = match (mesh_scale, mesh_unit) {
                (Some(s), _) => s,
                (None, Some(Unit::Mm)) => 0.001,
                _ => 1.0,
            };
            let m = io::read_mesh(&mesh, &MeshOptions { scale })?;
            let p = MeshSampling {
                points,
                method: if poisson {
                    SampleMethod::PoissonDisk
                } else {
                    SampleMethod::Uniform
                },
                seed,
                ..Default::default()
            };
            let (c, ms) = timed(|| cloud::sample::sample_mesh(&m, &p))
                .with_context(|| format!("{}", mesh.display()))?;
            write(&out, &c, None, out_opts.encoding)?;
            if out_opts.json {
                println!(
                    "{}",
                    json!({"faces": m.faces.len(), "vertices": m.vertices.len(), "output_points": c.len(), "seed": seed, "method": if poisson {"poisson"} else {"uniform"}, "compute_ms": ms})
                );
            } else {
                eprintln!(
                    "sample-mesh: {} faces -> {} points in {ms:.2} ms",
                    m.faces.len(),
                    c.len()
                );
            }
            Ok(())
        }
        Cmd::Info { input, json } => {
            let c = read(&input)?;
            let finite = c.cloud.finite_len();
            let bounds = c
                .cloud
                .bounds()
                .map(|(lo, hi)| json!({"min": [lo.x, lo.y, lo.z], "max": [hi.x, hi.y, hi.z]}));
            let v = json!({
                "points": c.cloud.len(), "width": c.width, "height": c.height, "organized": c.is_organized(),
                "fields": c.fields, "finite_points": finite, "bounds": bounds,
            });
            if json {
                println!("{v}");
            } else {
                println!(
                    "{}: {} points ({} finite), {} x {}{}, fields: {}",
                    input.display(),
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
}
