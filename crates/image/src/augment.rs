//! AoLP-aware geometric augmentation for training data (paper 1, section 3.2). Moving an image
//! moves the directions its polarization angles point in, so the angles must change with it:
//!
//! Convention: image axes x right, y down; AoLP is measured from +x towards +y (clockwise as
//! seen on screen), in `[0, π)`. [`Transform::Rotate`] by `t` degrees turns the content
//! counterclockwise on screen, so every AoLP becomes `AoLP - t mod π`; a horizontal flip maps it
//! to `π - AoLP` (mod π). Intensities, DoLP and masks only move.
//!
//! Channels `I0..I135` are transformed through their Stokes vector: `(s1, s2)` is rotated by
//! `-2t` (flip: `s2 -> -s2`), then `I_θ = (s0 + s1 cos 2θ + s2 sin 2θ) / 2` at each polarizer angle.
//! Pixels that come from outside the image are 0 (mask 0, background).

use nalgebra::{Matrix2, Vector2};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::image::Image;
use crate::polar::Channels;

/// A geometric transform about the image centre.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Transform {
    /// Counterclockwise on screen by this many degrees, about the image centre, same size.
    Rotate {
        /// Degrees.
        degrees: f64,
    },
    /// Mirror left to right.
    FlipHorizontal,
}

impl Transform {
    /// The output-to-input map of pixel centres (x, y) for a `w x h` image: `src = A dst + b`.
    fn inverse(&self, w: usize, h: usize) -> (Matrix2<f64>, Vector2<f64>) {
        let c = Vector2::new((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        let a = match *self {
            // On screen (y down) a counterclockwise turn by t maps (x, y) to
            // (x cos t + y sin t, -x sin t + y cos t) about the centre; its inverse is the
            // transpose.
            Transform::Rotate { degrees } => {
                let (s, co) = degrees.to_radians().sin_cos();
                Matrix2::new(co, -s, s, co)
            }
            Transform::FlipHorizontal => Matrix2::new(-1.0, 0.0, 0.0, 1.0),
        };
        (a, c - a * c)
    }

    /// What it does to an AoLP value (radians), result in `[0, π)`.
    pub fn aolp(&self, a: f32) -> f32 {
        let pi = std::f32::consts::PI;
        let v = match *self {
            Transform::Rotate { degrees } => a - degrees.to_radians() as f32,
            Transform::FlipHorizontal => pi - a,
        };
        let v = v.rem_euclid(pi);
        if v >= pi { 0.0 } else { v }
    }

    /// The `(s1, s2)` of a transformed pixel.
    fn stokes(&self, s1: f64, s2: f64) -> (f64, f64) {
        match *self {
            Transform::Rotate { degrees } => {
                let (s, c) = (2.0 * degrees.to_radians()).sin_cos();
                (s1 * c + s2 * s, -s1 * s + s2 * c)
            }
            Transform::FlipHorizontal => (s1, -s2),
        }
    }

    /// A box `[x0, y0, x1, y1]` (pixel-centre coordinates) after the transform: the bounding box
    /// of its moved corners, clipped to the image; `None` when it leaves the image.
    pub fn bbox(&self, b: [f64; 4], w: usize, h: usize) -> Option<[f64; 4]> {
        let (a, t) = self.inverse(w, h);
        let fwd = a.try_inverse()?;
        let corners = [[b[0], b[1]], [b[2], b[1]], [b[0], b[3]], [b[2], b[3]]]
            .map(|p| fwd * (Vector2::new(p[0], p[1]) - t));
        let (mut lo, mut hi) = (
            Vector2::repeat(f64::INFINITY),
            Vector2::repeat(f64::NEG_INFINITY),
        );
        for c in &corners {
            lo = lo.inf(c);
            hi = hi.sup(c);
        }
        let (mx, my) = (w as f64 - 1.0, h as f64 - 1.0);
        let out = [lo.x.max(0.0), lo.y.max(0.0), hi.x.min(mx), hi.y.min(my)];
        (out[0] <= out[2] && out[1] <= out[3]).then_some(out)
    }
}

fn warp(img: &Image, t: &Transform, nearest: bool) -> Image {
    let (w, h) = (img.width, img.height);
    let (a, b) = t.inverse(w, h);
    let mut out = vec![0.0f32; w * h];
    out.par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(y, row)| {
            for (x, o) in row.iter_mut().enumerate() {
                let s = a * Vector2::new(x as f64, y as f64) + b;
                *o = if nearest {
                    let (sx, sy) = (s.x.round(), s.y.round());
                    if sx >= 0.0 && sy >= 0.0 && sx < w as f64 && sy < h as f64 {
                        img.data[sy as usize * w + sx as usize]
                    } else {
                        0.0
                    }
                } else {
                    bilinear(img, s.x, s.y)
                };
            }
        });
    Image {
        width: w,
        height: h,
        data: out,
    }
}

/// Bilinear sample at (x, y); 0 outside (half a pixel of tolerance at the edges).
fn bilinear(img: &Image, x: f64, y: f64) -> f32 {
    let (w, h) = (img.width as f64, img.height as f64);
    if x < -0.5 || y < -0.5 || x > w - 0.5 || y > h - 0.5 {
        return 0.0;
    }
    let (x, y) = (x.clamp(0.0, w - 1.0), y.clamp(0.0, h - 1.0));
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(img.width - 1), (y0 + 1).min(img.height - 1));
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let at = |xx: usize, yy: usize| img.data[yy * img.width + xx] as f64;
    let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
    let bot = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
    (top * (1.0 - fy) + bot * fy) as f32
}

