//! An OBJ's diffuse texture: the image its MTL names (`map_Kd`) and each face's texture
//! coordinates, aligned with the faces [`super::read_mesh`] returns. The image itself is not
//! decoded here (the cloud crate reads no images); `binpick-synth` samples it when it renders.

use std::path::{Path, PathBuf};

use super::mesh::{MeshOptions, TriMesh};
use crate::error::{CloudError, Result};

/// Where an OBJ's faces sample its texture image.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjTexture {
    /// The texture image, as the MTL's `map_Kd` names it, relative to the MTL's folder.
    pub image: PathBuf,
    /// Per face of the mesh, in [`TriMesh::faces`] order: its three corners' `(u, v)` (v up, as
    /// OBJ has it), or `None` for a face without texture coordinates or of another material.
    pub face_uvs: Vec<Option<[[f32; 2]; 3]>>,
}

/// The texture of the OBJ at `path`, whose mesh `mesh` is (as read with `opts`).
///
/// `Ok(None)` when the OBJ has no `mtllib`, the MTL file is missing or names no `map_Kd`, no
/// face has texture coordinates, or the faces do not line up with `mesh` (then the mesh is used
/// without a texture, as before). The first material with a `map_Kd` is the one used; faces of
/// other materials get `None`. An unreadable OBJ or MTL (not missing: an I/O error) is an error.
pub fn read_obj_texture(
    path: impl AsRef<Path>,
    opts: &MeshOptions,
    mesh: &TriMesh,
) -> Result<Option<ObjTexture>> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| CloudError::io(path, e))?;
    parse_obj_texture(&bytes, path, opts, mesh)
}

/// A mesh file read once: [`super::read_mesh_with_colors`]'s mesh and colours and, for an OBJ,
/// [`read_obj_texture`]'s texture.
pub fn read_mesh_textured(
    path: impl AsRef<Path>,
    opts: &MeshOptions,
) -> Result<(TriMesh, Option<super::VertexColors>, Option<ObjTexture>)> {
    let path = path.as_ref();
    super::mesh::check_scale(opts)?;
    let format = super::mesh::mesh_format(path)?;
    let bytes = std::fs::read(path).map_err(|e| CloudError::io(path, e))?;
    let (mesh, colors) = super::parse_mesh_with_colors(&bytes, path, opts)?;
    let texture = match format {
        "obj" => parse_obj_texture(&bytes, path, opts, &mesh)?,
        _ => None,
    };
    Ok((mesh, colors, texture))
}

