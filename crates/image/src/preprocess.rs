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
//!   OpenCV computes the weights in fixed point; ours are f32 (2^x by a polynomial, relative
//!   error 3e-6), so results can differ by a grey level here and there.
//!
//!   Speed: the patch distances of each offset come from running column sums over tiles of
//!   48 x 192 pixels (Darbon et al. 2008's idea, as OpenCV does it), so a pixel costs O(1) per
//!   offset instead of O(template²); the weighting runs 8 pixels at a time with AVX2 and FMA
//!   where the CPU has them (a portable path gives the same bits elsewhere), tiles in parallel.
//!   At 8 bits every sum is an integer under 2^24, so f32 holds it exactly.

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

/// `img` reflected (reflect-101) by `pad` on every side, row-major, `width + 2 pad` wide.
fn reflect_padded(img: &Image, pad: usize) -> Vec<f32> {
    let (w, h) = (img.width, img.height);
    let ew = w + 2 * pad;
    (0..(h + 2 * pad) * ew)
        .map(|i| {
            let (x, y) = ((i % ew) as i64 - pad as i64, (i / ew) as i64 - pad as i64);
            img.data[reflect101(y, h) * w + reflect101(x, w)]
        })
        .collect()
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
    let (tr, sr) = (p.template / 2, p.search / 2);
    let pad = tr + sr;
    let (ext, ew) = (reflect_padded(img, pad), w + 2 * pad);
    let k = Kernel {
        ext: &ext,
        ew,
        t: p.template,
        sr,
        // exp(-d² / h²) with d² the patch's mean squared difference: -log2(e) / (h² area) per
        // unit of the patch's summed squared difference.
        scale: (-std::f64::consts::LOG2_E / (p.h * p.h * (p.template * p.template) as f64)) as f32,
        // OpenCV drops weights under 0.001, i.e. sums over ln(1000) h² area.
        cutoff: (1000f64.ln() * p.h * p.h * (p.template * p.template) as f64) as f32,
    };
    let max = (bins - 1) as f32;
    let mut out = vec![0.0f32; w * h];
    out.par_chunks_mut(TILE_ROWS * w)
        .enumerate()
        .for_each(|(bi, rows)| {
            let y0 = bi * TILE_ROWS;
            let nb = rows.len() / w;
            let mut x0 = 0;
            while x0 < w {
                let tw = TILE_COLS.min(w - x0);
                let (num, den) = k.tile(y0, nb, x0, tw);
                for ry in 0..nb {
                    for x in 0..tw {
                        let i = ry * tw + x;
                        // The centre weighs itself (about 1), so den > 0.
                        rows[ry * w + x0 + x] = round_sat(num[i] / den[i], max);
                    }
                }
                x0 += tw;
            }
        });
    Image::new(w, h, out)
}

/// Rows and columns of one NLM tile: its sums (and the template rows above and below) stay in
/// the core's caches while all `search²` offsets pass over it.
const TILE_ROWS: usize = 48;
const TILE_COLS: usize = 192;

/// What every NLM tile reads.
struct Kernel<'a> {
    /// The image reflected by `template / 2 + search / 2` on every side, `ew` wide.
    ext: &'a [f32],
    ew: usize,
    /// Template side and search radius.
    t: usize,
    sr: usize,
    /// Multiplier from a summed squared difference to log2 of its weight.
    scale: f32,
    /// Summed squared differences above this weigh under 0.001 and are dropped.
    cutoff: f32,
}

