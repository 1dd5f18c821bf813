//! Mask R-CNN on libtorch (feature `torch`): paper 2's intensity network and paper 1's polarized
//! one (section 3.2), trained here from rendered bins ([`train`]).
//!
//! - **Backbone**: a ResNet of basic blocks (widths and blocks per stage configurable; ResNet-18
//!   is `blocks = [2, 2, 2, 2]`, widths `[64, 128, 256, 512]`), GroupNorm instead of BatchNorm
//!   (batches of one image train the same as they infer), stem of two stride-2 3x3 convs.
//! - **FPN** P2..P5 (strides 4..32), **RPN** with one anchor size per level and three aspect
//!   ratios, **RoIAlign** ([`ops::roi_align`], on `grid_sampler_2d`), box head (two FCs) and mask
//!   head (four convs, a 2x deconv, 28 x 28 logits per class), batched NMS and mask pasting.
//! - **Architectures** ([`Arch`]): `intensity` (I as a 3-channel grey image), `concat` (I, DoLP
//!   and AoLP/π as the three channels of one image, one backbone: paper 1's concatenation
//!   baseline) and `polarized` (I, DoLP and AoLP each through its own backbone, fused at each
//!   scale by attention, eqs. 12-13: the three maps are concatenated, two convs Ω_i give three
//!   channels, a softmax over them the per-pixel weights α, and the fused map is Σ α_j C_j).
//!   The AoLP image's three channels are AoLP/π and (1 + cos 2φ)/2, (1 + sin 2φ)/2, so that the
//!   angle's wrap at π is no edge; DoLP is grey. Each channel is standardized per image.
//! - **Weights** are safetensors with the [`NetConfig`] in the metadata ([`weights`]); loading
//!   builds the network the file describes, and refuses a file that is not a binpick network or
//!   whose tensors do not fit its architecture.

pub mod ops;
pub mod train;
pub mod weights;

/// The tch version this module is built on (for thread counts and seeds).
pub use tch;

use std::borrow::Cow;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tch::nn;
use tch::{Device, Kind, Tensor};

use crate::error::{Result, Seg2dError};
use crate::image::Image;
use crate::mask::Mask;
use crate::polar::{Products, products};
use crate::segment::{Frame, Instance, Segmenter};
use ops::{Bbox, Coder, Rng};

/// Which inputs go in, and how they are fused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Arch {
    /// The intensity image alone (paper 2; paper 1's baseline).
    Intensity,
    /// I, DoLP and AoLP as one 3-channel image through one backbone.
    Concat,
    /// I, DoLP and AoLP, each through its own backbone, fused by attention at each FPN scale.
    Polarized,
}

impl Arch {
    /// By name: `intensity`, `concat` or `polarized`.
    pub fn parse(s: &str) -> Result<Arch> {
        match s {
            "intensity" => Ok(Arch::Intensity),
            "concat" => Ok(Arch::Concat),
            "polarized" => Ok(Arch::Polarized),
            other => Err(bad(
                "arch",
                format!("no architecture `{other}`; available: intensity, concat, polarized"),
            )),
        }
    }
    /// Its name.
    pub fn name(&self) -> &'static str {
        match self {
            Arch::Intensity => "intensity",
            Arch::Concat => "concat",
            Arch::Polarized => "polarized",
        }
    }
    /// Backbones.
    pub fn backbones(&self) -> usize {
        if *self == Arch::Polarized { 3 } else { 1 }
    }
    /// Whether it needs the polarization channels.
    pub fn needs_polar(&self) -> bool {
        *self != Arch::Intensity
    }
}

/// A category the network predicts.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Category {
    /// COCO `category_id`.
    pub id: u32,
    /// Its name.
    pub name: String,
}

