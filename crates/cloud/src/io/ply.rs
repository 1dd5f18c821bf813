//! PLY reading and writing through `ply-rs-bw` (ascii, binary little and big endian).
//!
//! Vertex properties understood: `x y z` (any scalar type), `nx ny nz` (or `normal_x ...`),
//! `curvature`, `intensity` (or `scalar_intensity`), `red green blue` (uchar). Faces:
//! `vertex_indices` or `vertex_index` lists of any integer type; polygons are fanned into
//! triangles. An organized cloud is written with a `comment binpick organized W H` line, which
//! the reader turns back into width and height.

use std::path::Path;

use nalgebra::Vector3;
use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{
    DefaultElement, ElementDef, Encoding, Ply, PropertyAccess, PropertyAccessResult, PropertyDef,
    PropertyType, ScalarType,
};
use ply_rs_bw::writer::Writer;

use crate::cloud::{Point, PointCloud};
use crate::error::{CloudError, Result};

/// PLY encodings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlyEncoding {
    /// Text.
    Ascii,
    /// Binary, little endian.
    BinaryLittleEndian,
    /// Binary, big endian.
    BinaryBigEndian,
}

#[derive(Debug, Clone)]
struct Vertex {
    p: [f64; 3],
    n: [f64; 3],
    curvature: f64,
    intensity: f64,
    rgb: [u8; 3],
    seen: u32, // bit flags of which groups were set
}

const HAS_N: u32 = 1;
const HAS_C: u32 = 2;
const HAS_I: u32 = 4;
const HAS_RGB: u32 = 8;

impl Vertex {
    fn set(&mut self, name: &str, v: f64) -> PropertyAccessResult {
        match name {
            "x" => self.p[0] = v,
            "y" => self.p[1] = v,
            "z" => self.p[2] = v,
            "nx" | "normal_x" => (self.n[0], self.seen) = (v, self.seen | HAS_N),
            "ny" | "normal_y" => self.n[1] = v,
            "nz" | "normal_z" => self.n[2] = v,
            "curvature" => (self.curvature, self.seen) = (v, self.seen | HAS_C),
            "intensity" | "scalar_intensity" => {
                (self.intensity, self.seen) = (v, self.seen | HAS_I)
            }
            "red" | "r" => {
                (self.rgb[0], self.seen) = (v.clamp(0.0, 255.0) as u8, self.seen | HAS_RGB)
            }
            "green" | "g" => self.rgb[1] = v.clamp(0.0, 255.0) as u8,
            "blue" | "b" => self.rgb[2] = v.clamp(0.0, 255.0) as u8,
            _ => return PropertyAccessResult::Ignored,
        }
        PropertyAccessResult::Set
    }
    fn get(&self, name: &str) -> Option<f64> {
        Some(match name {
            "x" => self.p[0],
            "y" => self.p[1],
            "z" => self.p[2],
            "nx" => self.n[0],
            "ny" => self.n[1],
            "nz" => self.n[2],
            "curvature" => self.curvature,
            "intensity" => self.intensity,
            _ => return None,
        })
    }
}

impl PropertyAccess for Vertex {
    fn new() -> Self {
        Vertex {
            p: [f64::NAN; 3],
            n: [f64::NAN; 3],
            curvature: 0.0,
            intensity: 0.0,
            rgb: [0; 3],
            seen: 0,
        }
    }
    fn set_char(&mut self, k: &str, v: i8) -> PropertyAccessResult {
        self.set(k, v as f64)
    }
    fn set_uchar(&mut self, k: &str, v: u8) -> PropertyAccessResult {
        self.set(k, v as f64)
    }
    fn set_short(&mut self, k: &str, v: i16) -> PropertyAccessResult {
        self.set(k, v as f64)
    }
    fn set_ushort(&mut self, k: &str, v: u16) -> PropertyAccessResult {
        self.set(k, v as f64)
    }
    fn set_int(&mut self, k: &str, v: i32) -> PropertyAccessResult {
        self.set(k, v as f64)
    }
    fn set_uint(&mut self, k: &str, v: u32) -> PropertyAccessResult {
        self.set(k, v as f64)
    }
    fn set_float(&mut self, k: &str, v: f32) -> PropertyAccessResult {
        self.set(k, v as f64)
    }
    fn set_double(&mut self, k: &str, v: f64) -> PropertyAccessResult {
        self.set(k, v)
    }
    fn get_float(&self, k: &str) -> Option<f32> {
        self.get(k).map(|v| v as f32)
    }
    fn get_uchar(&self, k: &str) -> Option<u8> {
        match k {
            "red" => Some(self.rgb[0]),
            "green" => Some(self.rgb[1]),
            "blue" => Some(self.rgb[2]),
            _ => None,
        }
    }
}

