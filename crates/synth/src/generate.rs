//! From settings to a scene: the bin on a table, a camera above it, a pile of objects dropped in,
//! print-out spoofs, varied textures and lighting; every choice drawn from the frame's seed.

use std::sync::Arc;

use binpick_cloud::Point;
use binpick_cloud::io::mesh::TriMesh;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{Result, SynthError};
use crate::model::Model;
use crate::pile::{BinShape, Obstacle, PileParams, drop_pile, scatter_on_table};
use crate::render::{RenderOptions, render};
use crate::rng::{Rng, key};
use crate::scene::{
    Camera, Environment, Instance, Material, MaterialKind, Role, Scene, Sprite, Texture,
};

/// A preset: which objects, materials and distractors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// Opaque parts from the given meshes (plastic and metal-like).
    Parts,
    /// Opaque procedural balls, cups and boxes (no mesh needed).
    Procedural,
    /// Transparent balls and cups in clutter, with print-out spoofs and varied backgrounds
    /// (paper 1's test sets).
    TransparentSpoofs,
}

impl Preset {
    /// Parses a preset name.
    pub fn parse(s: &str) -> Result<Preset> {
        match s {
            "parts" => Ok(Preset::Parts),
            "procedural" => Ok(Preset::Procedural),
            "transparent-spoofs" => Ok(Preset::TransparentSpoofs),
            _ => Err(SynthError::param(
                "preset",
                format!("`{s}`; use parts, procedural or transparent-spoofs"),
            )),
        }
    }

    /// The models a preset brings itself (empty for `Parts`).
    pub fn builtin_models(self) -> Result<Vec<Arc<Model>>> {
        Ok(match self {
            Preset::Parts => vec![],
            Preset::Procedural => vec![
                Arc::new(Model::ball("ball", 0.03)?),
                Arc::new(Model::cup("cup", 0.035, 0.09, 0.004)?),
                Arc::new(Model::cuboid("box", [0.04, 0.025, 0.015])?),
            ],
            Preset::TransparentSpoofs => vec![
                Arc::new(Model::ball("ball", 0.03)?),
                Arc::new(Model::cup("cup", 0.035, 0.09, 0.003)?),
            ],
        })
    }
}

/// Everything a data set is made from.
#[derive(Debug, Clone)]
pub struct SynthConfig {
    /// Image columns.
    pub width: usize,
    /// Image rows.
    pub height: usize,
    /// Objects dropped per frame.
    pub objects: usize,
    /// The data set's seed (frame `k` uses a seed derived from it and `k`).
    pub seed: u64,
    /// The preset.
    pub preset: Preset,
    /// The models (for `Parts`: the meshes given; otherwise the preset's).
    pub models: Vec<Arc<Model>>,
    /// The bin.
    pub bin: BinShape,
    /// Camera height above the bin's floor, metres.
    pub camera_height: f32,
    /// Print-out spoofs per frame (`None`: the preset's default).
    pub spoofs: Option<usize>,
    /// Rendering settings (the seed is replaced per frame).
    pub render: RenderOptions,
    /// Physics settings.
    pub pile: PileParams,
    /// The surroundings: the training kind, or a novel one for paper 1's "Env" test set.
    pub backdrop: Backdrop,
    /// Also write each frame's `depth.png` and `camera.json`, as a depth camera gives them,
    /// with `cloud.pcd` back-projected from that depth (0.1 mm steps) so both hold the same
    /// points.
    pub depth_png: bool,
    /// A user's cell: its camera and bin pose replace the built-in camera above the bin
    /// (`bin` and `width`/`height` are set from it by [`SynthConfig::with_cell`]).
    pub cell: Option<CellView>,
    /// `[fx, fy, cx, cy]` (pixels, OpenCV's convention) replacing the camera's, the cell's or
    /// the built-in one's; the image size stays.
    pub intrinsics: Option<[f64; 4]>,
    /// Parts of the randomised backdrops switched off, for ablations.
    pub ablation: Ablation,
    /// On a desk ([`Backdrop::desk`]): the share of the objects set down standing in their
    /// model's upright pose (z up, any turn about it); the rest lie as they fall from a random
    /// orientation. `None`: [`SynthConfig::DESK_UPRIGHT`].
    pub upright: Option<f64>,
}

/// What a rendered frame takes from a user's cell file (`binpick synth --cell`): the bin's
/// size and its pose in the camera frame, and the camera's intrinsics and resolution.
#[derive(Debug, Clone, PartialEq)]
pub struct CellView {
    /// The bin's inner size and wall.
    pub bin: BinShape,
    /// The bin frame (origin at the inner floor's centre, z out of the opening) in the camera
    /// frame.
    pub bin_pose: Isometry3<f64>,
    /// The camera (OpenCV frame; the cell's poses are in it).
    pub camera: Camera,
    /// The `[bin]` table as the cell wrote it, which the data set's `cell.toml` repeats.
    pub bin_table: binpick_grasp::cell::Bin,
}

impl CellView {
    /// The bin and camera of a validated cell; a cell without a `[camera]` table is refused,
    /// since the frames are rendered through it.
    pub fn from_cell(cell: &binpick_grasp::Cell) -> Result<CellView> {
        let camera = cell.file.camera.ok_or_else(|| {
            SynthError::param(
                "cell",
                format!(
                    "{} has no [camera] table; synth renders through the cell's camera: add \
                     [camera] with fx, fy, cx, cy, width and height (pixels)",
                    cell.path
                ),
            )
        })?;
        let b = &cell.file.bin;
        Ok(CellView {
            bin: BinShape {
                inner: b.inner_size.map(|v| v as f32),
                wall: b.wall_thickness as f32,
            },
            bin_pose: cell.bin_pose,
            camera,
            bin_table: *b,
        })
    }

    /// Reads a cell file ([`binpick_grasp::Cell::load`]) and takes its bin and camera.
    pub fn load(path: &std::path::Path) -> Result<CellView> {
        CellView::from_cell(&binpick_grasp::Cell::load(path)?)
    }

    /// Checks that the camera sees the bin: the inner floor's centre lies in front of the camera
    /// and projects into the image.
    fn check(&self) -> Result<()> {
        crate::scene::check_camera(&self.camera)?;
        let c = self.bin_pose * nalgebra::Point3::origin();
        let rim = self.bin_pose * nalgebra::Point3::new(0.0, 0.0, self.bin.inner[2] as f64);
        let cam = &self.camera;
        let seen = c.z > 0.0 && {
            let (u, v) = (cam.fx * c.x / c.z + cam.cx, cam.fy * c.y / c.z + cam.cy);
            (0.0..cam.width as f64).contains(&u) && (0.0..cam.height as f64).contains(&v)
        };
        if !seen || rim.z <= 0.05 {
            return Err(SynthError::param(
                "cell",
                format!(
                    "the camera does not see the bin: its floor's centre is at ({:.3}, {:.3}, \
                     {:.3}) m in the camera frame, which must be in front of the camera (z > 0, \
                     the rim more than 5 cm away) and project into the {} x {} image; bin.pose \
                     is the bin in the camera frame (x right, y down, z forward)",
                    c.x, c.y, c.z, cam.width, cam.height
                ),
            ));
        }
        Ok(())
    }
}