/// Everything that fixes the network's shape, plus its inference settings. Stored in every
/// weights file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NetConfig {
    /// Inputs and fusion.
    pub arch: Arch,
    /// Channels of the four backbone stages (multiples of 8).
    pub widths: Vec<i64>,
    /// Basic blocks per stage.
    pub blocks: Vec<i64>,
    /// FPN channels (a multiple of 8).
    pub fpn: i64,
    /// Hidden size of the box head's two FCs.
    pub box_fc: i64,
    /// Convs in the mask head.
    pub mask_convs: i64,
    /// The categories, in the order of the class logits (after background).
    pub categories: Vec<Category>,
    /// Anchor side per level P2..P5, input pixels.
    pub anchor_sizes: Vec<f32>,
    /// Anchor aspect ratios (h / w).
    pub aspect_ratios: Vec<f32>,
    /// An RoI of this side (pixels) is pooled from P4; each halving one level lower.
    pub canonical_size: f32,
    /// Inference: proposals kept per level before NMS.
    pub pre_nms: usize,
    /// Inference: proposals kept after NMS.
    pub post_nms: usize,
    /// Inference: detections below this score are dropped.
    pub score_thresh: f32,
    /// Inference: NMS IoU between detections of one class.
    pub nms_thresh: f32,
    /// Inference: most detections per image.
    pub max_detections: usize,
    /// Inference: mask probability threshold.
    pub mask_thresh: f32,
}

impl NetConfig {
    /// The slim network this CPU trains: widths 16-128, one block per stage, FPN 64.
    pub fn slim(arch: Arch, categories: Vec<Category>) -> NetConfig {
        NetConfig {
            arch,
            widths: vec![16, 32, 64, 128],
            blocks: vec![1, 1, 1, 1],
            fpn: 64,
            box_fc: 128,
            mask_convs: 2,
            categories,
            anchor_sizes: vec![16.0, 32.0, 64.0, 128.0],
            aspect_ratios: vec![0.5, 1.0, 2.0],
            canonical_size: 224.0,
            pre_nms: 500,
            post_nms: 200,
            score_thresh: 0.05,
            nms_thresh: 0.5,
            max_detections: 50,
            mask_thresh: 0.5,
        }
    }

    /// Checks the shape parameters.
    pub fn validate(&self) -> Result<()> {
        let v = |ok: bool, msg: &str| {
            if ok {
                Ok(())
            } else {
                Err(bad("net config", msg.to_string()))
            }
        };
        v(
            self.widths.len() == 4 && self.blocks.len() == 4,
            "widths and blocks need 4 stages each",
        )?;
        v(
            self.widths
                .iter()
                .all(|&w| w >= 8 && w % 8 == 0 && w <= 2048),
            "stage widths must be multiples of 8 in 8..=2048",
        )?;
        v(
            self.blocks.iter().all(|&b| (1..=16).contains(&b)),
            "blocks per stage must be 1..=16",
        )?;
        v(
            self.fpn >= 8 && self.fpn % 8 == 0 && self.fpn <= 1024,
            "fpn channels must be a multiple of 8 in 8..=1024",
        )?;
        v((8..=4096).contains(&self.box_fc), "box_fc must be 8..=4096")?;
        v(
            (0..=8).contains(&self.mask_convs),
            "mask_convs must be 0..=8",
        )?;
        v(
            !self.categories.is_empty() && self.categories.len() <= 1000,
            "1..=1000 categories",
        )?;
        v(
            self.anchor_sizes.len() == 4
                && self.anchor_sizes.iter().all(|s| s.is_finite() && *s > 0.0),
            "anchor_sizes needs 4 positive sizes (P2..P5)",
        )?;
        v(
            !self.aspect_ratios.is_empty()
                && self.aspect_ratios.iter().all(|r| r.is_finite() && *r > 0.0),
            "aspect_ratios must be positive",
        )?;
        v(
            self.canonical_size.is_finite() && self.canonical_size > 0.0,
            "canonical_size must be positive",
        )?;
        v(
            self.pre_nms > 0 && self.post_nms > 0 && self.max_detections > 0,
            "proposal and detection counts must be positive",
        )?;
        v(
            (0.0..=1.0).contains(&self.score_thresh)
                && (0.0..=1.0).contains(&self.nms_thresh)
                && (0.0..=1.0).contains(&self.mask_thresh),
            "thresholds must be in [0, 1]",
        )
    }
}

pub(crate) fn bad(op: &'static str, msg: String) -> Seg2dError {
    Seg2dError::BadInput { op, msg }
}

pub(crate) fn tch_err(op: &'static str, e: tch::TchError) -> Seg2dError {
    bad(op, e.to_string())
}

