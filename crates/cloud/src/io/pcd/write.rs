//! Writing PCD files in every encoding.

use std::path::Path;

use super::PcdEncoding;
use crate::cloud::PointCloud;
use crate::error::{CloudError, Result};

/// Writes a PCD file. `organized` gives `(width, height)` for an organized cloud
/// (`width * height` must equal the number of points); `None` writes `WIDTH n HEIGHT 1`.
pub fn write_pcd(
    path: impl AsRef<Path>,
    cloud: &PointCloud,
    encoding: PcdEncoding,
    organized: Option<(usize, usize)>,
) -> Result<()> {
    let path = path.as_ref();
    let bytes = encode_pcd(cloud, encoding, organized)?;
    std::fs::write(path, bytes).map_err(|e| CloudError::io(path, e))
}

/// Encodes a cloud as PCD bytes (see [`write_pcd`]).
pub fn encode_pcd(
    cloud: &PointCloud,
    encoding: PcdEncoding,
    organized: Option<(usize, usize)>,
) -> Result<Vec<u8>> {
    cloud.validate()?;
    let n = cloud.len();
    let (w, h) = organized.unwrap_or((n, 1));
    if w.checked_mul(h) != Some(n) {
        return Err(CloudError::SizeMismatch {
            what: "organized grid (width*height)",
            expected: n,
            got: w.saturating_mul(h),
        });
    }
    // Columns: (name, TYPE, values as f32 bits or u32).
    let mut names: Vec<&str> = vec!["x", "y", "z"];
    let mut cols: Vec<Box<dyn Fn(usize) -> u32 + '_>> = vec![
        Box::new(|i| cloud.points[i].x.to_bits()),
        Box::new(|i| cloud.points[i].y.to_bits()),
        Box::new(|i| cloud.points[i].z.to_bits()),
    ];
    let mut kinds: Vec<char> = vec!['F'; 3];
    if let Some(nr) = &cloud.normals {
        names.extend(["normal_x", "normal_y", "normal_z"]);
        cols.push(Box::new(move |i| nr[i].x.to_bits()));
        cols.push(Box::new(move |i| nr[i].y.to_bits()));
        cols.push(Box::new(move |i| nr[i].z.to_bits()));
        kinds.extend(['F'; 3]);
    }
    if let Some(c) = &cloud.curvature {
        names.push("curvature");
        cols.push(Box::new(move |i| c[i].to_bits()));
        kinds.push('F');
    }
    if let Some(c) = &cloud.intensity {
        names.push("intensity");
        cols.push(Box::new(move |i| c[i].to_bits()));
        kinds.push('F');
    }
    if let Some(c) = &cloud.colors {
        names.push("rgb");
        cols.push(Box::new(move |i| {
            (c[i][0] as u32) << 16 | (c[i][1] as u32) << 8 | c[i][2] as u32
        }));
        kinds.push('U');
    }
    let nf = names.len();
    let mut out = Vec::with_capacity(n * nf * 4 + 256);
    let join = |v: Vec<String>| v.join(" ");
    let enc = match encoding {
        PcdEncoding::Ascii => "ascii",
        PcdEncoding::Binary => "binary",
        PcdEncoding::BinaryCompressed => "binary_compressed",
    };
    let header = format!(
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {}\nSIZE {}\nTYPE {}\nCOUNT {}\nWIDTH {w}\nHEIGHT {h}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {enc}\n",
        names.join(" "),
        join(vec!["4".to_string(); nf]),
        join(kinds.iter().map(|k| k.to_string()).collect()),
        join(vec!["1".to_string(); nf]),
    );
    out.extend_from_slice(header.as_bytes());
    match encoding {
        PcdEncoding::Ascii => {
            let mut line = String::new();
            for i in 0..n {
                line.clear();
                for (j, col) in cols.iter().enumerate() {
                    if j > 0 {
                        line.push(' ');
                    }
                    let bits = col(i);
                    if kinds[j] == 'U' {
                        line.push_str(&bits.to_string());
                    } else {
                        let v = f32::from_bits(bits);
                        if v.is_nan() {
                            line.push_str("nan")
                        } else {
                            line.push_str(&format!("{v}"))
                        }
                    }
                }
                line.push('\n');
                out.extend_from_slice(line.as_bytes());
            }
        }
        PcdEncoding::Binary => {
            for i in 0..n {
                for col in &cols {
                    out.extend_from_slice(&col(i).to_le_bytes());
                }
            }
        }
        PcdEncoding::BinaryCompressed => {
            let mut raw = Vec::with_capacity(n * nf * 4);
            for col in &cols {
                for i in 0..n {
                    raw.extend_from_slice(&col(i).to_le_bytes());
                }
            }
            let comp = crate::io::lzf::compress(&raw);
            let too_big = |v: usize| {
                CloudError::param(
                    "points",
                    n,
                    format!("binary_compressed data of {v} bytes exceeds the format's 4 GiB limit"),
                )
            };
            let cs = u32::try_from(comp.len()).map_err(|_| too_big(comp.len()))?;
            let us = u32::try_from(raw.len()).map_err(|_| too_big(raw.len()))?;
            out.extend_from_slice(&cs.to_le_bytes());
            out.extend_from_slice(&us.to_le_bytes());
            out.extend_from_slice(&comp);
        }
    }
    Ok(out)
}