/// Parts of [`Backdrop::Random`]'s and [`Backdrop::Tabletop`]'s randomisation switched off, to
/// measure what each adds. The view and the table are drawn as without the switch; the pile
/// (where distractors took room) and the lights (drawn after the distractors' surfaces) differ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Ablation {
    /// No distractors.
    pub no_distractors: bool,
    /// No sensor effects on `rgb.png` (exposure, white balance, vignetting, blur, gamma).
    pub no_sensor_effects: bool,
    /// [`Backdrop::Clutter`] without its objects (the distractors it adds among the parts and
    /// the boxes and cups around them): only its marker board and walls. Written to
    /// `synth.json` only when set, so that earlier data sets' manifests stay what they were.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub no_clutter_objects: bool,
}

/// What surrounds the pile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Backdrop {
    /// Paper tables with plain, noise, checker or stripe prints, a plastic bin, soft panels.
    #[default]
    Standard,
    /// Surroundings the standard frames never show: a shiny metal table with a fine,
    /// high-contrast checker, a metal bin, harsh ceiling panels over a dark room.
    Novel,
    /// Domain randomisation, per frame and seeded, for networks that must work on photos: a
    /// table of random colour and procedural print (noise, stripes, checks, blobs), the bin
    /// shown or not (then the parts lie on the table), 2-9 distractors (boxes, balls, cups of
    /// random colour and print) among the parts, a light of random place, strength and
    /// ambience, the viewpoint tilted up to 50 degrees and 0.7-1.25 times as far, and sensor
    /// effects on `rgb.png` (blur, vignetting, white balance, gamma).
    Random,
    /// A desk, not a bin: [`Backdrop::Random`]'s randomisation, with the parts and distractors
    /// scattered close together on the table ([`crate::pile::scatter_on_table`]: 60 % of them
    /// standing in their model's upright pose, z up, the rest lying as they fall; `--upright`
    /// sets the share), and a camera 0.4-1.5 m from a point among them, 5-90 degrees above
    /// the table, at any azimuth, so that nearer objects hide farther ones, as on LM-O's desk.
    Tabletop,
    /// A crowded desk: [`Backdrop::Tabletop`]'s frames (the same view, parts and lights for
    /// the same seed) with clutter added from a stream of its own ([`clutter`]): 4-12 more
    /// distractors among the parts, larger and of higher contrast; most often a marker board
    /// under them (a white mat with a ring of black-and-white fiducials, as LM-O's desk has);
    /// 10-30 boxes and cups standing around them; and up to two walls of random print behind,
    /// where a low camera would otherwise see empty room.
    Clutter,
}

impl Backdrop {
    /// Whether the frame is domain-randomised (table prints, distractors, lights, sensor
    /// effects): [`Backdrop::Random`], [`Backdrop::Tabletop`] and [`Backdrop::Clutter`].
    pub fn randomised(self) -> bool {
        matches!(
            self,
            Backdrop::Random | Backdrop::Tabletop | Backdrop::Clutter
        )
    }

    /// Whether the parts stand on a desk instead of in a bin: [`Backdrop::Tabletop`] and
    /// [`Backdrop::Clutter`].
    pub fn desk(self) -> bool {
        matches!(self, Backdrop::Tabletop | Backdrop::Clutter)
    }

    /// The name [`Backdrop::parse`] reads (and `synth.json` writes).
    pub fn name(self) -> &'static str {
        match self {
            Backdrop::Standard => "standard",
            Backdrop::Novel => "novel",
            Backdrop::Random => "random",
            Backdrop::Tabletop => "tabletop",
            Backdrop::Clutter => "clutter",
        }
    }

    /// `standard`, `novel`, `random`, `tabletop` or `clutter` ([`Backdrop::name`]).
    pub fn parse(s: &str) -> Result<Backdrop> {
        const ALL: [Backdrop; 5] = [
            Backdrop::Standard,
            Backdrop::Novel,
            Backdrop::Random,
            Backdrop::Tabletop,
            Backdrop::Clutter,
        ];
        ALL.into_iter().find(|b| b.name() == s).ok_or_else(|| {
            SynthError::param(
                "backdrop",
                format!("`{s}`: use standard, novel, random, tabletop or clutter"),
            )
        })
    }
}

/// What `binpick synth` (and `binpick.synth` in Python) is asked for: mesh files and the
/// options of the command, turned into a [`SynthConfig`] by [`SynthOptions::config`].
#[derive(Debug, Clone, PartialEq)]
pub struct SynthOptions {
    /// Model meshes (OBJ, PLY, STL), one COCO category each, named by file stem.
    pub meshes: Vec<std::path::PathBuf>,
    /// Multiplies the meshes' coordinates (0.001 for millimetres).
    pub mesh_scale: f32,
    /// `parts`, `procedural` or `transparent-spoofs`; `None`: parts with meshes, procedural
    /// without.
    pub preset: Option<String>,
    /// Objects dropped per frame.
    pub objects: usize,
    /// Print-out spoofs per frame (`None`: the preset's).
    pub spoofs: Option<usize>,
    /// `standard` or `novel`.
    pub backdrop: String,
    /// Seed of every random step.
    pub seed: u64,
    /// Image columns.
    pub width: usize,
    /// Image rows.
    pub height: usize,
    /// No image noise and no scanner noise, dropouts or outliers.
    pub no_noise: bool,
    /// Also write `depth.png` and `camera.json` ([`SynthConfig::depth_png`]).
    pub depth_png: bool,
    /// A cell file whose bin and camera replace the built-in ones ([`CellView`]); its camera's
    /// resolution replaces `width` and `height`.
    pub cell: Option<std::path::PathBuf>,
    /// `[fx, fy, cx, cy]` replacing the camera's ([`SynthConfig::intrinsics`]).
    pub intrinsics: Option<[f64; 4]>,
    /// Parts of the randomisation switched off ([`SynthConfig::ablation`]).
    pub ablation: Ablation,
    /// The desk's upright share ([`SynthConfig::upright`]).
    pub upright: Option<f64>,
}

impl Default for SynthOptions {
    fn default() -> Self {
        SynthOptions {
            meshes: Vec::new(),
            mesh_scale: 1.0,
            preset: None,
            objects: 8,
            spoofs: None,
            backdrop: "standard".into(),
            seed: 1,
            width: 640,
            height: 480,
            no_noise: false,
            depth_png: false,
            cell: None,
            intrinsics: None,
            ablation: Ablation::default(),
            upright: None,
        }
    }
}

