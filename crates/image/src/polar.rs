//! Polarization: demosaicing a 2x2 polarizer mosaic, Stokes parameters, intensity, DoLP and AoLP,
//! exactly as `../shared/CLI.md` defines them:
//! `s0 = (I0 + I45 + I90 + I135) / 2`, `s1 = I0 - I90`, `s2 = I45 - I135`, `intensity = s0 / 2`,
//! `DoLP = sqrt(s1² + s2²) / s0` (0 where `s0 = 0`, never NaN; noise can push it above 1, as in
//! polanalyser), `AoLP = ½ atan2(s2, s1) mod π` in `[0, π)`.
//!
//! polanalyser's `intensity` is `s0` itself; ours is the mean of the four channels, `s0 / 2`.
//! Its bilinear demosaicing is OpenCV's Bayer bilinear on `u8`/`u16`, which rounds each
//! interpolated value half up: [`Demosaic::Bilinear`] does the same (and equals it away from the
//! border), [`Demosaic::BilinearExact`] keeps the exact average. At the border both replicate the
//! nearest super-pixel.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{ImageError, Result};
use crate::image::Image;

/// Where each polarizer angle sits in the 2x2 super-pixel: `grid[row][col]` in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Layout {
    /// Angles (0, 45, 90, 135, each once) at rows 0..2, columns 0..2.
    pub grid: [[u16; 2]; 2],
}

impl Default for Layout {
    /// Sony IMX250MZR (FLIR Blackfly S polarized): row 0 = [90, 45], row 1 = [135, 0].
    fn default() -> Self {
        Layout {
            grid: [[90, 45], [135, 0]],
        }
    }
}

impl Layout {
    /// Parses `"90,45,135,0"` (row 0 then row 1).
    pub fn parse(s: &str) -> Result<Layout> {
        let bad = || ImageError::BadInput {
            op: "layout",
            msg: format!(
                "{s:?}: expected four angles row by row, each of 0, 45, 90, 135 once, e.g. 90,45,135,0"
            ),
        };
        let v: Vec<u16> = s
            .split(',')
            .map(|t| t.trim().parse::<u16>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| bad())?;
        let mut sorted = v.clone();
        sorted.sort_unstable();
        if sorted != [0, 45, 90, 135] {
            return Err(bad());
        }
        Ok(Layout {
            grid: [[v[0], v[1]], [v[2], v[3]]],
        })
    }

    /// The (row, column) of `angle` in the super-pixel.
    fn offset(&self, angle: u16) -> (usize, usize) {
        for r in 0..2 {
            for c in 0..2 {
                if self.grid[r][c] == angle {
                    return (r, c);
                }
            }
        }
        (0, 0)
    }
}

/// How the mosaic becomes four full channels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Demosaic {
    /// Each 2x2 super-pixel becomes one pixel: `H/2 x W/2`.
    #[default]
    Quarter,
    /// Each angle interpolated bilinearly at every pixel (`H x W`), rounded half up to an
    /// integer as OpenCV does for 8- and 16-bit mosaics (so it equals polanalyser's).
    Bilinear,
    /// The same interpolation without rounding.
    BilinearExact,
}

/// The four polarizer channels.
#[derive(Debug, Clone, PartialEq)]
pub struct Channels {
    /// 0 degrees.
    pub i0: Image,
    /// 45 degrees.
    pub i45: Image,
    /// 90 degrees.
    pub i90: Image,
    /// 135 degrees.
    pub i135: Image,
}

/// Stokes parameters and what is derived from them.
#[derive(Debug, Clone, PartialEq)]
pub struct Products {
    /// `(I0 + I45 + I90 + I135) / 2`.
    pub s0: Image,
    /// `I0 - I90`.
    pub s1: Image,
    /// `I45 - I135`.
    pub s2: Image,
    /// `s0 / 2`.
    pub intensity: Image,
    /// Degree of linear polarization.
    pub dolp: Image,
    /// Angle of linear polarization, radians in `[0, π)`.
    pub aolp: Image,
}

/// Splits or interpolates a raw mosaic into its four channels. The mosaic needs even, non-zero
/// width and height.
pub fn demosaic(raw: &Image, layout: &Layout, method: Demosaic) -> Result<Channels> {
    let (w, h) = (raw.width, raw.height);
    if w == 0 || h == 0 || w % 2 == 1 || h % 2 == 1 {
        return Err(ImageError::BadInput {
            op: "demosaic",
            msg: format!(
                "a {w} x {h} mosaic: width and height must be even and non-zero (whole 2x2 super-pixels)"
            ),
        });
    }
    let (qw, qh) = (w / 2, h / 2);
    let quarter = |angle: u16| -> Image {
        let (oy, ox) = layout.offset(angle);
        let data = (0..qh)
            .flat_map(|y| (0..qw).map(move |x| (y, x)))
            .map(|(y, x)| raw.data[(2 * y + oy) * w + 2 * x + ox])
            .collect();
        Image {
            width: qw,
            height: qh,
            data,
        }
    };
    let channel = |angle: u16| -> Image {
        let q = quarter(angle);
        match method {
            Demosaic::Quarter => q,
            Demosaic::Bilinear | Demosaic::BilinearExact => {
                let (oy, ox) = layout.offset(angle);
                bilinear(&q, w, h, oy, ox, method == Demosaic::Bilinear)
            }
        }
    };
    Ok(Channels {
        i0: channel(0),
        i45: channel(45),
        i90: channel(90),
        i135: channel(135),
    })
}

