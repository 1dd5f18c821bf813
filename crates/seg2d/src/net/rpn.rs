//! The region proposal network: objectness and box deltas per anchor over P2..P5, and the
//! proposals decoded from them (per-level top-k, clipping, NMS).

use tch::Tensor;
use tch::nn;

use super::MaskRcnn;
use super::config::{RPN_CODER, STRIDES};
use super::loss::RPN_NMS;
use super::ops::{self, Bbox};

#[derive(Debug)]
pub(super) struct Rpn {
    pub(super) conv: nn::Conv2D,
    pub(super) cls: nn::Conv2D,
    pub(super) bbox: nn::Conv2D,
    pub(super) a: i64,
}

impl Rpn {
    pub(super) fn new(p: nn::Path<'_>, f: i64, a: i64) -> Rpn {
        let c3 = nn::ConvConfig {
            padding: 1,
            ..Default::default()
        };
        let small = nn::ConvConfig {
            ws_init: nn::Init::Randn {
                mean: 0.0,
                stdev: 0.01,
            },
            ..Default::default()
        };
        Rpn {
            conv: nn::conv2d(&p / "conv", f, f, 3, c3),
            cls: nn::conv2d(&p / "cls", f, a, 1, small),
            bbox: nn::conv2d(&p / "bbox", f, 4 * a, 1, small),
            a,
        }
    }
    /// Objectness `[H W A]` and deltas `[H W A, 4]`, ordered `(y, x, a)`.
    pub(super) fn forward(&self, p: &Tensor) -> (Tensor, Tensor) {
        let t = p.apply(&self.conv).relu();
        let s = p.size();
        let obj = t.apply(&self.cls).permute([0, 2, 3, 1]).reshape([-1]);
        let d = t
            .apply(&self.bbox)
            .reshape([1, self.a, 4, s[2], s[3]])
            .permute([0, 3, 4, 1, 2])
            .reshape([-1, 4]);
        (obj, d)
    }
}

impl MaskRcnn {
    /// RPN outputs over all levels, and the anchors and level of each.
    pub(super) fn rpn_all(&self, feats: &[Tensor]) -> (Tensor, Tensor, Vec<Bbox>, Vec<usize>) {
        let mut objs = Vec::new();
        let mut ds = Vec::new();
        let mut anchors = Vec::new();
        let mut level = Vec::new();
        for (l, p) in feats.iter().enumerate() {
            let (o, d) = self.rpn.forward(p);
            let s = p.size();
            let a = ops::anchors(
                s[2] as usize,
                s[3] as usize,
                STRIDES[l],
                self.config.anchor_sizes[l],
                &self.config.aspect_ratios,
            );
            level.extend(std::iter::repeat_n(l, a.len()));
            anchors.extend(a);
            objs.push(o);
            ds.push(d);
        }
        (Tensor::cat(&objs, 0), Tensor::cat(&ds, 0), anchors, level)
    }

    /// Proposals: per level the `pre` best anchors, decoded and clipped, NMS per level, the
    /// `post` best overall.
    pub(super) fn proposals(
        obj: &[f32],
        deltas: &[f32],
        anchors: &[Bbox],
        level: &[usize],
        (w, h): (f32, f32),
        pre: usize,
        post: usize,
    ) -> Vec<Bbox> {
        let mut chosen: Vec<usize> = Vec::new();
        for l in 0..4 {
            let mut idx: Vec<usize> = (0..anchors.len()).filter(|&i| level[i] == l).collect();
            // Best first, ties to the lower index: a total order, so partitioning out the
            // best `pre` and sorting only those gives what a full sort would.
            let order = |a: &usize, b: &usize| obj[*b].total_cmp(&obj[*a]).then(a.cmp(b));
            if idx.len() > pre {
                idx.select_nth_unstable_by(pre, order);
                idx.truncate(pre);
            }
            idx.sort_unstable_by(order);
            chosen.extend(idx);
        }
        let mut boxes = Vec::with_capacity(chosen.len());
        let mut scores = Vec::with_capacity(chosen.len());
        let mut groups = Vec::with_capacity(chosen.len());
        for &i in &chosen {
            let b = ops::clip(
                &RPN_CODER.decode(&anchors[i], &deltas[4 * i..4 * i + 4]),
                w,
                h,
            );
            if b[2] - b[0] >= 1.0 && b[3] - b[1] >= 1.0 && obj[i].is_finite() {
                boxes.push(b);
                scores.push(obj[i]);
                groups.push(level[i]);
            }
        }
        let keep = ops::batched_nms(&boxes, &scores, &groups, RPN_NMS, post);
        keep.into_iter().map(|i| boxes[i]).collect()
    }
}
