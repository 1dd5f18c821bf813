//! The pieces of Mask R-CNN that are not layers: boxes and their IoU, the box coder, anchors,
//! the matcher and sampler, batched NMS, RoIAlign (on `grid_sampler_2d`) and mask pasting.
//!
//! Boxes are `[x1, y1, x2, y2]` in input pixels, continuous coordinates: pixel `(i, j)` covers
//! `[i, i + 1) x [j, j + 1)`.

use tch::{Kind, Tensor};

use crate::error::{Result, Seg2dError};
use binpick_image::mask::Mask;

/// A box `[x1, y1, x2, y2]`.
pub type Bbox = [f32; 4];

/// Area of a box (0 when inverted).
pub fn area(b: &Bbox) -> f32 {
    (b[2] - b[0]).max(0.0) * (b[3] - b[1]).max(0.0)
}

/// Intersection over union of two boxes.
pub fn iou(a: &Bbox, b: &Bbox) -> f32 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    let union = area(a) + area(b) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

/// The share of `a`'s area that lies inside `b` (0 for an empty `a`).
pub fn inside_share(a: &Bbox, b: &Bbox) -> f32 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let aa = area(a);
    if aa > 0.0 { w * h / aa } else { 0.0 }
}

/// Box coder weights (RPN: 1, 1, 1, 1; box head: 10, 10, 5, 5).
#[derive(Debug, Clone, Copy)]
pub struct Coder {
    /// Weights on dx, dy, dw, dh.
    pub weights: [f32; 4],
}

/// The largest log-scale change a delta may ask for (torchvision's `log(1000 / 16)`).
const MAX_DWH: f32 = 4.135_166_6;

impl Coder {
    /// Deltas taking `anchor` to `target`.
    pub fn encode(&self, anchor: &Bbox, target: &Bbox) -> [f32; 4] {
        let (aw, ah) = (
            (anchor[2] - anchor[0]).max(1e-3),
            (anchor[3] - anchor[1]).max(1e-3),
        );
        let (ax, ay) = (anchor[0] + 0.5 * aw, anchor[1] + 0.5 * ah);
        let (tw, th) = (
            (target[2] - target[0]).max(1e-3),
            (target[3] - target[1]).max(1e-3),
        );
        let (tx, ty) = (target[0] + 0.5 * tw, target[1] + 0.5 * th);
        let w = self.weights;
        [
            w[0] * (tx - ax) / aw,
            w[1] * (ty - ay) / ah,
            w[2] * (tw / aw).ln(),
            w[3] * (th / ah).ln(),
        ]
    }

    /// The box `deltas` make of `anchor`.
    pub fn decode(&self, anchor: &Bbox, d: &[f32]) -> Bbox {
        let (aw, ah) = (anchor[2] - anchor[0], anchor[3] - anchor[1]);
        let (ax, ay) = (anchor[0] + 0.5 * aw, anchor[1] + 0.5 * ah);
        let w = self.weights;
        let (dx, dy) = (d[0] / w[0], d[1] / w[1]);
        let dw = (d[2] / w[2]).clamp(-MAX_DWH, MAX_DWH);
        let dh = (d[3] / w[3]).clamp(-MAX_DWH, MAX_DWH);
        let (cx, cy) = (ax + dx * aw, ay + dy * ah);
        let (bw, bh) = (aw * dw.exp(), ah * dh.exp());
        [cx - 0.5 * bw, cy - 0.5 * bh, cx + 0.5 * bw, cy + 0.5 * bh]
    }
}

/// Clips a box to a `w x h` image.
pub fn clip(b: &Bbox, w: f32, h: f32) -> Bbox {
    [
        b[0].clamp(0.0, w),
        b[1].clamp(0.0, h),
        b[2].clamp(0.0, w),
        b[3].clamp(0.0, h),
    ]
}

/// Anchors of one feature level, in the order of a `[A, H, W]` map flattened as `(y, x, a)`:
/// centred on the level's pixels, one per aspect ratio (`h / w`), of area `size²`.
pub fn anchors(fh: usize, fw: usize, stride: f32, size: f32, ratios: &[f32]) -> Vec<Bbox> {
    let mut out = Vec::with_capacity(fh * fw * ratios.len());
    for y in 0..fh {
        for x in 0..fw {
            let (cx, cy) = ((x as f32 + 0.5) * stride, (y as f32 + 0.5) * stride);
            for &r in ratios {
                let (w, h) = (size / r.sqrt(), size * r.sqrt());
                out.push([cx - 0.5 * w, cy - 0.5 * h, cx + 0.5 * w, cy + 0.5 * h]);
            }
        }
    }
    out
}

