//! Paper 2's preprocessing: non-local-means denoising, then contrast-limited adaptive histogram
//! equalization (CLAHE), for 8- and 16-bit images (no Rust crate does either at 16 bits).
//!
//! Both follow OpenCV's definitions (`fastNlMeansDenoising`, `createCLAHE`) so that results can be
//! checked against it; `fixtures/preprocess/` holds OpenCV 5.1's outputs and the recipe.
//!
//! - CLAHE: the image is split into `tiles` (padded by reflection to a multiple of the grid, as
//!   OpenCV does), each tile's histogram is clipped at `clip_limit x tile area / bins` and the
//!   excess spread evenly (the remainder one count every `bins / remainder` bins), its cumulative
//!   sum scaled to the range is the tile's look-up table, and each pixel interpolates bilinearly
//!   between the four nearest tiles' tables.
//! - NLM: each pixel becomes the weighted mean of the pixels in a `search x search` window, each
//!   weighted `exp(-d² / h²)` where `d²` is the mean squared difference between the two
//!   `template x template` patches; weights below 0.001 are dropped and the border is reflected.
//!   OpenCV computes the weights in fixed point; ours are exact, so results can differ by a grey
//!   level here and there.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{ImageError, Result};
use crate::image::Image;

/// CLAHE parameters (OpenCV's defaults).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Clahe {
    /// Contrast limit, in multiples of the mean histogram height; 0 disables clipping.
    pub clip_limit: f64,
    /// Tiles across and down.
    pub tiles: (usize, usize),
}

impl Default for Clahe {
    fn default() -> Self {
        Clahe {
            clip_limit: 40.0,
            tiles: (8, 8),
        }
    }
}

/// Non-local-means parameters (OpenCV's defaults).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Nlm {
    /// Filter strength, in grey levels of the image's own depth.
    pub h: f64,
    /// Patch side (odd).
    pub template: usize,
    /// Search window side (odd).
    pub search: usize,
}

impl Default for Nlm {
    fn default() -> Self {
        Nlm {
            h: 3.0,
            template: 7,
            search: 21,
        }
    }
}

fn levels(depth: u8, op: &'static str) -> Result<usize> {
    match depth {
        8 => Ok(256),
        16 => Ok(65536),
        d => Err(ImageError::BadInput {
            op,
            msg: format!("bit depth {d}: 8 or 16 are supported"),
        }),
    }
}

fn check_pixels(img: &Image, bins: usize, op: &'static str) -> Result<()> {
    if img.width == 0 || img.height == 0 {
        return Err(ImageError::BadInput {
            op,
            msg: "the image is empty".into(),
        });
    }
    let max = (bins - 1) as f32;
    if let Some(v) = img
        .data
        .iter()
        .find(|v| !(v.is_finite() && **v >= 0.0 && **v <= max && v.fract() == 0.0))
    {
        return Err(ImageError::BadInput {
            op,
            msg: format!("pixel value {v} is not an integer in 0..={max} for this bit depth"),
        });
    }
    Ok(())
}

/// Reflect-101 index (OpenCV's BORDER_DEFAULT) of `i` into `0..n`.
fn reflect101(i: i64, n: usize) -> usize {
    let n = n as i64;
    if n == 1 {
        return 0;
    }
    let period = 2 * (n - 1);
    let m = i.rem_euclid(period);
    (if m < n { m } else { period - m }) as usize
}

/// OpenCV's rounding for saturate_cast from float: to nearest, ties to even.
fn round_sat(v: f32, max: f32) -> f32 {
    v.round_ties_even().clamp(0.0, max)
}

