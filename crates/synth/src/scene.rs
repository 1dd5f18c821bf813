//! What is rendered: a pinhole camera, instances of models with materials and textures, a
//! point light that is also the structured-light projector, and an environment that specular
//! surfaces reflect.

use std::sync::Arc;

use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{Result, SynthError};
use crate::model::Model;
use crate::rng::{fbm, hash_unit, key};

/// The rendering camera: a pinhole in OpenCV's frame (x right, y down, z forward; the camera at
/// the origin), the same type the cell and the pipeline use.
pub use binpick_cloud::camera::CameraIntrinsics as Camera;

/// Checks a rendering camera: valid intrinsics, 8..=16384 pixels each way.
pub fn check_camera(cam: &Camera) -> Result<()> {
    cam.validate()?;
    if cam.width < 8 || cam.height < 8 || cam.width > 16384 || cam.height > 16384 {
        return Err(SynthError::param(
            "camera",
            format!(
                "{} x {} pixels; use 8..=16384 in each direction",
                cam.width, cam.height
            ),
        ));
    }
    Ok(())
}

/// The kind of surface, recorded in the ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MaterialKind {
    /// Opaque, mostly diffuse plastic.
    Plastic,
    /// Opaque, mostly specular (metal-like): strong, polarized highlights.
    Metal,
    /// A transparent dielectric: the background seen through it, plus a weak reflection that is
    /// strongly polarized.
    Transparent,
    /// Matte paper (a print-out spoof, or a background).
    Paper,
}

/// Surface parameters. Radiances are relative (1 = the light's full diffuse response).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    /// The kind.
    pub kind: MaterialKind,
    /// Diffuse albedo (times the texture).
    pub albedo: f32,
    /// Strength of the light's specular highlight.
    pub ks: f32,
    /// Blinn-Phong exponent of the highlight.
    pub shininess: f32,
    /// Strength of the environment's reflection (times Fresnel reflectance over its value at
    /// normal incidence).
    pub env: f32,
    /// Refractive index (polarization and Fresnel).
    pub ior: f32,
}

impl Material {
    /// Plastic of this albedo.
    pub fn plastic(albedo: f32) -> Material {
        Material {
            kind: MaterialKind::Plastic,
            albedo,
            ks: 0.15,
            shininess: 40.0,
            env: 0.15,
            ior: 1.5,
        }
    }

    /// A metal-like part: dark diffuse, strong highlights.
    pub fn metal(albedo: f32) -> Material {
        Material {
            kind: MaterialKind::Metal,
            albedo: albedo * 0.4,
            ks: 0.8,
            shininess: 60.0,
            env: 1.2,
            ior: 1.5,
        }
    }

    /// Glass-like.
    pub fn transparent() -> Material {
        Material {
            kind: MaterialKind::Transparent,
            albedo: 0.0,
            ks: 2.0,
            shininess: 300.0,
            env: 1.0,
            ior: 1.5,
        }
    }

    /// Matte paper.
    pub fn paper(albedo: f32) -> Material {
        Material {
            kind: MaterialKind::Paper,
            albedo,
            ks: 0.02,
            shininess: 10.0,
            env: 0.03,
            ior: 1.5,
        }
    }

    /// Whether the scanner and the light see it as a surface.
    pub fn is_opaque(&self) -> bool {
        self.kind != MaterialKind::Transparent
    }
}

/// A grey-level image mapped onto a model's local x-y plane (`[-hx, hx] x [-hy, hy]`).
#[derive(Debug, Clone, PartialEq)]
pub struct Sprite {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Values in `[0, 1]`, row-major.
    pub data: Vec<f32>,
    /// Half extents of the plane it covers.
    pub half: [f32; 2],
}

