//! PCD (PCL's point cloud format) reading and writing: `ascii`, `binary` and
//! `binary_compressed` (LZF), versions 0.6 and 0.7. The header is parsed here, point records
//! are decoded in `records.rs`, files are written in `write.rs`.
//!
//! Understood fields: `x y z`, `normal_x normal_y normal_z`, `curvature`, `intensity`, and
//! `rgb`/`rgba` (packed 0xAARRGGBB in 4 bytes, as `F` or `U`). Other fields (`label`, `_`
//! padding, ...) are read past and reported by [`PcdHeader::fields`]. Scalar types `I`/`U` of 1,
//! 2, 4, 8 bytes and `F` of 4 or 8 bytes; `COUNT` > 1 is read past for unknown fields and
//! refused for known ones.

use std::path::Path;

use crate::cloud::PointCloud;
use crate::error::{CloudError, Result};

mod records;
mod write;

use records::{decode_records, read_ascii};
pub use write::{encode_pcd, write_pcd};

/// PCD data encodings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PcdEncoding {
    /// Text, one point a line.
    Ascii,
    /// Raw little-endian records, one per point.
    Binary,
    /// LZF-compressed, field-major (struct of arrays).
    BinaryCompressed,
}

/// A PCD header's facts, as read.
#[derive(Debug, Clone, PartialEq)]
pub struct PcdHeader {
    /// Field names in file order.
    pub fields: Vec<String>,
    /// Grid columns (points for an unorganized cloud).
    pub width: usize,
    /// Grid rows (1 for an unorganized cloud).
    pub height: usize,
    /// Number of points (`width * height`).
    pub points: usize,
    /// The data encoding.
    pub encoding: PcdEncoding,
}

#[derive(Debug, Clone, Copy)]
struct FieldSpec {
    size: usize,
    kind: u8, // b'F', b'I', b'U'
    count: usize,
    offset: usize,
    role: Role,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Role {
    X,
    Y,
    Z,
    Nx,
    Ny,
    Nz,
    Curvature,
    Intensity,
    Rgb,
    Other,
}

fn role_of(name: &str) -> Role {
    match name {
        "x" => Role::X,
        "y" => Role::Y,
        "z" => Role::Z,
        "normal_x" => Role::Nx,
        "normal_y" => Role::Ny,
        "normal_z" => Role::Nz,
        "curvature" => Role::Curvature,
        "intensity" => Role::Intensity,
        "rgb" | "rgba" => Role::Rgb,
        _ => Role::Other,
    }
}

/// Reads a PCD file: the cloud (NaN points kept) and its header.
pub fn read_pcd(path: impl AsRef<Path>) -> Result<(PointCloud, PcdHeader)> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| CloudError::io(path, e))?;
    parse_pcd(&bytes, path)
}

/// Parses PCD bytes; `path` is used in error messages only.
pub fn parse_pcd(bytes: &[u8], path: &Path) -> Result<(PointCloud, PcdHeader)> {
    let ferr = |line: Option<usize>, msg: String| CloudError::format(path, line, msg);
    let HeaderLines {
        fields,
        sizes,
        types,
        counts,
        width,
        height,
        npoints,
        encoding,
        data: pos,
        lineno,
    } = header_lines(bytes, path)?;
    let fields = fields.ok_or_else(|| ferr(None, "header has no FIELDS line".into()))?;
    let nf = fields.len();
    let sizes = sizes.ok_or_else(|| ferr(None, "header has no SIZE line".into()))?;
    let types = types.ok_or_else(|| ferr(None, "header has no TYPE line".into()))?;
    let counts = counts.unwrap_or_else(|| vec![1; nf]);
    if sizes.len() != nf || types.len() != nf || counts.len() != nf {
        return Err(ferr(
            None,
            format!(
                "FIELDS has {nf} entries but SIZE has {}, TYPE {}, COUNT {}",
                sizes.len(),
                types.len(),
                counts.len()
            ),
        ));
    }
    let width = width.ok_or_else(|| ferr(None, "header has no WIDTH line".into()))?;
    let height = height.unwrap_or(1);
    let grid = width
        .checked_mul(height)
        .ok_or_else(|| ferr(None, format!("WIDTH {width} x HEIGHT {height} overflows")))?;
    let npoints = npoints.unwrap_or(grid);
    if npoints != grid {
        return Err(ferr(
            None,
            format!("POINTS {npoints} does not equal WIDTH {width} x HEIGHT {height} = {grid}"),
        ));
    }
    let (specs, point_size) = field_specs(&fields, &sizes, &types, &counts, path)?;
    let header = PcdHeader {
        fields: fields.clone(),
        width,
        height,
        points: npoints,
        encoding,
    };
    let body = &bytes[pos..];
    let cloud = match encoding {
        PcdEncoding::Ascii => read_ascii(body, &specs, npoints, lineno, path)?,
        PcdEncoding::Binary => decode_binary(body, &specs, npoints, point_size, path)?,
        PcdEncoding::BinaryCompressed => {
            decode_compressed(body, &specs, npoints, point_size, path)?
        }
    };
    Ok((cloud, header))
}

