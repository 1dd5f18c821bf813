//! The data set on disk: `coco.json`, `cell.toml`, `models/`, and `frames/NNNNNN/` with the
//! images, the organized cloud, the id image, normals and `gt.json`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use binpick_cloud::camera::{BopCamera, cloud_from_depth};
use binpick_cloud::io::mesh::{TriMesh, encode_stl_binary};
use binpick_cloud::io::pcd::{PcdEncoding, write_pcd};
use binpick_cloud::{Point, PointCloud};
use binpick_grasp::cell::{
    Bin, CellFile, Checks, Gripper, ModelEntry, PoseSpec, Robot, TaughtGrasp, Weights,
};
use binpick_image::image::{Image, write_gray_png};
use binpick_image::mask::Mask;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use serde_json::json;

use crate::error::{Result, SynthError};
use crate::generate::{FrameScene, ObjectTruth, SynthConfig, build_frame, pose_rows};
use crate::layout::{DatasetFiles, FrameFiles, POLAR_ANGLES};
use crate::render::{Rendered, render, unoccluded_pixels};
use crate::rng::Rng;
use crate::scene::Camera;

/// The mosaic's super-pixel: row 0 = [90, 45], row 1 = [135, 0] degrees (channel indices
/// 0..4 = 0, 45, 90, 135).
pub const MOSAIC: [[usize; 2]; 2] = [[2, 1], [3, 0]];

/// A frame's `gt.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameTruth {
    /// The camera.
    pub camera: Camera,
    /// The objects (including those fully hidden: `visible_fraction` 0).
    pub instances: Vec<ObjectTruth>,
    /// The bin frame in the camera frame, row-major 4x4.
    pub bin_pose: [[f64; 4]; 4],
    /// Spoofs: the model each shows and the paper's pose (camera frame).
    pub spoofs: Vec<serde_json::Value>,
    /// The light and projector, camera frame.
    pub light: [f64; 3],
    /// The frame's seed.
    pub seed: u64,
}

/// Frame `frame`'s folder under `root` ([`DatasetFiles::frame`]).
pub fn frame_dir(root: &Path, frame: usize) -> PathBuf {
    DatasetFiles::new(root).frame(frame).dir
}

fn clamp_img(w: usize, h: usize, v: impl Iterator<Item = f32>) -> Result<Image> {
    Ok(Image::new(w, h, v.map(|x| x.clamp(0.0, 255.0)).collect())?)
}

fn write_normals(path: &Path, r: &Rendered) -> Result<()> {
    let flat: Vec<f32> = r.normals.iter().flatten().copied().collect();
    Ok(binpick_image::image::write_npy_f32(
        path,
        &[r.height, r.width, 3],
        &flat,
    )?)
}

/// Millimetres per unit of the `depth.png` that `--depth-png` writes (BOP's `depth_scale`): 0.1 mm
/// steps, readings up to 6.5535 m.
pub const DEPTH_SCALE_MM: f64 = 0.1;

/// `depth.png` (16-bit, [`DEPTH_SCALE_MM`] per unit, 0 where the scanner saw nothing or beyond
/// the range) and its `camera.json` (BOP's convention), and the organized cloud they
/// back-project to, which becomes `cloud.pcd`: the two files hold the same points.
fn write_depth(files: &FrameFiles, cam: &Camera, r: &Rendered) -> Result<PointCloud> {
    let (w, h) = (r.width, r.height);
    let bop = BopCamera {
        depth_scale: DEPTH_SCALE_MM,
        ..BopCamera::from_intrinsics(cam, DEPTH_SCALE_MM / 1000.0)
    };
    // The intrinsics and scale exactly as a reader of camera.json gets them.
    let (back, metres) = bop.intrinsics(w, h)?;
    let depth: Vec<u16> = r
        .points
        .iter()
        .map(|p| {
            let u = (p[2] as f64 / metres).round();
            if p[2].is_finite() && (1.0..=65535.0).contains(&u) {
                u as u16
            } else {
                0
            }
        })
        .collect();
    let img = Image::new(w, h, depth.iter().map(|&d| d as f32).collect())?;
    write_gray_png(files.depth(), &img, 16)?;
    let text = serde_json::to_string_pretty(&bop)
        .map_err(|e| SynthError::io(files.camera(), std::io::Error::other(e)))?;
    std::fs::write(files.camera(), text + "\n").map_err(|e| SynthError::io(files.camera(), e))?;
    Ok(cloud_from_depth(&depth, metres, &back)?.into_cloud())
}

