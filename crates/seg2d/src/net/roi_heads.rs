//! The RoI heads: RoIAlign by level, the box head (two FCs, class scores and deltas), the mask
//! head (28 x 28 logits per class), and detection (decoding, batched NMS, mask pasting).

use rayon::prelude::*;
use tch::{Kind, Tensor, nn};

use super::MaskRcnn;
use super::config::{BOX_CODER, MASK_SIDE, STRIDES};
use super::input::Input;
use super::ops::{self, Bbox};
use crate::error::Result;
use binpick_image::mask::Mask;

#[derive(Debug)]
pub(super) struct BoxHead {
    pub(super) fc1: nn::Linear,
    pub(super) fc2: nn::Linear,
    pub(super) cls: nn::Linear,
    pub(super) bbox: nn::Linear,
}

#[derive(Debug)]
pub(super) struct MaskHead {
    pub(super) convs: Vec<nn::Conv2D>,
    pub(super) deconv: nn::ConvTranspose2D,
    pub(super) logits: nn::Conv2D,
}

/// One detection.
#[derive(Debug, Clone)]
pub struct Detection {
    /// `[x1, y1, x2, y2]`.
    pub bbox: Bbox,
    /// Class probability.
    pub score: f32,
    /// Index into the config's categories.
    pub category: usize,
    /// The mask, pasted into the image; never empty (a detection whose mask would be is
    /// dropped).
    pub mask: Mask,
}

impl MaskRcnn {
    pub(super) fn level_of(&self, b: &Bbox) -> usize {
        let side = ops::area(b).max(1e-6).sqrt();
        let k = (4.0 + (side / self.config.canonical_size + 1e-6).log2()).floor();
        (k.clamp(2.0, 5.0) as usize) - 2
    }

    /// RoIAlign over the levels each box belongs to; rows in the boxes' order.
    pub(super) fn pool(&self, feats: &[Tensor], boxes: &[Bbox], out: usize) -> Tensor {
        let mut parts = Vec::new();
        let mut order = Vec::with_capacity(boxes.len());
        for (l, f) in feats.iter().enumerate() {
            let idx: Vec<usize> = (0..boxes.len())
                .filter(|&i| self.level_of(&boxes[i]) == l)
                .collect();
            if idx.is_empty() {
                continue;
            }
            let bs: Vec<Bbox> = idx.iter().map(|&i| boxes[i]).collect();
            parts.push(ops::roi_align(f, &bs, 1.0 / STRIDES[l], out, 2));
            order.extend(idx);
        }
        let cat = Tensor::cat(&parts, 0);
        let mut inv = vec![0i64; boxes.len()];
        for (pos, &i) in order.iter().enumerate() {
            inv[i] = pos as i64;
        }
        cat.index_select(0, &Tensor::from_slice(&inv))
    }

    /// [`MaskRcnn::pool`] for inference: each box from its level's channels-last map
    /// ([`ops::roi_align_nhwc`]), in parallel; `[R, C, out, out]` in channels-last layout.
    fn pool_nhwc(&self, maps: &[ops::NhwcMap], boxes: &[Bbox], out: usize) -> Tensor {
        let c = maps[0].channels();
        let per = out * out * c;
        let levels: Vec<usize> = boxes.iter().map(|b| self.level_of(b)).collect();
        let mut data = vec![0.0f32; boxes.len() * per];
        data.par_chunks_mut(per)
            .zip(boxes.par_iter().zip(&levels))
            .for_each(|(dst, (b, &l))| {
                ops::roi_align_nhwc(&maps[l], b, 1.0 / STRIDES[l], out, 2, dst);
            });
        let (r, o, c) = (boxes.len() as i64, out as i64, c as i64);
        Tensor::from_slice(&data)
            .view([r, o, o, c])
            .permute([0, 3, 1, 2])
    }

    pub(super) fn box_forward(&self, pooled: &Tensor) -> (Tensor, Tensor) {
        let h = &self.box_head;
        let t = pooled
            .flatten(1, -1)
            .apply(&h.fc1)
            .relu()
            .apply(&h.fc2)
            .relu();
        (t.apply(&h.cls), t.apply(&h.bbox))
    }

    pub(super) fn mask_forward(&self, pooled: &Tensor) -> Tensor {
        let m = &self.mask_head;
        let mut t = pooled.shallow_clone();
        for c in &m.convs {
            t = t.apply(c).relu();
        }
        t.apply(&m.deconv).relu().apply(&m.logits)
    }

    /// Detections in one image, best first (those whose pasted mask is empty are dropped), and
    /// (for `polarized`) the attention weights per level as `[3, H, W]` tensors.
    pub fn detect(&self, input: &Input) -> Result<(Vec<Detection>, Vec<Tensor>)> {
        tch::no_grad(|| self.detect_inner(input))
    }

    fn detect_inner(&self, input: &Input) -> Result<(Vec<Detection>, Vec<Tensor>)> {
        let (w, h) = (input.width as f32, input.height as f32);
        let c = &self.config;
        let (feats, alphas) = self.features(input);
        let alphas: Vec<Tensor> = alphas.into_iter().map(|a| a.squeeze_dim(0)).collect();
        let (obj, deltas, anchors, level) = self.rpn_all(&feats);
        let props = Self::proposals(
            &ops::to_vec(&obj)?,
            &ops::to_vec(&deltas)?,
            &anchors,
            &level,
            (w, h),
            c.pre_nms,
            c.post_nms,
        );
        if props.is_empty() {
            return Ok((Vec::new(), alphas));
        }
        let maps = feats
            .iter()
            .map(ops::NhwcMap::new)
            .collect::<Result<Vec<_>>>()?;
        let (cls, breg) = self.box_forward(&self.pool_nhwc(&maps, &props, 7));
        let prob = ops::to_vec(&cls.softmax(1, Kind::Float))?;
        let breg = ops::to_vec(&breg)?;
        let k = c.categories.len();
        let mut boxes = Vec::new();
        let mut scores = Vec::new();
        let mut cats = Vec::new();
        for (r, p) in props.iter().enumerate() {
            for j in 1..=k {
                let s = prob[r * (k + 1) + j];
                if s <= c.score_thresh || !s.is_finite() {
                    continue;
                }
                let o = (r * (k + 1) + j) * 4;
                let b = ops::clip(&BOX_CODER.decode(p, &breg[o..o + 4]), w, h);
                if b[2] - b[0] >= 1.0 && b[3] - b[1] >= 1.0 {
                    boxes.push(b);
                    scores.push(s);
                    cats.push(j - 1);
                }
            }
        }
        let keep = ops::batched_nms(&boxes, &scores, &cats, c.nms_thresh, c.max_detections);
        if keep.is_empty() {
            return Ok((Vec::new(), alphas));
        }
        let kb: Vec<Bbox> = keep.iter().map(|&i| boxes[i]).collect();
        let logits = self.mask_forward(&self.pool_nhwc(&maps, &kb, 14)).sigmoid();
        let probs = ops::to_vec(&logits)?;
        let s = MASK_SIDE * MASK_SIDE;
        let dets = keep
            .iter()
            .enumerate()
            .filter_map(|(n, &i)| {
                let o = (n * k + cats[i]) * s;
                let (mask, area) = ops::paste_mask_counted(
                    &probs[o..o + s],
                    MASK_SIDE,
                    &boxes[i],
                    input.width,
                    input.height,
                    c.mask_thresh,
                );
                (area > 0).then_some(Detection {
                    bbox: boxes[i],
                    score: scores[i],
                    category: cats[i],
                    mask,
                })
            })
            .collect();
        Ok((dets, alphas))
    }
}