/// The header's values as its lines give them (none checked against another yet), where the
/// data starts, and the line number there.
struct HeaderLines {
    fields: Option<Vec<String>>,
    sizes: Option<Vec<usize>>,
    types: Option<Vec<u8>>,
    counts: Option<Vec<usize>>,
    width: Option<usize>,
    height: Option<usize>,
    npoints: Option<usize>,
    encoding: PcdEncoding,
    data: usize,
    lineno: usize,
}

/// Reads the header: text lines until and including `DATA`, each error naming its line.
fn header_lines(bytes: &[u8], path: &Path) -> Result<HeaderLines> {
    let ferr = |line: Option<usize>, msg: String| CloudError::format(path, line, msg);
    // Header: text lines until and including DATA.
    let mut pos = 0usize;
    let mut lineno = 0usize;
    let mut fields: Option<Vec<String>> = None;
    let mut sizes: Option<Vec<usize>> = None;
    let mut types: Option<Vec<u8>> = None;
    let mut counts: Option<Vec<usize>> = None;
    let (mut width, mut height, mut npoints) = (None, None, None);
    let encoding;
    loop {
        if pos >= bytes.len() {
            return Err(ferr(
                Some(lineno),
                "header ends before its DATA line (not a PCD file, or truncated)".into(),
            ));
        }
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map(|e| pos + e)
            .unwrap_or(bytes.len());
        let raw = &bytes[pos..end];
        pos = (end + 1).min(bytes.len());
        lineno += 1;
        let line = std::str::from_utf8(raw)
            .map_err(|_| ferr(Some(lineno), "header line is not text".into()))?;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut toks = line.split_whitespace();
        let key = toks.next().unwrap_or_default().to_ascii_uppercase();
        let rest: Vec<&str> = toks.collect();
        let parse_usizes = |what: &str| -> Result<Vec<usize>> {
            rest.iter()
                .map(|t| {
                    t.parse::<usize>().map_err(|_| {
                        ferr(
                            Some(lineno),
                            format!("{what}: `{t}` is not a non-negative integer"),
                        )
                    })
                })
                .collect()
        };
        let one = |what: &str| -> Result<usize> {
            match parse_usizes(what)?.as_slice() {
                [v] => Ok(*v),
                _ => Err(ferr(
                    Some(lineno),
                    format!("{what} needs exactly one value"),
                )),
            }
        };
        match key.as_str() {
            "VERSION" | "VIEWPOINT" => {}
            "FIELDS" | "COLUMNS" => fields = Some(rest.iter().map(|s| s.to_string()).collect()),
            "SIZE" => sizes = Some(parse_usizes("SIZE")?),
            "TYPE" => {
                let mut t = Vec::new();
                for s in &rest {
                    match *s {
                        "F" | "I" | "U" => t.push(s.as_bytes()[0]),
                        other => {
                            return Err(ferr(
                                Some(lineno),
                                format!("TYPE `{other}` is not one of F, I, U"),
                            ));
                        }
                    }
                }
                types = Some(t);
            }
            "COUNT" => counts = Some(parse_usizes("COUNT")?),
            "WIDTH" => width = Some(one("WIDTH")?),
            "HEIGHT" => height = Some(one("HEIGHT")?),
            "POINTS" => npoints = Some(one("POINTS")?),
            "DATA" => {
                encoding = match rest.first().map(|s| s.to_ascii_lowercase()).as_deref() {
                    Some("ascii") => PcdEncoding::Ascii,
                    Some("binary") => PcdEncoding::Binary,
                    Some("binary_compressed") => PcdEncoding::BinaryCompressed,
                    other => {
                        return Err(ferr(
                            Some(lineno),
                            format!(
                                "DATA `{}` is not ascii, binary or binary_compressed",
                                other.unwrap_or("")
                            ),
                        ));
                    }
                };
                break;
            }
            other => {
                return Err(ferr(
                    Some(lineno),
                    format!("unknown header keyword `{other}`"),
                ));
            }
        }
    }
    Ok(HeaderLines {
        fields,
        sizes,
        types,
        counts,
        width,
        height,
        npoints,
        encoding,
        data: pos,
        lineno,
    })
}

