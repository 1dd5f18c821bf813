//! Instance masks and COCO's run-length encoding (pycocotools' `maskApi.c`): runs over the mask
//! in column-major order, starting with background; the compressed string form codes each run
//! (after the second, as the difference to the run two before) in 5-bit groups offset by 48.

use serde::{Deserialize, Serialize};

use crate::error::{ImageError, Result};

/// A binary mask, row-major.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mask {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `height x width` flags, row by row.
    pub bits: Vec<bool>,
}

/// COCO RLE: `counts` alternate background and foreground runs, column-major.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Rle {
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// Run lengths, starting with background (possibly 0).
    pub counts: Vec<u32>,
}

/// COCO box `[x, y, w, h]` of pixels given by row-major index in an image `width` wide (all 0
/// when there are none): [`Mask::bbox`] of a region known by its pixel list, without a scan of
/// the whole image.
pub fn pixels_bbox(pixels: impl IntoIterator<Item = usize>, width: usize) -> [f64; 4] {
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for k in pixels {
        let (x, y) = (k % width, k / width);
        x0 = x0.min(x);
        y0 = y0.min(y);
        x1 = x1.max(x);
        y1 = y1.max(y);
    }
    if x0 == usize::MAX {
        return [0.0; 4];
    }
    [
        x0 as f64,
        y0 as f64,
        (x1 - x0 + 1) as f64,
        (y1 - y0 + 1) as f64,
    ]
}

impl Mask {
    /// An empty mask.
    pub fn empty(width: usize, height: usize) -> Mask {
        Mask {
            width,
            height,
            bits: vec![false; width * height],
        }
    }

    /// Foreground pixels.
    pub fn area(&self) -> u64 {
        self.bits.iter().filter(|&&b| b).count() as u64
    }

    /// COCO box `[x, y, w, h]` of the foreground (all 0 when empty).
    pub fn bbox(&self) -> [f64; 4] {
        let on = self.bits.iter().enumerate().filter(|(_, b)| **b);
        pixels_bbox(on.map(|(k, _)| k), self.width)
    }

    /// Its run-length encoding.
    pub fn to_rle(&self) -> Rle {
        let mut counts = Vec::new();
        let (mut cur, mut run) = (false, 0u32);
        for x in 0..self.width {
            for y in 0..self.height {
                let b = self.bits[y * self.width + x];
                if b != cur {
                    counts.push(run);
                    run = 0;
                    cur = b;
                }
                run += 1;
            }
        }
        counts.push(run);
        Rle {
            height: self.height,
            width: self.width,
            counts,
        }
    }
}

/// The most pixels a mask read from a file may have (16384 x 16384), so that a size in a COCO
/// file cannot ask for more memory than any image needs.
pub const MAX_MASK_PIXELS: usize = 1 << 28;

/// `width x height` when it is at most [`MAX_MASK_PIXELS`]; an error naming the size otherwise.
pub fn checked_pixels(width: usize, height: usize, op: &'static str) -> Result<usize> {
    width
        .checked_mul(height)
        .filter(|&n| n <= MAX_MASK_PIXELS)
        .ok_or_else(|| ImageError::BadInput {
            op,
            msg: format!(
                "a {width} x {height} mask; at most {MAX_MASK_PIXELS} pixels (16384 x 16384) are supported"
            ),
        })
}

impl Rle {
    /// The mask it encodes; an error when the runs do not cover `height x width` exactly.
    pub fn to_mask(&self) -> Result<Mask> {
        let n = checked_pixels(self.width, self.height, "RLE")?;
        let total: u64 = self.counts.iter().map(|&c| c as u64).sum();
        if total != n as u64 {
            return Err(ImageError::BadInput {
                op: "RLE",
                msg: format!(
                    "runs sum to {total} pixels, the mask is {} x {} = {n}",
                    self.width, self.height
                ),
            });
        }
        let mut m = Mask::empty(self.width, self.height);
        let mut k = 0usize;
        for (i, &c) in self.counts.iter().enumerate() {
            if i % 2 == 1 {
                for j in k..k + c as usize {
                    // Column-major position j is pixel (x = j / height, y = j % height).
                    let (x, y) = (j / self.height, j % self.height);
                    m.bits[y * self.width + x] = true;
                }
            }
            k += c as usize;
        }
        Ok(m)
    }