/// A colour camera's effects on a linear RGB image, seeded ([`crate::generate::Backdrop::randomised`]):
/// auto-exposure (the frame's mean luminance metered to 18 % grey, as an averaging meter does,
/// the gain held to 1/4-8), then an exposure error of 0.6-1.5, saturation scaled by 0.8-1.5
/// (about the luminance), white balance 0.8-1.2 a channel, vignetting darkening the corners
/// by up to 40 %, Gaussian blur of up to 1.5 px; and the [`Tone`] to apply after sRGB encoding.
/// `rgb` is linear, 255 for white.
pub fn sensor_effects(rgb: &[[f32; 3]], w: usize, h: usize, seed: u64) -> (Vec<[f32; 3]>, Tone) {
    let mut rng = Rng::new(crate::rng::key(&[seed, 0x5E_45_02]));
    let mean = rgb
        .iter()
        .map(|c| f64::from(crate::model::luminance(*c)))
        .sum::<f64>()
        / rgb.len().max(1) as f64;
    let metered = if mean > 1e-6 {
        (0.18 * 255.0 / mean).clamp(0.25, 8.0) as f32
    } else {
        1.0
    };
    let exposure = metered * rng.range(0.6, 1.5) as f32;
    let wb = [0; 3].map(|_| rng.range(0.8, 1.2) as f32 * exposure);
    let vignette = rng.range(0.0, 0.4) as f32;
    let sigma = rng.range(0.0, 1.5) as f32;
    let gamma = rng.range(0.8, 1.25) as f32;
    let saturation = rng.range(0.8, 1.5) as f32;
    // Drawn last, so that the effects above stay as they were.
    let contrast = rng.range(0.0, Tone::MAX_CONTRAST as f64) as f32;
    let (cx, cy) = (w as f32 / 2.0, h as f32 / 2.0);
    let r2max = cx * cx + cy * cy;
    let mut out: Vec<[f32; 3]> = rgb
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let (dx, dy) = ((i % w) as f32 + 0.5 - cx, (i / w) as f32 + 0.5 - cy);
            let v = 1.0 - vignette * (dx * dx + dy * dy) / r2max;
            let l = crate::model::luminance(*c);
            [0, 1, 2].map(|k| (l + saturation * (c[k] - l)).max(0.0) * wb[k] * v)
        })
        .collect();
    if sigma > 0.3 {
        let rad = (3.0 * sigma).ceil() as isize;
        let kernel: Vec<f32> = (-rad..=rad)
            .map(|d| (-(d * d) as f32 / (2.0 * sigma * sigma)).exp())
            .collect();
        let norm: f32 = kernel.iter().sum();
        let pass = |src: &[[f32; 3]], horizontal: bool| -> Vec<[f32; 3]> {
            (0..w * h)
                .map(|i| {
                    let (x, y) = ((i % w) as isize, (i / w) as isize);
                    let mut acc = [0.0f32; 3];
                    for (k, wgt) in kernel.iter().enumerate() {
                        let d = k as isize - rad;
                        let (xx, yy) = if horizontal {
                            ((x + d).clamp(0, w as isize - 1), y)
                        } else {
                            (x, (y + d).clamp(0, h as isize - 1))
                        };
                        let c = src[yy as usize * w + xx as usize];
                        for j in 0..3 {
                            acc[j] += wgt * c[j];
                        }
                    }
                    acc.map(|v| v / norm)
                })
                .collect()
        };
        out = pass(&pass(&out, true), false);
    }
    (out, Tone { gamma, contrast })
}

/// A colour camera's tone curve after sRGB encoding ([`sensor_effects`]): the gamma, then an
/// S-curve about mid grey. A bare sRGB encoding of a render is flatter than a camera's photo:
/// cameras steepen the mid-tones. Real photos at hand vary in luminance by a standard
/// deviation of 40-69 levels (the two polarization photos of `../shared/data/polar`, 56 in
/// LM-O's desk), the desk renders without the curve by 25.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tone {
    /// Exponent on the sRGB value (0..1).
    pub gamma: f32,
    /// The S-curve's steepness `k` (0: none): `v` goes to the logistic `s(k (v - 1/2))`,
    /// rescaled to map 0 and 1 to themselves, whose slope at mid grey is
    /// `k / (4 (2 s(k/2) - 1))`: 1 at `k` = 0, 1.3 at 4, 2.1 at 8.
    pub contrast: f32,
}