/// Levels P2..P5.
const STRIDES: [f32; 4] = [4.0, 8.0, 16.0, 32.0];
/// Inputs are padded to a multiple of this.
const PAD: usize = 32;
/// The smallest and largest image side accepted.
const MIN_SIDE: usize = 32;
const MAX_SIDE: usize = 4096;
const RPN_CODER: Coder = Coder {
    weights: [1.0, 1.0, 1.0, 1.0],
};
const BOX_CODER: Coder = Coder {
    weights: [10.0, 10.0, 5.0, 5.0],
};
/// Mask head output side.
pub const MASK_SIDE: usize = 28;

#[derive(Debug)]
struct ConvGn {
    conv: nn::Conv2D,
    gn: nn::GroupNorm,
}

fn conv_gn(p: nn::Path<'_>, cin: i64, cout: i64, k: i64, stride: i64) -> ConvGn {
    let cfg = nn::ConvConfig {
        stride,
        padding: k / 2,
        bias: false,
        ..Default::default()
    };
    ConvGn {
        conv: nn::conv2d(&p / "conv", cin, cout, k, cfg),
        gn: nn::group_norm(&p / "gn", 8.min(cout), cout, Default::default()),
    }
}

impl ConvGn {
    fn forward(&self, x: &Tensor) -> Tensor {
        x.apply(&self.conv).apply(&self.gn)
    }
}

#[derive(Debug)]
struct Block {
    c1: ConvGn,
    c2: ConvGn,
    down: Option<ConvGn>,
}

impl Block {
    fn new(p: nn::Path<'_>, cin: i64, cout: i64, stride: i64) -> Block {
        Block {
            c1: conv_gn(&p / "c1", cin, cout, 3, stride),
            c2: conv_gn(&p / "c2", cout, cout, 3, 1),
            down: (cin != cout || stride != 1).then(|| conv_gn(&p / "down", cin, cout, 1, stride)),
        }
    }
    fn forward(&self, x: &Tensor) -> Tensor {
        let y = self.c2.forward(&self.c1.forward(x).relu());
        let s = match &self.down {
            Some(d) => d.forward(x),
            None => x.shallow_clone(),
        };
        (y + s).relu()
    }
}

#[derive(Debug)]
struct Backbone {
    stem: [ConvGn; 2],
    stages: Vec<Vec<Block>>,
}

impl Backbone {
    fn new(p: nn::Path<'_>, cin: i64, cfg: &NetConfig) -> Backbone {
        let w0 = cfg.widths[0];
        let stem = [
            conv_gn(&p / "stem1", cin, w0, 3, 2),
            conv_gn(&p / "stem2", w0, w0, 3, 2),
        ];
        let mut stages = Vec::new();
        let mut c = w0;
        for (s, (&w, &n)) in cfg.widths.iter().zip(&cfg.blocks).enumerate() {
            let q = &p / format!("stage{s}");
            let blocks = (0..n)
                .map(|b| {
                    let stride = if s > 0 && b == 0 { 2 } else { 1 };
                    let blk = Block::new(&q / format!("b{b}"), c, w, stride);
                    c = w;
                    blk
                })
                .collect();
            stages.push(blocks);
        }
        Backbone { stem, stages }
    }
    /// C2..C5.
    fn forward(&self, x: &Tensor) -> Vec<Tensor> {
        let mut t = self.stem[1].forward(&self.stem[0].forward(x).relu()).relu();
        let mut out = Vec::with_capacity(4);
        for stage in &self.stages {
            for b in stage {
                t = b.forward(&t);
            }
            out.push(t.shallow_clone());
        }
        out
    }
}

/// Ω_i of eq. 12: the three maps concatenated, a 3x3 conv with ReLU, a 1x1 conv to 3 channels.
#[derive(Debug)]
struct Attention {
    a: nn::Conv2D,
    b: nn::Conv2D,
}

impl Attention {
    fn new(p: nn::Path<'_>, c: i64) -> Attention {
        let c3 = nn::ConvConfig {
            padding: 1,
            ..Default::default()
        };
        Attention {
            a: nn::conv2d(&p / "a", 3 * c, c, 3, c3),
            b: nn::conv2d(&p / "b", c, 3, 1, Default::default()),
        }
    }
    /// The fused map (eq. 13) and the weights `[1, 3, H, W]` (I, DoLP, AoLP).
    fn forward(&self, maps: &[Tensor]) -> (Tensor, Tensor) {
        let cat = Tensor::cat(maps, 1);
        let alpha = cat
            .apply(&self.a)
            .relu()
            .apply(&self.b)
            .softmax(1, Kind::Float);
        let mut fused = &maps[0] * alpha.narrow(1, 0, 1);
        for (j, m) in maps.iter().enumerate().skip(1) {
            fused += m * alpha.narrow(1, j as i64, 1);
        }
        (fused, alpha)
    }
}

