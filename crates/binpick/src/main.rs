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

mod net_cli;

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
    /// Render a data set of bins with ground truth: frames (intensity, I0..I135, raw mosaic,
    /// organized cloud, ids, normals, gt.json), coco.json, the meshes and a ready cell.toml.
    Synth {
        /// A model mesh (OBJ, PLY, STL); repeat for several models (one COCO category each).
        #[arg(long)]
        mesh: Vec<PathBuf>,
        /// Multiply the meshes' coordinates by this (0.001 for millimetres).
        #[arg(long)]
        mesh_scale: Option<f32>,
        /// The meshes' unit (m or mm); an alternative to --mesh-scale.
        #[arg(long, value_enum, conflicts_with = "mesh_scale")]
        mesh_unit: Option<Unit>,
        /// parts (the meshes, opaque), procedural (balls, cups, boxes) or transparent-spoofs
        /// (transparent balls and cups with print-out spoofs). Default: parts with --mesh,
        /// procedural without.
        #[arg(long)]
        preset: Option<String>,
        /// Frames.
        #[arg(long, default_value_t = 1)]
        count: usize,
        /// Objects dropped per frame.
        #[arg(long, default_value_t = 8)]
        objects: usize,
        /// Print-out spoofs per frame (default: the preset's).
        #[arg(long)]
        spoofs: Option<usize>,
        /// standard, or novel: surroundings the standard frames never show (shiny checkered
        /// metal table, metal bin, harsh lights; paper 1's novel-environment test set).
        #[arg(long, default_value = "standard")]
        backdrop: String,
        /// Seed (the same seed writes the same bytes).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Image columns.
        #[arg(long, default_value_t = 640)]
        width: usize,
        /// Image rows.
        #[arg(long, default_value_t = 480)]
        height: usize,
        /// No sensor noise on the images and no scanner noise, dropouts or outliers.
        #[arg(long)]
        no_noise: bool,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Evaluate the whole pick over a data set with ground truth (`binpick synth`'s layout):
    /// detection precision, recall, F1, mask IoU and mAP; pose success (ADD-S under 10 % of the
    /// diameter); pick success; per-stage timings.
    Eval {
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
    },
    /// The whole pick on one frame: segment, choose the closest instance, crop, filter,
    /// register, plan grasps. Prints the chosen instance, pose, grasp and stage timings.
    Pick {
        /// The cell (TOML; `binpick synth` writes one), with its models' meshes.
        #[arg(long)]
        cell: PathBuf,
        /// The frame folder (intensity.png, cloud.pcd; instances.png for the masks segmenter).
        #[arg(long)]
        frame: PathBuf,
        /// Also write overlay.png, aligned.ply and result.json here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Override the cell's segmenter (depth, masks or mask-rcnn).
        #[arg(long)]
        segmenter: Option<String>,
        /// mask-rcnn: the weights file (implies --segmenter mask-rcnn; needs the torch feature).
        #[arg(long)]
        weights: Option<PathBuf>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// FPFH features (PCL's definition), one row of 33 values per finite point.
    Features {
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
    },
    /// Register a model (cloud or mesh) to a scene: voxel, normals, FPFH, RANSAC, ICP.
    Register {
        /// Model: a saved model (.bpm, from `binpick model`), a cloud (.pcd, .ply) or a mesh
        /// (.obj, .stl, .ply with faces), sampled first.
        #[arg(long)]
        model: PathBuf,
        /// Scene cloud.
        #[arg(long)]
        scene: PathBuf,
        /// Voxel size, metres (normals 2v, FPFH 5v, RANSAC gate 1.5v, ICP gate v).
        #[arg(long, allow_negative_numbers = true)]
        voxel: f32,
        /// RANSAC seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// ICP metric.
        #[arg(long, value_enum, default_value = "point-to-plane")]
        icp: IcpArg,
        /// Start ICP here instead of running RANSAC: JSON with "transform" (4x4, row-major), e.g.
        /// an earlier `register --json` output.
        #[arg(long)]
        init: Option<PathBuf>,
        #[command(flatten)]
        model_opts: ModelOpts,
        /// ICP robust kernel: none, huber:K or tukey:K (K in metres).
        #[arg(long, default_value = "none")]
        kernel: String,
        /// Keep only mutually nearest feature pairs.
        #[arg(long)]
        mutual: bool,
        /// Lowe's ratio test on feature matches (e.g. 0.9).
        #[arg(long)]
        ratio: Option<f32>,
        /// RANSAC iteration cap.
        #[arg(long, default_value_t = 100_000)]
        max_iterations: usize,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Build a registration model once (voxel cloud, normals, keypoints, FPFH) and save it, so
    /// `register --model M.bpm` computes only the scene's side per frame.
    Model {
        /// A cloud (.pcd, .ply) or a mesh (.obj, .stl, .ply with faces), sampled first.
        input: PathBuf,
        /// Output model file (.bpm).
        out: PathBuf,
        /// Voxel size, metres (register with the same).
        #[arg(long, allow_negative_numbers = true)]
        voxel: f32,
        #[command(flatten)]
        model_opts: ModelOpts,
        /// A rotational symmetry AXIS_X,AXIS_Y,AXIS_Z:ORDER about the model origin (e.g.
        /// 0,0,1:4 for a square box seen along z); repeatable.
        #[arg(long = "symmetry")]
        symmetries: Vec<String>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Rank the taught grasps of a posed object: feasibility checks with reasons, weighted cost
    /// with its breakdown, non-maximum suppression for a diverse top K.
    Grasp {
        /// The cell description (TOML; see fixtures/cells/example.toml).
        #[arg(long)]
        cell: PathBuf,
        /// The object model's name in the cell.
        #[arg(long)]
        model: String,
        /// The object's pose: JSON with "transform" (4x4 row-major, model to camera), e.g. the
        /// output of `binpick register --json`.
        #[arg(long)]
        pose: PathBuf,
        /// The scene cloud (camera frame).
        #[arg(long)]
        scene: PathBuf,
        /// The target's own points (e.g. its segmented crop); without it the model's mesh named
        /// in the cell, moved by the pose, tells them.
        #[arg(long)]
        target: Option<PathBuf>,
        /// List at most this many candidates (feasible first, after suppression).
        #[arg(long)]
        top: Option<usize>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Polarization products of a raw 2x2 mosaic (or of four channel images): float32 .npy
    /// arrays (i0 i45 i90 i135 s0 s1 s2 intensity dolp aolp) and PNG previews.
    Polar {
        /// The raw mosaic: a single-channel 8- or 16-bit PNG.
        raw: Option<PathBuf>,
        /// Output folder (created).
        #[arg(long)]
        out: PathBuf,
        /// quarter (H/2 x W/2), bilinear (OpenCV-compatible, rounded) or bilinear-exact.
        #[arg(long, value_enum, default_value = "quarter")]
        demosaic: DemosaicArg,
        /// Super-pixel layout, row 0 then row 1 (default: the IMX250MZR's 90,45,135,0).
        #[arg(long, default_value = "90,45,135,0")]
        layout: String,
        /// The 0-degree channel, instead of RAW (with --i45, --i90, --i135).
        #[arg(long, conflicts_with = "raw")]
        i0: Option<PathBuf>,
        /// The 45-degree channel.
        #[arg(long, conflicts_with = "raw")]
        i45: Option<PathBuf>,
        /// The 90-degree channel.
        #[arg(long, conflicts_with = "raw")]
        i90: Option<PathBuf>,
        /// The 135-degree channel.
        #[arg(long, conflicts_with = "raw")]
        i135: Option<PathBuf>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Paper 2's preprocessing of an 8- or 16-bit grey PNG: non-local-means denoising, then
    /// CLAHE (OpenCV's definitions).
    Preprocess {
        /// Input PNG (8- or 16-bit grayscale).
        input: PathBuf,
        /// Output PNG (same bit depth).
        out: PathBuf,
        /// NLM strength in grey levels (0 skips denoising).
        #[arg(long, default_value_t = 3.0, allow_negative_numbers = true)]
        nlm_h: f64,
        /// CLAHE clip limit (0 skips CLAHE).
        #[arg(long, default_value_t = 40.0, allow_negative_numbers = true)]
        clahe_clip: f64,
        /// CLAHE tile grid, COLSxROWS.
        #[arg(long, default_value = "8x8")]
        clahe_tiles: String,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Segment one frame folder (intensity.png and, for the depth segmenter, an organized
    /// cloud.pcd): writes instances.png (16-bit ids, 0 background, nearest first),
    /// overlay.png and predictions.json (COCO results with RLE masks).
    Segment {
        /// masks, depth or mask-rcnn (default with --weights).
        #[arg(long, required_unless_present = "weights")]
        segmenter: Option<String>,
        /// mask-rcnn: a weights file from `binpick train` (it records its architecture).
        #[arg(long)]
        weights: Option<PathBuf>,
        /// With a polarized network and --frame: write its attention maps (attention_pN.png,
        /// red = intensity, green = DoLP, blue = AoLP weight) to this folder.
        #[arg(long, requires = "weights", conflicts_with = "dataset")]
        attention: Option<PathBuf>,
        /// The frame folder.
        #[arg(long, required_unless_present = "dataset", conflicts_with = "dataset")]
        frame: Option<PathBuf>,
        /// A data set (coco.json and frames/, as `binpick synth` writes): segment every image
        /// and write COCO results with the data set's image ids to --out (a .json file).
        #[arg(long)]
        dataset: Option<PathBuf>,
        /// With --dataset: the cell whose bin limits the segmented volume (default:
        /// DATASET/cell.toml when it exists; otherwise the whole cloud).
        #[arg(long)]
        cell: Option<PathBuf>,
        /// Output folder (created), or with --dataset the results file.
        #[arg(long)]
        out: PathBuf,
        /// masks: the id image (default: FRAME/ids.png).
        #[arg(long)]
        ids: Option<PathBuf>,
        /// COCO image id written in predictions.json.
        #[arg(long, default_value_t = 1)]
        image_id: u64,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// COCO metrics of instance predictions (as pycocotools computes them) for masks and
    /// boxes, plus paper 1's mAP over IoU .5:.7 and .75:.9.
    EvalSeg {
        /// The data set: a COCO JSON file, or a folder holding coco.json.
        #[arg(long)]
        dataset: PathBuf,
        /// COCO results JSON (image_id, category_id, segmentation (RLE) and/or bbox, score).
        #[arg(long)]
        pred: PathBuf,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Train a Mask R-CNN (intensity, concat or polarized) on a `binpick synth` data set; needs
    /// the `torch` feature. Writes the weights (safetensors, architecture recorded), a loss log
    /// and a loss-curve PNG.
    Train(net_cli::TrainArgs),
    /// Describe a Mask R-CNN weights file (architecture, parameters, precision, training
    /// state); with --out rewrite it, in F16 with --half (half the file). Needs `torch`.
    Weights(net_cli::WeightsArgs),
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
enum IcpArg {
    PointToPlane,
    PointToPoint,
    /// Generalized ICP (plane-to-plane).
    Gicp,
}

#[derive(Args)]
struct ModelOpts {
    /// Points sampled from a mesh model.
    #[arg(long, default_value_t = 20000)]
    model_points: usize,
    /// Multiply a mesh model's coordinates by this (0.001 for millimetres).
    #[arg(long, default_value_t = 1.0)]
    mesh_scale: f32,
    /// Where features are computed: all, voxel:LEAF (metres) or iss:RADIUS (metres).
    #[arg(long, default_value = "all")]
    keypoints: String,
}

fn parse_keypoints(s: &str) -> Result<binpick::pose::keypoints::KeypointMethod> {
    use binpick::pose::keypoints::{IssParams, KeypointMethod};
    let num = |v: &str| -> Result<f32> {
        v.parse::<f32>()
            .with_context(|| format!("--keypoints {s}: {v:?} is not a number of metres"))
    };
    Ok(match s.split_once(':') {
        None if s == "all" => KeypointMethod::All,
        Some(("voxel", v)) => KeypointMethod::Voxel { leaf: num(v)? },
        Some(("iss", v)) => {
            let r = num(v)?;
            KeypointMethod::Iss(IssParams {
                salient_radius: r,
                non_max_radius: r,
                ..Default::default()
            })
        }
        _ => bail!("--keypoints {s}: expected all, voxel:LEAF or iss:RADIUS"),
    })
}

fn parse_kernel(s: &str) -> Result<binpick::pose::register::RobustKernel> {
    use binpick::pose::register::RobustKernel;
    let num = |v: &str| -> Result<f64> {
        v.parse::<f64>()
            .with_context(|| format!("--kernel {s}: {v:?} is not a number of metres"))
    };
    Ok(match s.split_once(':') {
        None if s == "none" => RobustKernel::None,
        Some(("huber", v)) => RobustKernel::Huber(num(v)?),
        Some(("tukey", v)) => RobustKernel::Tukey(num(v)?),
        _ => bail!("--kernel {s}: expected none, huber:K or tukey:K"),
    })
}

fn parse_symmetry(s: &str) -> Result<Vec<nalgebra::Isometry3<f64>>> {
    let err =
        || anyhow::anyhow!("--symmetry {s}: expected AXIS_X,AXIS_Y,AXIS_Z:ORDER, e.g. 0,0,1:4");
    let (axis, order) = s.split_once(':').ok_or_else(err)?;
    let a: Vec<f64> = axis
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| err())?;
    if a.len() != 3 {
        return Err(err());
    }
    let order: usize = order.trim().parse().map_err(|_| err())?;
    Ok(binpick::pose::rotational_symmetry(
        &nalgebra::Vector3::new(a[0], a[1], a[2]),
        &nalgebra::Point3::origin(),
        order,
    )?)
}

/// A cloud to build a model from: a mesh is sampled (seed 1), a cloud read as is.
fn model_source(path: &Path, o: &ModelOpts) -> Result<cloud::PointCloud> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let opts = MeshOptions {
        scale: o.mesh_scale,
    };
    let mesh = match ext.as_str() {
        "obj" | "stl" => Some(io::read_mesh(path, &opts)?),
        "ply" => io::read_mesh(path, &opts).ok(),
        _ => None,
    };
    Ok(match &mesh {
        Some(m) => cloud::sample::sample_mesh(
            m,
            &MeshSampling {
                points: o.model_points,
                seed: 1,
                ..Default::default()
            },
        )?,
        None => read(path)?.cloud,
    })
}

fn icp_method(a: IcpArg) -> binpick::pose::register::IcpMethod {
    use binpick::pose::register::IcpMethod;
    match a {
        IcpArg::PointToPlane => IcpMethod::PointToPlane,
        IcpArg::PointToPoint => IcpMethod::PointToPoint,
        IcpArg::Gicp => IcpMethod::Generalized,
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum DemosaicArg {
    Quarter,
    Bilinear,
    BilinearExact,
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

/// A 4x4 row-major transform from JSON: `{"transform": [[...], ...]}` or the bare array.
fn read_transform(path: &Path) -> Result<nalgebra::Isometry3<f64>> {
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
        Cmd::Eval {
            cell,
            dataset,
            report,
            frames,
            json,
        } => {
            let c = binpick::grasp::Cell::load(&cell)?;
            let p = binpick::pipeline::Pipeline::from_cell(&c)?;
            let mut bar = progress_bar("eval");
            let r = binpick::eval::evaluate(&p, &dataset, frames, &mut bar)?;
            if let Some(dir) = &report {
                let d = p.models.first().map_or(0.1, |m| m.diameter);
                binpick::eval::write_report(dir, &r, d)?;
            }
            if json {
                let mut v = serde_json::to_value(&r)?;
                if let Some(o) = v.as_object_mut() {
                    o.remove("per_frame");
                }
                println!("{v}");
            } else {
                println!(
                    "detection: precision {:.3}, recall {:.3}, F1 {:.3}, mask IoU {:.3}, mAP.5:.7 {:.3}, mAP.75:.9 {:.3}, AP {:.3}",
                    r.precision,
                    r.recall,
                    r.f1,
                    r.mask_iou,
                    r.mask_map_50_70,
                    r.mask_map_75_90,
                    r.mask_ap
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
            }
            Ok(())
        }
        Cmd::Pick {
            cell,
            frame,
            out,
            segmenter,
            weights,
            json,
        } => {
            use binpick::pipeline::{Frame, Pipeline, aligned_cloud};
            let mut c = binpick::grasp::Cell::load(&cell)?;
            let segmenter = segmenter.or_else(|| weights.as_ref().map(|_| "mask-rcnn".into()));
            if let Some(sg) = segmenter {
                let t = c.file.pipeline.get_or_insert_with(Default::default);
                t.insert("segmenter".into(), toml::Value::String(sg));
            }
            if let Some(w) = weights {
                // Relative to the working directory, not to the cell.
                let w = std::env::current_dir()?.join(w);
                let t = c.file.pipeline.get_or_insert_with(Default::default);
                t.insert(
                    "weights".into(),
                    toml::Value::String(w.display().to_string()),
                );
            }
            let p = Pipeline::from_cell(&c)?;
            let f = Frame::load(&frame)?;
            let r = p.pick(&f)?;
            if let Some(dir) = &out {
                std::fs::create_dir_all(dir).with_context(|| dir.display().to_string())?;
                write_overlay(&dir.join("overlay.png"), &f, &r, &c)?;
                let posed = r.transform.zip(r.model.as_ref()).and_then(|(pose, m)| {
                    p.models.iter().find(|x| &x.name == m).map(|pm| (pose, pm))
                });
                if let Some((pose, pm)) = posed {
                    write(
                        &dir.join("aligned.ply"),
                        &aligned_cloud(&f, pm, &pose),
                        None,
                        None,
                    )?;
                }
                std::fs::write(dir.join("result.json"), serde_json::to_string_pretty(&r)?)
                    .with_context(|| dir.display().to_string())?;
            }
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                match (&r.instance_id, &r.grasp) {
                    (Some(id), Some(g)) => {
                        let t = r
                            .pose
                            .map(|m| [m[0][3], m[1][3], m[2][3]])
                            .unwrap_or_default();
                        println!(
                            "pick: instance {id} ({}) at [{:.3}, {:.3}, {:.3}] m, fitness {:.3}, grasp {} cost {:.3}",
                            r.model.as_deref().unwrap_or("?"),
                            t[0],
                            t[1],
                            t[2],
                            r.fitness.unwrap_or(0.0),
                            g.name,
                            g.cost
                        );
                    }
                    _ => println!("pick: {}", r.status),
                }
                for a in &r.attempts {
                    println!(
                        "  instance {} at {:.3} m: {}",
                        a.instance_id, a.depth, a.outcome
                    );
                }
                let st: Vec<String> = r
                    .stages_ms
                    .iter()
                    .map(|(k, v)| format!("{k} {v:.1}"))
                    .collect();
                println!(
                    "  {} instances; ms: {}; total {:.1}",
                    r.instances,
                    st.join(", "),
                    r.compute_ms
                );
            }
            Ok(())
        }
        Cmd::Synth {
            mesh,
            mesh_scale,
            mesh_unit,
            preset,
            count,
            objects,
            spoofs,
            backdrop,
            seed,
            width,
            height,
            no_noise,
            out,
            json,
        } => {
            use binpick::synth::{dataset, generate, model::Model};
            let scale = match (mesh_scale, mesh_unit) {
                (Some(s), _) => s,
                (None, Some(Unit::Mm)) => 0.001,
                _ => 1.0,
            };
            let preset = match preset {
                Some(p) => generate::Preset::parse(&p)?,
                None if mesh.is_empty() => generate::Preset::Procedural,
                None => generate::Preset::Parts,
            };
            let mut models = Vec::new();
            for m in &mesh {
                let tm = io::read_mesh(m, &MeshOptions { scale })?;
                let name: String = m
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "model".into())
                    .chars()
                    .map(|c| {
                        if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                            c
                        } else {
                            '_'
                        }
                    })
                    .collect();
                models.push(std::sync::Arc::new(
                    Model::from_mesh(&name, tm).with_context(|| m.display().to_string())?,
                ));
            }
            let mut cfg = generate::SynthConfig::new(preset, models)?;
            cfg.width = width;
            cfg.height = height;
            cfg.objects = objects;
            cfg.seed = seed;
            cfg.spoofs = spoofs;
            cfg.backdrop = generate::Backdrop::parse(&backdrop)?;
            if no_noise {
                cfg.render.image_noise = false;
                cfg.render.scanner_noise = false;
            }
            let mut bar = progress_bar("synth");
            let sum = dataset::write_dataset(&out, &cfg, count, &mut bar)?;
            if json {
                let mut v = serde_json::to_value(&sum)?;
                v["out"] = serde_json::json!(out.display().to_string());
                v["preset"] = serde_json::to_value(preset)?;
                println!("{v}");
            } else {
                eprintln!(
                    "synth: {} frames, {} objects, {} annotations in {} ({:.0} ms)",
                    sum.frames,
                    sum.objects,
                    sum.annotations,
                    out.display(),
                    sum.compute_ms
                );
            }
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
        Cmd::Features {
            input,
            out,
            normal_radius,
            fpfh_radius,
            json,
        } => {
            let src = read(&input)?;
            let t = Instant::now();
            let n = normals::estimate_normals(
                &src.cloud,
                &NormalEstimation {
                    neighbourhood: Neighbourhood::Radius(normal_radius),
                    ..Default::default()
                },
            )
            .with_context(|| format!("{}", input.display()))?;
            let f = binpick::pose::features::compute_fpfh(
                &n,
                &binpick::pose::features::FpfhParams {
                    radius: fpfh_radius,
                },
            )
            .with_context(|| format!("{}", input.display()))?;
            let ms = t.elapsed().as_secs_f64() * 1e3;
            if out.as_os_str() != "-" {
                let mut text = String::with_capacity(f.len() * 33 * 8);
                for h in &f {
                    let row: Vec<String> = h.iter().map(|v| format!("{v}")).collect();
                    text.push_str(&row.join(","));
                    text.push('\n');
                }
                std::fs::write(&out, text).with_context(|| format!("{}", out.display()))?;
            }
            report(json, "features", src.cloud.len(), f.len(), ms, json!({}));
            Ok(())
        }
        Cmd::Register {
            model,
            scene,
            voxel,
            seed,
            icp,
            init,
            model_opts,
            kernel,
            mutual,
            ratio,
            max_iterations,
            json,
        } => {
            let is_bpm = model
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("bpm"));
            let params = binpick::pose::register::RegisterParams {
                voxel,
                seed,
                icp: icp_method(icp),
                kernel: parse_kernel(&kernel)?,
                max_iterations,
                keypoints: parse_keypoints(&model_opts.keypoints)?,
                matching: binpick::pose::register::Matching { mutual, ratio },
                ..Default::default()
            };
            let scene_cloud = read(&scene)?.cloud;
            let init = match init {
                None => None,
                Some(p) => Some(read_transform(&p)?),
            };
            let r = if is_bpm {
                let m = binpick::pose::Model::load(&model)?;
                let t = Instant::now();
                let r = binpick::pose::register::register_model(&m, &scene_cloud, &params, init);
                (r, t.elapsed().as_secs_f64() * 1e3)
            } else {
                let m = model_source(&model, &model_opts)?;
                let t = Instant::now();
                let r = binpick::pose::register::register(&m, &scene_cloud, &params, init);
                (r, t.elapsed().as_secs_f64() * 1e3)
            };
            let (r, ms) = r;
            let r = r.with_context(|| format!("{} -> {}", model.display(), scene.display()))?;
            let m = r.transform.to_homogeneous();
            let rows: Vec<Vec<f64>> = (0..4)
                .map(|i| (0..4).map(|j| m[(i, j)]).collect())
                .collect();
            let v = json!({
                "transform": rows, "fitness": r.icp.fitness, "inlier_rmse": r.icp.inlier_rmse,
                "ransac": match r.ransac { Some(x) => json!({"iterations": x.iterations, "inliers": x.inliers}), None => json!({"iterations": 0, "inliers": 0, "skipped": true}) },
                "icp": {"iterations": r.icp.iterations, "converged": r.icp.converged},
                "compute_ms": ms, "stages_ms": r.stages_ms,
            });
            if json {
                println!("{v}");
            } else {
                eprintln!(
                    "register: fitness {:.3}, rmse {:.5} m, {ms:.1} ms",
                    r.icp.fitness, r.icp.inlier_rmse
                );
                for row in &rows {
                    println!("{:.6} {:.6} {:.6} {:.6}", row[0], row[1], row[2], row[3]);
                }
            }
            Ok(())
        }
        Cmd::Model {
            input,
            out,
            voxel,
            model_opts,
            symmetries,
            json,
        } => {
            let src = model_source(&input, &model_opts)?;
            let mut syms = Vec::new();
            for s in &symmetries {
                syms.extend(parse_symmetry(s)?);
            }
            let t = Instant::now();
            let m = binpick::pose::Model::from_cloud(
                &src,
                &binpick::pose::ModelParams {
                    voxel,
                    keypoints: parse_keypoints(&model_opts.keypoints)?,
                },
            )
            .with_context(|| format!("{}", input.display()))?
            .with_symmetries(syms);
            let ms = t.elapsed().as_secs_f64() * 1e3;
            m.save(&out)?;
            report(
                json,
                "model",
                src.len(),
                m.keypoints.len(),
                ms,
                json!({"dense_points": m.dense.len(), "voxel_points": m.sparse.len(),
                       "keypoints": m.keypoints.len(), "symmetries": m.symmetries.len(), "voxel": voxel}),
            );
            Ok(())
        }
        Cmd::Grasp {
            cell,
            model,
            pose,
            scene,
            target,
            top,
            json,
        } => {
            use binpick::grasp::{Cell, Planner, non_maximum_suppression, target_mask};
            let c = Cell::load(&cell)?;
            let entry = c.model_grasps(&model).map(|_| &c.file.models[&model])?;
            let pose_t = read_transform(&pose)?;
            let sc = read(&scene)?.cloud;
            let dist = c.file.checks.target_distance;
            let t0 = Instant::now();
            let own: Vec<cloud::Point> = match (&target, &entry.mesh) {
                (Some(t), _) => read(t)?.cloud.points,
                (None, Some(mesh)) => {
                    let dir = cell.parent().unwrap_or(Path::new("."));
                    let m = io::read_mesh(
                        dir.join(mesh),
                        &MeshOptions {
                            scale: entry.mesh_scale,
                        },
                    )?;
                    let s = cloud::sample::sample_mesh(
                        &m,
                        &MeshSampling {
                            points: 20_000,
                            seed: 1,
                            ..Default::default()
                        },
                    )?;
                    s.points
                        .iter()
                        .map(|p| (pose_t * p.cast::<f64>()).cast::<f32>())
                        .collect()
                }
                (None, None) => bail!(
                    "{}: model `{model}` names no mesh, so the target's points are unknown: pass --target CROP.pcd",
                    cell.display()
                ),
            };
            let mask = target_mask(&sc.points, &own, dist)?;
            let planner = Planner::new(&c, &sc.points, &mask)?;
            let ranked = planner.plan(&model, &pose_t)?;
            let ch = &c.file.checks;
            let list = non_maximum_suppression(
                &ranked,
                ch.nms_translation,
                ch.nms_rotation_deg,
                top.unwrap_or(usize::MAX),
            );
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            let best = ranked
                .first()
                .filter(|x| x.feasible)
                .map(|x| x.name.clone());
            if json {
                let cands: Vec<serde_json::Value> = list
                    .iter()
                    .map(|x| {
                        json!({"name": x.name, "pose": binpick::pose::se3::to_rows(&x.pose), "cost": x.cost,
                               "terms": x.terms, "raw": x.raw, "feasible": x.feasible, "reasons": x.reasons,
                               "width": x.width})
                    })
                    .collect();
                println!(
                    "{}",
                    json!({"model": model, "best": best, "candidates": cands, "evaluated": ranked.len(),
                           "feasible": ranked.iter().filter(|x| x.feasible).count(),
                           "scene_points": sc.len(), "target_points": mask.iter().filter(|&&m| m).count(),
                           "compute_ms": ms})
                );
            } else {
                for x in &list {
                    let status = if x.feasible {
                        "ok".to_string()
                    } else {
                        x.reasons.join("; ")
                    };
                    println!("{:<16} cost {:>8.4}  {status}", x.name, x.cost);
                }
                eprintln!(
                    "grasp: {} of {} feasible, best {}, {ms:.1} ms",
                    ranked.iter().filter(|x| x.feasible).count(),
                    ranked.len(),
                    best.as_deref().unwrap_or("none")
                );
            }
            Ok(())
        }
        Cmd::Polar {
            raw,
            out,
            demosaic,
            layout,
            i0,
            i45,
            i90,
            i135,
            json,
        } => {
            use binpick::seg2d::{colormap, image, polar};
            let method = match demosaic {
                DemosaicArg::Quarter => polar::Demosaic::Quarter,
                DemosaicArg::Bilinear => polar::Demosaic::Bilinear,
                DemosaicArg::BilinearExact => polar::Demosaic::BilinearExact,
            };
            let layout = polar::Layout::parse(&layout)?;
            let (channels, depth, t) = match (&raw, [&i0, &i45, &i90, &i135]) {
                (Some(r), [None, None, None, None]) => {
                    let l = image::read_png(r)?;
                    let t = Instant::now();
                    (polar::demosaic(&l.image, &layout, method)?, l.bit_depth, t)
                }
                (None, [Some(a), Some(b), Some(c), Some(d)]) => {
                    let l: Vec<image::Loaded> = [a, b, c, d]
                        .iter()
                        .map(image::read_png)
                        .collect::<Result<_, _>>()?;
                    if l.iter().any(|x| x.bit_depth != l[0].bit_depth) {
                        bail!(
                            "--i0/--i45/--i90/--i135 must share one bit depth (got {:?})",
                            l.iter().map(|x| x.bit_depth).collect::<Vec<_>>()
                        );
                    }
                    let depth = l[0].bit_depth;
                    let mut it = l.into_iter().map(|x| x.image);
                    let mut next = || {
                        it.next()
                            .ok_or_else(|| anyhow::anyhow!("four channels expected"))
                    };
                    let ch = polar::Channels {
                        i0: next()?,
                        i45: next()?,
                        i90: next()?,
                        i135: next()?,
                    };
                    (ch, depth, Instant::now())
                }
                _ => bail!("give a RAW mosaic, or all four of --i0 --i45 --i90 --i135"),
            };
            let p = polar::products(&channels)?;
            let ms = t.elapsed().as_secs_f64() * 1e3;
            std::fs::create_dir_all(&out).with_context(|| format!("{}", out.display()))?;
            let planes = [
                ("i0", &channels.i0),
                ("i45", &channels.i45),
                ("i90", &channels.i90),
                ("i135", &channels.i135),
                ("s0", &p.s0),
                ("s1", &p.s1),
                ("s2", &p.s2),
                ("intensity", &p.intensity),
                ("dolp", &p.dolp),
                ("aolp", &p.aolp),
            ];
            for (name, img) in planes {
                image::write_npy(out.join(format!("{name}.npy")), img)?;
            }
            // Previews: intensity in grey, DoLP in viridis (0..1), AoLP around the hue circle.
            let full = if depth == 16 { 65535.0 } else { 255.0 };
            let grey = image::Image::new(
                p.intensity.width,
                p.intensity.height,
                p.intensity.data.iter().map(|v| v / full * 255.0).collect(),
            )?;
            image::write_gray_png(out.join("intensity.png"), &grey, 8)?;
            let rgb = |f: &dyn Fn(f32) -> [u8; 3], img: &image::Image| -> Vec<u8> {
                img.data.iter().flat_map(|&v| f(v)).collect()
            };
            let (w, h) = (p.dolp.width, p.dolp.height);
            image::write_rgb_png(
                out.join("dolp.png"),
                w,
                h,
                &rgb(&colormap::viridis, &p.dolp),
            )?;
            image::write_rgb_png(
                out.join("aolp.png"),
                w,
                h,
                &rgb(&|a| colormap::cyclic(a, std::f32::consts::PI), &p.aolp),
            )?;
            let mean = |img: &image::Image| {
                img.data.iter().map(|&v| v as f64).sum::<f64>() / img.data.len().max(1) as f64
            };
            let v = json!({"width": w, "height": h, "bit_depth": depth, "demosaic": format!("{method:?}").to_lowercase(),
                           "s0_mean": mean(&p.s0), "dolp_mean": mean(&p.dolp), "out": out.display().to_string(),
                           "compute_ms": ms});
            if json {
                println!("{v}");
            } else {
                eprintln!(
                    "polar: {w} x {h}, mean DoLP {:.3}, {ms:.1} ms -> {}",
                    mean(&p.dolp),
                    out.display()
                );
            }
            Ok(())
        }
        Cmd::Preprocess {
            input,
            out,
            nlm_h,
            clahe_clip,
            clahe_tiles,
            json,
        } => {
            use binpick::seg2d::{image, preprocess};
            let tiles = clahe_tiles
                .split_once('x')
                .and_then(|(a, b)| {
                    Some((
                        a.trim().parse::<usize>().ok()?,
                        b.trim().parse::<usize>().ok()?,
                    ))
                })
                .ok_or_else(|| {
                    anyhow::anyhow!("--clahe-tiles {clahe_tiles}: expected COLSxROWS, e.g. 8x8")
                })?;
            if !(nlm_h.is_finite() && nlm_h >= 0.0 && clahe_clip.is_finite() && clahe_clip >= 0.0) {
                bail!(
                    "--nlm-h {nlm_h} and --clahe-clip {clahe_clip} must be finite and >= 0 (0 skips the step)"
                );
            }
            let l = image::read_png(&input)?;
            let t = Instant::now();
            let mut img = l.image;
            if nlm_h > 0.0 {
                img = preprocess::nlm(
                    &img,
                    l.bit_depth,
                    &preprocess::Nlm {
                        h: nlm_h,
                        ..Default::default()
                    },
                )
                .with_context(|| format!("{}", input.display()))?;
            }
            if clahe_clip > 0.0 {
                img = preprocess::clahe(
                    &img,
                    l.bit_depth,
                    &preprocess::Clahe {
                        clip_limit: clahe_clip,
                        tiles,
                    },
                )
                .with_context(|| format!("{}", input.display()))?;
            }
            let ms = t.elapsed().as_secs_f64() * 1e3;
            if out.as_os_str() != "-" {
                image::write_gray_png(&out, &img, l.bit_depth)?;
            }
            let v = json!({"width": img.width, "height": img.height, "bit_depth": l.bit_depth, "compute_ms": ms});
            if json {
                println!("{v}");
            } else {
                eprintln!(
                    "preprocess: {} x {} ({}-bit) in {ms:.1} ms",
                    img.width, img.height, l.bit_depth
                );
            }
            Ok(())
        }
        Cmd::Segment {
            segmenter,
            weights,
            attention: _,
            frame: None,
            dataset: Some(dataset),
            cell,
            out,
            ids: _,
            image_id: _,
            json,
        } => {
            let segmenter = segmenter.unwrap_or_else(|| "mask-rcnn".into());
            // One network for all images (the masks plugin reads each frame's own ids).
            let shared = if segmenter == "masks" {
                None
            } else {
                Some(segment_plugin(&segmenter, None, weights.as_deref())?)
            };
            use binpick::pipeline::{Frame, segment_frame};
            use binpick::seg2d::{coco, segment};
            let gt = coco::CocoDataset::load(dataset.join("coco.json"))?;
            let cell_path = cell.or_else(|| Some(dataset.join("cell.toml")).filter(|p| p.exists()));
            let cell = cell_path.map(binpick::grasp::Cell::load).transpose()?;
            let t = Instant::now();
            let mut preds = Vec::new();
            for img in &gt.images {
                let dir = dataset.join(
                    std::path::Path::new(&img.file_name)
                        .parent()
                        .with_context(|| format!("image {}: file_name has no folder", img.id))?,
                );
                let f = Frame::load(&dir)?;
                let own;
                let seg: &dyn segment::Segmenter = match &shared {
                    Some(s) => s.as_ref(),
                    None => {
                        own = segment_plugin(&segmenter, f.ids.clone(), None)?;
                        own.as_ref()
                    }
                };
                let inst = match &cell {
                    Some(c) => segment_frame(c, seg, &f)?,
                    None => {
                        let xyz: Vec<[f32; 3]> = f
                            .cloud
                            .cloud()
                            .points
                            .iter()
                            .map(|p| [p.x, p.y, p.z])
                            .collect();
                        seg.segment(&segment::Frame {
                            intensity: &f.intensity,
                            polar: f.polar.as_ref(),
                            cloud: Some(segment::Points {
                                width: f.cloud.width(),
                                height: f.cloud.height(),
                                xyz: &xyz,
                            }),
                        })?
                    }
                };
                let (w, h) = (f.cloud.width(), f.cloud.height());
                for i in &inst {
                    preds.push(json!({"image_id": img.id, "category_id": i.class, "score": i.score, "bbox": i.bbox,
                        "segmentation": {"size": [h, w], "counts": i.mask.to_rle().to_string_form()}}));
                }
            }
            let ms = t.elapsed().as_secs_f64() * 1e3;
            std::fs::write(&out, serde_json::Value::Array(preds.clone()).to_string())
                .with_context(|| out.display().to_string())?;
            let v = json!({"segmenter": segmenter, "images": gt.images.len(), "predictions": preds.len(), "compute_ms": ms});
            if json {
                println!("{v}");
            } else {
                eprintln!(
                    "segment: {} predictions on {} images -> {}",
                    preds.len(),
                    gt.images.len(),
                    out.display()
                );
            }
            Ok(())
        }
        Cmd::Segment {
            segmenter,
            weights,
            attention,
            frame,
            dataset: _,
            cell: _,
            out,
            ids,
            image_id,
            json,
        } => {
            use binpick::seg2d::{image, segment};
            let segmenter = segmenter.unwrap_or_else(|| "mask-rcnn".into());
            let frame = frame.context("give --frame DIR or --dataset D")?;
            let intensity = image::read_png(frame.join("intensity.png"))?.image;
            let polar = binpick::pipeline::load_polar(&frame)?;
            let cloud_path = frame.join("cloud.pcd");
            let xyz: Option<Vec<[f32; 3]>> = if cloud_path.exists() {
                let c = read(&cloud_path)?;
                if !c.is_organized() {
                    bail!(
                        "{}: the cloud is not organized (width x height)",
                        cloud_path.display()
                    );
                }
                Some(c.cloud.points.iter().map(|p| [p.x, p.y, p.z]).collect())
            } else {
                None
            };
            let (w, h) = (intensity.width, intensity.height);
            let sf = segment::Frame {
                intensity: &intensity,
                polar: polar.as_ref(),
                cloud: xyz.as_deref().map(|x| segment::Points {
                    width: w,
                    height: h,
                    xyz: x,
                }),
            };
            let t = Instant::now();
            let inst = match (&attention, &weights) {
                (Some(dir), Some(wt)) => net_cli::segment_with_attention(wt, &sf, dir)?,
                _ => {
                    let ids = Some(ids.unwrap_or_else(|| frame.join("ids.png")));
                    segment_plugin(&segmenter, ids, weights.as_deref())?.segment(&sf)?
                }
            };
            let ms = t.elapsed().as_secs_f64() * 1e3;
            std::fs::create_dir_all(&out).with_context(|| format!("{}", out.display()))?;
            let mut idimg = image::Image::filled(w, h, 0.0);
            for (k, i) in inst.iter().enumerate() {
                for (v, &b) in idimg.data.iter_mut().zip(&i.mask.bits) {
                    if b {
                        *v = (k + 1) as f32;
                    }
                }
            }
            image::write_gray_png(out.join("instances.png"), &idimg, 16)?;
            // Overlay: the intensity in grey, each instance tinted by a hue of its own.
            let max = intensity.data.iter().copied().fold(1.0f32, f32::max);
            let mut rgb = Vec::with_capacity(w * h * 3);
            for (k, &v) in intensity.data.iter().enumerate() {
                let g = v / max * 255.0;
                let id = idimg.data[k] as usize;
                if id == 0 {
                    rgb.extend([g as u8; 3]);
                } else {
                    let c = binpick::seg2d::colormap::cyclic(id as f32 * 0.618, 1.0);
                    rgb.extend((0..3).map(|i| (0.5 * g + 0.5 * c[i] as f32) as u8));
                }
            }
            image::write_rgb_png(out.join("overlay.png"), w, h, &rgb)?;
            let preds: Vec<serde_json::Value> = inst
                .iter()
                .map(|i| {
                    json!({"image_id": image_id, "category_id": i.class, "score": i.score, "bbox": i.bbox,
                           "segmentation": {"size": [h, w], "counts": i.mask.to_rle().to_string_form()}})
                })
                .collect();
            std::fs::write(
                out.join("predictions.json"),
                serde_json::Value::Array(preds).to_string(),
            )
            .with_context(|| format!("{}", out.display()))?;
            let v = json!({"segmenter": segmenter, "instances": inst.len(), "width": w, "height": h, "compute_ms": ms});
            if json {
                println!("{v}");
            } else {
                eprintln!(
                    "segment: {} instances in {ms:.1} ms -> {}",
                    inst.len(),
                    out.display()
                );
            }
            Ok(())
        }
        Cmd::EvalSeg {
            dataset,
            pred,
            json,
        } => {
            use binpick::seg2d::{coco, metrics};
            let gt_path = if dataset.is_dir() {
                dataset.join("coco.json")
            } else {
                dataset.clone()
            };
            let gt = coco::CocoDataset::load(&gt_path)?;
            let res = coco::load_results(&pred)?;
            let has_masks = res.iter().all(|r| r.segmentation.is_some()) && !res.is_empty();
            let t = Instant::now();
            let mut out = serde_json::Map::new();
            let names = [
                "AP", "AP50", "AP75", "APs", "APm", "APl", "AR1", "AR10", "AR100", "ARs", "ARm",
                "ARl",
            ];
            for (kind, key) in [
                (metrics::IouType::Segm, "segm"),
                (metrics::IouType::Bbox, "bbox"),
            ] {
                if kind == metrics::IouType::Segm && !has_masks && !res.is_empty() {
                    continue;
                }
                let all = metrics::evaluate(&gt, &res, kind, &metrics::Params::default())
                    .with_context(|| format!("{} against {}", pred.display(), gt_path.display()))?;
                let lo = metrics::evaluate(
                    &gt,
                    &res,
                    kind,
                    &metrics::Params::with_thresholds(&metrics::linspace(0.5, 0.7, 5)),
                )?;
                let hi = metrics::evaluate(
                    &gt,
                    &res,
                    kind,
                    &metrics::Params::with_thresholds(&metrics::linspace(0.75, 0.9, 4)),
                )?;
                let mut m = serde_json::Map::new();
                for (n, v) in names.iter().zip(all.stats()) {
                    m.insert(n.to_string(), json!(v));
                }
                m.insert("mAP_50_70".into(), json!(lo.ap[0]));
                m.insert("mAP_75_90".into(), json!(hi.ap[0]));
                out.insert(key.into(), serde_json::Value::Object(m));
            }
            // Paper 2's per-detection figures: one-to-one matches at IoU 0.5.
            let m = metrics::match_at(&gt, &res, 0.5, 0.0)?;
            out.insert("match_50".into(), serde_json::to_value(m)?);
            let ms = t.elapsed().as_secs_f64() * 1e3;
            out.insert("predictions".into(), json!(res.len()));
            out.insert("images".into(), json!(gt.images.len()));
            out.insert("compute_ms".into(), json!(ms));
            if json {
                println!("{}", serde_json::Value::Object(out));
            } else {
                for key in ["segm", "bbox", "match_50"] {
                    if let Some(serde_json::Value::Object(m)) = out.get(key) {
                        let line: Vec<String> = m
                            .iter()
                            .map(|(k, v)| format!("{k} {:.4}", v.as_f64().unwrap_or(-1.0)))
                            .collect();
                        println!("{key}: {}", line.join(", "));
                    }
                }
            }
            Ok(())
        }
        Cmd::Train(a) => net_cli::train(a),
        Cmd::Weights(a) => net_cli::weights(a),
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

/// The overlay: the intensity image with every mask tinted, the chosen instance in green, and the
/// grasp's contact point and approach drawn in red.
fn write_overlay(
    path: &std::path::Path,
    f: &binpick::pipeline::Frame,
    r: &binpick::pipeline::PickResult,
    cell: &binpick::grasp::Cell,
) -> Result<()> {
    let (w, h) = (f.intensity.width, f.intensity.height);
    let mut rgb: Vec<u8> = f
        .intensity
        .data
        .iter()
        .flat_map(|&v| {
            let g = v.clamp(0.0, 255.0) as u8;
            [g, g, g]
        })
        .collect();
    for (k, m) in r.masks.iter().enumerate() {
        let chosen = r.instance_id == Some((k + 1) as u32);
        let col = if chosen {
            [40u8, 220, 40]
        } else {
            [
                (60 + 53 * k % 190) as u8,
                (90 + 97 * k % 160) as u8,
                (200 - 31 * k % 150) as u8,
            ]
        };
        for (i, &b) in m.iter().enumerate() {
            if b {
                for c in 0..3 {
                    let v = rgb[3 * i + c] as u16;
                    rgb[3 * i + c] = ((v + 2 * col[c] as u16) / 3) as u8;
                }
            }
        }
    }
    if let (Some(g), Some(cam)) = (&r.grasp, &cell.file.camera) {
        let proj = |p: [f64; 3]| -> Option<(i64, i64)> {
            (p[2] > 1e-6).then(|| {
                (
                    (cam.fx * p[0] / p[2] + cam.cx) as i64,
                    (cam.fy * p[1] / p[2] + cam.cy) as i64,
                )
            })
        };
        let o = [g.pose[0][3], g.pose[1][3], g.pose[2][3]];
        let back = [
            o[0] - 0.05 * g.pose[0][2],
            o[1] - 0.05 * g.pose[1][2],
            o[2] - 0.05 * g.pose[2][2],
        ];
        let mut dot = |x: i64, y: i64| {
            if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                let i = 3 * (y as usize * w + x as usize);
                rgb[i..i + 3].copy_from_slice(&[255, 30, 30]);
            }
        };
        if let (Some(a), Some(b)) = (proj(o), proj(back)) {
            let n = (a.0 - b.0).abs().max((a.1 - b.1).abs()).max(1);
            for t in 0..=n {
                let x = b.0 + (a.0 - b.0) * t / n;
                let y = b.1 + (a.1 - b.1) * t / n;
                for d in -1..=1 {
                    dot(x + d, y);
                    dot(x, y + d);
                }
            }
            for d in -6..=6 {
                for e in -1..=1 {
                    dot(a.0 + d, a.1 + e);
                    dot(a.0 + e, a.1 + d);
                }
            }
        }
    }
    binpick::seg2d::image::write_rgb_png(path, w, h, &rgb)?;
    Ok(())
}

/// A segmenter plugin by name; `mask-rcnn` loads `weights`.
fn segment_plugin(
    name: &str,
    ids: Option<PathBuf>,
    weights: Option<&Path>,
) -> Result<Box<dyn binpick::seg2d::segment::Segmenter>> {
    if name == "mask-rcnn" {
        let w = weights.context(
            "the mask-rcnn segmenter needs --weights W (from `binpick train`, or fixtures/models/)",
        )?;
        return net_cli::segmenter(w);
    }
    Ok(binpick::seg2d::segment::by_name(
        name,
        &binpick::seg2d::segment::PluginConfig {
            ids,
            ..Default::default()
        },
    )?)
}

/// A frame counter on stderr: redrawn in place on a terminal, a line every 10 frames otherwise.
fn progress_bar(label: &'static str) -> impl FnMut(usize, usize) {
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    move |done: usize, total: usize| {
        let line = format!("{label} {} {done}/{total} frames", bar(done, total));
        progress_line(tty, &line, done, total, 10);
    }
}

/// A 30-character bar, `[####    ]`.
fn bar(done: usize, total: usize) -> String {
    let w = (30 * done / total.max(1)).min(30);
    format!("[{}{}]", "#".repeat(w), " ".repeat(30 - w))
}

/// Shows a progress line on stderr: redrawn in place on a terminal, otherwise printed every
/// `every` steps and at the end.
fn progress_line(tty: bool, line: &str, done: usize, total: usize, every: usize) {
    if tty {
        eprint!("\r{line}");
        if done == total {
            eprintln!();
        }
    } else if done == total || done.is_multiple_of(every) {
        eprintln!("{line}");
    }
}
