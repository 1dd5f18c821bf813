//! Triangle meshes from OBJ (tobj), PLY (ply-rs-bw) and STL (binary or ascii).

use std::path::Path;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::cloud::{Point, is_finite};
use crate::error::{CloudError, Result};

/// An indexed triangle mesh, metres (after [`MeshOptions::scale`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriMesh {
    /// Vertex positions.
    pub vertices: Vec<Point>,
    /// Triangles as indices into `vertices`.
    pub faces: Vec<[u32; 3]>,
}

impl TriMesh {
    /// The box `[-hx, hx] x [-hy, hy] x [-hz, hz]` (metres, centred at the origin) as 12
    /// outward-wound triangles: a procedural part, or a bin wall or gripper finger.
    pub fn cuboid(hx: f32, hy: f32, hz: f32) -> TriMesh {
        let vertices = (0..8)
            .map(|i| {
                Point::new(
                    if i & 1 == 0 { -hx } else { hx },
                    if i & 2 == 0 { -hy } else { hy },
                    if i & 4 == 0 { -hz } else { hz },
                )
            })
            .collect();
        let faces = vec![
            [0, 2, 1],
            [1, 2, 3],
            [4, 5, 6],
            [5, 7, 6],
            [0, 1, 4],
            [1, 5, 4],
            [2, 6, 3],
            [3, 6, 7],
            [0, 4, 2],
            [2, 4, 6],
            [1, 3, 5],
            [3, 7, 5],
        ];
        TriMesh { vertices, faces }
    }
}

/// How to read a mesh.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MeshOptions {
    /// Multiplies every coordinate (0.001 for a model in millimetres, as BOP's are).
    pub scale: f32,
}

impl Default for MeshOptions {
    fn default() -> Self {
        MeshOptions { scale: 1.0 }
    }
}

impl MeshOptions {
    /// Options for a file in millimetres.
    pub fn millimetres() -> Self {
        MeshOptions { scale: 0.001 }
    }
}

impl TriMesh {
    /// Checks indices and coordinates: every index names a vertex, every vertex is finite, and
    /// there is at least one face.
    pub fn validate(&self, path: &Path) -> Result<()> {
        let merr = |msg: String| CloudError::Mesh {
            path: path.into(),
            msg,
        };
        if self.faces.is_empty() {
            return Err(merr("has no faces".into()));
        }
        let nv = self.vertices.len();
        if let Some(i) = self.vertices.iter().position(|p| !is_finite(p)) {
            return Err(merr(format!("vertex {i} is not finite")));
        }
        for (fi, f) in self.faces.iter().enumerate() {
            if let Some(&bad) = f.iter().find(|&&i| i as usize >= nv) {
                return Err(merr(format!(
                    "face {fi} refers to vertex {bad}, but there are only {nv} vertices"
                )));
            }
        }
        Ok(())
    }

    /// Area of face `f`, m².
    pub fn face_area(&self, f: usize) -> f32 {
        let [a, b, c] = self.tri(f);
        0.5 * (b - a).cross(&(c - a)).norm()
    }

    /// Unit normal of face `f` (right-handed winding), or `None` for a degenerate face.
    pub fn face_normal(&self, f: usize) -> Option<Vector3<f32>> {
        let [a, b, c] = self.tri(f);
        let n = (b - a).cross(&(c - a));
        let l = n.norm();
        (l > 0.0 && l.is_finite()).then(|| n / l)
    }

    pub(crate) fn tri(&self, f: usize) -> [Point; 3] {
        let [i, j, k] = self.faces[f];
        [
            self.vertices[i as usize],
            self.vertices[j as usize],
            self.vertices[k as usize],
        ]
    }

    /// Axis-aligned bounds, or `None` for a mesh without vertices.
    pub fn bounds(&self) -> Option<(Point, Point)> {
        let first = *self.vertices.first()?;
        Some(
            self.vertices
                .iter()
                .fold((first, first), |(lo, hi), p| (lo.inf(p), hi.sup(p))),
        )
    }
}

/// Reads a mesh by extension (`.obj`, `.ply`, `.stl`), scales it and validates it.
pub fn read_mesh(path: impl AsRef<Path>, opts: &MeshOptions) -> Result<TriMesh> {
    let path = path.as_ref();
    check_scale(opts)?;
    mesh_format(path)?;
    let bytes = std::fs::read(path).map_err(|e| CloudError::io(path, e))?;
    parse_mesh(&bytes, path, opts)
}

/// [`read_mesh`] on bytes in memory: `path` names the format (by extension) and the errors.
/// An OBJ's `mtllib` is not followed (materials do not matter here).
pub fn parse_mesh(bytes: &[u8], path: &Path, opts: &MeshOptions) -> Result<TriMesh> {
    Ok(parse_mesh_with_colors(bytes, path, opts)?.0)
}