#[derive(Debug)]
struct Fpn {
    lateral: Vec<nn::Conv2D>,
    output: Vec<nn::Conv2D>,
}

impl Fpn {
    fn new(p: nn::Path<'_>, widths: &[i64], f: i64) -> Fpn {
        let c3 = nn::ConvConfig {
            padding: 1,
            ..Default::default()
        };
        Fpn {
            lateral: widths
                .iter()
                .enumerate()
                .map(|(i, &w)| nn::conv2d(&p / format!("lat{i}"), w, f, 1, Default::default()))
                .collect(),
            output: (0..widths.len())
                .map(|i| nn::conv2d(&p / format!("out{i}"), f, f, 3, c3))
                .collect(),
        }
    }
    fn forward(&self, cs: &[Tensor]) -> Vec<Tensor> {
        let n = cs.len();
        let mut out: Vec<Tensor> = Vec::with_capacity(n);
        let mut last = cs[n - 1].apply(&self.lateral[n - 1]);
        out.push(last.apply(&self.output[n - 1]));
        for i in (0..n - 1).rev() {
            let s = cs[i].size();
            last =
                cs[i].apply(&self.lateral[i]) + last.upsample_nearest2d([s[2], s[3]], None, None);
            out.push(last.apply(&self.output[i]));
        }
        out.reverse();
        out
    }
}

#[derive(Debug)]
struct Rpn {
    conv: nn::Conv2D,
    cls: nn::Conv2D,
    bbox: nn::Conv2D,
    a: i64,
}

impl Rpn {
    fn new(p: nn::Path<'_>, f: i64, a: i64) -> Rpn {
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
    fn forward(&self, p: &Tensor) -> (Tensor, Tensor) {
        let t = p.apply(&self.conv).relu();
        let s = p.size();
        let obj = t.apply(&self.cls).permute([0, 2, 3, 1]).reshape([-1]);
        let d = t
            .apply(&self.bbox)
            .view([1, self.a, 4, s[2], s[3]])
            .permute([0, 3, 4, 1, 2])
            .reshape([-1, 4]);
        (obj, d)
    }
}

#[derive(Debug)]
struct BoxHead {
    fc1: nn::Linear,
    fc2: nn::Linear,
    cls: nn::Linear,
    bbox: nn::Linear,
}

#[derive(Debug)]
struct MaskHead {
    convs: Vec<nn::Conv2D>,
    deconv: nn::ConvTranspose2D,
    logits: nn::Conv2D,
}

/// The network and its weights.
#[derive(Debug)]
pub struct MaskRcnn {
    config: NetConfig,
    vs: nn::VarStore,
    backbones: Vec<Backbone>,
    attention: Vec<Attention>,
    fpn: Fpn,
    rpn: Rpn,
    box_head: BoxHead,
    mask_head: MaskHead,
}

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

/// A training target.
#[derive(Debug)]
pub struct Target {
    /// Boxes, `[x1, y1, x2, y2]`.
    pub boxes: Vec<Bbox>,
    /// Index into the config's categories, per box.
    pub categories: Vec<usize>,
    /// `[G, 1, H, W]` float masks at the image's size (unpadded).
    pub masks: Tensor,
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
const RPN_NMS: f32 = 0.7;
const RPN_BATCH: usize = 256;
const ROI_BATCH: usize = 128;

impl MaskRcnn {
    /// A freshly initialized network (`tch::manual_seed` fixes the initial weights).
    pub fn new(config: NetConfig) -> Result<MaskRcnn> {
        config.validate()?;
        let vs = nn::VarStore::new(Device::Cpu);
        let root = vs.root();
        let nb = config.arch.backbones();
        let backbones = (0..nb)
            .map(|b| Backbone::new(&root / format!("backbone{b}"), 3, &config))
            .collect();
        let attention = if nb == 3 {
            config
                .widths
                .iter()
                .enumerate()
                .map(|(i, &w)| Attention::new(&root / format!("attention{i}"), w))
                .collect()
        } else {
            Vec::new()
        };
        let f = config.fpn;
        let fpn = Fpn::new(&root / "fpn", &config.widths, f);
        let a = config.aspect_ratios.len() as i64;
        let rpn = Rpn::new(&root / "rpn", f, a);
        let k = config.categories.len() as i64;
        let p = &root / "box";
        let small = |s: f64| nn::LinearConfig {
            ws_init: nn::Init::Randn {
                mean: 0.0,
                stdev: s,
            },
            ..Default::default()
        };
        let box_head = BoxHead {
            fc1: nn::linear(&p / "fc1", f * 49, config.box_fc, Default::default()),
            fc2: nn::linear(&p / "fc2", config.box_fc, config.box_fc, Default::default()),
            cls: nn::linear(&p / "cls", config.box_fc, k + 1, small(0.01)),
            bbox: nn::linear(&p / "bbox", config.box_fc, 4 * (k + 1), small(0.001)),
        };
        let p = &root / "mask";
        let c3 = nn::ConvConfig {
            padding: 1,
            ..Default::default()
        };
        let mask_head = MaskHead {
            convs: (0..config.mask_convs)
                .map(|i| nn::conv2d(&p / format!("c{i}"), f, f, 3, c3))
                .collect(),
            deconv: nn::conv_transpose2d(
                &p / "deconv",
                f,
                f,
                2,
                nn::ConvTransposeConfig {
                    stride: 2,
                    ..Default::default()
                },
            ),
            logits: nn::conv2d(&p / "logits", f, k, 1, Default::default()),
        };
        Ok(MaskRcnn {
            config,
            vs,
            backbones,
            attention,
            fpn,
            rpn,
            box_head,
            mask_head,
        })
    }