/// The seeded generator of the samplers and augmentation (SplitMix64).
pub use crate::rng::SplitMix64 as Rng;

/// For each box in `items`, the best-overlapping box of `truth` and that IoU (`(-1, 0)` when
/// `truth` is empty).
pub fn best_match(items: &[Bbox], truth: &[Bbox]) -> Vec<(isize, f32)> {
    items
        .iter()
        .map(|b| {
            let mut best = (-1isize, 0.0f32);
            for (k, t) in truth.iter().enumerate() {
                let v = iou(b, t);
                if v > best.1 {
                    best = (k as isize, v);
                }
            }
            best
        })
        .collect()
}

/// Picks at most `total` of the labelled items, at most `total * fraction` of them positive
/// (label 1), the rest negative (label 0); -1 is ignored. Returns (positives, negatives).
pub fn sample(
    labels: &[i8],
    total: usize,
    fraction: f32,
    rng: &mut Rng,
) -> (Vec<usize>, Vec<usize>) {
    let mut pos: Vec<usize> = (0..labels.len()).filter(|&i| labels[i] == 1).collect();
    let mut neg: Vec<usize> = (0..labels.len()).filter(|&i| labels[i] == 0).collect();
    rng.shuffle(&mut pos);
    rng.shuffle(&mut neg);
    pos.truncate(((total as f32 * fraction) as usize).max(1));
    neg.truncate(total.saturating_sub(pos.len()));
    (pos, neg)
}

/// Greedy NMS over boxes grouped by `group` (boxes of different groups never suppress each
/// other): indices kept, best score first, at most `keep`.
pub fn batched_nms(
    boxes: &[Bbox],
    scores: &[f32],
    group: &[usize],
    thresh: f32,
    keep: usize,
) -> Vec<usize> {
    let mut order: Vec<usize> = (0..boxes.len()).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
    let mut kept: Vec<usize> = Vec::new();
    let mut dead = vec![false; boxes.len()];
    for (n, &i) in order.iter().enumerate() {
        if dead[i] {
            continue;
        }
        kept.push(i);
        if kept.len() == keep {
            break;
        }
        for &j in &order[n + 1..] {
            if !dead[j] && group[j] == group[i] && iou(&boxes[i], &boxes[j]) > thresh {
                dead[j] = true;
            }
        }
    }
    kept
}

/// RoIAlign on `grid_sampler_2d`: for each box (input pixels), `out x out` bins, each the mean of
/// `ratio x ratio` bilinear samples of the zero-padded feature map (`spatial_scale` = 1 /
/// stride). `features` is `[1, C, H, W]` (every box samples it) or `[R, C, H, W]` (box `r`
/// samples map `r`). Returns `[R, C, out, out]`.
pub fn roi_align(
    features: &Tensor,
    boxes: &[Bbox],
    spatial_scale: f32,
    out: usize,
    ratio: usize,
) -> Tensor {
    let size = features.size();
    let (n, c, h, w) = (size[0], size[1], size[2], size[3]);
    let r = boxes.len() as i64;
    if r == 0 {
        return Tensor::zeros(
            [0, c, out as i64, out as i64],
            (Kind::Float, features.device()),
        );
    }
    let s = out * ratio;
    let mut grid = Vec::with_capacity(boxes.len() * s * s * 2);
    for b in boxes {
        let (x1, y1) = (b[0] * spatial_scale, b[1] * spatial_scale);
        let bw = ((b[2] - b[0]) * spatial_scale).max(1e-3) / out as f32;
        let bh = ((b[3] - b[1]) * spatial_scale).max(1e-3) / out as f32;
        for iy in 0..s {
            // Sample centre in the map's edge coordinates (pixel k spans [k, k + 1)).
            let y = y1 + bh * ((iy / ratio) as f32 + ((iy % ratio) as f32 + 0.5) / ratio as f32);
            for ix in 0..s {
                let x =
                    x1 + bw * ((ix / ratio) as f32 + ((ix % ratio) as f32 + 0.5) / ratio as f32);
                // align_corners = false: -1 and 1 are the map's outer edges.
                grid.push(2.0 * x / w as f32 - 1.0);
                grid.push(2.0 * y / h as f32 - 1.0);
            }
        }
    }
    let grid = Tensor::from_slice(&grid).to_device(features.device());
    let sampled = if n == 1 && r != 1 {
        let g = grid.view([1, r * s as i64, s as i64, 2]);
        features
            .grid_sampler_2d(&g, 0, 0, false)
            .view([c, r, s as i64, s as i64])
            .permute([1, 0, 2, 3])
    } else {
        let g = grid.view([r, s as i64, s as i64, 2]);
        features.grid_sampler_2d(&g, 0, 0, false)
    };
    if ratio == 1 {
        sampled.contiguous()
    } else {
        let k = ratio as i64;
        sampled.avg_pool2d([k, k], [k, k], [0, 0], false, true, None::<i64>)
    }
}