/// The two sample indices (equal when the pixel holds a sample) around full-resolution
/// coordinate `y` for samples at `offset + 2k`, `k` in `0..n`, clamped to the grid.
fn around(y: usize, offset: usize, n: usize) -> (usize, usize) {
    let t = y as i64 - offset as i64;
    let clamp = |k: i64| k.clamp(0, n as i64 - 1) as usize;
    if t.rem_euclid(2) == 0 {
        let k = clamp(t.div_euclid(2));
        (k, k)
    } else {
        let k = t.div_euclid(2);
        (clamp(k), clamp(k + 1))
    }
}

/// Full-resolution bilinear interpolation of a channel sampled at `(oy + 2i, ox + 2j)`.
fn bilinear(q: &Image, w: usize, h: usize, oy: usize, ox: usize, round: bool) -> Image {
    let cols: Vec<(usize, usize)> = (0..w).map(|x| around(x, ox, q.width)).collect();
    let mut data = vec![0.0f32; w * h];
    data.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        let (r0, r1) = around(y, oy, q.height);
        let (a, b) = (&q.data[r0 * q.width..], &q.data[r1 * q.width..]);
        for (o, &(c0, c1)) in row.iter_mut().zip(&cols) {
            // Sums of four integers below 2^24 are exact in f32.
            let v = ((a[c0] + a[c1]) + (b[c0] + b[c1])) * 0.25;
            *o = if round { (v + 0.5).floor() } else { v };
        }
    });
    Image {
        width: w,
        height: h,
        data,
    }
}

/// Stokes parameters, intensity, DoLP and AoLP of four same-size channels.
pub fn products(ch: &Channels) -> Result<Products> {
    let (w, h) = (ch.i0.width, ch.i0.height);
    for (name, c) in [("i45", &ch.i45), ("i90", &ch.i90), ("i135", &ch.i135)] {
        if (c.width, c.height) != (w, h) {
            return Err(ImageError::BadInput {
                op: "polarization",
                msg: format!(
                    "{name} is {} x {} but i0 is {w} x {h}: the four channels must match",
                    c.width, c.height
                ),
            });
        }
    }
    let n = w * h;
    let mut planes: [Vec<f32>; 6] = std::array::from_fn(|_| vec![0.0f32; n]);
    let [p0, p1, p2, p3, p4, p5] = &mut planes;
    const CHUNK: usize = 4096;
    p0.par_chunks_mut(CHUNK)
        .zip(p1.par_chunks_mut(CHUNK))
        .zip(p2.par_chunks_mut(CHUNK))
        .zip(p3.par_chunks_mut(CHUNK))
        .zip(p4.par_chunks_mut(CHUNK))
        .zip(p5.par_chunks_mut(CHUNK))
        .enumerate()
        .for_each(|(c, (((((o0, o1), o2), o3), o4), o5))| {
            let start = c * CHUNK;
            for k in 0..o0.len() {
                let i = start + k;
                let (a, b, cc, d) = (
                    ch.i0.data[i] as f64,
                    ch.i45.data[i] as f64,
                    ch.i90.data[i] as f64,
                    ch.i135.data[i] as f64,
                );
                let s0 = (a + b + cc + d) / 2.0;
                let (s1, s2) = (a - cc, b - d);
                let dolp = if s0 != 0.0 {
                    (s1 * s1 + s2 * s2).sqrt() / s0
                } else {
                    0.0
                };
                let aolp = (0.5 * s2.atan2(s1)).rem_euclid(std::f64::consts::PI);
                // rem_euclid can round up to π itself for tiny negative angles.
                let aolp = if aolp >= std::f64::consts::PI {
                    0.0
                } else {
                    aolp
                };
                o0[k] = s0 as f32;
                o1[k] = s1 as f32;
                o2[k] = s2 as f32;
                o3[k] = (s0 / 2.0) as f32;
                o4[k] = dolp as f32;
                o5[k] = aolp as f32;
            }
        });
    let [v0, v1, v2, v3, v4, v5] = planes;
    let plane = |data: Vec<f32>| Image {
        width: w,
        height: h,
        data,
    };
    Ok(Products {
        s0: plane(v0),
        s1: plane(v1),
        s2: plane(v2),
        intensity: plane(v3),
        dolp: plane(v4),
        aolp: plane(v5),
    })
}