    /// Its configuration.
    pub fn config(&self) -> &NetConfig {
        &self.config
    }

    /// Mutable inference settings (thresholds, counts); the shape fields must not change.
    pub fn set_inference(
        &mut self,
        score_thresh: Option<f32>,
        max_detections: Option<usize>,
    ) -> Result<()> {
        let mut c = self.config.clone();
        if let Some(s) = score_thresh {
            c.score_thresh = s;
        }
        if let Some(m) = max_detections {
            c.max_detections = m;
        }
        c.validate()?;
        self.config = c;
        Ok(())
    }

    /// The variables (for the optimizer and the weights file).
    pub fn var_store(&self) -> &nn::VarStore {
        &self.vs
    }

    /// Sets subnormal weights (nonzero, below `f32::MIN_POSITIVE` = 1.2e-38 in magnitude) to
    /// zero; returns how many there were. They change no output, but x86 CPUs compute with
    /// them many times slower: Adam leaves them in weights whose gradients vanish, and a few
    /// percent of them made the shipped polarized network's attention convolutions 10-20x
    /// slower. Training calls this after every step; [`weights::load`] reads them as zero.
    pub fn flush_subnormal(&mut self) -> usize {
        tch::no_grad(|| {
            let mut n = 0;
            for mut v in self.vs.trainable_variables() {
                let m = v.abs().lt(f32::MIN_POSITIVE as f64).logical_and(&v.ne(0.0));
                n += m.sum(Kind::Int64).int64_value(&[]) as usize;
                let _ = v.masked_fill_(&m, 0.0);
            }
            n
        })
    }

    /// Parameters.
    pub fn parameter_count(&self) -> usize {
        self.vs
            .trainable_variables()
            .iter()
            .map(|t| t.numel())
            .sum()
    }

    /// The input tensor for an intensity image and (for `concat` and `polarized`) the
    /// polarization products. Sizes must agree.
    pub fn input(&self, intensity: &Image, polar: Option<&Products>) -> Result<Input> {
        make_input(self.config.arch, intensity, polar)
    }

    /// P2..P5 and, for `polarized`, the attention weights per level (`[1, 3, H, W]`).
    fn features(&self, x: &Tensor) -> (Vec<Tensor>, Vec<Tensor>) {
        if self.backbones.len() == 1 {
            let cs = self.backbones[0].forward(x);
            return (self.fpn.forward(&cs), Vec::new());
        }
        let per: Vec<Vec<Tensor>> = self
            .backbones
            .iter()
            .enumerate()
            .map(|(b, bb)| bb.forward(&x.narrow(1, 3 * b as i64, 3)))
            .collect();
        let mut fused = Vec::with_capacity(4);
        let mut alphas = Vec::with_capacity(4);
        for (l, att) in self.attention.iter().enumerate() {
            let maps: Vec<Tensor> = per.iter().map(|cs| cs[l].shallow_clone()).collect();
            let (f, a) = att.forward(&maps);
            fused.push(f);
            alphas.push(a);
        }
        (self.fpn.forward(&fused), alphas)
    }