impl SynthOptions {
    /// The preset these options name or imply.
    pub fn preset(&self) -> Result<Preset> {
        match &self.preset {
            Some(p) => Preset::parse(p),
            None if self.meshes.is_empty() => Ok(Preset::Procedural),
            None => Ok(Preset::Parts),
        }
    }

    /// Reads the meshes and builds the configuration.
    pub fn config(&self) -> Result<SynthConfig> {
        let models = self
            .meshes
            .iter()
            .map(|m| Model::from_mesh_file(m, self.mesh_scale).map(Arc::new))
            .collect::<Result<Vec<_>>>()?;
        let mut cfg = SynthConfig::new(self.preset()?, models)?;
        cfg.width = self.width;
        cfg.height = self.height;
        cfg.objects = self.objects;
        cfg.seed = self.seed;
        cfg.spoofs = self.spoofs;
        cfg.backdrop = Backdrop::parse(&self.backdrop)?;
        cfg.depth_png = self.depth_png;
        cfg.intrinsics = self.intrinsics;
        cfg.ablation = self.ablation;
        cfg.upright = self.upright;
        if self.no_noise {
            cfg.render.image_noise = false;
            cfg.render.scanner_noise = false;
        }
        match &self.cell {
            Some(p) => cfg.with_cell(CellView::load(p)?),
            None => Ok(cfg),
        }
    }
}

impl SynthConfig {
    /// Defaults for a preset and models: 640 x 480, 8 objects, a 40 x 30 x 20 cm bin.
    pub fn new(preset: Preset, models: Vec<Arc<Model>>) -> Result<SynthConfig> {
        let models = if preset == Preset::Parts {
            if models.is_empty() {
                return Err(SynthError::param(
                    "models",
                    "the parts preset needs at least one mesh (--mesh)",
                ));
            }
            models
        } else {
            let mut m = preset.builtin_models()?;
            m.extend(models);
            m
        };
        Ok(SynthConfig {
            width: 640,
            height: 480,
            objects: 8,
            seed: 1,
            preset,
            models,
            bin: BinShape {
                inner: [0.40, 0.30, 0.20],
                wall: 0.01,
            },
            camera_height: 0.9,
            spoofs: None,
            render: RenderOptions::default(),
            pile: PileParams::default(),
            backdrop: Backdrop::Standard,
            depth_png: false,
            cell: None,
            intrinsics: None,
            ablation: Ablation::default(),
            upright: None,
        })
    }

    /// The share of a desk's objects set down upright when [`SynthConfig::upright`] is unset.
    pub const DESK_UPRIGHT: f64 = 0.6;

    /// Renders through a user's cell: its bin, its bin pose and its camera (the image size
    /// becomes the camera's). The cell is checked: the camera must see the bin.
    pub fn with_cell(mut self, cell: CellView) -> Result<SynthConfig> {
        cell.check()?;
        self.bin = cell.bin;
        self.width = cell.camera.width;
        self.height = cell.camera.height;
        self.cell = Some(cell);
        Ok(self)
    }

    /// The camera: the cell's ([`SynthConfig::with_cell`]), or above the bin's centre looking
    /// down, the rim filling about 92 % of the image; with [`SynthConfig::intrinsics`], those.
    pub fn camera(&self) -> Camera {
        let mut c = self.base_camera();
        if let Some([fx, fy, cx, cy]) = self.intrinsics {
            (c.fx, c.fy, c.cx, c.cy) = (fx, fy, cx, cy);
        }
        c
    }

    fn base_camera(&self) -> Camera {
        if let Some(c) = &self.cell {
            return c.camera;
        }
        let d = (self.camera_height - self.bin.inner[2] - self.bin.wall) as f64;
        let fx = (0.46 * self.width as f64 * d
            / (self.bin.inner[0] as f64 / 2.0 + self.bin.wall as f64))
            .min(
                0.46 * self.height as f64 * d
                    / (self.bin.inner[1] as f64 / 2.0 + self.bin.wall as f64),
            );
        Camera {
            fx,
            fy: fx,
            cx: self.width as f64 / 2.0,
            cy: self.height as f64 / 2.0,
            width: self.width,
            height: self.height,
        }
    }

    /// The bin frame in the camera frame (bin to camera): the cell's, or the camera
    /// `camera_height` above the floor's centre looking straight down.
    pub fn bin_pose(&self) -> Isometry3<f64> {
        if let Some(c) = &self.cell {
            return c.bin_pose;
        }
        // Camera at (0, 0, H) in the bin frame, looking down: x along the bin's x, z = -bin z.
        let cam_in_bin = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, self.camera_height as f64),
            UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
        );
        cam_in_bin.inverse()
    }

    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        crate::scene::check_camera(&self.camera())?;
        if let Some(c) = &self.cell {
            c.check()?;
            if (c.camera.width, c.camera.height) != (self.width, self.height) {
                return Err(SynthError::param(
                    "cell",
                    format!(
                        "the image is {} x {} but the cell's camera is {} x {}; the cell sets \
                         the resolution",
                        self.width, self.height, c.camera.width, c.camera.height
                    ),
                ));
            }
        }
        if let Some(u) = self.upright {
            if !(0.0..=1.0).contains(&u) {
                return Err(SynthError::param(
                    "upright",
                    format!("a share of {u}; give one in [0, 1]"),
                ));
            }
            if !self.backdrop.desk() {
                return Err(SynthError::param(
                    "upright",
                    format!(
                        "sets how many objects stand on a desk, but the backdrop `{}` drops \
                         them into a bin; use --backdrop tabletop or clutter",
                        self.backdrop.name()
                    ),
                ));
            }
        }
        if self.objects > 200 {
            return Err(SynthError::param(
                "objects",
                format!("{} per frame; at most 200", self.objects),
            ));
        }
        if self.cell.is_none()
            && !(self.camera_height > self.bin.inner[2] + self.bin.wall + 0.05
                && self.camera_height < 10.0)
        {
            return Err(SynthError::param(
                "camera height",
                format!(
                    "{} m must be at least 5 cm above the rim ({} m) and under 10 m",
                    self.camera_height,
                    self.bin.inner[2] + self.bin.wall
                ),
            ));
        }
        if self.models.is_empty() {
            return Err(SynthError::param("models", "none to drop"));
        }
        for m in &self.models {
            if m.diameter > self.bin.inner[0].min(self.bin.inner[1]) {
                return Err(SynthError::BadMesh {
                    name: m.name.clone(),
                    msg: format!(
                        "is {:.3} m across, larger than the bin's {:.2} x {:.2} m floor \
                         (is it in millimetres? use --mesh-unit mm or --mesh-scale; a larger \
                         bin: --cell with your cell's [bin] and [camera])",
                        m.diameter, self.bin.inner[0], self.bin.inner[1]
                    ),
                });
            }
        }
        Ok(())
    }
}