impl Kernel<'_> {
    /// Weighted sums (numerator, denominator) of the tile at rows `y0..y0 + nb`, columns
    /// `x0..x0 + tw`, row-major `nb x tw`. Uses AVX2 and FMA where the CPU has them; the
    /// portable path does the same operations in the same order, so both give the same bits.
    fn tile(&self, y0: usize, nb: usize, x0: usize, tw: usize) -> (Vec<f32>, Vec<f32>) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            #[allow(unsafe_code)]
            // SAFETY: the CPU has just been checked to support AVX2 and FMA, all that
            // `tile_avx2` enables.
            return unsafe { self.tile_avx2(y0, nb, x0, tw) };
        }
        self.tile_impl::<false>(y0, nb, x0, tw)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn tile_avx2(&self, y0: usize, nb: usize, x0: usize, tw: usize) -> (Vec<f32>, Vec<f32>) {
        self.tile_impl::<true>(y0, nb, x0, tw)
    }

    /// For each offset: column sums of the squared differences over the template's rows,
    /// kept by a running sum down the tile (the entering row added, the leaving one
    /// subtracted: exact in f32 at 8 bits, where every sum is an integer under 2^24, and
    /// restarted every tile and offset, so that nothing drifts at 16 bits), then summed across
    /// the template, weighted and accumulated ([`Acc`]).
    #[inline(always)]
    fn tile_impl<const AVX: bool>(
        &self,
        y0: usize,
        nb: usize,
        x0: usize,
        tw: usize,
    ) -> (Vec<f32>, Vec<f32>) {
        let (t, sr, ew) = (self.t, self.sr, self.ew);
        let tr = t / 2;
        let cw = tw + 2 * tr;
        let mut num = vec![0.0f32; nb * tw];
        let mut den = vec![0.0f32; nb * tw];
        let mut col = vec![0.0f32; cw];
        let row = |r: usize, d: usize| {
            let e = (y0 + r) * ew + x0 + d;
            &self.ext[e..e + cw]
        };
        for dy in 0..2 * sr + 1 {
            for dx in 0..2 * sr + 1 {
                col.iter_mut().for_each(|v| *v = 0.0);
                // Patch row r is image row y0 + r - tr: extended row y0 + r + sr, and
                // y0 + r + dy for the offset patch.
                for r in 0..nb + 2 * tr {
                    let (a, b) = (row(r + sr, sr), row(r + dy, dx));
                    if r >= t {
                        let (a0, b0) = (row(r - t + sr, sr), row(r - t + dy, dx));
                        for ((((v, a), b), a0), b0) in col.iter_mut().zip(a).zip(b).zip(a0).zip(b0)
                        {
                            let (e, e0) = (a - b, a0 - b0);
                            *v += e.mul_add(e, -(e0 * e0));
                        }
                    } else {
                        for ((v, a), b) in col.iter_mut().zip(a).zip(b) {
                            let e = a - b;
                            *v = e.mul_add(e, *v);
                        }
                    }
                    if r + 1 < t {
                        continue;
                    }
                    let ry = r + 1 - t;
                    let eq = (y0 + ry + dy + tr) * ew + x0 + dx + tr;
                    let acc = Acc {
                        col: &col,
                        q: &self.ext[eq..eq + tw],
                        num: &mut num[ry * tw..(ry + 1) * tw],
                        den: &mut den[ry * tw..(ry + 1) * tw],
                    };
                    #[cfg(target_arch = "x86_64")]
                    if AVX {
                        #[allow(unsafe_code)]
                        // SAFETY: AVX is true only in `tile_avx2`, which runs only on CPUs
                        // with AVX2 and FMA.
                        unsafe {
                            acc.run_avx2(t, self.cutoff, self.scale)
                        };
                        continue;
                    }
                    acc.run(t, self.cutoff, self.scale);
                }
            }
        }
        (num, den)
    }
}

/// One row of one offset: pixel x's patch distance is the sum of the `t` column sums
/// `col[x..x + t]`; its weight times the offset pixel `q[x]` joins `num[x]`, the weight `den[x]`.
struct Acc<'a> {
    col: &'a [f32],
    q: &'a [f32],
    num: &'a mut [f32],
    den: &'a mut [f32],
}

/// The weight of a summed squared difference `s`: 0 over the cutoff, else 2^(s scale).
#[inline(always)]
fn weigh(s: f32, cutoff: f32, scale: f32) -> f32 {
    let g = exp2(s * scale);
    if s > cutoff { 0.0 } else { g }
}