/// A surface's albedo pattern.
#[derive(Debug, Clone, PartialEq)]
pub enum Texture {
    /// Uniform.
    Plain,
    /// Fractal noise in the model frame: `1 + amp (noise - 0.5)`, features `1/freq` m.
    Noise {
        /// Relative amplitude.
        amp: f32,
        /// Spatial frequency, 1/m.
        freq: f32,
        /// Seed.
        seed: u64,
    },
    /// A checkerboard in the model's x-y plane: `a` and `b` times the albedo.
    Checker {
        /// Square size, m.
        size: f32,
        /// Factor on even squares.
        a: f32,
        /// Factor on odd squares.
        b: f32,
    },
    /// Stripes across model x.
    Stripes {
        /// Period, m.
        period: f32,
        /// Factor on the first half.
        a: f32,
        /// Factor on the second half.
        b: f32,
    },
    /// A printed image (a spoof).
    Image(Arc<Sprite>),
    /// Blobs: fractal noise thresholded at its median, `a` inside and `b` outside, features
    /// `1/freq` m.
    Blobs {
        /// Spatial frequency, 1/m.
        freq: f32,
        /// Factor inside the blobs.
        a: f32,
        /// Factor outside.
        b: f32,
        /// Seed.
        seed: u64,
    },
    /// A marker board in the model's x-y plane, `[-hx, hx] x [-hy, hy]`: white, with a ring of
    /// square fiducials along its edge (black squares of side `cell`, a gap of a quarter
    /// `cell` between them and to the edge, each holding a random 4 x 4 pattern of white
    /// bits inside a black border one bit wide), and `inner` within the ring.
    Markers {
        /// The board's half extents, m.
        half: [f32; 2],
        /// A fiducial's side, m.
        cell: f32,
        /// Seed of the bit patterns.
        seed: u64,
        /// The board's print inside the ring.
        inner: Box<Texture>,
    },
}

/// The albedo factor of a marker board's black ink ([`Texture::Markers`]).
pub const MARKER_INK: f32 = 0.04;

impl Texture {
    /// The factor at a model-frame point.
    pub fn factor(&self, p: &Vector3<f32>) -> f32 {
        match self {
            Texture::Plain => 1.0,
            Texture::Noise { amp, freq, seed } => {
                1.0 + amp * (fbm([p.x * freq, p.y * freq, p.z * freq], *seed) - 0.5) * 2.0
            }
            Texture::Checker { size, a, b } => {
                let i = (p.x / size).floor() as i64 + (p.y / size).floor() as i64;
                if i.rem_euclid(2) == 0 { *a } else { *b }
            }
            Texture::Stripes { period, a, b } => {
                if (p.x / period).rem_euclid(1.0) < 0.5 {
                    *a
                } else {
                    *b
                }
            }
            Texture::Blobs { freq, a, b, seed } => {
                if fbm([p.x * freq, p.y * freq, p.z * freq], *seed) < 0.5 {
                    *a
                } else {
                    *b
                }
            }
            Texture::Markers {
                half,
                cell,
                seed,
                inner,
            } => {
                let gap = 0.25 * cell;
                let pitch = cell + gap;
                // From the board's corner; cells counted from the corner, ring = first or last.
                let (u, v) = (p.x + half[0] - gap, p.y + half[1] - gap);
                let (ni, nj) = (
                    ((2.0 * half[0] - gap) / pitch).floor().max(1.0),
                    ((2.0 * half[1] - gap) / pitch).floor().max(1.0),
                );
                let (i, j) = ((u / pitch).floor(), (v / pitch).floor());
                let (fu, fv) = (u - i * pitch, v - j * pitch);
                let on_board = u >= 0.0 && v >= 0.0 && i < ni && j < nj;
                let ring = i == 0.0 || j == 0.0 || i == ni - 1.0 || j == nj - 1.0;
                if !(on_board && ring) {
                    let inside = i > 0.0 && j > 0.0 && i < ni - 1.0 && j < nj - 1.0;
                    return if inside { inner.factor(p) } else { 1.0 };
                }
                if fu >= *cell || fv >= *cell {
                    return 1.0;
                }
                // Six bits a side: the outer ring black, the 4 x 4 inside random.
                let (bx, by) = ((fu / cell * 6.0) as i64, (fv / cell * 6.0) as i64);
                if bx == 0 || by == 0 || bx >= 5 || by >= 5 {
                    return MARKER_INK;
                }
                let h = key(&[*seed, i as u64, j as u64, (bx * 8 + by) as u64]);
                if hash_unit(h) < 0.5 { MARKER_INK } else { 1.0 }
            }
            Texture::Image(s) => {
                let u = (p.x / s.half[0] * 0.5 + 0.5) * s.width as f32;
                let v = (0.5 - p.y / s.half[1] * 0.5) * s.height as f32;
                let (x, y) = (u.floor(), v.floor());
                if x < 0.0 || y < 0.0 || x >= s.width as f32 || y >= s.height as f32 {
                    return 1.0;
                }
                s.data[y as usize * s.width + x as usize]
            }
        }
    }
}