/// One image's feature map (`[1, C, H, W]`) read out of libtorch in channels-last order (each
/// pixel's `C` values together), for [`roi_align_nhwc`].
#[derive(Debug, Clone)]
pub struct NhwcMap {
    data: Vec<f32>,
    h: usize,
    w: usize,
    c: usize,
}

impl NhwcMap {
    /// The values of `t`, `[1, C, H, W]` (a copy; free of a permute when `t` is channels-last).
    pub fn new(t: &Tensor) -> Result<NhwcMap> {
        let s = t.size();
        if s.len() != 4 || s[0] != 1 {
            return Err(Seg2dError::BadInput {
                op: "roi align",
                msg: format!("a feature map is [1, C, H, W], not {s:?}"),
            });
        }
        let data = to_vec(&t.permute([0, 2, 3, 1]))?;
        Ok(NhwcMap {
            data,
            h: s[2] as usize,
            w: s[3] as usize,
            c: s[1] as usize,
        })
    }
    /// Channels.
    pub fn channels(&self) -> usize {
        self.c
    }
}

/// [`roi_align`] of one box for inference, on a channels-last map, into `dst`
/// (`out x out x C`, channels last): the same samples and the same bilinear weights as
/// `grid_sampler_2d` (zero outside the map), averaged over `ratio x ratio` per bin, without
/// autograd. libtorch's sampler gathers each sample's channels a plane apart; here they are
/// adjacent, 5-10x faster for the heads' hundreds of boxes.
pub fn roi_align_nhwc(
    map: &NhwcMap,
    b: &Bbox,
    spatial_scale: f32,
    out: usize,
    ratio: usize,
    dst: &mut [f32],
) {
    let (h, w, c) = (map.h as i64, map.w as i64, map.c);
    dst.fill(0.0);
    let (x1, y1) = (b[0] * spatial_scale, b[1] * spatial_scale);
    let bw = ((b[2] - b[0]) * spatial_scale).max(1e-3) / out as f32;
    let bh = ((b[3] - b[1]) * spatial_scale).max(1e-3) / out as f32;
    let norm = 1.0 / (ratio * ratio) as f32;
    let pixel = |x: i64, y: i64| -> Option<&[f32]> {
        (x >= 0 && y >= 0 && x < w && y < h).then(|| {
            let o = (y * w + x) as usize * c;
            &map.data[o..o + c]
        })
    };
    for oy in 0..out {
        for ox in 0..out {
            let acc = &mut dst[(oy * out + ox) * c..(oy * out + ox + 1) * c];
            for sy in 0..ratio {
                // Edge coordinates (pixel k spans [k, k + 1)) to pixel-centre ones.
                let ye = y1 + bh * (oy as f32 + (sy as f32 + 0.5) / ratio as f32);
                let yc = ye - 0.5;
                let y0 = yc.floor();
                let fy = yc - y0;
                for sx in 0..ratio {
                    let xe = x1 + bw * (ox as f32 + (sx as f32 + 0.5) / ratio as f32);
                    let xc = xe - 0.5;
                    let x0 = xc.floor();
                    let fx = xc - x0;
                    let (x0, y0) = (x0 as i64, y0 as i64);
                    for (px, py, wt) in [
                        (x0, y0, (1.0 - fx) * (1.0 - fy)),
                        (x0 + 1, y0, fx * (1.0 - fy)),
                        (x0, y0 + 1, (1.0 - fx) * fy),
                        (x0 + 1, y0 + 1, fx * fy),
                    ] {
                        if let Some(p) = pixel(px, py) {
                            let wt = wt * norm;
                            for (a, v) in acc.iter_mut().zip(p) {
                                *a += wt * v;
                            }
                        }
                    }
                }
            }
        }
    }
}

/// `t` (`[N, C, H, W]`) with the same values in channels-last (NHWC) memory order.
pub fn channels_last(t: &Tensor) -> Tensor {
    t.permute([0, 2, 3, 1]).contiguous().permute([0, 3, 1, 2])
}