    /// Foreground pixels.
    pub fn area(&self) -> u64 {
        self.counts
            .iter()
            .skip(1)
            .step_by(2)
            .map(|&c| c as u64)
            .sum()
    }

    /// pycocotools' compressed string (`rleToString`).
    pub fn to_string_form(&self) -> String {
        let mut s = String::new();
        for i in 0..self.counts.len() {
            let mut x = self.counts[i] as i64;
            if i > 2 {
                x -= self.counts[i - 2] as i64;
            }
            loop {
                let mut c = (x & 0x1f) as u8;
                x >>= 5;
                let more = if c & 0x10 != 0 { x != -1 } else { x != 0 };
                if more {
                    c |= 0x20;
                }
                s.push((c + 48) as char);
                if !more {
                    break;
                }
            }
        }
        s
    }

    /// Parses pycocotools' compressed string (`rleFrString`) for a `height x width` mask.
    pub fn from_string_form(s: &str, height: usize, width: usize) -> Result<Rle> {
        let bad = |msg: String| ImageError::BadInput {
            op: "RLE string",
            msg,
        };
        let b = s.as_bytes();
        let mut counts: Vec<u32> = Vec::new();
        let mut p = 0;
        while p < b.len() {
            let (mut x, mut k) = (0i64, 0u32);
            loop {
                let Some(&ch) = b.get(p) else {
                    return Err(bad(format!("{s:?} ends inside a run")));
                };
                if !(48..48 + 64).contains(&ch) || k > 12 {
                    return Err(bad(format!("{s:?}: byte {p} is not a COCO RLE character")));
                }
                let c = (ch - 48) as i64;
                x |= (c & 0x1f) << (5 * k);
                p += 1;
                k += 1;
                if c & 0x20 == 0 {
                    if c & 0x10 != 0 {
                        // Sign extension; past 64 bits there is nothing left to extend (13
                        // characters overflowed the shift: a fuzz finding).
                        x |= (-1i64).checked_shl(5 * k).unwrap_or(0);
                    }
                    break;
                }
            }
            let m = counts.len();
            if m > 2 {
                x += counts[m - 2] as i64;
            }
            let x = u32::try_from(x)
                .map_err(|_| bad(format!("{s:?}: run {m} is negative or too long")))?;
            counts.push(x);
        }
        let r = Rle {
            height,
            width,
            counts,
        };
        r.to_mask()?; // checks the runs cover the mask
        Ok(r)
    }
}

/// pycocotools' IoU of a detection `d` and a ground truth `g`; with `crowd`, the intersection
/// over the detection's area (a crowd region may hold many). 0 when the union is empty.
pub fn iou(d: &Mask, g: &Mask, crowd: bool) -> Result<f64> {
    if (d.width, d.height) != (g.width, g.height) {
        return Err(ImageError::BadInput {
            op: "mask IoU",
            msg: format!(
                "a {} x {} mask against a {} x {} one",
                d.width, d.height, g.width, g.height
            ),
        });
    }
    // One pass for the intersection and both areas (eval calls this for every pair).
    let (mut i, mut ad, mut ag) = (0usize, 0usize, 0usize);
    for (&a, &b) in d.bits.iter().zip(&g.bits) {
        i += usize::from(a & b);
        ad += usize::from(a);
        ag += usize::from(b);
    }
    let (i, ad, ag) = (i as f64, ad as f64, ag as f64);
    let u = if crowd { ad } else { ad + ag - i };
    Ok(if u > 0.0 { i / u } else { 0.0 })
}