/// An intensity-like image (intensity, DoLP, s0) moved by `t`, bilinear.
pub fn transform_image(img: &Image, t: &Transform) -> Image {
    warp(img, t, false)
}

/// A mask or id image moved by `t`, nearest neighbour (ids are never blended).
pub fn transform_mask(mask: &Image, t: &Transform) -> Image {
    warp(mask, t, true)
}

/// An AoLP image moved by `t` with its angles changed (see the module doc). Angles are sampled
/// at the nearest pixel: averaging angles across the 0/π seam would be wrong.
pub fn transform_aolp(aolp: &Image, t: &Transform) -> Image {
    let mut m = warp(aolp, t, true);
    for v in &mut m.data {
        *v = t.aolp(*v);
    }
    m
}

/// The four polarizer channels moved by `t`, their Stokes vectors rotated with them.
pub fn transform_channels(ch: &Channels, t: &Transform) -> Channels {
    let g = |i: &Image| warp(i, t, false);
    let (a, b, c, d) = (g(&ch.i0), g(&ch.i45), g(&ch.i90), g(&ch.i135));
    let n = a.data.len();
    let mut out: [Vec<f32>; 4] = std::array::from_fn(|_| vec![0.0; n]);
    let [o0, o1, o2, o3] = &mut out;
    let px = a.data.iter().zip(&b.data).zip(&c.data).zip(&d.data);
    let outs = o0
        .iter_mut()
        .zip(o1.iter_mut())
        .zip(o2.iter_mut())
        .zip(o3.iter_mut());
    for ((((i0, i45), i90), i135), (((q0, q1), q2), q3)) in px.zip(outs) {
        let (i0, i45, i90, i135) = (*i0 as f64, *i45 as f64, *i90 as f64, *i135 as f64);
        let s0 = (i0 + i45 + i90 + i135) / 2.0;
        let (s1, s2) = t.stokes(i0 - i90, i45 - i135);
        // I_θ = (s0 + s1 cos 2θ + s2 sin 2θ) / 2 at θ = 0, 45, 90, 135.
        *q0 = ((s0 + s1) / 2.0) as f32;
        *q1 = ((s0 + s2) / 2.0) as f32;
        *q2 = ((s0 - s1) / 2.0) as f32;
        *q3 = ((s0 - s2) / 2.0) as f32;
    }
    let [o0, o1, o2, o3] = out;
    let img = |data| Image {
        width: a.width,
        height: a.height,
        data,
    };
    Channels {
        i0: img(o0),
        i45: img(o1),
        i90: img(o2),
        i135: img(o3),
    }
}