/// Per-vertex colours of a mesh, sRGB, one per vertex.
pub type VertexColors = Vec<[u8; 3]>;

/// [`read_mesh`] with the per-vertex colours when the file has them: a PLY's `red green blue`
/// (uchar) vertex properties, or an OBJ's `v x y z r g b` (0..1, rounded to 8 bits). STL has
/// none. An OBJ's texture image (`map_Kd`) is found by [`super::read_obj_texture`].
pub fn read_mesh_with_colors(
    path: impl AsRef<Path>,
    opts: &MeshOptions,
) -> Result<(TriMesh, Option<VertexColors>)> {
    let path = path.as_ref();
    check_scale(opts)?;
    mesh_format(path)?;
    let bytes = std::fs::read(path).map_err(|e| CloudError::io(path, e))?;
    parse_mesh_with_colors(&bytes, path, opts)
}

/// [`read_mesh_with_colors`] on bytes in memory (see [`parse_mesh`]).
pub fn parse_mesh_with_colors(
    bytes: &[u8],
    path: &Path,
    opts: &MeshOptions,
) -> Result<(TriMesh, Option<VertexColors>)> {
    check_scale(opts)?;
    let (mut mesh, colors) = match mesh_format(path)? {
        "obj" => parse_obj(bytes, path)?,
        "ply" => ply_mesh(bytes, path)?,
        _ => (parse_stl(bytes, path)?, None),
    };
    if opts.scale != 1.0 {
        for v in &mut mesh.vertices {
            v.coords *= opts.scale;
        }
    }
    mesh.validate(path)?;
    if let Some(c) = &colors
        && c.len() != mesh.vertices.len()
    {
        return Err(CloudError::Mesh {
            path: path.into(),
            msg: format!(
                "{} vertex colours for {} vertices",
                c.len(),
                mesh.vertices.len()
            ),
        });
    }
    Ok((mesh, colors))
}

pub(super) fn check_scale(opts: &MeshOptions) -> Result<()> {
    if !(opts.scale.is_finite() && opts.scale > 0.0) {
        return Err(CloudError::param(
            "scale",
            opts.scale,
            "must be a positive finite number",
        ));
    }
    Ok(())
}

/// `obj`, `ply` or `stl`, from the extension.
pub(super) fn mesh_format(path: &Path) -> Result<&'static str> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    match ext.as_str() {
        "obj" => Ok("obj"),
        "ply" => Ok("ply"),
        "stl" => Ok("stl"),
        _ => Err(CloudError::UnsupportedFormat {
            path: path.into(),
            what: "mesh",
            expected: ".obj, .ply or .stl",
        }),
    }
}

fn parse_obj(bytes: &[u8], path: &Path) -> Result<(TriMesh, Option<VertexColors>)> {
    let lo = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ignore_points: true,
        ignore_lines: true,
    };
    // Only positions and faces are kept. Texture coordinates and normals are dropped before
    // tobj sees them: tobj 4.0.5 multiplies a face's vt and vn indices unchecked, and an
    // absurd index overflowed there (found by the `obj` fuzz target, twice: the second time
    // behind a vertical tab, which tobj counts as whitespace).
    let kept: Vec<u8> = bytes
        .split_inclusive(|&b| b == b'\n')
        .filter(|line| {
            // The first word as tobj splits it (Unicode whitespace, vertical tab included).
            let first = std::str::from_utf8(line)
                .ok()
                .and_then(|l| l.split_whitespace().next());
            !matches!(first, Some("vt" | "vn" | "vp"))
        })
        .flatten()
        .copied()
        .collect();
    let mut reader = std::io::Cursor::new(kept);
    // Materials are not read: a missing or unreadable .mtl is no reason to refuse the shape.
    let (models, _) =
        tobj::load_obj_buf(&mut reader, &lo, |_| Err(tobj::LoadError::OpenFileFailed)).map_err(
            |e| CloudError::Mesh {
                path: path.into(),
                msg: format!("OBJ: {e}"),
            },
        )?;
    let mut mesh = TriMesh::default();
    // Colours only when every model of the file has one per vertex.
    let mut colors: Option<VertexColors> = Some(Vec::new());
    for m in models {
        let base = mesh.vertices.len() as u64;
        let pos = &m.mesh.positions;
        let vc = &m.mesh.vertex_color;
        match &mut colors {
            Some(c) if !vc.is_empty() && vc.len() == pos.len() => c.extend(
                vc.chunks_exact(3)
                    .map(|v| [0, 1, 2].map(|k| (v[k].clamp(0.0, 1.0) * 255.0).round() as u8)),
            ),
            _ => colors = None,
        }
        mesh.vertices
            .extend(pos.chunks_exact(3).map(|c| Point::new(c[0], c[1], c[2])));
        for t in m.mesh.indices.chunks_exact(3) {
            let f = [t[0] as u64 + base, t[1] as u64 + base, t[2] as u64 + base];
            let f: [u32; 3] = [0, 1, 2].map(|k| u32::try_from(f[k]).unwrap_or(u32::MAX));
            mesh.faces.push(f);
        }
    }
    let colors = colors.filter(|c| !c.is_empty());
    Ok((mesh, colors))
}