/// CLAHE of an 8- or 16-bit image (values integers in range).
pub fn clahe(img: &Image, depth: u8, p: &Clahe) -> Result<Image> {
    let bins = levels(depth, "CLAHE")?;
    check_pixels(img, bins, "CLAHE")?;
    let (tx, ty) = p.tiles;
    if tx == 0
        || ty == 0
        || tx > img.width
        || ty > img.height
        || !(p.clip_limit.is_finite() && p.clip_limit >= 0.0)
    {
        return Err(ImageError::BadInput {
            op: "CLAHE",
            msg: format!(
                "tiles {tx} x {ty} and clip limit {} on a {} x {} image: tiles must be 1..=size, the limit >= 0",
                p.clip_limit, img.width, img.height
            ),
        });
    }
    let (w, h) = (img.width, img.height);
    // Padded size: a whole number of tiles (OpenCV pads by tiles - size % tiles when it must).
    let pw = if w % tx == 0 { w } else { w + tx - w % tx };
    let ph = if h % ty == 0 { h } else { h + ty - h % ty };
    let (tw, th) = (pw / tx, ph / ty);
    let area = tw * th;
    let lut_scale = (bins - 1) as f32 / area as f32;
    let clip = if p.clip_limit > 0.0 {
        ((p.clip_limit * area as f64 / bins as f64) as usize).max(1)
    } else {
        0
    };
    let px = |x: usize, y: usize| -> usize {
        img.data[reflect101(y as i64, h) * w + reflect101(x as i64, w)] as usize
    };
    let max = (bins - 1) as f32;
    let luts: Vec<Vec<f32>> = (0..tx * ty)
        .into_par_iter()
        .map(|t| {
            let (cx, cy) = (t % tx, t / tx);
            let mut hist = vec![0usize; bins];
            for y in cy * th..(cy + 1) * th {
                for x in cx * tw..(cx + 1) * tw {
                    hist[px(x, y)] += 1;
                }
            }
            if clip > 0 {
                let mut clipped = 0usize;
                for v in hist.iter_mut() {
                    if *v > clip {
                        clipped += *v - clip;
                        *v = clip;
                    }
                }
                let batch = clipped / bins;
                let mut residual = clipped - batch * bins;
                for v in hist.iter_mut() {
                    *v += batch;
                }
                if let Some(step) = bins.checked_div(residual) {
                    let step = step.max(1);
                    let mut i = 0;
                    while i < bins && residual > 0 {
                        hist[i] += 1;
                        i += step;
                        residual -= 1;
                    }
                }
            }
            let mut sum = 0usize;
            hist.iter()
                .map(|&c| {
                    sum += c;
                    round_sat(sum as f32 * lut_scale, max)
                })
                .collect()
        })
        .collect();
    let (inv_tw, inv_th) = (1.0f32 / tw as f32, 1.0f32 / th as f32);
    let xs: Vec<(usize, usize, f32)> = (0..w)
        .map(|x| {
            let txf = x as f32 * inv_tw - 0.5;
            let t1 = txf.floor();
            let xa = txf - t1;
            let t1 = t1 as i64;
            (t1.max(0) as usize, ((t1 + 1) as usize).min(tx - 1), xa)
        })
        .collect();
    let mut out = vec![0.0f32; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        let tyf = y as f32 * inv_th - 0.5;
        let t1 = tyf.floor();
        let ya = tyf - t1;
        let t1 = t1 as i64;
        let (r1, r2) = (t1.max(0) as usize, ((t1 + 1) as usize).min(ty - 1));
        for (x, o) in row.iter_mut().enumerate() {
            let v = img.data[y * w + x] as usize;
            let (c1, c2, xa) = xs[x];
            let top = luts[r1 * tx + c1][v] * (1.0 - xa) + luts[r1 * tx + c2][v] * xa;
            let bot = luts[r2 * tx + c1][v] * (1.0 - xa) + luts[r2 * tx + c2][v] * xa;
            *o = round_sat(top * (1.0 - ya) + bot * ya, max);
        }
    });
    Image::new(w, h, out)
}