/// The brute-force RoIAlign [`roi_align`] must equal: the same samples, bilinear by hand, zero
/// outside the map. `map` is one `h x w` channel, row-major.
pub fn roi_align_reference(
    map: &[f32],
    w: usize,
    h: usize,
    b: &Bbox,
    spatial_scale: f32,
    out: usize,
    ratio: usize,
) -> Vec<f32> {
    let at = |x: i64, y: i64| -> f32 {
        if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
            0.0
        } else {
            map[y as usize * w + x as usize]
        }
    };
    let bw = ((b[2] - b[0]) * spatial_scale).max(1e-3) / out as f32;
    let bh = ((b[3] - b[1]) * spatial_scale).max(1e-3) / out as f32;
    let mut res = vec![0.0f32; out * out];
    for oy in 0..out {
        for ox in 0..out {
            let mut sum = 0.0f64;
            for sy in 0..ratio {
                for sx in 0..ratio {
                    let ye =
                        b[1] * spatial_scale + bh * (oy as f32 + (sy as f32 + 0.5) / ratio as f32);
                    let xe =
                        b[0] * spatial_scale + bw * (ox as f32 + (sx as f32 + 0.5) / ratio as f32);
                    // Edge coordinates to pixel-centre coordinates.
                    let (xc, yc) = (xe as f64 - 0.5, ye as f64 - 0.5);
                    let (x0, y0) = (xc.floor() as i64, yc.floor() as i64);
                    let (fx, fy) = (xc - x0 as f64, yc - y0 as f64);
                    sum += (1.0 - fx) * (1.0 - fy) * at(x0, y0) as f64
                        + fx * (1.0 - fy) * at(x0 + 1, y0) as f64
                        + (1.0 - fx) * fy * at(x0, y0 + 1) as f64
                        + fx * fy * at(x0 + 1, y0 + 1) as f64;
                }
            }
            res[oy * out + ox] = (sum / (ratio * ratio) as f64) as f32;
        }
    }
    res
}

/// Pastes an `m x m` mask probability map (row-major) predicted for box `b` into a `w x h`
/// image: each pixel inside the box samples the map bilinearly (edges clamped) and is set when
/// the probability is at least `thresh`.
pub fn paste_mask(probs: &[f32], m: usize, b: &Bbox, w: usize, h: usize, thresh: f32) -> Mask {
    paste_mask_counted(probs, m, b, w, h, thresh).0
}

/// [`paste_mask`] and the number of pixels it set (counting them afterwards would read the
/// whole image: 25 ms for 50 masks at 1024 x 1024).
pub fn paste_mask_counted(
    probs: &[f32],
    m: usize,
    b: &Bbox,
    w: usize,
    h: usize,
    thresh: f32,
) -> (Mask, u64) {
    let mut mask = Mask::empty(w, h);
    let mut set = 0;
    let (bw, bh) = ((b[2] - b[0]).max(1e-3), (b[3] - b[1]).max(1e-3));
    let x0 = b[0].floor().max(0.0) as usize;
    let y0 = b[1].floor().max(0.0) as usize;
    let x1 = (b[2].ceil().max(0.0) as usize).min(w);
    let y1 = (b[3].ceil().max(0.0) as usize).min(h);
    let at = |x: usize, y: usize| probs[y * m + x];
    for y in y0..y1 {
        let v = ((y as f32 + 0.5 - b[1]) / bh * m as f32 - 0.5).clamp(0.0, m as f32 - 1.0);
        let (vy, fy) = (v.floor() as usize, v - v.floor());
        let vy1 = (vy + 1).min(m - 1);
        for x in x0..x1 {
            let u = ((x as f32 + 0.5 - b[0]) / bw * m as f32 - 0.5).clamp(0.0, m as f32 - 1.0);
            let (ux, fx) = (u.floor() as usize, u - u.floor());
            let ux1 = (ux + 1).min(m - 1);
            let p = (1.0 - fx) * (1.0 - fy) * at(ux, vy)
                + fx * (1.0 - fy) * at(ux1, vy)
                + (1.0 - fx) * fy * at(ux, vy1)
                + fx * fy * at(ux1, vy1);
            // Only pixels whose centre lies in the box.
            let (cx, cy) = (x as f32 + 0.5, y as f32 + 0.5);
            if p >= thresh && cx >= b[0] && cx <= b[2] && cy >= b[1] && cy <= b[3] {
                mask.bits[y * w + x] = true;
                set += 1;
            }
        }
    }
    (mask, set)
}

/// A tensor's values as a flat `Vec<f32>`.
pub fn to_vec(t: &Tensor) -> Result<Vec<f32>> {
    Vec::<f32>::try_from(&t.to_kind(Kind::Float).flatten(0, -1).contiguous()).map_err(|e| {
        Seg2dError::BadInput {
            op: "tensor",
            msg: e.to_string(),
        }
    })
}