impl Acc<'_> {
    /// Pixels `from..`, one at a time.
    #[inline(always)]
    fn run_from(self, from: usize, t: usize, cutoff: f32, scale: f32) {
        let n = self.num.len();
        for x in from..n {
            let mut s = self.col[x];
            for c in &self.col[x + 1..x + t] {
                s += c;
            }
            let g = weigh(s, cutoff, scale);
            self.num[x] = g.mul_add(self.q[x], self.num[x]);
            self.den[x] += g;
        }
    }

    #[inline(always)]
    fn run(self, t: usize, cutoff: f32, scale: f32) {
        self.run_from(0, t, cutoff, scale)
    }

    /// [`Acc::run`], 8 pixels at a time, with the same operations in the same order.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    #[allow(unsafe_code)]
    fn run_avx2(self, t: usize, cutoff: f32, scale: f32) {
        use std::arch::x86_64::*;
        let n = self.num.len();
        // Every read below stays inside these bounds, checked once.
        if self.q.len() < n || self.den.len() < n || self.col.len() + 1 < n + t {
            return self.run(t, cutoff, scale);
        }
        let (vcut, vscale, vmin) = (
            _mm256_set1_ps(cutoff),
            _mm256_set1_ps(scale),
            _mm256_set1_ps(EXP2_MIN),
        );
        let (vmagic, vmagic_bits, v127) = (
            _mm256_set1_ps(EXP2_ROUND),
            _mm256_set1_epi32(EXP2_ROUND.to_bits() as i32),
            _mm256_set1_epi32(127),
        );
        let c = EXP2_POLY.map(|v| _mm256_set1_ps(v));
        let mut x = 0;
        while x + 8 <= n {
            // SAFETY: x + 8 <= n bounds num, den and q; x + j + 8 <= n + t - 1 <= col.len()
            // bounds col (both checked above).
            unsafe {
                let cp = self.col.as_ptr().add(x);
                let mut s = _mm256_loadu_ps(cp);
                for j in 1..t {
                    s = _mm256_add_ps(s, _mm256_loadu_ps(cp.add(j)));
                }
                let keep = _mm256_cmp_ps(s, vcut, _CMP_LE_OQ);
                if _mm256_movemask_ps(keep) == 0 {
                    // All 8 weights are dropped.
                    x += 8;
                    continue;
                }
                // exp2, as the scalar `exp2`.
                let xv = _mm256_max_ps(_mm256_mul_ps(s, vscale), vmin);
                let r = _mm256_add_ps(xv, vmagic);
                let f = _mm256_sub_ps(xv, _mm256_sub_ps(r, vmagic));
                let ni = _mm256_sub_epi32(_mm256_castps_si256(r), vmagic_bits);
                let mut p = _mm256_fmadd_ps(f, c[4], c[3]);
                p = _mm256_fmadd_ps(p, f, c[2]);
                p = _mm256_fmadd_ps(p, f, c[1]);
                p = _mm256_fmadd_ps(p, f, c[0]);
                let two_n = _mm256_castsi256_ps(_mm256_slli_epi32(_mm256_add_epi32(ni, v127), 23));
                let g = _mm256_and_ps(_mm256_mul_ps(p, two_n), keep);
                let np = self.num.as_mut_ptr().add(x);
                let dp = self.den.as_mut_ptr().add(x);
                let qv = _mm256_loadu_ps(self.q.as_ptr().add(x));
                _mm256_storeu_ps(np, _mm256_fmadd_ps(g, qv, _mm256_loadu_ps(np)));
                _mm256_storeu_ps(dp, _mm256_add_ps(_mm256_loadu_ps(dp), g));
            }
            x += 8;
        }
        self.run_from(x, t, cutoff, scale)
    }
}

/// 2^f for |f| <= 1/2: a degree-4 polynomial fitted for the least largest relative error
/// (2.7e-6 in f32, far below what decides a grey level).
const EXP2_POLY: [f32; 5] = [
    0.999_999_3,
    0.693_121_8,
    0.240_247_46,
    0.055_917_867,
    0.009_570_084,
];

/// Adding 1.5 x 2^23 to a small float rounds it to an integer held in the low mantissa bits.
const EXP2_ROUND: f32 = 12_582_912.0;
/// [`exp2`]'s inputs are clamped here, so that 2^n stays a normal float's exponent (dropped
/// weights go far below it).
const EXP2_MIN: f32 = -100.0;

/// 2^x for x in [-11, 0] (the weights' range), from plain arithmetic (the AVX2 path repeats it
/// lane for lane): x = n + f with n integer and |f| <= 1/2, 2^f by [`EXP2_POLY`], 2^n by the
/// exponent bits.
#[inline(always)]
fn exp2(x: f32) -> f32 {
    let x = x.max(EXP2_MIN);
    let r = x + EXP2_ROUND;
    let f = x - (r - EXP2_ROUND);
    let ni = (r.to_bits() as i32).wrapping_sub(EXP2_ROUND.to_bits() as i32);
    let c = EXP2_POLY;
    let p = f
        .mul_add(c[4], c[3])
        .mul_add(f, c[2])
        .mul_add(f, c[1])
        .mul_add(f, c[0]);
    p * f32::from_bits(((ni + 127) << 23) as u32)
}

/// Paper 2's preprocessing: [`nlm`], then [`clahe`].
pub fn denoise_and_equalize(img: &Image, depth: u8, n: &Nlm, c: &Clahe) -> Result<Image> {
    clahe(&nlm(img, depth, n)?, depth, c)
}

#[cfg(test)]
#[path = "tests/preprocess.rs"]
mod tests;