/// What an instance is, for the ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// An object to pick, with its id in `instances.png` (1-based).
    Object(u16),
    /// The bin.
    Bin,
    /// The table or floor under it.
    Table,
    /// A print-out spoof (background in the masks).
    Spoof,
    /// Something else among the parts (background in the masks and the ground truth).
    Distractor,
}

/// One placed model.
#[derive(Debug, Clone)]
pub struct Instance {
    /// The model.
    pub model: Arc<Model>,
    /// Model to camera.
    pub pose: Isometry3<f64>,
    /// Its surface.
    pub material: Material,
    /// Its albedo pattern.
    pub texture: Texture,
    /// Colour of the albedo in `rgb.png`, times the model's vertex colours (linear RGB;
    /// `[1, 1, 1]` keeps them). A tint of luminance 1 leaves the grey images as they were.
    pub tint: [f32; 3],
    /// What it is.
    pub role: Role,
}

/// What specular surfaces reflect: a ceiling of bright panels above a dim room.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Environment {
    /// Radiance between panels.
    pub base: f32,
    /// Radiance of a panel.
    pub panel: f32,
    /// Panel spacing, in tangent units of the direction (about 0.6).
    pub period: f32,
    /// Grid offset.
    pub offset: [f32; 2],
}

impl Environment {
    /// The radiance arriving from direction `d` (camera frame, unit; the camera looks along +z,
    /// the ceiling is towards -z).
    pub fn radiance(&self, d: &Vector3<f32>) -> f32 {
        if d.z > -0.05 {
            return self.base * 0.5;
        }
        let (a, b) = (d.x / -d.z + self.offset[0], d.y / -d.z + self.offset[1]);
        let fa = (a / self.period).rem_euclid(1.0);
        let fb = (b / self.period).rem_euclid(1.0);
        if fa < 0.3 && fb < 0.45 {
            self.panel
        } else {
            self.base
        }
    }
}

impl Default for Environment {
    fn default() -> Self {
        Environment {
            base: 0.25,
            panel: 1.6,
            period: 0.6,
            offset: [0.1, 0.2],
        }
    }
}

/// Everything a frame is rendered from.
#[derive(Debug, Clone)]
pub struct Scene {
    /// The camera.
    pub camera: Camera,
    /// Instances (objects, bin, table, spoofs).
    pub instances: Vec<Instance>,
    /// The point light and structured-light projector, camera frame, metres.
    pub light: Vector3<f64>,
    /// Light strength (diffuse radiance of a white surface facing it).
    pub light_power: f32,
    /// Ambient radiance factor.
    pub ambient: f32,
    /// The point light's colour in `rgb.png` (linear, luminance 1; `[1.0; 3]` is white). The
    /// grey images and the polarization channels see white light.
    pub light_color: [f32; 3],
    /// The reflected surroundings.
    pub env: Environment,
}