/// One object's ground truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectTruth {
    /// Its id in `instances.png`.
    pub id: u16,
    /// The model's name.
    pub model: String,
    /// Model to camera, row-major 4x4.
    pub pose: [[f64; 4]; 4],
    /// The material.
    pub material: MaterialKind,
    /// Visible pixels over the pixels it would cover alone.
    pub visible_fraction: f64,
    /// Visible pixels.
    pub visible_pixels: u64,
}

/// A built frame: the scene and what is known about it.
#[derive(Debug, Clone)]
pub struct FrameScene {
    /// The scene.
    pub scene: Scene,
    /// The frame's seed.
    pub seed: u64,
    /// The bin frame in the camera frame (the cell's, or randomised with [`Backdrop::Random`]).
    pub bin_pose: Isometry3<f64>,
    /// Object instances' indices in `scene.instances`, with their ids and models.
    pub objects: Vec<(usize, u16, usize)>,
    /// Spoof poses (camera frame) and the model each shows.
    pub spoofs: Vec<(Isometry3<f64>, String)>,
    /// Physics steps run.
    pub pile_steps: usize,
    /// Largest penetration between colliders at rest, metres.
    pub max_penetration: f32,
}

fn rows(iso: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let m = iso.to_homogeneous();
    std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
}

/// The pose as row-major 4x4.
pub fn pose_rows(iso: &Isometry3<f64>) -> [[f64; 4]; 4] {
    rows(iso)
}

fn merge(parts: &[(TriMesh, Vector3<f32>)]) -> TriMesh {
    let mut out = TriMesh::default();
    for (m, off) in parts {
        let base = out.vertices.len() as u32;
        out.vertices
            .extend(m.vertices.iter().map(|p| Point::from(p.coords + off)));
        out.faces
            .extend(m.faces.iter().map(|f| f.map(|i| i + base)));
    }
    out
}

fn bin_mesh(b: &BinShape) -> TriMesh {
    let [lx, ly, lz] = b.inner;
    let w = b.wall;
    merge(&[
        (
            TriMesh::cuboid(lx / 2.0 + w, ly / 2.0 + w, w / 2.0),
            Vector3::new(0.0, 0.0, -w / 2.0),
        ),
        (
            TriMesh::cuboid(w / 2.0, ly / 2.0 + w, lz / 2.0),
            Vector3::new(lx / 2.0 + w / 2.0, 0.0, lz / 2.0),
        ),
        (
            TriMesh::cuboid(w / 2.0, ly / 2.0 + w, lz / 2.0),
            Vector3::new(-lx / 2.0 - w / 2.0, 0.0, lz / 2.0),
        ),
        (
            TriMesh::cuboid(lx / 2.0, w / 2.0, lz / 2.0),
            Vector3::new(0.0, ly / 2.0 + w / 2.0, lz / 2.0),
        ),
        (
            TriMesh::cuboid(lx / 2.0, w / 2.0, lz / 2.0),
            Vector3::new(0.0, -ly / 2.0 - w / 2.0, lz / 2.0),
        ),
    ])
}

fn random_texture(rng: &mut Rng) -> Texture {
    match rng.below(5) {
        0 => Texture::Plain,
        1 => Texture::Noise {
            amp: rng.range(0.2, 0.6) as f32,
            freq: rng.range(10.0, 80.0) as f32,
            seed: rng.next_u64(),
        },
        2 => Texture::Checker {
            size: rng.range(0.02, 0.08) as f32,
            a: rng.range(0.4, 1.0) as f32,
            b: rng.range(0.4, 1.0) as f32,
        },
        3 => Texture::Stripes {
            period: rng.range(0.01, 0.06) as f32,
            a: rng.range(0.5, 1.0) as f32,
            b: rng.range(0.3, 0.8) as f32,
        },
        _ => Texture::Noise {
            amp: 0.8,
            freq: rng.range(100.0, 300.0) as f32, // cloth-like grain
            seed: rng.next_u64(),
        },
    }
}

/// A print-out of a model: its rendered intensity on white paper, and the paper's half size
/// (life size).
pub fn spoof_sprite(model: &Arc<Model>, seed: u64) -> Result<Sprite> {
    let mut rng = Rng::new(seed);
    let n = 96usize;
    let f = n as f64 * 1.2;
    let dist = 1.7 * model.diameter as f64;
    let q = rng.quaternion();
    let rot = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]));
    let (lo, hi) = model.mesh.bounds().ok_or_else(|| SynthError::BadMesh {
        name: model.name.clone(),
        msg: "has no vertices".into(),
    })?;
    let c = ((lo.coords + hi.coords) * 0.5).cast::<f64>();
    let pose = Isometry3::from_parts(
        Translation3::from(Vector3::new(0.0, 0.0, dist) - rot * c),
        rot,
    );
    let scene = Scene {
        camera: Camera {
            fx: f,
            fy: f,
            cx: n as f64 / 2.0,
            cy: n as f64 / 2.0,
            width: n,
            height: n,
        },
        instances: vec![Instance {
            model: model.clone(),
            pose,
            material: Material::plastic(rng.range(0.4, 0.8) as f32),
            texture: Texture::Noise {
                amp: 0.2,
                freq: 40.0,
                seed: rng.next_u64(),
            },
            tint: [1.0; 3],
            role: Role::Object(1),
        }],
        light: Vector3::new(0.05, -0.05, 0.0),
        light_power: 0.85,
        ambient: 0.2,
        light_color: [1.0; 3],
        env: Environment::default(),
    };
    let opts = RenderOptions {
        image_noise: false,
        scanner_noise: false,
        ..RenderOptions::default()
    };
    let r = render(&scene, &opts);
    let g = 2.0 * opts.gain;
    let data = r
        .stokes
        .iter()
        .zip(&r.ids)
        .map(|(s, &id)| {
            if id == 0 {
                0.92
            } else {
                (s[0] / g).clamp(0.0, 1.0)
            }
        })
        .collect();
    let half = (dist * (n as f64 / 2.0) / f) as f32;
    Ok(Sprite {
        width: n,
        height: n,
        data,
        half: [half, half],
    })
}