/// Each field's layout in a point record (checked: scalar sizes, counts, roles), and the
/// record's size.
fn field_specs(
    fields: &[String],
    sizes: &[usize],
    types: &[u8],
    counts: &[usize],
    path: &Path,
) -> Result<(Vec<FieldSpec>, usize)> {
    let ferr = |line: Option<usize>, msg: String| CloudError::format(path, line, msg);
    let nf = fields.len();
    let mut specs = Vec::with_capacity(nf);
    let mut offset = 0usize;
    for i in 0..nf {
        let (size, kind, count) = (sizes[i], types[i], counts[i]);
        let ok = match kind {
            b'F' => size == 4 || size == 8,
            _ => matches!(size, 1 | 2 | 4 | 8),
        };
        if !ok {
            return Err(ferr(
                None,
                format!(
                    "field `{}`: TYPE {} with SIZE {size} is not a valid scalar",
                    fields[i], kind as char
                ),
            ));
        }
        if count == 0 {
            return Err(ferr(None, format!("field `{}` has COUNT 0", fields[i])));
        }
        let role = role_of(&fields[i]);
        if role != Role::Other && count != 1 {
            return Err(ferr(
                None,
                format!(
                    "field `{}` has COUNT {count}; binpick reads it only as a scalar",
                    fields[i]
                ),
            ));
        }
        if role == Role::Rgb && size != 4 {
            return Err(ferr(
                None,
                format!(
                    "field `{}` must be 4 bytes (packed colour), not {size}",
                    fields[i]
                ),
            ));
        }
        specs.push(FieldSpec {
            size,
            kind,
            count,
            offset,
            role,
        });
        offset = size
            .checked_mul(count)
            .and_then(|b| offset.checked_add(b))
            .ok_or_else(|| ferr(None, "point record size overflows".into()))?;
    }
    let point_size = offset;
    for (r, n) in [(Role::X, "x"), (Role::Y, "y"), (Role::Z, "z")] {
        if !specs.iter().any(|s| s.role == r) {
            return Err(ferr(None, format!("FIELDS has no `{n}`")));
        }
    }
    Ok((specs, point_size))
}

/// `DATA binary`: point-major records.
fn decode_binary(
    body: &[u8],
    specs: &[FieldSpec],
    npoints: usize,
    point_size: usize,
    path: &Path,
) -> Result<PointCloud> {
    let ferr = |line: Option<usize>, msg: String| CloudError::format(path, line, msg);
    let need = npoints
        .checked_mul(point_size)
        .ok_or_else(|| ferr(None, "data size overflows".into()))?;
    if body.len() < need {
        return Err(ferr(
            None,
            format!(
                "binary data is truncated: {npoints} points x {point_size} bytes = {need} bytes expected, {} present",
                body.len()
            ),
        ));
    }
    Ok(decode_records(&body[..need], specs, npoints, |s, i| {
        i * point_size + s.offset
    }))
}

/// `DATA binary_compressed`: two size words, then LZF of the field-major records.
fn decode_compressed(
    body: &[u8],
    specs: &[FieldSpec],
    npoints: usize,
    point_size: usize,
    path: &Path,
) -> Result<PointCloud> {
    let ferr = |line: Option<usize>, msg: String| CloudError::format(path, line, msg);
    if body.len() < 8 {
        return Err(ferr(
            None,
            "binary_compressed data is truncated before its two size words".into(),
        ));
    }
    let csize = u32::from_le_bytes([body[0], body[1], body[2], body[3]]) as usize;
    let usize_ = u32::from_le_bytes([body[4], body[5], body[6], body[7]]) as usize;
    let need = npoints
        .checked_mul(point_size)
        .ok_or_else(|| ferr(None, "data size overflows".into()))?;
    if usize_ != need {
        return Err(ferr(
            None,
            format!(
                "binary_compressed: uncompressed size {usize_} bytes does not match {npoints} points x {point_size} bytes = {need}"
            ),
        ));
    }
    // LZF expands at most ~132x (a 3-byte back-reference covers 264 bytes): a larger
    // declared size is a lying header, refused before allocating for it.
    if need > csize.saturating_mul(140).saturating_add(64) {
        return Err(ferr(
            None,
            format!(
                "binary_compressed: {csize} compressed bytes cannot expand to the {need} bytes the header declares"
            ),
        ));
    }
    if body.len() - 8 < csize {
        return Err(ferr(
            None,
            format!(
                "binary_compressed data is truncated: {csize} compressed bytes declared, {} present",
                body.len() - 8
            ),
        ));
    }
    let raw = if npoints == 0 {
        Vec::new()
    } else {
        crate::io::lzf::decompress(&body[8..8 + csize], need)
            .map_err(|m| ferr(None, format!("binary_compressed: {m}")))?
    };
    // Field-major layout: each field's values for all points, one after another.
    let mut starts = Vec::with_capacity(specs.len());
    let mut acc = 0usize;
    for s in specs {
        starts.push(acc);
        acc += s.size * s.count * npoints;
    }
    let specs2: Vec<FieldSpec> = specs
        .iter()
        .zip(&starts)
        .map(|(s, &st)| FieldSpec { offset: st, ..*s })
        .collect();
    Ok(decode_records(&raw, &specs2, npoints, |s, i| {
        s.offset + i * s.size * s.count
    }))
}
