//! Training: the targets of one image and the five losses of Mask R-CNN (RPN objectness and
//! boxes; RoI classes, boxes and masks), with torchvision's sampling.

use tch::{Device, Kind, Tensor};

use super::config::{BOX_CODER, MASK_SIDE, RPN_CODER};
use super::input::Input;
use super::ops::{self, Bbox, Rng};
use super::{MaskRcnn, bad};
use crate::error::Result;

/// A training target.
#[derive(Debug)]
pub struct Target {
    /// Boxes, `[x1, y1, x2, y2]`.
    pub boxes: Vec<Bbox>,
    /// Index into the config's categories, per box.
    pub categories: Vec<usize>,
    /// `[G, 1, H, W]` float masks at the image's size (unpadded).
    pub masks: Tensor,
    /// Regions that are neither object nor background (instances a training crop cut): an
    /// anchor or RoI mostly inside one is not sampled as a negative.
    pub ignore: Vec<Bbox>,
}

/// An anchor or RoI with at least this share of its area inside an ignored region is left out
/// of the negatives.
const IGNORE_INSIDE: f32 = 0.5;

/// Turns the negatives (label 0) among `items` that lie mostly inside an ignored region into
/// "not sampled" (-1).
fn drop_ignored(labels: &mut [i8], items: &[Bbox], ignore: &[Bbox]) {
    if ignore.is_empty() {
        return;
    }
    for (l, b) in labels.iter_mut().zip(items) {
        if *l == 0
            && ignore
                .iter()
                .any(|g| ops::inside_share(b, g) >= IGNORE_INSIDE)
        {
            *l = -1;
        }
    }
}

/// The five losses of one step.
#[derive(Debug)]
pub struct Losses {
    /// RPN objectness (binary cross-entropy).
    pub rpn_obj: Tensor,
    /// RPN box regression (smooth L1).
    pub rpn_box: Tensor,
    /// Box head classification (cross-entropy).
    pub cls: Tensor,
    /// Box head regression (smooth L1).
    pub bbox: Tensor,
    /// Mask head (binary cross-entropy on the true class's mask).
    pub mask: Tensor,
}

impl Losses {
    /// Their sum.
    pub fn total(&self) -> Tensor {
        &self.rpn_obj + &self.rpn_box + &self.cls + &self.bbox + &self.mask
    }
}

/// Train-time sampling settings (torchvision's defaults, scaled to small images).
const RPN_PRE_NMS_TRAIN: usize = 1000;
const RPN_POST_NMS_TRAIN: usize = 500;
pub(super) const RPN_NMS: f32 = 0.7;
const RPN_BATCH: usize = 256;
const ROI_BATCH: usize = 128;

impl MaskRcnn {
    /// The training losses for one image. The samplers draw from `rng` in a fixed order (RPN
    /// anchors, then RoIs), so a seed gives the same losses.
    pub fn losses(&self, input: &Input, target: &Target, rng: &mut Rng) -> Result<Losses> {
        self.check_target(input, target)?;
        let (feats, _) = self.features(input);
        let (obj, deltas, anchors, level) = self.rpn_all(&feats);
        let (rpn_obj, rpn_box) = rpn_losses(&obj, &deltas, &anchors, target, rng);
        // Proposals (no gradient through them), plus the true boxes.
        let objv = ops::to_vec(&obj.detach())?;
        let dv = ops::to_vec(&deltas.detach())?;
        let mut props = Self::proposals(
            &objv,
            &dv,
            &anchors,
            &level,
            (input.width as f32, input.height as f32),
            RPN_PRE_NMS_TRAIN,
            RPN_POST_NMS_TRAIN,
        );
        props.extend(target.boxes.iter().copied());
        let (cls, bbox, mask) = self.roi_losses(&feats, &props, target, rng);
        Ok(Losses {
            rpn_obj,
            rpn_box,
            cls,
            bbox,
            mask,
        })
    }