/// Builds frame `frame` of a data set. Every random choice draws from one stream seeded by
/// `(seed, frame)`, in a fixed order: surroundings, print-outs, the pile, materials, lights.
pub fn build_frame(cfg: &SynthConfig, frame: usize) -> Result<FrameScene> {
    cfg.validate()?;
    let seed = key(&[cfg.seed, frame as u64]);
    let mut rng = Rng::new(seed);
    let random = cfg.backdrop.randomised();
    let camera = if random {
        jitter_intrinsics(cfg.camera(), seed)
    } else {
        cfg.camera()
    };
    let novel = cfg.backdrop == Backdrop::Novel;
    let desk = cfg.backdrop.desk();
    // Domain randomisation draws from a stream of its own, as colours do, so that it changes
    // nothing of the other backdrops' frames.
    let mut dr = Rng::new(key(&[seed, 0xD0_4A_17]));
    // The desk's part of the table, half extents: a random share of the bin's floor (drawn
    // only for the desk, so that the random backdrop's frames stay as they were).
    let spread = if desk { dr.range(0.6, 1.2) as f32 } else { 1.0 };
    let region = [
        cfg.bin.inner[0] / 2.0 * spread,
        cfg.bin.inner[1] / 2.0 * spread,
    ];
    let bin_pose = if desk {
        desk_view(region, &mut dr)
    } else if random {
        random_view(&cfg.bin_pose(), &mut dr)
    } else {
        cfg.bin_pose()
    };
    let mut instances = surroundings(cfg, &mut rng, &bin_pose, novel)?;
    // Colours draw from a stream of their own, so that they change nothing else of a frame.
    let mut colors = Rng::new(key(&[seed, 0xC0_10_55]));
    for inst in &mut instances {
        inst.tint = random_tint(&mut colors, 0.6);
    }
    if random {
        randomise_surroundings(&mut instances, &mut dr);
    }
    if desk {
        // No bin; the parts stand on the table itself (its top at z = 0).
        instances.retain(|i| i.role != Role::Bin);
        for inst in instances.iter_mut().filter(|i| i.role == Role::Table) {
            inst.pose = bin_pose * Isometry3::translation(0.0, 0.0, -0.01);
        }
    }
    let (obstacles, spoofs) = print_outs(cfg, &mut rng, &bin_pose, &mut instances)?;
    let mut which: Vec<usize> = (0..cfg.objects)
        .map(|_| rng.below(cfg.models.len()))
        .collect();
    let mut distractors = if random {
        distractor_models(&mut dr)?
    } else {
        Vec::new()
    };
    let n_desk_distractors = distractors.len();
    // The crowded desk's own stream: what it adds changes nothing drawn before it.
    let mut cl = Rng::new(key(&[seed, 0xC1_077E]));
    let crowded = cfg.backdrop == Backdrop::Clutter && !cfg.ablation.no_distractors;
    if crowded && !cfg.ablation.no_clutter_objects {
        distractors.extend(crowded_distractors(&mut cl)?);
    }
    if cfg.ablation.no_distractors {
        distractors.clear();
    }
    which.extend((0..distractors.len()).map(|k| cfg.models.len() + k));
    let models: Vec<&Model> = cfg
        .models
        .iter()
        .chain(&distractors)
        .map(|m| m.as_ref())
        .collect();
    let pile = if desk {
        scatter_on_table(
            &models,
            &which,
            region,
            cfg.upright.unwrap_or(SynthConfig::DESK_UPRIGHT),
            &cfg.pile,
            rng.next_u64(),
        )?
    } else {
        drop_pile(
            &models,
            &which,
            &cfg.bin,
            &obstacles,
            &cfg.pile,
            rng.next_u64(),
        )?
    };
    let mut objects = Vec::new();
    for (k, pose) in &pile.objects {
        let mi = which[*k];
        if mi >= cfg.models.len() {
            // The crowded desk's own distractors draw their surfaces from its stream.
            let (material, texture, tint) = if mi - cfg.models.len() >= n_desk_distractors {
                let (m, t) = contrasty_surface(&mut cl);
                (m, t, random_tint(&mut cl, 1.0))
            } else {
                let (m, t) = random_surface(&mut dr);
                (m, t, random_tint(&mut dr, 0.9))
            };
            instances.push(Instance {
                model: distractors[mi - cfg.models.len()].clone(),
                pose: bin_pose * pose,
                material,
                texture,
                tint,
                role: Role::Distractor,
            });
            continue;
        }
        let mut material = match cfg.preset {
            Preset::TransparentSpoofs => Material::transparent(),
            _ => {
                if rng.unit() < 0.7 {
                    Material::plastic(rng.range(0.35, 0.85) as f32)
                } else {
                    Material::metal(rng.range(0.5, 0.9) as f32)
                }
            }
        };
        let mut texture = Texture::Noise {
            amp: rng.range(0.05, 0.25) as f32,
            freq: rng.range(20.0, 80.0) as f32,
            seed: rng.next_u64(),
        };
        if random && cfg.models[mi].colors.is_some() && cfg.preset != Preset::TransparentSpoofs {
            (material, texture) = captured_surface(&mut dr);
        }
        let id = (objects.len() + 1) as u16;
        objects.push((instances.len(), id, mi));
        // A mesh's own colours are kept (randomised: within 15 % a channel); a colourless part
        // gets a random colour.
        let tint = if cfg.models[mi].colors.is_some() {
            if random {
                [0; 3].map(|_| dr.range(0.85, 1.15) as f32)
            } else {
                [1.0; 3]
            }
        } else {
            random_tint(&mut colors, 0.8)
        };
        instances.push(Instance {
            model: cfg.models[mi].clone(),
            pose: bin_pose * pose,
            material,
            texture,
            tint,
            role: Role::Object(id),
        });
    }
    if crowded {
        let objects = !cfg.ablation.no_clutter_objects;
        clutter(&mut instances, &bin_pose, region, objects, &mut cl)?;
    }
    let env = environment(&mut rng, novel);
    let mut light = Vector3::new(rng.range(0.1, 0.2), rng.range(-0.08, 0.08), 0.0);
    let mut light_power = rng.range(0.7, 0.95) as f32;
    let mut ambient = rng.range(0.08, 0.25) as f32;
    let mut light_color = [1.0f32; 3];
    if random {
        light = Vector3::new(
            dr.range(-0.5, 0.5),
            dr.range(-0.5, 0.5),
            dr.range(-0.2, 0.3),
        );
        light_power = dr.range(0.4, 1.4) as f32;
        ambient = dr.range(0.05, 0.45) as f32;
        // Drawn last, so that everything else of a frame stays as it was.
        light_color = random_tint(&mut dr, 0.3);
    }
    Ok(FrameScene {
        scene: Scene {
            camera,
            instances,
            light,
            light_power,
            ambient,
            light_color,
            env,
        },
        seed,
        bin_pose,
        objects,
        spoofs,
        pile_steps: pile.steps,
        max_penetration: pile.max_penetration,
    })
}

