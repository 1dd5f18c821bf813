//! Instance masks and COCO's run-length encoding (pycocotools' `maskApi.c`): runs over the mask
//! in column-major order, starting with background; the compressed string form codes each run
//! (after the second, as the difference to the run two before) in 5-bit groups offset by 48.

use serde::{Deserialize, Serialize};

use crate::error::{Result, Seg2dError};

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
        let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
        for (k, _) in self.bits.iter().enumerate().filter(|(_, b)| **b) {
            let (x, y) = (k % self.width, k / self.width);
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

impl Rle {
    /// The mask it encodes; an error when the runs do not cover `height x width` exactly.
    pub fn to_mask(&self) -> Result<Mask> {
        let n = self.height * self.width;
        let total: u64 = self.counts.iter().map(|&c| c as u64).sum();
        if total != n as u64 {
            return Err(Seg2dError::BadInput {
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
        let bad = |msg: String| Seg2dError::BadInput {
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
                        x |= -1i64 << (5 * k);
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
        return Err(Seg2dError::BadInput {
            op: "mask IoU",
            msg: format!(
                "a {} x {} mask against a {} x {} one",
                d.width, d.height, g.width, g.height
            ),
        });
    }
    let i = d
        .bits
        .iter()
        .zip(&g.bits)
        .filter(|(a, b)| **a && **b)
        .count() as f64;
    let u = if crowd {
        d.area() as f64
    } else {
        d.area() as f64 + g.area() as f64 - i
    };
    Ok(if u > 0.0 { i / u } else { 0.0 })
}