impl Tone {
    /// No change: sRGB as it is.
    pub const IDENTITY: Tone = Tone {
        gamma: 1.0,
        contrast: 0.0,
    };
    /// The steepest S-curve [`sensor_effects`] draws (its contrast is drawn in `0..MAX`).
    pub const MAX_CONTRAST: f32 = 8.0;

    /// A linear value (`0..255`, clamped) as the 8-bit sRGB level the camera writes.
    pub fn encode(&self, linear: f32) -> u8 {
        let v = linear_to_srgb(linear / 255.0).powf(self.gamma);
        let k = self.contrast;
        let v = if k > 1e-3 {
            let s = |x: f32| 1.0 / (1.0 + (-x).exp());
            let (lo, hi) = (s(-k / 2.0), s(k / 2.0));
            (s(k * (v - 0.5)) - lo) / (hi - lo)
        } else {
            v
        };
        (255.0 * v.clamp(0.0, 1.0)).round() as u8
    }
}

/// Linear `0..1` (clamped) to sRGB `0..1`.
fn linear_to_srgb(v: f32) -> f32 {
    let v = v.clamp(0.0, 1.0);
    if v <= 0.003_130_8 {
        12.92 * v
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    }
}

/// Renders and writes one frame; returns its truth.
pub fn write_frame(
    dir: &Path,
    fs: &FrameScene,
    cfg: &SynthConfig,
) -> Result<(FrameTruth, Rendered)> {
    std::fs::create_dir_all(dir).map_err(|e| SynthError::io(dir, e))?;
    let opts = crate::render::RenderOptions {
        seed: fs.seed,
        ..cfg.render
    };
    let r = render(&fs.scene, &opts);
    let (w, h) = (r.width, r.height);
    let files = FrameFiles::new(dir);
    for (c, angle) in r.channels.iter().zip(POLAR_ANGLES) {
        write_gray_png(files.polar(angle), &clamp_img(w, h, c.iter().copied())?, 8)?;
    }
    // Intensity = s0 / 2 = the mean of the four (measured, noisy) channels.
    let intensity = (0..w * h).map(|i| 0.25 * r.channels.iter().map(|c| c[i]).sum::<f32>());
    write_gray_png(files.intensity(), &clamp_img(w, h, intensity)?, 8)?;
    // sRGB-encoded, as a colour camera writes its photos (the grey images stay linear).
    let (lin, tone) = if cfg.backdrop.randomised() && !cfg.ablation.no_sensor_effects {
        sensor_effects(&r.rgb, w, h, fs.seed)
    } else {
        (r.rgb.clone(), Tone::IDENTITY)
    };
    let rgb: Vec<u8> = lin.iter().flat_map(|c| c.map(|v| tone.encode(v))).collect();
    binpick_image::image::write_rgb_png(files.rgb(), w, h, &rgb)?;
    let raw = (0..w * h).map(|i| {
        let (x, y) = (i % w, i / w);
        r.channels[MOSAIC[y % 2][x % 2]][i]
    });
    write_gray_png(files.raw(), &clamp_img(w, h, raw)?, 8)?;
    let ids = Image::new(w, h, r.ids.iter().map(|&v| v as f32).collect())?;
    write_gray_png(files.instances(), &ids, 16)?;
    let cloud = if cfg.depth_png {
        write_depth(&files, &fs.scene.camera, &r)?
    } else {
        PointCloud::from_points(
            r.points
                .iter()
                .map(|p| Point::new(p[0], p[1], p[2]))
                .collect(),
        )
    };
    write_pcd(
        files.cloud(),
        &cloud,
        PcdEncoding::BinaryCompressed,
        Some((w, h)),
    )?;
    write_normals(&files.normals(), &r)?;
    let full = unoccluded_pixels(&fs.scene);
    let mut visible = vec![0u64; fs.objects.len() + 1];
    for &id in &r.ids {
        if (id as usize) < visible.len() {
            visible[id as usize] += 1;
        }
    }
    let instances = fs
        .objects
        .iter()
        .map(|&(k, id, mi)| {
            let inst = &fs.scene.instances[k];
            let vis = visible[id as usize];
            ObjectTruth {
                id,
                model: cfg.models[mi].name.clone(),
                pose: pose_rows(&inst.pose),
                material: inst.material.kind,
                visible_fraction: if full[k] > 0 {
                    (vis as f64 / full[k] as f64).min(1.0)
                } else {
                    0.0
                },
                visible_pixels: vis,
            }
        })
        .collect();
    let truth = FrameTruth {
        camera: fs.scene.camera,
        instances,
        bin_pose: pose_rows(&fs.bin_pose),
        spoofs: fs
            .spoofs
            .iter()
            .map(|(p, m)| json!({"model": m, "pose": pose_rows(p)}))
            .collect(),
        light: fs.scene.light.into(),
        seed: fs.seed,
    };
    let text = serde_json::to_string_pretty(&truth)
        .map_err(|e| SynthError::param("gt.json", e.to_string()))?;
    let gt = files.truth();
    std::fs::write(&gt, text).map_err(|e| SynthError::io(&gt, e))?;
    Ok((truth, r))
}

