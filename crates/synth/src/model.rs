//! Object models ready to render and to drop: a mesh in metres (model frame), its triangle BVH
//! and shading normals, plus the procedural parts (balls, cups, boxes).

use std::sync::Arc;

use binpick_cloud::Point;
use binpick_cloud::io::mesh::TriMesh;
use nalgebra::Vector3;

use crate::bvh::{Bvh, Hit, Ray};
use crate::error::{Result, SynthError};

/// Corners whose face normal is further than this from the smoothed vertex normal are shaded
/// flat (a CAD part's sharp edges stay sharp).
const CREASE_COS: f32 = 0.866; // 30 degrees

/// How the physics engine sees a model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Collider {
    /// A ball of this radius at the origin.
    Ball(f32),
    /// A box of these half extents at the origin.
    Cuboid([f32; 3]),
    /// The convex hull of the vertices.
    Hull,
}

/// A model that can be rendered and dropped.
#[derive(Debug, Clone)]
pub struct Model {
    /// Its name (the COCO category and the cell's model key).
    pub name: String,
    /// The mesh, metres, in the model frame the ground-truth poses refer to.
    pub mesh: TriMesh,
    /// Its collider.
    pub collider: Collider,
    /// The largest distance between two vertices (approximated by the bounding box diagonal).
    pub diameter: f32,
    pub(crate) bvh: Bvh,
    pub(crate) corner_normals: Vec<[Vector3<f32>; 3]>,
    /// An analytic sphere of this radius at the origin (exact normals).
    pub(crate) sphere: Option<f32>,
    /// Linear RGB albedo factors per vertex (`0..1`, decoded from the file's sRGB), when the
    /// mesh has colours: interpolated across each triangle in `rgb.png`, their luminance in
    /// the grey images.
    pub colors: Option<Vec<[f32; 3]>>,
    /// A texture image (an OBJ's `map_Kd`), when the mesh has one: it replaces the vertex
    /// colours on the faces it covers.
    pub texture: Option<Arc<TextureMap>>,
}

/// A texture image in linear RGB and where each face samples it ([`Model::with_texture`]).
#[derive(Debug, Clone, PartialEq)]
pub struct TextureMap {
    width: usize,
    height: usize,
    /// Linear RGB, row-major, top row first.
    texels: Vec<[f32; 3]>,
    face_uvs: Vec<Option<[[f32; 2]; 3]>>,
}

impl TextureMap {
    /// Bilinear sample at `(u, v)` (OBJ's convention: v up), wrapping at the edges.
    fn sample(&self, u: f32, v: f32) -> [f32; 3] {
        let (w, h) = (self.width, self.height);
        let x = u.rem_euclid(1.0) * w as f32 - 0.5;
        let y = (1.0 - v.rem_euclid(1.0)) * h as f32 - 0.5;
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let at = |xi: f32, yi: f32| {
            let xi = (xi as i64).rem_euclid(w as i64) as usize;
            let yi = (yi as i64).rem_euclid(h as i64) as usize;
            self.texels[yi * w + xi]
        };
        let (a, b, c, d) = (
            at(x0, y0),
            at(x0 + 1.0, y0),
            at(x0, y0 + 1.0),
            at(x0 + 1.0, y0 + 1.0),
        );
        [0, 1, 2].map(|k| {
            (a[k] * (1.0 - fx) + b[k] * fx) * (1.0 - fy) + (c[k] * (1.0 - fx) + d[k] * fx) * fy
        })
    }
}