/// Rasterizes one COCO polygon `[x0, y0, x1, y1, ...]` (pixel coordinates, at least 3 points) into
/// an `h x w` mask exactly as pycocotools' `rleFrPoly` does: the boundary is walked on a 5x
/// upsampled grid and a pixel is inside when its centre lies below a crossing of its column.
pub fn polygon_mask(xy: &[f64], h: usize, w: usize) -> Result<Mask> {
    if xy.len() < 6 || !xy.len().is_multiple_of(2) || xy.iter().any(|v| !v.is_finite()) {
        return Err(ImageError::BadInput {
            op: "polygon",
            msg: format!(
                "{} coordinates; a polygon needs an even number, at least 6, all finite",
                xy.len()
            ),
        });
    }
    checked_pixels(w, h, "polygon")?;
    // pycocotools walks every edge pixel by pixel at 5x, so a vertex a million image widths
    // away would take as long as its distance. Polygons may stray off their image (pycocotools
    // clips them), but not by more than 16 times its size and 4096 pixels.
    let reach = 16.0 * (w + h) as f64 + 4096.0;
    if let Some(p) = xy
        .chunks_exact(2)
        .find(|p| p[0].abs() > reach || p[1].abs() > reach)
    {
        return Err(ImageError::BadInput {
            op: "polygon",
            msg: format!(
                "vertex ({}, {}) lies far outside the {w} x {h} image (more than {reach} pixels from its corner)",
                p[0], p[1]
            ),
        });
    }
    let k = xy.len() / 2;
    let scale = 5.0f64;
    let mut x: Vec<i64> = (0..k).map(|j| (scale * xy[2 * j] + 0.5) as i64).collect();
    let mut y: Vec<i64> = (0..k)
        .map(|j| (scale * xy[2 * j + 1] + 0.5) as i64)
        .collect();
    x.push(x[0]);
    y.push(y[0]);
    let (mut u, mut v) = (Vec::new(), Vec::new());
    for j in 0..k {
        let (mut xs, mut xe, mut ys, mut ye) = (x[j], x[j + 1], y[j], y[j + 1]);
        let dx = (xe - xs).abs();
        let dy = (ys - ye).abs();
        let flip = (dx >= dy && xs > xe) || (dx < dy && ys > ye);
        if flip {
            std::mem::swap(&mut xs, &mut xe);
            std::mem::swap(&mut ys, &mut ye);
        }
        let s = if dx >= dy {
            if dx == 0 {
                0.0
            } else {
                (ye - ys) as f64 / dx as f64
            }
        } else {
            (xe - xs) as f64 / dy as f64
        };
        if dx >= dy {
            for d in 0..=dx {
                let t = if flip { dx - d } else { d };
                u.push(t + xs);
                v.push((ys as f64 + s * t as f64 + 0.5) as i64);
            }
        } else {
            for d in 0..=dy {
                let t = if flip { dy - d } else { d };
                v.push(t + ys);
                u.push((xs as f64 + s * t as f64 + 0.5) as i64);
            }
        }
    }
    // Points along the y-boundary, downsampled.
    let mut a: Vec<u64> = Vec::new();
    for j in 1..u.len() {
        if u[j] != u[j - 1] {
            let xd = if u[j] < u[j - 1] { u[j] } else { u[j] - 1 } as f64;
            let xd = (xd + 0.5) / scale - 0.5;
            if xd.floor() != xd || xd < 0.0 || xd > (w as f64 - 1.0) {
                continue;
            }
            let yd = if v[j] < v[j - 1] { v[j] } else { v[j - 1] } as f64;
            let mut yd = (yd + 0.5) / scale - 0.5;
            if yd < 0.0 {
                yd = 0.0;
            } else if yd > h as f64 {
                yd = h as f64;
            }
            let yd = yd.ceil();
            a.push(xd as u64 * h as u64 + yd as u64);
        }
    }
    a.push((h * w) as u64);
    a.sort_unstable();
    let mut p = 0u64;
    for e in a.iter_mut() {
        let t = *e;
        *e -= p;
        p = t;
    }
    let mut b: Vec<u64> = Vec::with_capacity(a.len());
    let mut j = 0;
    b.push(a[j]);
    j += 1;
    while j < a.len() {
        if a[j] > 0 {
            b.push(a[j]);
            j += 1;
        } else {
            j += 1;
            if j < a.len() {
                if let Some(last) = b.last_mut() {
                    *last += a[j];
                }
                j += 1;
            }
        }
    }
    Rle {
        height: h,
        width: w,
        counts: b.iter().map(|&c| c as u32).collect(),
    }
    .to_mask()
}