fn ply_mesh(bytes: &[u8], path: &Path) -> Result<(TriMesh, Option<VertexColors>)> {
    let c = super::ply::ply_contents(bytes, path)?;
    let colors = c.cloud.colors;
    let mut mesh = TriMesh {
        vertices: c.cloud.points,
        faces: Vec::with_capacity(c.faces.len()),
    };
    let nv = mesh.vertices.len();
    for (fi, poly) in c.faces.iter().enumerate() {
        if poly.len() < 3 {
            return Err(CloudError::Mesh {
                path: path.into(),
                msg: format!(
                    "face {fi} has {} vertices; a face needs at least 3",
                    poly.len()
                ),
            });
        }
        let conv = |i: i64| -> Result<u32> {
            u32::try_from(i)
                .ok()
                .filter(|&u| (u as usize) < nv)
                .ok_or_else(|| CloudError::Mesh {
                    path: path.into(),
                    msg: format!(
                        "face {fi} refers to vertex {i}, but there are only {nv} vertices"
                    ),
                })
        };
        for k in 1..poly.len() - 1 {
            mesh.faces
                .push([conv(poly[0])?, conv(poly[k])?, conv(poly[k + 1])?]);
        }
    }
    Ok((mesh, colors))
}

/// Parses STL bytes (binary or ascii). Vertices are not merged: each triangle has its own three.
pub fn parse_stl(bytes: &[u8], path: &Path) -> Result<TriMesh> {
    let merr = |msg: String| CloudError::Mesh {
        path: path.into(),
        msg,
    };
    let is_binary = bytes.len() >= 84 && {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as u64;
        84 + 50 * n == bytes.len() as u64
    };
    let looks_ascii = bytes.trim_ascii_start().starts_with(b"solid") && !is_binary;
    let mut mesh = TriMesh::default();
    if looks_ascii {
        let text =
            std::str::from_utf8(bytes).map_err(|_| merr("ascii STL is not valid text".into()))?;
        let mut cur: Vec<Point> = Vec::with_capacity(3);
        for (li, line) in text.lines().enumerate() {
            let mut t = line.split_whitespace();
            match t.next() {
                Some("vertex") => {
                    let v: Vec<f32> = t
                        .map(|s| s.parse::<f32>())
                        .collect::<std::result::Result<_, _>>()
                        .map_err(|_| {
                            CloudError::format(path, Some(li + 1), "bad vertex coordinates")
                        })?;
                    if v.len() != 3 {
                        return Err(CloudError::format(
                            path,
                            Some(li + 1),
                            "a vertex needs 3 coordinates",
                        ));
                    }
                    cur.push(Point::new(v[0], v[1], v[2]));
                }
                Some("endfacet") => {
                    if cur.len() != 3 {
                        return Err(CloudError::format(
                            path,
                            Some(li + 1),
                            format!("facet has {} vertices, expected 3", cur.len()),
                        ));
                    }
                    let b = mesh.vertices.len() as u32;
                    mesh.vertices.append(&mut cur);
                    mesh.faces.push([b, b + 1, b + 2]);
                }
                _ => {}
            }
        }
    } else {
        if bytes.len() < 84 {
            return Err(merr(format!(
                "binary STL is truncated: {} bytes, a header needs 84",
                bytes.len()
            )));
        }
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        let need = 84usize.saturating_add(n.saturating_mul(50));
        if bytes.len() < need {
            return Err(merr(format!(
                "binary STL is truncated: {n} triangles need {need} bytes, the file has {}",
                bytes.len()
            )));
        }
        let f = |o: usize| f32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
        for t in 0..n {
            let o = 84 + 50 * t + 12;
            let b = mesh.vertices.len() as u32;
            for k in 0..3 {
                let q = o + 12 * k;
                mesh.vertices.push(Point::new(f(q), f(q + 4), f(q + 8)));
            }
            mesh.faces.push([b, b + 1, b + 2]);
        }
    }
    Ok(mesh)
}

/// Writes a binary STL (for tests and tools).
pub fn encode_stl_binary(mesh: &TriMesh) -> Vec<u8> {
    let mut out = vec![0u8; 80];
    out.extend_from_slice(&(mesh.faces.len() as u32).to_le_bytes());
    for f in 0..mesh.faces.len() {
        let n = mesh.face_normal(f).unwrap_or_else(Vector3::zeros);
        for v in [n.x, n.y, n.z] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for p in mesh.tri(f) {
            for v in [p.x, p.y, p.z] {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out.extend_from_slice(&[0, 0]);
    }
    out
}