/// sRGB (8 bits) to linear, as the camera's inverse gamma.
fn srgb_to_linear(c: u8) -> f32 {
    let v = c as f32 / 255.0;
    if v <= 0.04045 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

/// Rec. 709 luminance of linear RGB (the grey renderer's albedo factor of a colour).
pub fn luminance(c: [f32; 3]) -> f32 {
    0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
}

impl Model {
    /// A model from a mesh (already in metres). Faces must not be empty and vertices finite.
    pub fn from_mesh(name: &str, mesh: TriMesh) -> Result<Model> {
        Self::build(name, mesh, Collider::Hull, None)
    }

    /// A model from a mesh file (OBJ, PLY, STL) scaled by `scale` (0.001 for millimetres),
    /// named after the file's stem with every character other than ASCII letters, digits, `-`
    /// and `_` replaced by `_` (the COCO category and the cell's model key).
    pub fn from_mesh_file(path: &std::path::Path, scale: f32) -> Result<Model> {
        // One read of the file: the mesh, its vertex colours and an OBJ's texture.
        let (mesh, colors, texture) =
            binpick_cloud::io::read_mesh_textured(path, &binpick_cloud::io::MeshOptions { scale })?;
        let name: String = path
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
        let model = Self::from_mesh(&name, mesh)
            .and_then(|m| match &colors {
                Some(c) => m.with_vertex_colors(c),
                None => Ok(m),
            })
            .and_then(|m| match texture {
                Some(t) => {
                    let image = binpick_image::image::read_rgb(&t.image)?;
                    m.with_texture(&image, t.face_uvs)
                }
                None => Ok(m),
            });
        model.map_err(|e| match e {
            SynthError::BadMesh { msg, .. } => SynthError::BadMesh {
                name: path.display().to_string(),
                msg,
            },
            e => e,
        })
    }

    /// The model with these per-vertex colours (sRGB, one per vertex).
    pub fn with_vertex_colors(mut self, colors: &[[u8; 3]]) -> Result<Model> {
        if colors.len() != self.mesh.vertices.len() {
            return Err(SynthError::BadMesh {
                name: self.name.clone(),
                msg: format!(
                    "{} vertex colours for {} vertices",
                    colors.len(),
                    self.mesh.vertices.len()
                ),
            });
        }
        self.colors = Some(colors.iter().map(|c| c.map(srgb_to_linear)).collect());
        Ok(self)
    }

    /// The model with a texture image (sRGB 0..255 planes, as `binpick_image` decodes them)
    /// and each face's corner `(u, v)`, `None` where a face has none (it keeps its vertex
    /// colour, or white).
    pub fn with_texture(
        mut self,
        image: &binpick_image::image::Rgb,
        face_uvs: Vec<Option<[[f32; 2]; 3]>>,
    ) -> Result<Model> {
        let (w, h) = (image.width(), image.height());
        if face_uvs.len() != self.mesh.faces.len() || w == 0 || h == 0 {
            return Err(SynthError::BadMesh {
                name: self.name.clone(),
                msg: format!(
                    "texture coordinates for {} faces of {}, on a {w} x {h} image",
                    face_uvs.len(),
                    self.mesh.faces.len()
                ),
            });
        }
        if face_uvs
            .iter()
            .flatten()
            .flatten()
            .flatten()
            .any(|c| !c.is_finite())
        {
            return Err(SynthError::BadMesh {
                name: self.name.clone(),
                msg: "a texture coordinate is not finite".into(),
            });
        }
        let [r, g, b] = image.planes();
        let lin = |v: f32| srgb_to_linear(v.round().clamp(0.0, 255.0) as u8);
        let texels = (0..w * h)
            .map(|i| [lin(r.data[i]), lin(g.data[i]), lin(b.data[i])])
            .collect();
        self.texture = Some(Arc::new(TextureMap {
            width: w,
            height: h,
            texels,
            face_uvs,
        }));
        Ok(self)
    }

    /// The albedo colour at a hit: the texture's where the face has texture coordinates, else
    /// the interpolated vertex colours, else white.
    pub(crate) fn color_at(&self, hit: &Hit) -> [f32; 3] {
        let (w0, w1, w2) = (1.0 - hit.u - hit.v, hit.u, hit.v);
        if let Some(t) = &self.texture
            && let Some(Some([a, b, d])) = t.face_uvs.get(hit.tri as usize)
        {
            let u = a[0] * w0 + b[0] * w1 + d[0] * w2;
            let v = a[1] * w0 + b[1] * w1 + d[1] * w2;
            return t.sample(u, v);
        }
        let Some(c) = &self.colors else {
            return [1.0; 3];
        };
        let f = self.mesh.faces[hit.tri as usize];
        let [a, b, d] = f.map(|i| c[i as usize]);
        [0, 1, 2].map(|k| (a[k] * w0 + b[k] * w1 + d[k] * w2).clamp(0.0, 1.0))
    }

    /// A ball of radius `r` (metres), as a subdivided icosahedron rendered with exact normals.
    pub fn ball(name: &str, r: f32) -> Result<Model> {
        Self::build(name, icosphere(r, 3), Collider::Ball(r), Some(r))
    }

    /// An open cup: outer radius `r`, height `h`, wall and bottom thickness `wall` (metres),
    /// standing on `z = 0`.
    pub fn cup(name: &str, r: f32, h: f32, wall: f32) -> Result<Model> {
        if !(wall > 0.0 && wall < r && wall < h) {
            return Err(SynthError::param(
                "cup",
                format!("wall {wall} must be positive and thinner than radius {r} and height {h}"),
            ));
        }
        let profile = [
            (0.0, 0.0),
            (r, 0.0),
            (r, h),
            (r - wall, h),
            (r - wall, wall),
            (0.0, wall),
        ];
        Self::build(name, lathe(&profile, 40), Collider::Hull, None)
    }

    /// A box of half extents `h` (metres).
    pub fn cuboid(name: &str, h: [f32; 3]) -> Result<Model> {
        Self::build(
            name,
            TriMesh::cuboid(h[0], h[1], h[2]),
            Collider::Cuboid(h),
            None,
        )
    }

    fn build(name: &str, mesh: TriMesh, collider: Collider, sphere: Option<f32>) -> Result<Model> {
        let bad = |msg: String| SynthError::BadMesh {
            name: name.to_string(),
            msg,
        };
        if mesh.faces.is_empty() {
            return Err(bad("has no triangles".into()));
        }
        if mesh
            .vertices
            .iter()
            .any(|p| !p.coords.iter().all(|v| v.is_finite()))
        {
            return Err(bad("has non-finite vertices".into()));
        }
        let nv = mesh.vertices.len();
        if let Some(f) = mesh
            .faces
            .iter()
            .find(|f| f.iter().any(|&i| i as usize >= nv))
        {
            return Err(bad(format!("face {f:?} indexes past the {nv} vertices")));
        }
        let (lo, hi) = mesh
            .bounds()
            .ok_or_else(|| bad("has no finite vertices".into()))?;
        let diameter = (hi - lo).norm();
        if diameter.is_nan() || diameter <= 1e-3 {
            return Err(bad(format!(
                "is {diameter:.2e} m across: too small (is it in millimetres? scale it)"
            )));
        }
        let corners: Vec<[Vector3<f32>; 3]> = mesh
            .faces
            .iter()
            .map(|f| f.map(|i| mesh.vertices[i as usize].coords))
            .collect();
        let face_n: Vec<Vector3<f32>> = corners
            .iter()
            .map(|c| (c[1] - c[0]).cross(&(c[2] - c[0])))
            .collect();
        let mut vn = vec![Vector3::zeros(); nv];
        for (f, n) in mesh.faces.iter().zip(&face_n) {
            for &i in f {
                vn[i as usize] += n; // area-weighted
            }
        }
        let corner_normals = mesh
            .faces
            .iter()
            .zip(&face_n)
            .map(|(f, n)| {
                let fnrm = n.try_normalize(0.0).unwrap_or_else(Vector3::z);
                f.map(|i| match vn[i as usize].try_normalize(0.0) {
                    Some(v) if v.dot(&fnrm) > CREASE_COS => v,
                    _ => fnrm,
                })
            })
            .collect();
        Ok(Model {
            name: name.to_string(),
            bvh: Bvh::build(&corners),
            mesh,
            collider,
            diameter,
            corner_normals,
            sphere,
            colors: None,
            texture: None,
        })
    }

    /// The nearest hit of a ray given in the model frame.
    pub(crate) fn intersect(&self, ray: &Ray, t_max: f32) -> Option<Hit> {
        self.bvh.intersect(ray, t_max)
    }

    /// Whether a model-frame ray hits the model before `t_max`.
    pub(crate) fn occluded(&self, ray: &Ray, t_max: f32) -> bool {
        self.bvh.occluded(ray, t_max)
    }

    /// The shading normal at a hit (model frame, unit, not yet turned to face the ray).
    pub(crate) fn normal_at(&self, hit: &Hit, p: &Vector3<f32>) -> Vector3<f32> {
        if let (Some(_), Some(n)) = (self.sphere, p.try_normalize(0.0)) {
            return n;
        }
        let c = &self.corner_normals[hit.tri as usize];
        let n = c[0] * (1.0 - hit.u - hit.v) + c[1] * hit.u + c[2] * hit.v;
        n.try_normalize(0.0).unwrap_or(c[0])
    }

    /// The geometric (face) normal of a triangle, model frame, unit.
    pub(crate) fn face_normal(&self, tri: u32) -> Vector3<f32> {
        let f = self.mesh.faces[tri as usize];
        let v = |k: usize| self.mesh.vertices[f[k] as usize].coords;
        (v(1) - v(0))
            .cross(&(v(2) - v(0)))
            .try_normalize(0.0)
            .unwrap_or_else(Vector3::z)
    }
}

/// Makes a closed mesh's triangles wind outwards (positive signed volume).
fn orient_outward(mut m: TriMesh) -> TriMesh {
    let vol: f32 = m
        .faces
        .iter()
        .map(|f| {
            let v = |k: usize| m.vertices[f[k] as usize].coords;
            v(0).dot(&v(1).cross(&v(2)))
        })
        .sum();
    if vol < 0.0 {
        for f in &mut m.faces {
            f.swap(1, 2);
        }
    }
    m
}

/// A subdivided icosahedron of radius `r`.
pub fn icosphere(r: f32, levels: usize) -> TriMesh {
    let t = (1.0 + 5f32.sqrt()) / 2.0;
    let mut v: Vec<Vector3<f32>> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|a| Vector3::from(*a).normalize())
    .collect();
    let mut f: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..levels {
        let mut mid = std::collections::HashMap::new();
        let mut nf = Vec::with_capacity(f.len() * 4);
        let mut midpoint = |a: u32, b: u32, v: &mut Vec<Vector3<f32>>| -> u32 {
            let k = (a.min(b), a.max(b));
            *mid.entry(k).or_insert_with(|| {
                v.push(((v[a as usize] + v[b as usize]) * 0.5).normalize());
                (v.len() - 1) as u32
            })
        };
        for [a, b, c] in f {
            let ab = midpoint(a, b, &mut v);
            let bc = midpoint(b, c, &mut v);
            let ca = midpoint(c, a, &mut v);
            nf.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        f = nf;
    }
    orient_outward(TriMesh {
        vertices: v.iter().map(|p| Point::from(p * r)).collect(),
        faces: f,
    })
}

/// A closed surface of revolution about z from a profile of `(radius, z)` points that starts and
/// ends on the axis.
pub fn lathe(profile: &[(f32, f32)], segments: usize) -> TriMesh {
    let mut vertices = Vec::new();
    let mut ring_start = Vec::new();
    for &(r, z) in profile {
        ring_start.push(vertices.len() as u32);
        if r == 0.0 {
            vertices.push(Point::new(0.0, 0.0, z));
        } else {
            for s in 0..segments {
                let a = std::f32::consts::TAU * s as f32 / segments as f32;
                vertices.push(Point::new(r * a.cos(), r * a.sin(), z));
            }
        }
    }
    let idx = |ring: usize, s: usize| -> u32 {
        if profile[ring].0 == 0.0 {
            ring_start[ring]
        } else {
            ring_start[ring] + (s % segments) as u32
        }
    };
    let mut faces = Vec::new();
    for ring in 0..profile.len() - 1 {
        for s in 0..segments {
            let (a, b) = (idx(ring, s), idx(ring, s + 1));
            let (c, d) = (idx(ring + 1, s), idx(ring + 1, s + 1));
            if a != b {
                faces.push([a, b, d]);
            }
            if c != d {
                faces.push([a, d, c]);
            }
        }
    }
    faces.retain(|f| f[0] != f[1] && f[1] != f[2] && f[0] != f[2]);
    orient_outward(TriMesh { vertices, faces })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn signed_volume(m: &TriMesh) -> f32 {
        m.faces
            .iter()
            .map(|f| {
                let v = |k: usize| m.vertices[f[k] as usize].coords;
                v(0).dot(&v(1).cross(&v(2))) / 6.0
            })
            .sum()
    }

    #[test]
    fn procedural_volumes_match_their_formulas() {
        let s = icosphere(0.05, 3);
        let want = 4.0 / 3.0 * std::f32::consts::PI * 0.05f32.powi(3);
        assert!((signed_volume(&s) - want).abs() / want < 0.02);
        let c = Model::cup("cup", 0.04, 0.1, 0.004).map(|m| m.mesh);
        let c = c.map_err(|e| e.to_string());
        assert!(c.is_ok(), "{c:?}");
        if let Ok(c) = c {
            let pi = std::f32::consts::PI;
            // Outer cylinder minus the hollow, polygon-approximated (40 segments: ~0.4 % low).
            let want = pi * 0.04f32.powi(2) * 0.1 - pi * 0.036f32.powi(2) * 0.096;
            assert!((signed_volume(&c) - want).abs() / want < 0.02);
        }
    }

    #[test]
    fn tiny_or_empty_meshes_are_refused() {
        assert!(Model::from_mesh("e", TriMesh::default()).is_err());
        let e = Model::from_mesh("mm", TriMesh::cuboid(1e-4, 1e-4, 1e-4));
        assert!(matches!(e, Err(SynthError::BadMesh { .. })));
        assert!(Model::cup("c", 0.01, 0.05, 0.02).is_err());
    }
}