    /// Refuses targets that do not fit the image or the network (libtorch would panic).
    fn check_target(&self, input: &Input, target: &Target) -> Result<()> {
        let g = target.boxes.len();
        if target.categories.len() != g
            || target.masks.size().first().copied().unwrap_or(0) != g as i64
        {
            return Err(bad(
                "train",
                "target boxes, categories and masks differ in count".into(),
            ));
        }
        if let Some(&c) = target
            .categories
            .iter()
            .find(|&&c| c >= self.config.categories.len())
        {
            return Err(bad(
                "train",
                format!(
                    "target category index {c} beyond the network's {}",
                    self.config.categories.len()
                ),
            ));
        }
        let ms = target.masks.size();
        let want = [g as i64, 1, input.height as i64, input.width as i64];
        if ms.as_slice() != want {
            return Err(bad(
                "train",
                format!(
                    "target masks are {ms:?}; the image needs {want:?} (count, 1, height, width)"
                ),
            ));
        }
        if let Some(b) = target
            .boxes
            .iter()
            .chain(&target.ignore)
            .find(|b| !(b.iter().all(|v| v.is_finite()) && b[2] > b[0] && b[3] > b[1]))
        {
            return Err(bad(
                "train",
                format!("target box {b:?} is not a finite box with x2 > x1, y2 > y1"),
            ));
        }
        Ok(())
    }

    /// The box head's classification and regression losses and the mask head's, over
    /// `ROI_BATCH` RoIs sampled from `props` (a quarter foreground).
    fn roi_losses(
        &self,
        feats: &[Tensor],
        props: &[Bbox],
        target: &Target,
        rng: &mut Rng,
    ) -> (Tensor, Tensor, Tensor) {
        let pm = ops::best_match(props, &target.boxes);
        let mut labels: Vec<i8> = pm
            .iter()
            .map(|&(gi, v)| if gi >= 0 && v >= 0.5 { 1 } else { 0 })
            .collect();
        drop_ignored(&mut labels, props, &target.ignore);
        let (fg, bg) = ops::sample(&labels, ROI_BATCH, 0.25, rng);
        let rois: Vec<Bbox> = fg.iter().chain(&bg).map(|&i| props[i]).collect();
        if rois.is_empty() {
            // Every proposal ignored and no object: zeros that keep the graph.
            let z = feats[0].sum(Kind::Float) * 0.0;
            return (z.shallow_clone(), z.shallow_clone(), z);
        }
        let cls_t: Vec<i64> = fg
            .iter()
            .map(|&i| target.categories[pm[i].0 as usize] as i64 + 1)
            .chain(bg.iter().map(|_| 0))
            .collect();
        let pooled = self.pool(feats, &rois, 7);
        let (cls, breg) = self.box_forward(&pooled);
        let cls_loss = cls.cross_entropy_loss::<Tensor>(
            &Tensor::from_slice(&cls_t),
            None,
            tch::Reduction::Mean,
            -100,
            0.0,
        );
        let k1 = self.config.categories.len() as i64 + 1;
        let (bbox_loss, mask_loss) = if fg.is_empty() {
            let z = Tensor::zeros([], (Kind::Float, Device::Cpu));
            (z.shallow_clone(), z)
        } else {
            let mut t = Vec::with_capacity(fg.len() * 4);
            let mut rows = Vec::with_capacity(fg.len());
            for (r, &i) in fg.iter().enumerate() {
                t.extend(BOX_CODER.encode(&props[i], &target.boxes[pm[i].0 as usize]));
                rows.push(r as i64 * k1 + cls_t[r]);
            }
            let pred = breg
                .view([-1, 4])
                .index_select(0, &Tensor::from_slice(&rows));
            let bl = pred.smooth_l1_loss(
                &Tensor::from_slice(&t).view([-1, 4]),
                tch::Reduction::Sum,
                1.0 / 9.0,
            ) / rois.len() as f64;
            // Masks: the true mask cropped to each foreground RoI, at 28 x 28.
            let fg_boxes: Vec<Bbox> = fg.iter().map(|&i| props[i]).collect();
            let gi: Vec<i64> = fg.iter().map(|&i| pm[i].0 as i64).collect();
            let gt = target.masks.index_select(0, &Tensor::from_slice(&gi));
            let mt = ops::roi_align(&gt, &fg_boxes, 1.0, MASK_SIDE, 2)
                .ge(0.5)
                .to_kind(Kind::Float);
            let logits = self.mask_forward(&self.pool(feats, &fg_boxes, 14));
            let k = self.config.categories.len() as i64;
            let ch: Vec<i64> = (0..fg.len()).map(|r| r as i64 * k + cls_t[r] - 1).collect();
            let s = MASK_SIDE as i64;
            // reshape, not view: the head's output is channels-last.
            let pick = logits
                .reshape([-1, s, s])
                .index_select(0, &Tensor::from_slice(&ch));
            let ml = pick.binary_cross_entropy_with_logits::<Tensor>(
                &mt.view([-1, s, s]),
                None,
                None,
                tch::Reduction::Mean,
            );
            (bl, ml)
        };
        (cls_loss, bbox_loss, mask_loss)
    }
}