/// The table under the bin and the bin, with their materials (shiny metal for the novel
/// backdrop).
fn surroundings(
    cfg: &SynthConfig,
    rng: &mut Rng,
    bin_pose: &Isometry3<f64>,
    novel: bool,
) -> Result<Vec<Instance>> {
    let mut instances = Vec::new();
    let table = Arc::new(Model::cuboid("table", [1.5, 1.5, 0.01])?);
    let (material, texture) = if novel {
        (
            Material::metal(rng.range(0.5, 0.9) as f32),
            Texture::Checker {
                size: rng.range(0.004, 0.012) as f32,
                a: 1.0,
                b: rng.range(0.05, 0.2) as f32,
            },
        )
    } else {
        (
            Material::paper(rng.range(0.25, 0.85) as f32),
            random_texture(rng),
        )
    };
    instances.push(Instance {
        model: table,
        pose: bin_pose * Isometry3::translation(0.0, 0.0, -(cfg.bin.wall as f64) - 0.01),
        material,
        texture,
        tint: [1.0; 3],
        role: Role::Table,
    });
    let bin = Arc::new(Model::from_mesh("bin", bin_mesh(&cfg.bin))?);
    instances.push(Instance {
        model: bin,
        pose: *bin_pose,
        material: if novel {
            Material::metal(rng.range(0.3, 0.8) as f32)
        } else {
            Material::plastic(rng.range(0.2, 0.7) as f32)
        },
        texture: if rng.unit() < 0.5 {
            Texture::Plain
        } else {
            Texture::Noise {
                amp: 0.3,
                freq: rng.range(20.0, 60.0) as f32,
                seed: rng.next_u64(),
            }
        },
        tint: [1.0; 3],
        role: Role::Bin,
    });
    Ok(instances)
}

/// A print-out's pose and the name of the model printed on it.
type Print = (Isometry3<f64>, String);

/// The preset's flat print-outs on the bin floor (added to `instances`): their boxes, which the
/// pile rests on, and their poses with the model each shows.
fn print_outs(
    cfg: &SynthConfig,
    rng: &mut Rng,
    bin_pose: &Isometry3<f64>,
    instances: &mut Vec<Instance>,
) -> Result<(Vec<Obstacle>, Vec<Print>)> {
    let n_spoofs = cfg.spoofs.unwrap_or(match cfg.preset {
        Preset::TransparentSpoofs => 2,
        _ => 0,
    });
    let mut obstacles = Vec::new();
    let mut spoofs = Vec::new();
    for _ in 0..n_spoofs {
        let m = &cfg.models[rng.below(cfg.models.len())];
        let sprite = Arc::new(spoof_sprite(m, rng.next_u64())?);
        let [hx, hy] = sprite.half;
        let half = [hx, hy, 0.0005];
        let (lx, ly) = (cfg.bin.inner[0] / 2.0 - hx, cfg.bin.inner[1] / 2.0 - hy);
        let x = if lx > 0.0 {
            rng.range(-lx as f64, lx as f64)
        } else {
            0.0
        };
        let y = if ly > 0.0 {
            rng.range(-ly as f64, ly as f64)
        } else {
            0.0
        };
        let yaw = rng.range(0.0, std::f64::consts::TAU);
        let in_bin = Isometry3::from_parts(
            Translation3::new(x, y, 0.0005 + 0.0011 * obstacles.len() as f64),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        );
        obstacles.push(Obstacle { half, pose: in_bin });
        let paper = Arc::new(Model::cuboid("spoof", half)?);
        let pose = bin_pose * in_bin;
        spoofs.push((pose, m.name.clone()));
        instances.push(Instance {
            model: paper,
            pose,
            material: Material::paper(0.9),
            texture: Texture::Image(sprite),
            tint: [1.0; 3],
            role: Role::Spoof,
        });
    }
    Ok((obstacles, spoofs))
}

/// The viewpoint randomised ([`Backdrop::Random`]): the bin tilted about its floor's centre by
/// up to 50 degrees about a random axis across the line of sight, then 0.7-1.25 times as far.
fn random_view(bin_pose: &Isometry3<f64>, rng: &mut Rng) -> Isometry3<f64> {
    let c = bin_pose.translation.vector;
    let phi = rng.range(0.0, std::f64::consts::TAU);
    let axis = Vector3::new(phi.cos(), phi.sin(), 0.0);
    let tilt = rng.range(0.0, 50f64.to_radians());
    let r = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), tilt);
    let scale = rng.range(0.7, 1.25);
    let about = Isometry3::from_parts(Translation3::from(c * scale), r)
        * Isometry3::translation(-c.x, -c.y, -c.z);
    about * bin_pose
}

/// The desk's viewpoint ([`Backdrop::Tabletop`]): the table frame in the camera frame, for a
/// camera 0.4-1.5 m from a point within half the desk `region` of its centre, 5-90 degrees
/// above the table, at a random azimuth and up to 10 degrees of roll.
fn desk_view(region: [f32; 2], rng: &mut Rng) -> Isometry3<f64> {
    let target = Vector3::new(
        rng.range(-0.5, 0.5) * region[0] as f64,
        rng.range(-0.5, 0.5) * region[1] as f64,
        rng.range(0.0, 0.06),
    );
    let dist = rng.range(0.4, 1.5);
    let elev = rng.range(5f64.to_radians(), 90f64.to_radians());
    let azim = rng.range(0.0, std::f64::consts::TAU);
    let roll = rng.range(-10f64.to_radians(), 10f64.to_radians());
    let away = Vector3::new(elev.cos() * azim.cos(), elev.cos() * azim.sin(), elev.sin());
    let eye = target + away * dist;
    // OpenCV axes: z along the line of sight, y down the image (away from the table's up,
    // or, looking straight down, towards the azimuth), x = y x z.
    let z = -away;
    let up = Vector3::z();
    let down = -(up - z * up.dot(&z));
    let y = if down.norm() > 1e-6 {
        down.normalize()
    } else {
        Vector3::new(azim.cos(), azim.sin(), 0.0)
    };
    let x = y.cross(&z);
    let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
    let cam = Isometry3::from_parts(
        Translation3::from(eye),
        UnitQuaternion::from_rotation_matrix(&r)
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll),
    );
    cam.inverse()
}

/// A procedural print of random kind and scale: noise, checks, stripes or blobs.
fn random_print(rng: &mut Rng) -> Texture {
    match rng.below(5) {
        0 => Texture::Blobs {
            freq: rng.range(5.0, 40.0) as f32,
            a: rng.range(0.2, 1.0) as f32,
            b: rng.range(0.2, 1.0) as f32,
            seed: rng.next_u64(),
        },
        _ => random_texture(rng),
    }
}

/// A frame's own intrinsics about the camera's ([`Backdrop::randomised`]), from a stream of
/// their own: focal lengths 0.85-1.15 times (one factor, the aspect within ±1 %), the
/// principal point moved by up to 3 % of the image's side. `gt.json` records each frame's.
fn jitter_intrinsics(mut cam: Camera, seed: u64) -> Camera {
    let mut rng = Rng::new(key(&[seed, 0x1A_7C_33]));
    let f = rng.range(0.85, 1.15);
    cam.fx *= f;
    cam.fy *= f * rng.range(0.99, 1.01);
    cam.cx += rng.range(-0.03, 0.03) * cam.width as f64;
    cam.cy += rng.range(-0.03, 0.03) * cam.height as f64;
    cam
}

