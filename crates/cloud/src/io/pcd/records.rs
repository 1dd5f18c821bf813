//! Decoding PCD point records (binary, field-major after LZF, or ascii lines) into a cloud.

use std::path::Path;

use nalgebra::Vector3;

use super::{FieldSpec, Role};
use crate::cloud::{Point, PointCloud};
use crate::error::{CloudError, Result};

fn scalar(bytes: &[u8], kind: u8, size: usize) -> f64 {
    let mut b = [0u8; 8];
    b[..size].copy_from_slice(&bytes[..size]);
    match (kind, size) {
        (b'F', 4) => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        (b'F', _) => f64::from_le_bytes(b),
        (b'U', 1) => b[0] as f64,
        (b'U', 2) => u16::from_le_bytes([b[0], b[1]]) as f64,
        (b'U', 4) => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        (b'U', _) => u64::from_le_bytes(b) as f64,
        (_, 1) => b[0] as i8 as f64,
        (_, 2) => i16::from_le_bytes([b[0], b[1]]) as f64,
        (_, 4) => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        _ => i64::from_le_bytes(b) as f64,
    }
}

fn unpack_rgb(bytes: &[u8]) -> [u8; 3] {
    // 0x00RRGGBB little-endian: bytes are B, G, R, A.
    [bytes[2], bytes[1], bytes[0]]
}

struct Builder {
    cloud: PointCloud,
}

impl Builder {
    fn new(specs: &[FieldSpec], n: usize) -> Self {
        let has = |r: Role| specs.iter().any(|s| s.role == r);
        let mut cloud = PointCloud {
            points: Vec::with_capacity(n),
            ..Default::default()
        };
        if has(Role::Nx) && has(Role::Ny) && has(Role::Nz) {
            cloud.normals = Some(Vec::with_capacity(n));
        }
        if has(Role::Curvature) {
            cloud.curvature = Some(Vec::with_capacity(n));
        }
        if has(Role::Intensity) {
            cloud.intensity = Some(Vec::with_capacity(n));
        }
        if has(Role::Rgb) {
            cloud.colors = Some(Vec::with_capacity(n));
        }
        Builder { cloud }
    }
}

pub(super) fn decode_records(
    data: &[u8],
    specs: &[FieldSpec],
    n: usize,
    at: impl Fn(&FieldSpec, usize) -> usize,
) -> PointCloud {
    let mut b = Builder::new(specs, n);
    for i in 0..n {
        let (mut p, mut nrm) = ([f32::NAN; 3], [f32::NAN; 3]);
        for s in specs {
            let o = at(s, i);
            let v = &data[o..o + s.size];
            match s.role {
                Role::X => p[0] = scalar(v, s.kind, s.size) as f32,
                Role::Y => p[1] = scalar(v, s.kind, s.size) as f32,
                Role::Z => p[2] = scalar(v, s.kind, s.size) as f32,
                Role::Nx => nrm[0] = scalar(v, s.kind, s.size) as f32,
                Role::Ny => nrm[1] = scalar(v, s.kind, s.size) as f32,
                Role::Nz => nrm[2] = scalar(v, s.kind, s.size) as f32,
                Role::Curvature => {
                    if let Some(c) = b.cloud.curvature.as_mut() {
                        c.push(scalar(v, s.kind, s.size) as f32)
                    }
                }
                Role::Intensity => {
                    if let Some(c) = b.cloud.intensity.as_mut() {
                        c.push(scalar(v, s.kind, s.size) as f32)
                    }
                }
                Role::Rgb => {
                    if let Some(c) = b.cloud.colors.as_mut() {
                        c.push(unpack_rgb(v))
                    }
                }
                Role::Other => {}
            }
        }
        b.cloud.points.push(Point::new(p[0], p[1], p[2]));
        if let Some(ns) = b.cloud.normals.as_mut() {
            ns.push(Vector3::new(nrm[0], nrm[1], nrm[2]));
        }
    }
    b.cloud
}

pub(super) fn read_ascii(
    body: &[u8],
    specs: &[FieldSpec],
    n: usize,
    header_lines: usize,
    path: &Path,
) -> Result<PointCloud> {
    let text = std::str::from_utf8(body)
        .map_err(|_| CloudError::format(path, None, "ascii data is not valid text"))?;
    let per_point: usize = specs.iter().map(|s| s.count).sum();
    let mut b = Builder::new(specs, n.min(1 << 24));
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let mut toks: Vec<&str> = Vec::with_capacity(per_point);
    for i in 0..n {
        let Some((li, line)) = lines.next() else {
            return Err(CloudError::format(
                path,
                None,
                format!("ascii data is truncated: POINTS declares {n}, only {i} lines present"),
            ));
        };
        let lineno = header_lines + li + 1;
        toks.clear();
        toks.extend(line.split_whitespace());
        if toks.len() != per_point {
            return Err(CloudError::format(
                path,
                Some(lineno),
                format!("expected {per_point} values, found {}", toks.len()),
            ));
        }
        let (mut p, mut nrm) = ([f32::NAN; 3], [f32::NAN; 3]);
        let mut t = 0usize;
        for s in specs {
            let tok = toks[t];
            t += s.count;
            if s.role == Role::Other {
                continue;
            }
            if s.role == Role::Rgb {
                // PCL writes packed colour as a float (TYPE F) or an integer (TYPE U).
                let bits = if s.kind == b'F' {
                    tok.parse::<f32>().map(f32::to_bits).ok()
                } else {
                    tok.parse::<u64>().ok().map(|v| v as u32)
                };
                let bits = bits.ok_or_else(|| {
                    CloudError::format(
                        path,
                        Some(lineno),
                        format!("`{tok}` is not a packed colour"),
                    )
                })?;
                if let Some(c) = b.cloud.colors.as_mut() {
                    c.push(unpack_rgb(&bits.to_le_bytes()));
                }
                continue;
            }
            let v: f32 = parse_float(tok).ok_or_else(|| {
                CloudError::format(path, Some(lineno), format!("`{tok}` is not a number"))
            })?;
            match s.role {
                Role::X => p[0] = v,
                Role::Y => p[1] = v,
                Role::Z => p[2] = v,
                Role::Nx => nrm[0] = v,
                Role::Ny => nrm[1] = v,
                Role::Nz => nrm[2] = v,
                Role::Curvature => {
                    if let Some(c) = b.cloud.curvature.as_mut() {
                        c.push(v)
                    }
                }
                Role::Intensity => {
                    if let Some(c) = b.cloud.intensity.as_mut() {
                        c.push(v)
                    }
                }
                Role::Rgb | Role::Other => {}
            }
        }
        b.cloud.points.push(Point::new(p[0], p[1], p[2]));
        if let Some(ns) = b.cloud.normals.as_mut() {
            ns.push(Vector3::new(nrm[0], nrm[1], nrm[2]));
        }
    }
    Ok(b.cloud)
}

fn parse_float(tok: &str) -> Option<f32> {
    match tok {
        "nan" | "NaN" | "-nan" | "NAN" => Some(f32::NAN),
        _ => tok.parse::<f32>().ok(),
    }
}