/// The RPN's objectness and box losses over `RPN_BATCH` anchors sampled half positive: an
/// anchor is positive at IoU 0.7 with a true box (and every box's best anchors are), negative
/// under 0.3.
fn rpn_losses(
    obj: &Tensor,
    deltas: &Tensor,
    anchors: &[Bbox],
    target: &Target,
    rng: &mut Rng,
) -> (Tensor, Tensor) {
    let m = ops::best_match(anchors, &target.boxes);
    let mut labels: Vec<i8> = m
        .iter()
        .map(|&(_, v)| {
            if v >= 0.7 {
                1
            } else if v < 0.3 {
                0
            } else {
                -1
            }
        })
        .collect();
    // Each true box's best anchors are positive too (they regress to the box they
    // overlap best, which may be another).
    for t in &target.boxes {
        let best = anchors
            .iter()
            .map(|a| ops::iou(a, t))
            .fold(0.0f32, f32::max);
        if best <= 0.0 {
            continue;
        }
        for (i, a) in anchors.iter().enumerate() {
            if ops::iou(a, t) == best {
                labels[i] = 1;
            }
        }
    }
    drop_ignored(&mut labels, anchors, &target.ignore);
    let (pos, neg) = ops::sample(&labels, RPN_BATCH, 0.5, rng);
    let sampled: Vec<i64> = pos.iter().chain(&neg).map(|&i| i as i64).collect();
    let tgt: Vec<f32> = pos
        .iter()
        .map(|_| 1.0)
        .chain(neg.iter().map(|_| 0.0))
        .collect();
    let n_sampled = sampled.len().max(1) as f64;
    // Nothing to sample (an ignored region over the whole image): a zero that keeps the graph.
    let rpn_obj = if sampled.is_empty() {
        obj.sum(Kind::Float) * 0.0
    } else {
        obj.index_select(0, &Tensor::from_slice(&sampled))
            .binary_cross_entropy_with_logits::<Tensor>(
                &Tensor::from_slice(&tgt),
                None,
                None,
                tch::Reduction::Mean,
            )
    };
    let rpn_box = if pos.is_empty() {
        Tensor::zeros([], (Kind::Float, Device::Cpu))
    } else {
        let mut t = Vec::with_capacity(pos.len() * 4);
        for &i in &pos {
            let gi = m[i].0.max(0) as usize;
            t.extend(RPN_CODER.encode(&anchors[i], &target.boxes[gi]));
        }
        let pi: Vec<i64> = pos.iter().map(|&i| i as i64).collect();
        deltas
            .index_select(0, &Tensor::from_slice(&pi))
            .smooth_l1_loss(
                &Tensor::from_slice(&t).view([-1, 4]),
                tch::Reduction::Sum,
                1.0 / 9.0,
            )
            / n_sampled
    };
    (rpn_obj, rpn_box)
}