#[derive(Debug, Default)]
struct Face {
    idx: Vec<i64>,
}

impl Face {
    fn set<T: Into<i64>>(&mut self, k: &str, v: Vec<T>) -> PropertyAccessResult {
        if k == "vertex_indices" || k == "vertex_index" {
            self.idx = v.into_iter().map(Into::into).collect();
            PropertyAccessResult::Set
        } else {
            PropertyAccessResult::Ignored
        }
    }
}

impl PropertyAccess for Face {
    fn new() -> Self {
        Face::default()
    }
    fn set_list_char(&mut self, k: &str, v: Vec<i8>) -> PropertyAccessResult {
        self.set(k, v)
    }
    fn set_list_uchar(&mut self, k: &str, v: Vec<u8>) -> PropertyAccessResult {
        self.set(k, v)
    }
    fn set_list_short(&mut self, k: &str, v: Vec<i16>) -> PropertyAccessResult {
        self.set(k, v)
    }
    fn set_list_ushort(&mut self, k: &str, v: Vec<u16>) -> PropertyAccessResult {
        self.set(k, v)
    }
    fn set_list_int(&mut self, k: &str, v: Vec<i32>) -> PropertyAccessResult {
        self.set(k, v)
    }
    fn set_list_uint(&mut self, k: &str, v: Vec<u32>) -> PropertyAccessResult {
        self.set(k, v)
    }
}

/// What a PLY file holds: vertices as a cloud, polygon faces (vertex indices, unvalidated), the
/// organized size if the file records one, and the vertex property names.
pub(crate) struct PlyContents {
    pub cloud: PointCloud,
    pub faces: Vec<Vec<i64>>,
    pub organized: Option<(usize, usize)>,
    pub fields: Vec<String>,
}

/// A PLY file's contents from its bytes; `path` names them in errors.
pub(crate) fn ply_contents(bytes: &[u8], path: &Path) -> Result<PlyContents> {
    let mut reader = Reader::new(std::io::Cursor::new(bytes));
    let ferr = |msg: String| CloudError::format(path, None, msg);
    let vp = Parser::<Vertex>::new();
    let header = vp
        .read_header(&mut reader)
        .map_err(|e| ferr(format!("bad PLY header: {e}")))?;
    let mut verts: Option<Vec<Vertex>> = None;
    let mut faces = Vec::new();
    let mut fields = Vec::new();
    if header.encoding == Encoding::Ascii {
        // ply-rs-bw writes NaN as `NaN` but cannot read it back: ascii bodies are parsed here.
        let mut rest = String::new();
        std::io::Read::read_to_string(reader.get_mut(), &mut rest)
            .map_err(|e| ferr(format!("ascii body: {e}")))?;
        let (v, f, fl) = parse_ascii_body(&rest, &header, path)?;
        (verts, faces, fields) = (Some(v), f, fl);
    }
    for (name, def) in header
        .elements
        .iter()
        .filter(|_| header.encoding != Encoding::Ascii)
    {
        match name.as_str() {
            "vertex" => {
                fields = def.properties.keys().cloned().collect();
                for k in ["x", "y", "z"] {
                    if !def.properties.contains_key(k) {
                        return Err(ferr(format!("vertex element has no `{k}` property")));
                    }
                }
                let v = vp
                    .read_payload_for_element(&mut reader, def, &header)
                    .map_err(|e| {
                        ferr(format!(
                            "vertex data: {e} (truncated or not matching the header?)"
                        ))
                    })?;
                verts = Some(v);
            }
            "face" => {
                let f = Parser::<Face>::new()
                    .read_payload_for_element(&mut reader, def, &header)
                    .map_err(|e| {
                        ferr(format!(
                            "face data: {e} (truncated or not matching the header?)"
                        ))
                    })?;
                faces = f.into_iter().map(|f| f.idx).collect();
            }
            _ => {
                Parser::<DefaultElement>::new()
                    .read_payload_for_element(&mut reader, def, &header)
                    .map_err(|e| ferr(format!("element `{name}`: {e}")))?;
            }
        }
    }
    let verts = verts.ok_or_else(|| ferr("no `vertex` element".into()))?;
    let seen = verts.iter().fold(u32::MAX, |a, v| a & v.seen);
    let seen = if verts.is_empty() { 0 } else { seen };
    let cloud = PointCloud {
        points: verts
            .iter()
            .map(|v| Point::new(v.p[0] as f32, v.p[1] as f32, v.p[2] as f32))
            .collect(),
        normals: (seen & HAS_N != 0).then(|| {
            verts
                .iter()
                .map(|v| Vector3::new(v.n[0] as f32, v.n[1] as f32, v.n[2] as f32))
                .collect()
        }),
        curvature: (seen & HAS_C != 0).then(|| verts.iter().map(|v| v.curvature as f32).collect()),
        intensity: (seen & HAS_I != 0).then(|| verts.iter().map(|v| v.intensity as f32).collect()),
        colors: (seen & HAS_RGB != 0).then(|| verts.iter().map(|v| v.rgb).collect()),
    };
    let organized = header.comments.iter().find_map(|c| {
        let t: Vec<&str> = c.split_whitespace().collect();
        match t.as_slice() {
            ["binpick", "organized", w, h] => Some((w.parse().ok()?, h.parse().ok()?)),
            _ => None,
        }
    });
    if let Some((w, h)) = organized
        && usize::checked_mul(w, h) != Some(cloud.len())
    {
        return Err(ferr(format!(
            "comment says organized {w}x{h} but the file has {} vertices",
            cloud.len()
        )));
    }
    Ok(PlyContents {
        cloud,
        faces,
        organized,
        fields,
    })
}