/// A summary of a written data set.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Frames written.
    pub frames: usize,
    /// Annotations (visible objects) in `coco.json`.
    pub annotations: usize,
    /// Objects that stayed in the bin, over all frames.
    pub objects: usize,
    /// Largest penetration between colliders at rest, metres.
    pub max_penetration: f32,
    /// Milliseconds spent rendering and simulating (file writing included).
    pub compute_ms: f64,
}

/// Writes a whole data set: frames `0..count`, `coco.json`, `models/`, `cell.toml` and
/// `synth.json`. `progress(done, count)` is called after each frame.
pub fn write_dataset(
    root: &Path,
    cfg: &SynthConfig,
    count: usize,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Summary> {
    write_frames(root, cfg, 0, count, progress)
}

/// Writes frames `first..first + count` of the data set `cfg` describes, exactly as a single
/// run of `first + count` frames writes them (each frame's seed comes from the data set's seed
/// and the frame's index, and image and annotation ids from the index), with a `coco.json` of
/// those frames and a `synth.json` ([`crate::shard::Manifest`]) naming the range, so that
/// [`crate::shard::merge`] can join shards into the single run's bytes.
pub fn write_frames(
    root: &Path,
    cfg: &SynthConfig,
    first: usize,
    count: usize,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Summary> {
    cfg.validate()?;
    if count == 0 || count > 100_000 {
        return Err(SynthError::param(
            "count",
            format!("{count} frames; use 1..=100000"),
        ));
    }
    if first.saturating_add(count) > crate::shard::MAX_FRAMES {
        return Err(SynthError::param(
            "first frame",
            format!(
                "frames {first}..{} go past the last frame index, {} (frame folders have six digits)",
                first.saturating_add(count),
                crate::shard::MAX_FRAMES - 1
            ),
        ));
    }
    let t0 = std::time::Instant::now();
    std::fs::create_dir_all(root).map_err(|e| SynthError::io(root, e))?;
    let mut images = Vec::new();
    let mut annotations = Vec::new();
    let mut objects = 0;
    let mut max_pen = 0.0f32;
    for (done, f) in (first..first + count).enumerate() {
        let fs = build_frame(cfg, f)?;
        let dir = frame_dir(root, f);
        let (truth, r) = write_frame(&dir, &fs, cfg)?;
        objects += truth.instances.len();
        max_pen = max_pen.max(fs.max_penetration);
        let image_id = (f + 1) as u64;
        images.push(json!({
            "id": image_id,
            "width": r.width,
            "height": r.height,
            "file_name": DatasetFiles::frame_file_name(f),
        }));
        for o in &truth.instances {
            if o.visible_pixels == 0 {
                continue;
            }
            let mask = Mask {
                width: r.width,
                height: r.height,
                bits: r.ids.iter().map(|&v| v == o.id).collect(),
            };
            let rle = mask.to_rle();
            let cat = cfg
                .models
                .iter()
                .position(|m| m.name == o.model)
                .map_or(1, |k| k + 1);
            annotations.push(json!({
                "id": image_id * 1000 + o.id as u64,
                "image_id": image_id,
                "category_id": cat,
                "segmentation": {"size": [r.height, r.width], "counts": rle.to_string_form()},
                "area": mask.area() as f64,
                "bbox": mask.bbox(),
                "iscrowd": 0,
                "instance_id": o.id,
                "visible_fraction": o.visible_fraction,
                "material": o.material,
            }));
        }
        progress(done + 1, count);
    }
    let categories: Vec<_> = cfg
        .models
        .iter()
        .enumerate()
        .map(|(k, m)| json!({"id": k + 1, "name": m.name, "supercategory": "object"}))
        .collect();
    let n_ann = annotations.len();
    let coco = json!({
        "info": {"description": "binpick synth", "seed": cfg.seed, "preset": cfg.preset},
        "images": images,
        "annotations": annotations,
        "categories": categories,
    });
    write_coco(root, &coco)?;
    write_models_and_cell(root, cfg)?;
    crate::shard::Manifest::new(cfg, first, count).write(root)?;
    Ok(Summary {
        frames: count,
        annotations: n_ann,
        objects,
        max_penetration: max_pen,
        compute_ms: t0.elapsed().as_secs_f64() * 1e3,
    })
}

/// Writes `coco.json` as every writer of a data set does (compact, keys sorted), so that a
/// merge of shards gives a single run's bytes.
pub(crate) fn write_coco(root: &Path, coco: &serde_json::Value) -> Result<()> {
    let p = DatasetFiles::new(root).coco();
    let text =
        serde_json::to_string(coco).map_err(|e| SynthError::param("coco.json", e.to_string()))?;
    std::fs::write(&p, text).map_err(|e| SynthError::io(&p, e))
}

/// A suction grasp in the object frame: contact point and tool rotation (z into the surface).
#[derive(Debug, Clone, PartialEq)]
pub struct SuctionGrasp {
    /// Its name.
    pub name: String,
    /// Contact point, object frame.
    pub position: Vector3<f64>,
    /// Tool frame rotation, row-major.
    pub rotation: [[f64; 3]; 3],
}

/// Suction grasps derived from a mesh: points where the surface is flat enough for a cup over a
/// patch of 6 mm radius (more on parts so large that 4,000 samples are sparser; normals within 20 degrees: planes, and cylinders or spheres of 18 mm
/// radius or more), spread by farthest point sampling, the tool's z pointing into the surface.
pub fn suction_grasps(mesh: &TriMesh, max: usize, seed: u64) -> Result<Vec<SuctionGrasp>> {
    let samples = binpick_cloud::sample::sample_uniform(mesh, 4000, seed)?;
    let normals = samples.normals.clone().unwrap_or_default();
    // Outward normals: flip all if the mesh winds inwards.
    let vol: f32 = mesh
        .faces
        .iter()
        .map(|f| {
            let v = |k: usize| mesh.vertices[f[k] as usize].coords;
            v(0).dot(&v(1).cross(&v(2)))
        })
        .sum();
    let sign = if vol < 0.0 { -1.0 } else { 1.0 };
    // 6 mm, or more on a large part so a patch holds a few samples.
    let area: f32 = (0..mesh.faces.len()).map(|f| mesh.face_area(f)).sum();
    let spacing = (area / samples.points.len().max(1) as f32).sqrt();
    let r2 = 0.006f32.max(2.5 * spacing).powi(2);
    let cos = 20f32.to_radians().cos();
    let pts = &samples.points;
    let flat: Vec<usize> = (0..pts.len())
        .filter(|&i| {
            let (mut near, mut good) = (0, 0);
            for j in 0..pts.len() {
                // Facing away: the other side of a thin wall, not this surface.
                let c = normals[j].dot(&normals[i]);
                if c > 0.0 && (pts[j] - pts[i]).norm_squared() <= r2 {
                    near += 1;
                    if c > cos {
                        good += 1;
                    }
                }
            }
            near >= 5 && good as f32 >= 0.9 * near as f32
        })
        .collect();
    let mut chosen: Vec<usize> = Vec::new();
    let mut rng = Rng::new(seed);
    if let Some(&first) = flat.get(rng.below(flat.len().max(1))) {
        chosen.push(first);
    }
    let mut dmin: Vec<f32> = flat
        .iter()
        .map(|&i| {
            chosen
                .first()
                .map_or(f32::INFINITY, |&c| (pts[i] - pts[c]).norm())
        })
        .collect();
    while chosen.len() < max.min(flat.len()) {
        let (k, _) = dmin
            .iter()
            .enumerate()
            .fold((0, -1.0f32), |b, (k, &d)| if d > b.1 { (k, d) } else { b });
        let c = flat[k];
        chosen.push(c);
        for (d, &i) in dmin.iter_mut().zip(&flat) {
            *d = d.min((pts[i] - pts[c]).norm());
        }
    }
    Ok(chosen
        .iter()
        .enumerate()
        .map(|(g, &i)| {
            let z = (-normals[i] * sign).cast::<f64>().normalize();
            let helper = if z.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            };
            let x = helper.cross(&z).normalize();
            let y = z.cross(&x);
            SuctionGrasp {
                name: format!("suction-{g:02}"),
                position: pts[i].coords.cast::<f64>(),
                rotation: [[x.x, y.x, z.x], [x.y, y.y, z.y], [x.z, y.z, z.z]],
            }
        })
        .collect())
}

/// Writes `models/NAME.stl` and `cell.toml` (camera, bin, robot, a suction gripper and grasps
/// derived from each mesh; the `[pipeline]` defaults, the depth segmenter, apply).
pub fn write_models_and_cell(root: &Path, cfg: &SynthConfig) -> Result<()> {
    let mdir = DatasetFiles::new(root).models();
    std::fs::create_dir_all(&mdir).map_err(|e| SynthError::io(&mdir, e))?;
    let mut models = BTreeMap::new();
    for (k, m) in cfg.models.iter().enumerate() {
        let file = format!("{}.stl", m.name);
        let p = mdir.join(&file);
        std::fs::write(&p, encode_stl_binary(&m.mesh)).map_err(|e| SynthError::io(&p, e))?;
        let grasps = suction_grasps(&m.mesh, 96, cfg.seed.wrapping_add(k as u64))?
            .into_iter()
            .map(|g| TaughtGrasp {
                name: g.name,
                pose: PoseSpec {
                    position: [g.position.x, g.position.y, g.position.z],
                    rotation: Some(g.rotation),
                    rpy_deg: None,
                },
                approach: None,
                symmetry: None,
            })
            .collect();
        models.insert(
            m.name.clone(),
            ModelEntry {
                mesh: Some(format!("models/{file}")),
                mesh_scale: 1.0,
                symmetries: None,
                grasps,
            },
        );
    }
    let text = cell_file(cfg, models)
        .to_toml()
        .map_err(|e| SynthError::param("cell.toml", e.to_string()))?;
    let p = DatasetFiles::new(root).cell();
    std::fs::write(&p, format!("{CELL_HEADER}{text}")).map_err(|e| SynthError::io(&p, e))
}

/// What `cell.toml` starts with.
const CELL_HEADER: &str = "# Written by `binpick synth`: a ready cell for this data set's frames.
# Units: metres, degrees where a key says _deg; poses are in the camera frame.
# No [pipeline] table: the defaults apply (the depth segmenter, which needs no training).
# A model with `grasps = []` has no patch flat enough for a suction cup.

";

/// The cell of a data set: its camera, its bin (a user's cell's `[bin]` as written), a robot
/// base beside the bin level with its rim, a suction gripper, and `models`.
fn cell_file(cfg: &SynthConfig, models: BTreeMap<String, ModelEntry>) -> CellFile {
    let cam = cfg.camera();
    let bin = cfg.bin_pose();
    let br = bin.rotation.to_rotation_matrix();
    let brows: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| br[(i, j)]));
    let bt = bin.translation.vector;
    let up = br * Vector3::z();
    let base = bin
        * nalgebra::Point3::new(
            -(cfg.bin.inner[0] as f64) / 2.0 - 0.3,
            0.0,
            cfg.bin.inner[2] as f64,
        );
    let bin_table = match &cfg.cell {
        Some(c) => c.bin_table,
        None => Bin {
            inner_size: cfg.bin.inner.map(|v| v as f64),
            wall_thickness: cfg.bin.wall as f64,
            pose: PoseSpec {
                position: [bt.x, bt.y, bt.z],
                rotation: Some(brows),
                rpy_deg: None,
            },
        },
    };
    CellFile {
        bin: bin_table,
        robot: Robot {
            base: PoseSpec {
                position: [base.x, base.y, base.z],
                rotation: Some(brows),
                rpy_deg: None,
            },
            up: [up.x, up.y, up.z],
            workspace_min: [-1.5, -1.5, -1.0],
            workspace_max: [1.5, 1.5, 1.5],
            preferred_rpy_deg: [180.0, 0.0, 0.0],
        },
        gripper: Gripper::Suction {
            radius: 0.008,
            length: 0.12,
            max_tilt_deg: 25.0,
        },
        checks: Checks {
            approach_cone_deg: 60.0,
            ..Default::default()
        },
        weights: Weights::default(),
        models,
        camera: Some(cam),
        pipeline: Default::default(),
    }
}