/// [`read_obj_texture`] on the OBJ's bytes in memory; `path` locates its MTL.
pub fn parse_obj_texture(
    bytes: &[u8],
    path: &Path,
    opts: &MeshOptions,
    mesh: &TriMesh,
) -> Result<Option<ObjTexture>> {
    let text = String::from_utf8_lossy(bytes);
    let parsed = parse(&text);
    let Some(lib) = &parsed.mtllib else {
        return Ok(None);
    };
    let dir = path.parent().unwrap_or(Path::new("."));
    let mtl_path = dir.join(lib);
    let mtl = match std::fs::read(&mtl_path) {
        Ok(b) => String::from_utf8_lossy(&b).into_owned(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(CloudError::io(&mtl_path, e)),
    };
    let Some((material, image)) = first_texture(&mtl) else {
        return Ok(None);
    };
    let image = mtl_path.parent().unwrap_or(Path::new(".")).join(image);
    Ok(align(&parsed, &material, opts.scale, mesh).map(|face_uvs| ObjTexture { image, face_uvs }))
}

/// One triangle of the file: its corners' position and texture-coordinate indices (0-based,
/// resolved), and its material.
struct Tri {
    pos: [usize; 3],
    uv: Option<[usize; 3]>,
    material: Option<usize>,
}

#[derive(Default)]
struct Parsed {
    mtllib: Option<String>,
    positions: Vec<[f32; 3]>,
    uvs: Vec<[f32; 2]>,
    materials: Vec<String>,
    tris: Vec<Tri>,
    /// A face this parser could not resolve: the texture is then not used at all.
    broken: bool,
}

fn floats<const N: usize>(it: &mut std::str::SplitWhitespace<'_>) -> Option<[f32; N]> {
    let mut out = [0f32; N];
    for v in &mut out {
        *v = it.next()?.parse().ok()?;
    }
    Some(out)
}

/// A 1-based (or negative, relative) OBJ index resolved against `count` items.
fn resolve(s: &str, count: usize) -> Option<usize> {
    let i: i64 = s.parse().ok()?;
    let r = if i > 0 { i - 1 } else { count as i64 + i };
    (0..count as i64).contains(&r).then_some(r as usize)
}

fn parse(text: &str) -> Parsed {
    let mut p = Parsed::default();
    let mut material = None;
    for line in text.lines() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("mtllib") if p.mtllib.is_none() => {
                p.mtllib = line
                    .trim()
                    .strip_prefix("mtllib")
                    .map(|s| s.trim().to_string());
            }
            Some("v") => match floats::<3>(&mut it) {
                Some(v) => p.positions.push(v),
                None => p.broken = true,
            },
            Some("vt") => match floats::<2>(&mut it) {
                Some(v) => p.uvs.push(v),
                None => p.broken = true,
            },
            Some("usemtl") => {
                let name = it.next().unwrap_or("").to_string();
                material = Some(
                    p.materials
                        .iter()
                        .position(|m| *m == name)
                        .unwrap_or_else(|| {
                            p.materials.push(name);
                            p.materials.len() - 1
                        }),
                );
            }
            Some("f") => {
                let corners: Option<Vec<(usize, Option<usize>)>> = it
                    .map(|c| {
                        let mut parts = c.split('/');
                        let v = resolve(parts.next()?, p.positions.len())?;
                        let t = match parts.next() {
                            None | Some("") => None,
                            Some(t) => Some(resolve(t, p.uvs.len())?),
                        };
                        Some((v, t))
                    })
                    .collect();
                let Some(c) = corners.filter(|c| c.len() >= 3) else {
                    p.broken = true;
                    continue;
                };
                // A fan, as tobj triangulates.
                for k in 1..c.len() - 1 {
                    let idx = [0, k, k + 1];
                    let uv = idx.map(|i| c[i].1);
                    p.tris.push(Tri {
                        pos: idx.map(|i| c[i].0),
                        uv: match uv {
                            [Some(a), Some(b), Some(d)] => Some([a, b, d]),
                            _ => None,
                        },
                        material,
                    });
                }
            }
            _ => {}
        }
    }
    p
}

/// The first `newmtl` with a `map_Kd`: its name and the image (the line's last word; options
/// such as `-s 1 1 1` come before it).
fn first_texture(mtl: &str) -> Option<(String, String)> {
    let mut current: Option<String> = None;
    for line in mtl.lines() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("newmtl") => current = it.next().map(str::to_string),
            Some("map_Kd") => {
                if let (Some(m), Some(img)) = (&current, it.last()) {
                    return Some((m.clone(), img.to_string()));
                }
            }
            _ => {}
        }
    }
    None
}

/// Each face's corner coordinates, when the file's triangles are the mesh's, face for face and
/// position for position.
fn align(
    p: &Parsed,
    material: &str,
    scale: f32,
    mesh: &TriMesh,
) -> Option<Vec<Option<[[f32; 2]; 3]>>> {
    if p.broken || p.tris.len() != mesh.faces.len() || p.tris.iter().all(|t| t.uv.is_none()) {
        return None;
    }
    let textured = p.materials.iter().position(|m| m == material);
    let mut out = Vec::with_capacity(p.tris.len());
    for (t, f) in p.tris.iter().zip(&mesh.faces) {
        for (&pi, &vi) in t.pos.iter().zip(f) {
            let want = p.positions[pi].map(|c| c * scale);
            let have = mesh.vertices.get(vi as usize)?;
            if [have.x, have.y, have.z] != want {
                return None;
            }
        }
        out.push(match t.uv {
            Some(uv) if t.material == textured => Some(uv.map(|i| p.uvs[i])),
            _ => None,
        });
    }
    Some(out)
}