type AsciiBody = (Vec<Vertex>, Vec<Vec<i64>>, Vec<String>);

fn parse_ascii_body(text: &str, header: &ply_rs_bw::ply::Header, path: &Path) -> Result<AsciiBody> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (mut verts, mut faces, mut fields) = (None, Vec::new(), Vec::new());
    let header_lines = 0; // line numbers below count from the end of the header
    for (name, def) in header.elements.iter() {
        let is_vertex = name == "vertex";
        if is_vertex {
            fields = def.properties.keys().cloned().collect();
            for k in ["x", "y", "z"] {
                if !def.properties.contains_key(k) {
                    return Err(CloudError::format(
                        path,
                        None,
                        format!("vertex element has no `{k}` property"),
                    ));
                }
            }
        }
        let mut vs = Vec::with_capacity(if is_vertex { def.count.min(1 << 24) } else { 0 });
        for i in 0..def.count {
            let Some((li, line)) = lines.next() else {
                return Err(CloudError::format(
                    path,
                    None,
                    format!(
                        "ascii body is truncated: element `{name}` declares {} entries, only {i} present",
                        def.count
                    ),
                ));
            };
            let lineno = Some(header_lines + li + 1);
            let mut toks = line.split_whitespace();
            let mut next = |what: &str| -> Result<f64> {
                let t = toks.next().ok_or_else(|| {
                    CloudError::format(
                        path,
                        lineno,
                        format!(
                            "element `{name}` {i}: missing value for `{what}` (body line {})",
                            li + 1
                        ),
                    )
                })?;
                t.parse::<f64>().map_err(|_| {
                    CloudError::format(
                        path,
                        lineno,
                        format!(
                            "element `{name}` {i}: `{t}` is not a number (body line {})",
                            li + 1
                        ),
                    )
                })
            };
            let mut v = Vertex::new();
            for (pname, pdef) in def.properties.iter() {
                match pdef.data_type {
                    PropertyType::Scalar(_) => {
                        let x = next(pname)?;
                        if is_vertex {
                            v.set(pname, x);
                        }
                    }
                    PropertyType::List(_, _) => {
                        let n = next(pname)?;
                        if !(0.0..=1e6).contains(&n) || n.fract() != 0.0 {
                            return Err(CloudError::format(
                                path,
                                lineno,
                                format!("element `{name}` {i}: bad list length {n}"),
                            ));
                        }
                        let items: Vec<f64> = (0..n as usize)
                            .map(|_| next(pname))
                            .collect::<Result<_>>()?;
                        if name == "face" && (pname == "vertex_indices" || pname == "vertex_index")
                        {
                            if items.iter().any(|x| x.fract() != 0.0) {
                                return Err(CloudError::format(
                                    path,
                                    lineno,
                                    format!("face {i}: vertex indices must be integers"),
                                ));
                            }
                            faces.push(items.iter().map(|&x| x as i64).collect());
                        }
                    }
                }
            }
            if is_vertex {
                vs.push(v);
            }
        }
        if is_vertex {
            verts = Some(vs);
        }
    }
    let verts = verts.ok_or_else(|| CloudError::format(path, None, "no `vertex` element"))?;
    Ok((verts, faces, fields))
}