/// The randomised surface of a mesh that brings its own colours ([`Backdrop::randomised`]).
/// Those colours are the part's appearance as a camera captured it, so they are not darkened
/// again: matte to glossy plastic of albedo 0.8-1.0 (highlight strength 0-0.25, shininess
/// 8-80, environment reflection 0-0.12), and only a faint albedo noise (up to 8 %) over them.
/// The draws come from the randomisation stream.
fn captured_surface(dr: &mut Rng) -> (Material, Texture) {
    let mut material = Material::plastic(dr.range(0.8, 1.0) as f32);
    material.ks = dr.range(0.0, 0.25) as f32;
    material.shininess = (8f64.ln() + dr.unit() * 10f64.ln()).exp() as f32;
    material.env = dr.range(0.0, 0.12) as f32;
    let texture = Texture::Noise {
        amp: dr.range(0.0, 0.08) as f32,
        freq: dr.range(20.0, 80.0) as f32,
        seed: dr.next_u64(),
    };
    (material, texture)
}

/// A distractor's or table's random surface: plastic, metal or paper of random albedo, with a
/// random print.
fn random_surface(rng: &mut Rng) -> (Material, Texture) {
    let albedo = rng.range(0.15, 0.95) as f32;
    let material = match rng.below(3) {
        0 => Material::plastic(albedo),
        1 => Material::metal(albedo),
        _ => Material::paper(albedo),
    };
    (material, random_print(rng))
}

/// The table and bin randomised ([`Backdrop::Random`]): the table's surface, print and colour;
/// the bin's colour, and half the time no bin drawn at all (the parts then lie on the table;
/// its walls still hold the pile).
fn randomise_surroundings(instances: &mut Vec<Instance>, rng: &mut Rng) {
    for inst in instances.iter_mut() {
        if inst.role == Role::Table {
            (inst.material, inst.texture) = random_surface(rng);
        }
        inst.tint = random_tint(rng, 0.9);
    }
    if rng.unit() < 0.5 {
        instances.retain(|i| i.role != Role::Bin);
    }
}

/// 2-9 distractors of random shape and size ([`Backdrop::Random`]): boxes 1-6 cm a half side,
/// balls of 1.5-4 cm radius, cups.
fn distractor_models(rng: &mut Rng) -> Result<Vec<Arc<Model>>> {
    let n = 2 + rng.below(8);
    (0..n)
        .map(|_| {
            let m = match rng.below(3) {
                0 => Model::cuboid("distractor", [0; 3].map(|_| rng.range(0.01, 0.06) as f32))?,
                1 => Model::ball("distractor", rng.range(0.015, 0.04) as f32)?,
                _ => {
                    let r = rng.range(0.02, 0.05) as f32;
                    Model::cup("distractor", r, rng.range(0.04, 0.12) as f32, 0.004)?
                }
            };
            Ok(Arc::new(m))
        })
        .collect()
}

/// The crowded desk's extra distractors among the parts ([`Backdrop::Clutter`]): 4-12 boxes
/// (1-8 cm a half side; a third of them flat, like phones and books), balls (1.5-5 cm radius)
/// and cups (2-6 cm radius, 4-15 cm tall).
fn crowded_distractors(rng: &mut Rng) -> Result<Vec<Arc<Model>>> {
    let n = 4 + rng.below(9);
    (0..n)
        .map(|_| {
            let m = match rng.below(4) {
                0 => Model::cuboid("distractor", [0; 3].map(|_| rng.range(0.01, 0.08) as f32))?,
                1 => Model::cuboid(
                    "distractor",
                    [
                        rng.range(0.02, 0.08) as f32,
                        rng.range(0.02, 0.05) as f32,
                        rng.range(0.004, 0.015) as f32,
                    ],
                )?,
                2 => Model::ball("distractor", rng.range(0.015, 0.05) as f32)?,
                _ => {
                    let r = rng.range(0.02, 0.06) as f32;
                    Model::cup("distractor", r, rng.range(0.04, 0.15) as f32, 0.004)?
                }
            };
            Ok(Arc::new(m))
        })
        .collect()
}

/// A clutter object's surface ([`Backdrop::Clutter`]): plastic, metal or paper, dark
/// (albedo 0.03-0.2), bright (0.7-0.95) or anything between, with a print whose two tones may
/// span black to white.
fn contrasty_surface(rng: &mut Rng) -> (Material, Texture) {
    let albedo = match rng.below(3) {
        0 => rng.range(0.03, 0.2),
        1 => rng.range(0.7, 0.95),
        _ => rng.range(0.03, 0.95),
    } as f32;
    let material = match rng.below(3) {
        0 => Material::plastic(albedo),
        1 => Material::metal(albedo),
        _ => Material::paper(albedo),
    };
    let (a, b) = (rng.range(0.05, 1.0) as f32, rng.range(0.05, 1.0) as f32);
    let texture = match rng.below(5) {
        0 => Texture::Plain,
        1 => Texture::Checker {
            size: rng.range(0.005, 0.04) as f32,
            a,
            b,
        },
        2 => Texture::Stripes {
            period: rng.range(0.005, 0.04) as f32,
            a,
            b,
        },
        3 => Texture::Blobs {
            freq: rng.range(20.0, 120.0) as f32,
            a,
            b,
            seed: rng.next_u64(),
        },
        _ => Texture::Noise {
            amp: rng.range(0.3, 0.9) as f32,
            freq: rng.range(20.0, 200.0) as f32,
            seed: rng.next_u64(),
        },
    };
    (material, texture)
}