/// Non-local-means denoising of an 8- or 16-bit image (values integers in range).
pub fn nlm(img: &Image, depth: u8, p: &Nlm) -> Result<Image> {
    let bins = levels(depth, "NLM")?;
    check_pixels(img, bins, "NLM")?;
    if p.template.is_multiple_of(2)
        || p.search.is_multiple_of(2)
        || p.template == 0
        || p.search == 0
        || !(p.h.is_finite() && p.h > 0.0)
    {
        return Err(ImageError::BadInput {
            op: "NLM",
            msg: format!(
                "template {} and search {} must be odd and positive, h {} positive",
                p.template, p.search, p.h
            ),
        });
    }
    let (w, h) = (img.width, img.height);
    let (tr, sr) = ((p.template / 2) as i64, (p.search / 2) as i64);
    let pad = tr + sr;
    // The image reflected by `pad` on every side, in f64.
    let (ew, eh) = (w + 2 * pad as usize, h + 2 * pad as usize);
    let ext: Vec<f64> = (0..eh)
        .flat_map(|y| (0..ew).map(move |x| (x, y)))
        .map(|(x, y)| {
            img.data[reflect101(y as i64 - pad, h) * w + reflect101(x as i64 - pad, w)] as f64
        })
        .collect();
    let area = (p.template * p.template) as f64;
    let inv_h2 = 1.0 / (p.h * p.h);
    let cutoff = 1000f64.ln() * p.h * p.h * area * (1.0 + 1e-12);
    const LUT_N: usize = 8192;
    let lut_scale = LUT_N as f64 / 1000f64.ln();
    let lut: Vec<f64> = (0..=LUT_N + 1)
        .map(|i| (-(i as f64) / lut_scale).exp())
        .collect();
    let max = (bins - 1) as f32;
    // Rows in blocks: for each offset, the squared differences of the block's rows (and the
    // template's margin) are box-summed down the columns with a running sum, then across.
    const BLOCK: usize = 32;
    let t = p.template;
    let cw = w + 2 * tr as usize; // columns of patch centres' neighbourhoods
    let mut out = vec![0.0f32; w * h];
    out.par_chunks_mut(BLOCK * w)
        .enumerate()
        .for_each(|(bi, rows)| {
            let y0 = bi * BLOCK;
            let nb = rows.len() / w;
            let mut num = vec![0.0f64; nb * w];
            let mut den = vec![0.0f64; nb * w];
            let mut diff = vec![0.0f64; (nb + 2 * tr as usize) * cw];
            let mut col = vec![0.0f64; cw];
            for dy in -sr..=sr {
                for dx in -sr..=sr {
                    // diff[r][c]: squared difference at extended row y0 + r + sr, column c + sr
                    // (r spans the block plus the template margin above and below).
                    for (r, drow) in diff.chunks_mut(cw).enumerate() {
                        let ey = y0 + r + sr as usize;
                        let a = &ext[ey * ew + sr as usize..];
                        let bq = &ext[((ey as i64 + dy) as usize) * ew + (sr + dx) as usize..];
                        for (c, d) in drow.iter_mut().enumerate() {
                            let e = a[c] - bq[c];
                            *d = e * e;
                        }
                    }
                    // Column sums over the first template rows, then slide down the block.
                    col.iter_mut().for_each(|v| *v = 0.0);
                    for drow in diff.chunks(cw).take(t) {
                        for (v, d) in col.iter_mut().zip(drow) {
                            *v += d;
                        }
                    }
                    for ry in 0..nb {
                        if ry > 0 {
                            let (add, sub) = (
                                &diff[(ry + t - 1) * cw..(ry + t) * cw],
                                &diff[(ry - 1) * cw..ry * cw],
                            );
                            for ((v, a), s) in col.iter_mut().zip(add).zip(sub) {
                                *v += a - s;
                            }
                        }
                        let mut win: f64 = col[..t].iter().sum();
                        let y = y0 + ry;
                        let qrow = ((y as i64 + pad + dy) as usize) * ew;
                        for x in 0..w {
                            if x > 0 {
                                win += col[x + t - 1] - col[x - 1];
                            }
                            // exp(-d²/h²) < 0.001 exactly when d² > ln(1000) h²: skip those without exp.
                            if win > cutoff {
                                continue;
                            }
                            // exp by table: linear interpolation over 8192 steps of [0, ln 1000]
                            // (relative error below 1e-7).
                            let u = (win / area).max(0.0) * inv_h2 * lut_scale;
                            let i = (u as usize).min(LUT_N - 1);
                            let f = u - i as f64;
                            let wgt = lut[i] + (lut[i + 1] - lut[i]) * f;
                            if wgt >= 0.001 {
                                let q = ext[qrow + (x as i64 + pad + dx) as usize];
                                num[ry * w + x] += wgt * q;
                                den[ry * w + x] += wgt;
                            }
                        }
                    }
                }
            }
            for (k, o) in rows.iter_mut().enumerate() {
                *o = round_sat((num[k] / den[k]) as f32, max);
            }
        });
    Image::new(w, h, out)
}

/// Paper 2's preprocessing: [`nlm`], then [`clahe`].
pub fn denoise_and_equalize(img: &Image, depth: u8, n: &Nlm, c: &Clahe) -> Result<Image> {
    clahe(&nlm(img, depth, n)?, depth, c)
}