/// Writes a cloud as PLY. `organized` is recorded as a comment (see the module doc).
pub fn write_ply(
    path: impl AsRef<Path>,
    cloud: &PointCloud,
    encoding: PlyEncoding,
    organized: Option<(usize, usize)>,
) -> Result<()> {
    let path = path.as_ref();
    let bytes = encode_ply(cloud, encoding, organized)?;
    std::fs::write(path, bytes).map_err(|e| CloudError::io(path, e))
}

/// Encodes a cloud as PLY bytes (see [`write_ply`]).
pub fn encode_ply(
    cloud: &PointCloud,
    encoding: PlyEncoding,
    organized: Option<(usize, usize)>,
) -> Result<Vec<u8>> {
    cloud.validate()?;
    if let Some((w, h)) = organized
        && w.checked_mul(h) != Some(cloud.len())
    {
        return Err(CloudError::SizeMismatch {
            what: "organized grid (width*height)",
            expected: cloud.len(),
            got: w.saturating_mul(h),
        });
    }
    let mut ply = Ply::<Vertex>::new();
    ply.header.encoding = match encoding {
        PlyEncoding::Ascii => Encoding::Ascii,
        PlyEncoding::BinaryLittleEndian => Encoding::BinaryLittleEndian,
        PlyEncoding::BinaryBigEndian => Encoding::BinaryBigEndian,
    };
    if let Some((w, h)) = organized {
        ply.header
            .comments
            .push(format!("binpick organized {w} {h}"));
    }
    let mut el = ElementDef::new("vertex".to_string());
    let mut add = |n: &str, t: ScalarType| {
        el.properties.insert(
            n.to_string(),
            PropertyDef::new(n.to_string(), PropertyType::Scalar(t)),
        );
    };
    for n in ["x", "y", "z"] {
        add(n, ScalarType::Float);
    }
    if cloud.normals.is_some() {
        for n in ["nx", "ny", "nz"] {
            add(n, ScalarType::Float);
        }
    }
    if cloud.curvature.is_some() {
        add("curvature", ScalarType::Float);
    }
    if cloud.intensity.is_some() {
        add("intensity", ScalarType::Float);
    }
    if cloud.colors.is_some() {
        for n in ["red", "green", "blue"] {
            add(n, ScalarType::UChar);
        }
    }
    el.count = cloud.len();
    ply.header.elements.insert("vertex".to_string(), el);
    let verts: Vec<Vertex> = (0..cloud.len())
        .map(|i| {
            let p = cloud.points[i];
            let mut v = Vertex::new();
            v.p = [p.x as f64, p.y as f64, p.z as f64];
            if let Some(n) = &cloud.normals {
                v.n = [n[i].x as f64, n[i].y as f64, n[i].z as f64];
            }
            if let Some(c) = &cloud.curvature {
                v.curvature = c[i] as f64;
            }
            if let Some(c) = &cloud.intensity {
                v.intensity = c[i] as f64;
            }
            if let Some(c) = &cloud.colors {
                v.rgb = c[i];
            }
            v
        })
        .collect();
    ply.payload.insert("vertex".to_string(), verts);
    let mut out = Vec::new();
    Writer::new()
        .write_ply(&mut out, &mut ply)
        .map_err(|e| CloudError::format("<memory>", None, format!("PLY writer: {e}")))?;
    Ok(out)
}