/// The crowded desk's surroundings ([`Backdrop::Clutter`]), added to `instances` (all
/// [`Role::Distractor`], so background in the masks), drawn from `rng`, in the table frame
/// `table` (camera from table) about the parts' `region` (half extents):
/// - three times in four, a marker board ([`Texture::Markers`], fiducials of 3.5-6 cm) 0.9-1.2
///   times the region plus its ring, lying on the table under the parts, its inside plain or
///   printed;
/// - with `objects`, 10-30 boxes (1-12 cm a half side across, 0.5-15 cm tall) and cups standing
///   on the table outside the board, up to 0.9 m from its centre, no two footprints overlapping;
/// - one or two walls 1.5 m tall, 3 m wide, 0.8-1.6 m beyond the centre on the far side from
///   the camera (within 60 degrees of straight behind), with a random print.
fn clutter(
    instances: &mut Vec<Instance>,
    table: &Isometry3<f64>,
    region: [f32; 2],
    objects: bool,
    rng: &mut Rng,
) -> Result<()> {
    let surface = |rng: &mut Rng| {
        let (material, texture) = contrasty_surface(rng);
        (material, texture, random_tint(rng, 1.0))
    };
    let mut keep_out = [region[0] as f64 + 0.02, region[1] as f64 + 0.02];
    if rng.unit() < 0.75 {
        let cell = rng.range(0.035, 0.06) as f32;
        let grow = rng.range(0.9, 1.2) as f32;
        let half = region.map(|r| r * grow + 1.5 * cell);
        let inner = if rng.unit() < 0.5 {
            Texture::Plain
        } else {
            random_print(rng)
        };
        let board = Arc::new(Model::cuboid("board", [half[0], half[1], 0.0005])?);
        keep_out = half.map(|h| h as f64 + 0.01);
        instances.push(Instance {
            model: board,
            // Its top 0.1 mm above the table, under the parts' footing.
            pose: table * Isometry3::translation(0.0, 0.0, -0.0004),
            material: Material::paper(rng.range(0.8, 0.95) as f32),
            texture: Texture::Markers {
                half,
                cell,
                seed: rng.next_u64(),
                inner: Box::new(inner),
            },
            tint: random_tint(rng, 0.1),
            role: Role::Distractor,
        });
    }
    let n = if objects { 10 + rng.below(21) } else { 0 };
    let mut placed: Vec<([f64; 2], f64)> = Vec::new();
    for _ in 0..n {
        let cup = rng.unit() < 0.3;
        let (model, foot, h) = if cup {
            let r = rng.range(0.03, 0.06);
            let h = rng.range(0.06, 0.15);
            (Model::cup("clutter", r as f32, h as f32, 0.004)?, r, 0.0)
        } else {
            let (hx, hy) = (rng.range(0.01, 0.12), rng.range(0.01, 0.12));
            let hz = (0.005f64.ln() + rng.unit() * 30f64.ln()).exp() / 2.0;
            (
                Model::cuboid("clutter", [hx as f32, hy as f32, hz as f32])?,
                hx.hypot(hy),
                hz,
            )
        };
        let spot = (0..20).find_map(|_| {
            let ang = rng.range(0.0, std::f64::consts::TAU);
            let d = rng.range(0.1, 0.9);
            let p = [d * ang.cos(), d * ang.sin()];
            let clear = p[0].abs() > keep_out[0] + foot || p[1].abs() > keep_out[1] + foot;
            (clear
                && placed
                    .iter()
                    .all(|(q, rq)| (p[0] - q[0]).hypot(p[1] - q[1]) > foot + rq))
            .then_some(p)
        });
        let yaw = rng.range(0.0, std::f64::consts::TAU);
        let (material, texture, tint) = surface(rng);
        let Some(p) = spot else { continue };
        placed.push((p, foot));
        instances.push(Instance {
            model: Arc::new(model),
            pose: table
                * Isometry3::from_parts(
                    Translation3::new(p[0], p[1], h),
                    UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
                ),
            material,
            texture,
            tint,
            role: Role::Distractor,
        });
    }
    // The camera's place on the table, seen from above: the walls stand beyond the centre.
    let eye = table.inverse() * nalgebra::Point3::origin();
    let away = f64::atan2(-eye.y, -eye.x);
    for _ in 0..1 + rng.below(2) {
        let dir = away + rng.range(-60f64.to_radians(), 60f64.to_radians());
        let d = Vector3::new(dir.cos(), dir.sin(), 0.0);
        let dist = rng.range(0.8, 1.6);
        // The wall's face (the model's x-y plane) upright, its normal towards the centre.
        let stand =
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2);
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), f64::atan2(-d.x, d.y));
        let wall = Arc::new(Model::cuboid("wall", [1.5, 0.75, 0.005])?);
        let (material, texture, tint) = surface(rng);
        instances.push(Instance {
            model: wall,
            pose: table
                * Isometry3::from_parts(
                    Translation3::from(d * dist + Vector3::z() * 0.7),
                    turn * stand,
                ),
            material,
            texture,
            tint,
            role: Role::Distractor,
        });
    }
    Ok(())
}

/// A random colour of luminance 1 (so the grey images do not change), saturation up to
/// `max_sat`, no channel above 2.
fn random_tint(rng: &mut Rng, max_sat: f64) -> [f32; 3] {
    let hue = rng.range(0.0, 6.0);
    let mut sat = rng.range(0.0, max_sat);
    // HSV at value 1.
    let x = 1.0 - (hue % 2.0 - 1.0).abs();
    let full = match hue as u32 {
        0 => [1.0, x, 0.0],
        1 => [x, 1.0, 0.0],
        2 => [0.0, 1.0, x],
        3 => [0.0, x, 1.0],
        4 => [x, 0.0, 1.0],
        _ => [1.0, 0.0, x],
    };
    loop {
        let c = full.map(|v: f64| (1.0 - sat + sat * v) as f32);
        let l = crate::model::luminance(c);
        let c = c.map(|v| v / l);
        if c.iter().all(|&v| v <= 2.0) || sat < 1e-3 {
            return c;
        }
        sat *= 0.8;
    }
}

/// The lights and ceiling panels the surfaces reflect (harsh for the novel backdrop).
fn environment(rng: &mut Rng, novel: bool) -> Environment {
    if novel {
        Environment {
            base: rng.range(0.02, 0.08) as f32,
            panel: rng.range(3.0, 5.0) as f32,
            period: rng.range(0.25, 0.4) as f32,
            offset: [rng.range(0.0, 1.0) as f32, rng.range(0.0, 1.0) as f32],
        }
    } else {
        Environment {
            base: rng.range(0.15, 0.4) as f32,
            panel: rng.range(1.0, 2.2) as f32,
            period: rng.range(0.4, 0.9) as f32,
            offset: [rng.range(0.0, 1.0) as f32, rng.range(0.0, 1.0) as f32],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_imply_the_preset_and_fill_the_config() -> Result<()> {
        let mesh = std::path::PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../fixtures/meshes/fandisk.obj"
        ));
        let none = SynthOptions::default();
        assert_eq!(none.preset()?, Preset::Procedural);
        let parts = SynthOptions {
            meshes: vec![mesh.clone()],
            mesh_scale: 0.02,
            objects: 3,
            width: 96,
            height: 64,
            seed: 9,
            no_noise: true,
            backdrop: "novel".into(),
            ..Default::default()
        };
        assert_eq!(parts.preset()?, Preset::Parts);
        let cfg = parts.config()?;
        assert_eq!(
            (cfg.width, cfg.height, cfg.objects, cfg.seed),
            (96, 64, 3, 9)
        );
        assert_eq!(cfg.backdrop, Backdrop::Novel);
        assert!(!cfg.render.image_noise && !cfg.render.scanner_noise);
        assert_eq!(cfg.models.len(), 1);
        assert_eq!(cfg.models[0].name, "fandisk");
        let bad = SynthOptions {
            preset: Some("shiny".into()),
            ..Default::default()
        };
        assert!(bad.preset().is_err() && bad.config().is_err());
        let missing = SynthOptions {
            meshes: vec![mesh.with_file_name("no such part.obj")],
            ..Default::default()
        };
        let e = missing
            .config()
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("no such part.obj"), "{e}");
        Ok(())
    }
}
