//! The feature extractor: a ResNet of basic blocks with GroupNorm, paper 1's attention fusion
//! of the three backbones' maps (eqs. 12-13), and the FPN (P2..P5).

use tch::nn;
use tch::{Kind, Tensor};

use super::NetConfig;

#[derive(Debug)]
pub(super) struct ConvGn {
    pub(super) conv: nn::Conv2D,
    pub(super) gn: nn::GroupNorm,
    stride: i64,
}

pub(super) fn conv_gn(p: nn::Path<'_>, cin: i64, cout: i64, k: i64, stride: i64) -> ConvGn {
    let cfg = nn::ConvConfig {
        stride,
        padding: k / 2,
        bias: false,
        ..Default::default()
    };
    ConvGn {
        conv: nn::conv2d(&p / "conv", cin, cout, k, cfg),
        gn: nn::group_norm(&p / "gn", 8.min(cout), cout, Default::default()),
        stride,
    }
}

impl ConvGn {
    pub(super) fn forward(&self, x: &Tensor) -> Tensor {
        x.apply(&self.conv).apply(&self.gn)
    }
    /// [`ConvGn::forward`] of an input whose channels are all the same image, given once: the
    /// kernel summed over its input channels computes the same convolution on a third of the
    /// data (equal up to float rounding).
    fn forward_repeated(&self, x: &Tensor) -> Tensor {
        let w = &self.conv.ws;
        if x.size()[1] != 1 || w.size()[1] == 1 {
            return self.forward(x);
        }
        let folded = w.sum_dim_intlist([1i64].as_slice(), true, w.kind());
        let (s, k) = (self.stride, w.size()[3]);
        x.conv2d(
            &folded,
            self.conv.bs.as_ref(),
            [s, s],
            [k / 2, k / 2],
            [1, 1],
            1,
        )
        .apply(&self.gn)
    }
}

#[derive(Debug)]
pub(super) struct Block {
    pub(super) c1: ConvGn,
    pub(super) c2: ConvGn,
    pub(super) down: Option<ConvGn>,
}

impl Block {
    pub(super) fn new(p: nn::Path<'_>, cin: i64, cout: i64, stride: i64) -> Block {
        Block {
            c1: conv_gn(&p / "c1", cin, cout, 3, stride),
            c2: conv_gn(&p / "c2", cout, cout, 3, 1),
            down: (cin != cout || stride != 1).then(|| conv_gn(&p / "down", cin, cout, 1, stride)),
        }
    }
    pub(super) fn forward(&self, x: &Tensor) -> Tensor {
        let y = self.c2.forward(&self.c1.forward(x).relu());
        let s = match &self.down {
            Some(d) => d.forward(x),
            None => x.shallow_clone(),
        };
        (y + s).relu()
    }
}

#[derive(Debug)]
pub(super) struct Backbone {
    pub(super) stem: [ConvGn; 2],
    pub(super) stages: Vec<Vec<Block>>,
}

impl Backbone {
    pub(super) fn new(p: nn::Path<'_>, cin: i64, cfg: &NetConfig) -> Backbone {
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
    /// C2..C5 of `x`: `[1, 3, H, W]`, or `[1, 1, H, W]` for a grey image the stem would see
    /// three times.
    pub(super) fn forward(&self, x: &Tensor) -> Vec<Tensor> {
        let mut t = self.stem[1]
            .forward(&self.stem[0].forward_repeated(x).relu())
            .relu();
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
pub(super) struct Attention {
    pub(super) a: nn::Conv2D,
    pub(super) b: nn::Conv2D,
}

impl Attention {
    pub(super) fn new(p: nn::Path<'_>, c: i64) -> Attention {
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
    pub(super) fn forward(&self, maps: &[Tensor]) -> (Tensor, Tensor) {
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
pub(super) struct Fpn {
    pub(super) lateral: Vec<nn::Conv2D>,
    pub(super) output: Vec<nn::Conv2D>,
}

impl Fpn {
    pub(super) fn new(p: nn::Path<'_>, widths: &[i64], f: i64) -> Fpn {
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
    pub(super) fn forward(&self, cs: &[Tensor]) -> Vec<Tensor> {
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
