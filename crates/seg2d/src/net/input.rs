//! The network's input: the standardized channels of each architecture (intensity; I, DoLP and
//! AoLP), padded to a multiple of 32.

use std::borrow::Cow;

use rayon::prelude::*;
use tch::Tensor;

use super::bad;
use super::config::{Arch, MAX_SIDE, MIN_SIDE, PAD};
use crate::error::Result;
use binpick_image::image::Image;
use binpick_image::polar::Products;

/// The network's input: the standardized channels, padded.
#[derive(Debug)]
pub struct Input {
    /// `[1, 3 * backbones, H', W']` with `H', W'` multiples of 32.
    pub tensor: Tensor,
    /// The image's columns (before padding).
    pub width: usize,
    /// The image's rows.
    pub height: usize,
}

/// Mean and standard deviation (at least 1e-3) of `v`, summed in fixed chunks so that any
/// number of threads gives the same figures.
fn moments(v: &[f32]) -> (f64, f64) {
    const CHUNK: usize = 1 << 14;
    let n = v.len().max(1) as f64;
    let sum = |f: &(dyn Fn(f32) -> f64 + Sync)| -> f64 {
        v.par_chunks(CHUNK)
            .map(|c| c.iter().map(|&x| f(x)).sum::<f64>())
            .collect::<Vec<f64>>()
            .iter()
            .sum()
    };
    let mean = sum(&|x| x as f64) / n;
    let var = sum(&|x| (x as f64 - mean).powi(2)) / n;
    (mean, var.sqrt().max(1e-3))
}

/// The input tensor for `arch` (see the module docs for the channels).
pub fn make_input(arch: Arch, intensity: &Image, polar: Option<&Products>) -> Result<Input> {
    let (w, h) = (intensity.width, intensity.height);
    if w < MIN_SIDE || h < MIN_SIDE || w > MAX_SIDE || h > MAX_SIDE {
        return Err(bad(
            "mask r-cnn",
            format!("image is {w} x {h}; the network takes {MIN_SIDE}..={MAX_SIDE} pixels a side"),
        ));
    }
    if intensity.data.len() != w * h {
        return Err(bad(
            "mask r-cnn",
            format!(
                "image data holds {} values, not {w} x {h}",
                intensity.data.len()
            ),
        ));
    }
    if intensity.data.iter().any(|v| !v.is_finite()) {
        return Err(bad(
            "mask r-cnn",
            "the intensity image has NaN or infinite pixels".into(),
        ));
    }
    let i = Cow::Borrowed(intensity.data.as_slice());
    let pol = |what: &str| -> Result<&Products> {
        let p = polar.ok_or_else(|| {
            bad(
                "mask r-cnn",
                format!("the {what} network needs the polarization channels (I0, I45, I90, I135 or a raw mosaic); this frame has only an intensity image"),
            )
        })?;
        if p.dolp.width != w || p.dolp.height != h || p.aolp.width != w || p.aolp.height != h {
            return Err(bad(
                "mask r-cnn",
                format!(
                    "polarization images are {} x {}, the intensity image {w} x {h}",
                    p.dolp.width, p.dolp.height
                ),
            ));
        }
        Ok(p)
    };
    let clean = |v: &[f32]| -> Cow<'_, [f32]> {
        v.iter()
            .map(|x| if x.is_finite() { *x } else { 0.0 })
            .collect()
    };
    // Each distinct channel once, with how many input channels repeat it (standardized once).
    let chans: Vec<(Cow<'_, [f32]>, usize)> = match arch {
        Arch::Intensity => vec![(i, 3)],
        Arch::Concat => {
            let p = pol("concat")?;
            let a = p
                .aolp
                .data
                .iter()
                .map(|a| {
                    if a.is_finite() {
                        a / std::f32::consts::PI
                    } else {
                        0.0
                    }
                })
                .collect();
            vec![(i, 1), (clean(&p.dolp.data), 1), (a, 1)]
        }
        Arch::Polarized => {
            let p = pol("polarized")?;
            let a = clean(&p.aolp.data);
            // Elementwise, so the same values on any number of threads.
            let (cos, sin): (Vec<f32>, Vec<f32>) = a
                .par_iter()
                .map(|a| (0.5 * (1.0 + (2.0 * a).cos()), 0.5 * (1.0 + (2.0 * a).sin())))
                .unzip();
            vec![
                (i, 3),
                (clean(&p.dolp.data), 3),
                (a.iter().map(|a| a / std::f32::consts::PI).collect(), 1),
                (cos.into(), 1),
                (sin.into(), 1),
            ]
        }
    };
    let n: usize = chans.iter().map(|c| c.1).sum();
    let (pw, ph) = (w.div_ceil(PAD) * PAD, h.div_ceil(PAD) * PAD);
    let mut data = vec![0.0f32; n * pw * ph];
    let plane = pw * ph;
    let mut c = 0;
    for (ch, repeat) in chans {
        let (mean, sd) = moments(&ch);
        data[c * plane..(c + 1) * plane]
            .par_chunks_mut(pw)
            .zip(ch.par_chunks(w))
            .for_each(|(row, src)| {
                for (o, &x) in row.iter_mut().zip(src) {
                    *o = ((x as f64 - mean) / sd) as f32;
                }
            });
        for r in 1..repeat {
            data.copy_within(c * plane..(c + 1) * plane, (c + r) * plane);
        }
        c += repeat;
    }
    let tensor = Tensor::from_slice(&data).view([1, n as i64, ph as i64, pw as i64]);
    Ok(Input {
        tensor,
        width: w,
        height: h,
    })
}