    /// RPN outputs over all levels, and the anchors and level of each.
    fn rpn_all(&self, feats: &[Tensor]) -> (Tensor, Tensor, Vec<Bbox>, Vec<usize>) {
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
    fn proposals(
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

    fn level_of(&self, b: &Bbox) -> usize {
        let side = ops::area(b).max(1e-6).sqrt();
        let k = (4.0 + (side / self.config.canonical_size + 1e-6).log2()).floor();
        (k.clamp(2.0, 5.0) as usize) - 2
    }

    /// RoIAlign over the levels each box belongs to; rows in the boxes' order.
    fn pool(&self, feats: &[Tensor], boxes: &[Bbox], out: usize) -> Tensor {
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

    fn box_forward(&self, pooled: &Tensor) -> (Tensor, Tensor) {
        let h = &self.box_head;
        let t = pooled
            .flatten(1, -1)
            .apply(&h.fc1)
            .relu()
            .apply(&h.fc2)
            .relu();
        (t.apply(&h.cls), t.apply(&h.bbox))
    }

    fn mask_forward(&self, pooled: &Tensor) -> Tensor {
        let m = &self.mask_head;
        let mut t = pooled.shallow_clone();
        for c in &m.convs {
            t = t.apply(c).relu();
        }
        t.apply(&m.deconv).relu().apply(&m.logits)
    }

    /// The training losses for one image.
    pub fn losses(&self, input: &Input, target: &Target, rng: &mut Rng) -> Result<Losses> {
        let (w, h) = (input.width as f32, input.height as f32);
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
            .find(|b| !(b.iter().all(|v| v.is_finite()) && b[2] > b[0] && b[3] > b[1]))
        {
            return Err(bad(
                "train",
                format!("target box {b:?} is not a finite box with x2 > x1, y2 > y1"),
            ));
        }
        let (feats, _) = self.features(&input.tensor);
        let (obj, deltas, anchors, level) = self.rpn_all(&feats);
        // RPN targets.
        let m = ops::best_match(&anchors, &target.boxes);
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
        let (pos, neg) = ops::sample(&labels, RPN_BATCH, 0.5, rng);
        let sampled: Vec<i64> = pos.iter().chain(&neg).map(|&i| i as i64).collect();
        let tgt: Vec<f32> = pos
            .iter()
            .map(|_| 1.0)
            .chain(neg.iter().map(|_| 0.0))
            .collect();
        let n_sampled = sampled.len().max(1) as f64;
        let rpn_obj = obj
            .index_select(0, &Tensor::from_slice(&sampled))
            .binary_cross_entropy_with_logits::<Tensor>(
                &Tensor::from_slice(&tgt),
                None,
                None,
                tch::Reduction::Mean,
            );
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
        // Proposals (no gradient through them), plus the true boxes.
        let objv = ops::to_vec(&obj.detach())?;
        let dv = ops::to_vec(&deltas.detach())?;
        let mut props = Self::proposals(
            &objv,
            &dv,
            &anchors,
            &level,
            (w, h),
            RPN_PRE_NMS_TRAIN,
            RPN_POST_NMS_TRAIN,
        );
        props.extend(target.boxes.iter().copied());
        let pm = ops::best_match(&props, &target.boxes);
        let labels: Vec<i8> = pm
            .iter()
            .map(|&(gi, v)| if gi >= 0 && v >= 0.5 { 1 } else { 0 })
            .collect();
        let (fg, bg) = ops::sample(&labels, ROI_BATCH, 0.25, rng);
        let rois: Vec<Bbox> = fg.iter().chain(&bg).map(|&i| props[i]).collect();
        let cls_t: Vec<i64> = fg
            .iter()
            .map(|&i| target.categories[pm[i].0 as usize] as i64 + 1)
            .chain(bg.iter().map(|_| 0))
            .collect();
        let pooled = self.pool(&feats, &rois, 7);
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
            let logits = self.mask_forward(&self.pool(&feats, &fg_boxes, 14));
            let k = self.config.categories.len() as i64;
            let ch: Vec<i64> = (0..fg.len()).map(|r| r as i64 * k + cls_t[r] - 1).collect();
            let s = MASK_SIDE as i64;
            let pick = logits
                .view([-1, s, s])
                .index_select(0, &Tensor::from_slice(&ch));
            let ml = pick.binary_cross_entropy_with_logits::<Tensor>(
                &mt.view([-1, s, s]),
                None,
                None,
                tch::Reduction::Mean,
            );
            (bl, ml)
        };
        Ok(Losses {
            rpn_obj,
            rpn_box,
            cls: cls_loss,
            bbox: bbox_loss,
            mask: mask_loss,
        })
    }

    /// Detections in one image, best first (those whose pasted mask is empty are dropped), and
    /// (for `polarized`) the attention weights per level as `[3, H, W]` tensors.
    pub fn detect(&self, input: &Input) -> Result<(Vec<Detection>, Vec<Tensor>)> {
        tch::no_grad(|| self.detect_inner(input))
    }

    fn detect_inner(&self, input: &Input) -> Result<(Vec<Detection>, Vec<Tensor>)> {
        let (w, h) = (input.width as f32, input.height as f32);
        let c = &self.config;
        let (feats, alphas) = self.features(&input.tensor);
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
        let (cls, breg) = self.box_forward(&self.pool(&feats, &props, 7));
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
        let logits = self.mask_forward(&self.pool(&feats, &kb, 14)).sigmoid();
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

/// The network as a [`Segmenter`] plugin (`mask-rcnn`). libtorch tensors are not `Sync`, so
/// the network sits behind a mutex: one frame at a time per segmenter.
#[derive(Debug)]
pub struct NetSegmenter {
    net: std::sync::Mutex<MaskRcnn>,
    config: NetConfig,
    name: String,
}

impl NetSegmenter {
    /// Loads a weights file (its architecture comes from the file).
    pub fn load(path: impl AsRef<std::path::Path>) -> Result<NetSegmenter> {
        Ok(NetSegmenter::new(weights::load(path)?.0))
    }
    /// Wraps a network.
    pub fn new(net: MaskRcnn) -> NetSegmenter {
        let name = format!("mask-rcnn-{}", net.config.arch.name());
        let config = net.config.clone();
        NetSegmenter {
            net: std::sync::Mutex::new(net),
            config,
            name,
        }
    }
    /// The network's configuration.
    pub fn config(&self) -> &NetConfig {
        &self.config
    }
    /// Changes the inference settings (see [`MaskRcnn::set_inference`]).
    pub fn set_inference(
        &mut self,
        score_thresh: Option<f32>,
        max_detections: Option<usize>,
    ) -> Result<()> {
        let net = self.net.get_mut().map_err(|_| {
            bad(
                "mask r-cnn",
                "the network's lock was poisoned by a panic".into(),
            )
        })?;
        net.set_inference(score_thresh, max_detections)?;
        self.config = net.config.clone();
        Ok(())
    }
    /// Instances and, for the polarized network, the attention weights per FPN level
    /// (`[3, H, W]`: I, DoLP, AoLP).
    pub fn segment_with_attention(
        &self,
        frame: &Frame<'_>,
    ) -> Result<(Vec<Instance>, Vec<Tensor>)> {
        let prods = match (self.config.arch.needs_polar(), frame.polar) {
            (true, Some(ch)) => Some(products(ch)?),
            _ => None,
        };
        let net = self.net.lock().map_err(|_| {
            bad(
                "mask r-cnn",
                "the network's lock was poisoned by a panic".into(),
            )
        })?;
        let input = net.input(frame.intensity, prods.as_ref())?;
        let (dets, alphas) = net.detect(&input)?;
        let inst = dets
            .into_iter()
            .map(|d| Instance {
                bbox: [
                    d.bbox[0] as f64,
                    d.bbox[1] as f64,
                    (d.bbox[2] - d.bbox[0]) as f64,
                    (d.bbox[3] - d.bbox[1]) as f64,
                ],
                score: d.score,
                class: self.config.categories[d.category].id,
                mask: d.mask,
            })
            .collect();
        Ok((inst, alphas))
    }
}

impl Segmenter for NetSegmenter {
    fn name(&self) -> &str {
        &self.name
    }
    fn segment(&self, frame: &Frame<'_>) -> Result<Vec<Instance>> {
        Ok(self.segment_with_attention(frame)?.0)
    }
}
