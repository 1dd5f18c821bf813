//! Training on a COCO data set as `binpick synth` writes it (`coco.json`, and per image
//! `intensity.png` with `i0.png .. i135.png` beside it), seeded, with AoLP-aware geometric
//! augmentation ([`binpick_image::augment`]): the polarizer channels are flipped and rotated through
//! their Stokes vectors, so DoLP and AoLP come out as a rotated camera would have seen them.
//!
//! Sample order and augmentation depend only on the seed and the step, so a run resumed from a
//! checkpoint sees the same images as one that was not interrupted (Adam's moments restart).

use std::path::Path;

use tch::nn::{self, OptimizerConfig};
use tch::{Kind, Tensor};

use super::ops::{Bbox, Rng, to_vec};
use super::{Arch, Category, Input, MaskRcnn, Target, bad, make_input_with};
use crate::coco::{CocoDataset, segmentation_mask_in};
use crate::error::{Result, Seg2dError};
use binpick_image::augment::{Transform, transform_channels, transform_image, transform_mask};
use binpick_image::image::{Image, Rgb, read_png, read_rgb};
use binpick_image::mask::Mask;
use binpick_image::polar::{Channels, products};

/// One training image.
#[derive(Debug, Clone)]
pub struct Sample {
    /// The intensity image.
    pub intensity: Image,
    /// I0..I135 (for `concat` and `polarized`).
    pub polar: Option<Channels>,
    /// The colour image (for `rgb`).
    pub rgb: Option<Rgb>,
    /// Instance masks.
    pub masks: Vec<Mask>,
    /// Index into the categories, per mask.
    pub categories: Vec<usize>,
    /// Regions the losses neither call objects nor background: the instances a training crop
    /// cut to less than [`CROP_KEEP`] of their area ([`crop_sample`]). Empty as loaded.
    pub ignore: Vec<Mask>,
}

/// A training crop keeps an instance as an object when at least this share of its pixels lies
/// inside the window; one cut more is ignored ([`Sample::ignore`]), so that the network is not
/// taught that a fragment of a part (the bottom of a can) is the whole part.
pub const CROP_KEEP: f64 = 0.75;

/// A loaded data set.
#[derive(Debug, Clone)]
pub struct TrainSet {
    /// The images.
    pub samples: Vec<Sample>,
    /// Categories (COCO ids and names), in the order the network's logits use.
    pub categories: Vec<Category>,
}

/// The colour image of a training image: `rgb.png` beside a frame's `intensity.png` (as
/// `binpick synth` writes it), or the image itself when it is not an `intensity.png`.
fn load_rgb(ipath: &Path, dir: &Path, w: usize, h: usize) -> Result<Rgb> {
    let beside = ipath.parent().unwrap_or(dir).join("rgb.png");
    let is_intensity = ipath.file_name().is_some_and(|n| n == "intensity.png");
    let path = if is_intensity {
        beside
    } else {
        ipath.to_path_buf()
    };
    if !path.exists() {
        return Err(bad(
            "train",
            format!(
                "{}: missing; the rgb network trains on colour images (binpick synth writes rgb.png beside intensity.png)",
                path.display()
            ),
        ));
    }
    let c = read_rgb(&path)?;
    if (c.width(), c.height()) != (w, h) {
        return Err(Seg2dError::Format {
            path: path.display().to_string(),
            msg: format!(
                "is {} x {}; coco.json says {w} x {h}",
                c.width(),
                c.height()
            ),
        });
    }
    Ok(c)
}

/// Reads a data set folder; with `limit`, only its first images. Polarizer channels are read
/// when `arch` needs them (and their absence is an error).
pub fn load_dataset(dir: &Path, arch: Arch, limit: Option<usize>) -> Result<TrainSet> {
    let coco_path = dir.join("coco.json");
    let coco = CocoDataset::load(&coco_path)?;
    let p = coco_path.display().to_string();
    if coco.categories.is_empty() {
        return Err(Seg2dError::Format {
            path: p,
            msg: "no categories".into(),
        });
    }
    let mut cats: Vec<Category> = coco
        .categories
        .iter()
        .map(|c| Category {
            id: c.id,
            name: c.name.clone(),
        })
        .collect();
    cats.sort_by_key(|c| c.id);
    let mut samples = Vec::new();
    for img in coco.images.iter().take(limit.unwrap_or(usize::MAX)) {
        let ipath = dir.join(&img.file_name);
        let intensity = read_png(&ipath)?.image;
        if intensity.width != img.width || intensity.height != img.height {
            return Err(Seg2dError::Format {
                path: ipath.display().to_string(),
                msg: format!(
                    "is {} x {}; coco.json says {} x {}",
                    intensity.width, intensity.height, img.width, img.height
                ),
            });
        }
        let polar = if arch.needs_polar() {
            let folder = ipath.parent().unwrap_or(dir);
            let ch = |a: &str| -> Result<Image> {
                let f = folder.join(format!("i{a}.png"));
                if !f.exists() {
                    return Err(bad(
                        "train",
                        format!(
                            "{}: missing; the {} network trains on I0..I135 (binpick synth writes them)",
                            f.display(),
                            arch.name()
                        ),
                    ));
                }
                Ok(read_png(&f)?.image)
            };
            Some(Channels {
                i0: ch("0")?,
                i45: ch("45")?,
                i90: ch("90")?,
                i135: ch("135")?,
            })
        } else {
            None
        };
        let rgb = if arch.needs_rgb() {
            Some(load_rgb(&ipath, dir, img.width, img.height)?)
        } else {
            None
        };
        let mut masks = Vec::new();
        let mut categories = Vec::new();
        for a in coco
            .annotations
            .iter()
            .filter(|a| a.image_id == img.id && a.iscrowd == 0)
        {
            let Some(ci) = cats.iter().position(|c| c.id == a.category_id) else {
                return Err(Seg2dError::Format {
                    path: p.clone(),
                    msg: format!("annotation {} has unknown category {}", a.id, a.category_id),
                });
            };
            let m = segmentation_mask_in(a, Some((img.height, img.width)), &p)?;
            if m.width != img.width || m.height != img.height {
                return Err(Seg2dError::Format {
                    path: p.clone(),
                    msg: format!("annotation {}: mask size differs from its image", a.id),
                });
            }
            if m.area() > 0 {
                masks.push(m);
                categories.push(ci);
            }
        }
        samples.push(Sample {
            intensity,
            polar,
            rgb,
            masks,
            categories,
            ignore: Vec::new(),
        });
    }
    if samples.is_empty() {
        return Err(Seg2dError::Format {
            path: p,
            msg: "no images".into(),
        });
    }
    Ok(TrainSet {
        samples,
        categories: cats,
    })
}

/// Reads several data sets as one, in the order given (so shards of a `binpick synth` run
/// give the samples of the merged data set, in its order), without merging them on disk.
/// Categories are joined by name: the first data set's, then each name not seen yet (keeping
/// its id where it is free, else the next free one), sorted by id. With `limit`, only the
/// first images over all of them.
pub fn load_datasets(
    dirs: &[impl AsRef<Path>],
    arch: Arch,
    limit: Option<usize>,
) -> Result<TrainSet> {
    let Some(first) = dirs.first() else {
        return Err(bad("train", "no data set given".into()));
    };
    let mut all = load_dataset(first.as_ref(), arch, limit)?;
    for dir in &dirs[1..] {
        let left = limit.map(|l| l.saturating_sub(all.samples.len()));
        if left == Some(0) {
            break;
        }
        let set = load_dataset(dir.as_ref(), arch, left)?;
        let mut map = Vec::with_capacity(set.categories.len());
        for c in &set.categories {
            let k = match all.categories.iter().position(|a| a.name == c.name) {
                Some(k) => k,
                None => {
                    let taken = |id: u32| all.categories.iter().any(|a| a.id == id);
                    let id = if taken(c.id) {
                        all.categories.iter().map(|a| a.id).max().unwrap_or(0) + 1
                    } else {
                        c.id
                    };
                    all.categories.push(Category {
                        id,
                        name: c.name.clone(),
                    });
                    all.categories.len() - 1
                }
            };
            map.push(k);
        }
        all.samples.extend(set.samples.into_iter().map(|mut s| {
            for c in &mut s.categories {
                *c = map[*c];
            }
            s
        }));
    }
    // Sorted by id, as one data set's categories are.
    let mut order: Vec<usize> = (0..all.categories.len()).collect();
    order.sort_by_key(|&k| all.categories[k].id);
    let mut new_index = vec![0; order.len()];
    for (n, &k) in order.iter().enumerate() {
        new_index[k] = n;
    }
    all.categories = order.iter().map(|&k| all.categories[k].clone()).collect();
    for s in &mut all.samples {
        for c in &mut s.categories {
            *c = new_index[*c];
        }
    }
    Ok(all)
}

/// Training settings.
#[derive(Debug, Clone)]
pub struct TrainConfig {
    /// Steps (one image each).
    pub steps: usize,
    /// Peak learning rate (Adam).
    pub lr: f64,
    /// Linear warm-up steps.
    pub warmup: usize,
    /// Weight decay.
    pub weight_decay: f64,
    /// Gradient norm clip.
    pub clip: f64,
    /// Seed for sample order, sampling and augmentation.
    pub seed: u64,
    /// Random horizontal flips and rotations up to `rotate_deg`.
    pub augment: bool,
    /// Largest rotation, degrees.
    pub rotate_deg: f64,
    /// Train on a `(width, height)` window of each image, placed about a random object (a
    /// quarter of the window's side either way) and inside the image: cheaper steps on large
    /// frames; the network still runs on whole images. `None`: whole images.
    pub crop: Option<(usize, usize)>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            steps: 3000,
            lr: 2e-3,
            warmup: 200,
            weight_decay: 1e-4,
            clip: 10.0,
            seed: 1,
            augment: true,
            rotate_deg: 30.0,
            crop: None,
        }
    }
}

/// The losses of one step, as numbers.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct StepLog {
    /// 1-based step.
    pub step: usize,
    /// Sum of the five.
    pub total: f32,
    /// RPN objectness.
    pub rpn_obj: f32,
    /// RPN boxes.
    pub rpn_box: f32,
    /// Classification.
    pub cls: f32,
    /// Box regression.
    pub bbox: f32,
    /// Masks.
    pub mask: f32,
    /// Learning rate used.
    pub lr: f64,
}

/// The learning rate at `step` (0-based): warm-up, then cosine to 2 % of the peak.
pub fn lr_at(cfg: &TrainConfig, step: usize) -> f64 {
    if step < cfg.warmup {
        return cfg.lr * (0.1 + 0.9 * step as f64 / cfg.warmup.max(1) as f64);
    }
    let t = (step - cfg.warmup) as f64 / (cfg.steps.saturating_sub(cfg.warmup)).max(1) as f64;
    cfg.lr * (0.02 + 0.98 * 0.5 * (1.0 + (std::f64::consts::PI * t.min(1.0)).cos()))
}

fn mask_image(m: &Mask) -> Image {
    Image {
        width: m.width,
        height: m.height,
        data: m.bits.iter().map(|&b| if b { 1.0 } else { 0.0 }).collect(),
    }
}

fn box_of(m: &Mask) -> Bbox {
    let b = m.bbox();
    // COCO [x, y, w, h] of whole pixels: the box runs to x + w.
    [
        b[0] as f32,
        b[1] as f32,
        (b[0] + b[2]) as f32,
        (b[1] + b[3]) as f32,
    ]
}

/// The network input and target for one sample under `t` (none: as it is).
pub fn prepare(arch: Arch, s: &Sample, t: &[Transform]) -> Result<(Input, Target)> {
    prepare_with(arch, s, t, None)
}

/// A colour photo's look, changed: what a camera's response, white balance and sensor do that
/// per-channel standardization does not undo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Photometric {
    /// Gamma on `v / 255`.
    pub gamma: f32,
    /// Channel mixing (rows: output R, G, B), near the identity.
    pub mix: [[f32; 3]; 3],
    /// Gaussian noise, grey levels (1 sigma).
    pub noise: f32,
    /// Seed of the noise.
    pub seed: u64,
}

impl Photometric {
    /// A random look: gamma 0.6-1.6 (log-uniform), mixing weights within ±0.15 of the identity,
    /// noise up to 5 grey levels.
    pub fn random(rng: &mut Rng) -> Photometric {
        let gamma = (0.6f64.ln() + rng.unit() * (1.6f64 / 0.6).ln()).exp() as f32;
        let mut mix = [[0.0f32; 3]; 3];
        for (r, row) in mix.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = if r == c { 1.0 } else { 0.0 } + ((rng.unit() * 2.0 - 1.0) * 0.15) as f32;
            }
        }
        Photometric {
            gamma,
            mix,
            noise: (rng.unit() * 5.0) as f32,
            seed: rng.next_u64(),
        }
    }

    /// `rgb` with this look, clamped to 0..255.
    pub fn apply(&self, rgb: &Rgb) -> Rgb {
        let planes = rgb.planes();
        let n = planes[0].data.len();
        let mut out = [
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        ];
        let mut noise = Rng(self.seed);
        for i in 0..n {
            let v = planes.map(|p| 255.0 * (p.data[i].clamp(0.0, 255.0) / 255.0).powf(self.gamma));
            for (c, o) in out.iter_mut().enumerate() {
                let m = &self.mix[c];
                // Box-Muller from two uniforms: the same numbers on any machine.
                let (u1, u2) = (noise.unit().max(1e-12), noise.unit());
                let g = ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32;
                o.push(
                    (m[0] * v[0] + m[1] * v[1] + m[2] * v[2] + self.noise * g).clamp(0.0, 255.0),
                );
            }
        }
        let [r, g, b] = out.map(|data| Image {
            width: rgb.width(),
            height: rgb.height(),
            data,
        });
        Rgb { r, g, b }
    }
}

/// [`prepare`] with a photometric change of the colour image (the `rgb` network's training).
pub fn prepare_with(
    arch: Arch,
    s: &Sample,
    t: &[Transform],
    look: Option<&Photometric>,
) -> Result<(Input, Target)> {
    let mut intensity = s.intensity.clone();
    let mut polar = s.polar.clone();
    let mut rgb = s.rgb.clone();
    let mut masks: Vec<Image> = s.masks.iter().map(mask_image).collect();
    let mut ignored: Vec<Image> = s.ignore.iter().map(mask_image).collect();
    for tr in t {
        intensity = transform_image(&intensity, tr);
        polar = polar.map(|c| transform_channels(&c, tr));
        rgb = rgb.map(|c| Rgb {
            r: transform_image(&c.r, tr),
            g: transform_image(&c.g, tr),
            b: transform_image(&c.b, tr),
        });
        masks = masks.iter().map(|m| transform_mask(m, tr)).collect();
        ignored = ignored.iter().map(|m| transform_mask(m, tr)).collect();
    }
    if let (Some(look), Some(c)) = (look, &rgb) {
        rgb = Some(look.apply(c));
    }
    let prods = match (&polar, arch.needs_polar()) {
        (Some(c), true) => Some(products(c)?),
        (None, true) => {
            return Err(bad(
                "train",
                format!("the {} network needs I0..I135", arch.name()),
            ));
        }
        _ => None,
    };
    let input = make_input_with(arch, &intensity, prods.as_ref(), rgb.as_ref())?;
    let (w, h) = (intensity.width, intensity.height);
    let mut boxes = Vec::new();
    let mut categories = Vec::new();
    let mut data: Vec<f32> = Vec::new();
    for (m, &c) in masks.iter().zip(&s.categories) {
        let mk = Mask {
            width: w,
            height: h,
            bits: m.data.iter().map(|&v| v >= 0.5).collect(),
        };
        if mk.area() < 4 {
            continue;
        }
        boxes.push(box_of(&mk));
        categories.push(c);
        data.extend(mk.bits.iter().map(|&b| if b { 1.0f32 } else { 0.0 }));
    }
    let masks = Tensor::from_slice(&data).view([boxes.len() as i64, 1, h as i64, w as i64]);
    let ignore = ignored
        .iter()
        .map(|m| Mask {
            width: w,
            height: h,
            bits: m.data.iter().map(|&v| v >= 0.5).collect(),
        })
        .filter(|m| m.area() > 0)
        .map(|m| box_of(&m))
        .collect();
    Ok((
        input,
        Target {
            boxes,
            categories,
            masks,
            ignore,
        },
    ))
}

/// The window `[x0, y0, w, h]` a step trains on (see [`TrainConfig::crop`]): about a random
/// object's box centre, moved by up to a quarter of its side, inside the image (the whole
/// image where it is smaller). Where the object's box fits in the window, the window holds it
/// whole.
pub fn crop_window(s: &Sample, cw: usize, ch: usize, rng: &mut Rng) -> [usize; 4] {
    let (w, h) = (s.intensity.width, s.intensity.height);
    let (cw, ch) = (cw.min(w), ch.min(h));
    let chosen = (!s.masks.is_empty()).then(|| s.masks[rng.below(s.masks.len())].bbox());
    let (cx, cy) = match chosen {
        None => (rng.unit() * w as f64, rng.unit() * h as f64),
        Some(b) => (b[0] + b[2] / 2.0, b[1] + b[3] / 2.0),
    };
    let jx = (rng.unit() - 0.5) * 0.5 * cw as f64;
    let jy = (rng.unit() - 0.5) * 0.5 * ch as f64;
    // The start along one side: jittered about the centre, holding [lo, lo + len) when it fits.
    let start = |c: f64, j: f64, side: usize, full: usize, lo: f64, len: f64| {
        let mut v = c + j - side as f64 / 2.0;
        if len <= side as f64 {
            v = v.clamp(lo + len - side as f64, lo);
        }
        v.clamp(0.0, (full - side) as f64) as usize
    };
    let b = chosen.unwrap_or([0.0, 0.0, f64::INFINITY, f64::INFINITY]);
    let x0 = start(cx, jx, cw, w, b[0], b[2]);
    let y0 = start(cy, jy, ch, h, b[1], b[3]);
    [x0, y0, cw, ch]
}

/// The window `[x0, y0, w, h]` of a row-major grid `width` wide.
fn crop_rows<T: Copy>(data: &[T], width: usize, [x0, y0, w, h]: [usize; 4]) -> Vec<T> {
    (y0..y0 + h)
        .flat_map(|y| data[y * width + x0..y * width + x0 + w].iter().copied())
        .collect()
}

fn crop_image(img: &Image, win: [usize; 4]) -> Image {
    Image {
        width: win[2],
        height: win[3],
        data: crop_rows(&img.data, img.width, win),
    }
}

/// `s` cut to the window `[x0, y0, w, h]` (inside the image): every image, channel, plane
/// and mask. An instance wholly outside is dropped; one with less than [`CROP_KEEP`] of its
/// pixels inside becomes an ignored region ([`Sample::ignore`]).
pub fn crop_sample(s: &Sample, win: [usize; 4]) -> Sample {
    let cut = |m: &Mask| Mask {
        width: win[2],
        height: win[3],
        bits: crop_rows(&m.bits, m.width, win),
    };
    let mut masks = Vec::new();
    let mut categories = Vec::new();
    let mut ignore: Vec<Mask> = s.ignore.iter().map(cut).collect();
    for (m, &c) in s.masks.iter().zip(&s.categories) {
        let inside = cut(m);
        let a = inside.area();
        if a == 0 {
            continue;
        }
        if a as f64 >= CROP_KEEP * m.area() as f64 {
            masks.push(inside);
            categories.push(c);
        } else {
            ignore.push(inside);
        }
    }
    Sample {
        intensity: crop_image(&s.intensity, win),
        polar: s.polar.as_ref().map(|c| Channels {
            i0: crop_image(&c.i0, win),
            i45: crop_image(&c.i45, win),
            i90: crop_image(&c.i90, win),
            i135: crop_image(&c.i135, win),
        }),
        rgb: s.rgb.as_ref().map(|c| Rgb {
            r: crop_image(&c.r, win),
            g: crop_image(&c.g, win),
            b: crop_image(&c.b, win),
        }),
        masks,
        categories,
        ignore,
    }
}

/// The transforms for `step`.
fn transforms(cfg: &TrainConfig, rng: &mut Rng) -> Vec<Transform> {
    let mut t = Vec::new();
    if !cfg.augment {
        return t;
    }
    if rng.unit() < 0.5 {
        t.push(Transform::FlipHorizontal);
    }
    if rng.unit() < 0.5 && cfg.rotate_deg > 0.0 {
        t.push(Transform::Rotate {
            degrees: (rng.unit() * 2.0 - 1.0) * cfg.rotate_deg,
        });
    }
    t
}

/// Which sample step `step` trains on: a fresh permutation each epoch.
fn sample_at(seed: u64, n: usize, step: usize) -> usize {
    let epoch = step / n;
    let mut perm: Vec<usize> = (0..n).collect();
    Rng(seed ^ (epoch as u64).wrapping_mul(0xA24B_AED4_963E_E407)).shuffle(&mut perm);
    perm[step % n]
}

/// Trains `net` from step `start` (0-based) to `cfg.steps`. `on_step` sees every step's
/// losses; `checkpoint(net, steps_done)` is called when it returns true from `want`, and at the
/// end.
pub fn train(
    net: &mut MaskRcnn,
    set: &TrainSet,
    cfg: &TrainConfig,
    start: usize,
    mut on_step: impl FnMut(&StepLog),
    mut checkpoint: impl FnMut(&MaskRcnn, usize) -> Result<()>,
    checkpoint_every: usize,
) -> Result<Vec<StepLog>> {
    if set.samples.is_empty() {
        return Err(bad("train", "the training set has no images".into()));
    }
    if set.categories != net.config().categories {
        return Err(bad(
            "train",
            "the data set's categories differ from the network's (resume on the data set it was trained on)".into(),
        ));
    }
    if !(cfg.lr.is_finite() && cfg.lr > 0.0 && cfg.lr < 1.0) {
        return Err(bad(
            "train",
            format!("learning rate {} is not in (0, 1)", cfg.lr),
        ));
    }
    if let Some((cw, ch)) = cfg.crop
        && (cw < super::config::MIN_SIDE || ch < super::config::MIN_SIDE)
    {
        return Err(bad(
            "train",
            format!(
                "a crop of {cw} x {ch}: the network takes at least {} pixels a side",
                super::config::MIN_SIDE
            ),
        ));
    }
    if !(cfg.rotate_deg.is_finite() && (0.0..=180.0).contains(&cfg.rotate_deg)) {
        return Err(bad(
            "train",
            format!("rotation {} is not in [0, 180] degrees", cfg.rotate_deg),
        ));
    }
    let arch = net.config().arch;
    let mut opt = nn::Adam {
        wd: cfg.weight_decay,
        ..Default::default()
    }
    .build(net.var_store(), lr_at(cfg, start))
    .map_err(|e| super::tch_err("train", e))?;
    let mut logs = Vec::new();
    for step in start..cfg.steps {
        let mut rng = Rng(cfg
            .seed
            .wrapping_mul(0x9E37_79B9)
            .wrapping_add((step as u64).wrapping_mul(0x2545_F491_4F6C_DD1D)));
        let mut s = &set.samples[sample_at(cfg.seed, set.samples.len(), step)];
        let cropped;
        if let Some((cw, ch)) = cfg.crop {
            cropped = crop_sample(s, crop_window(s, cw, ch, &mut rng));
            s = &cropped;
        }
        let t = transforms(cfg, &mut rng);
        let look = (cfg.augment && arch.needs_rgb()).then(|| Photometric::random(&mut rng));
        let (input, target) = prepare_with(arch, s, &t, look.as_ref())?;
        let lr = lr_at(cfg, step);
        opt.set_lr(lr);
        let l = net.losses(&input, &target, &mut rng)?;
        let total = l.total();
        let v = to_vec(&Tensor::stack(
            &[&total, &l.rpn_obj, &l.rpn_box, &l.cls, &l.bbox, &l.mask]
                .map(|t| t.detach().to_kind(Kind::Float)),
            0,
        ))?;
        if !v[0].is_finite() {
            return Err(bad(
                "train",
                format!("the loss became {} at step {} (lower --lr)", v[0], step + 1),
            ));
        }
        opt.backward_step_clip_norm(&total, cfg.clip);
        net.flush_subnormal();
        let log = StepLog {
            step: step + 1,
            total: v[0],
            rpn_obj: v[1],
            rpn_box: v[2],
            cls: v[3],
            bbox: v[4],
            mask: v[5],
            lr,
        };
        on_step(&log);
        logs.push(log);
        if checkpoint_every > 0 && (step + 1) % checkpoint_every == 0 && step + 1 < cfg.steps {
            checkpoint(net, step + 1)?;
        }
    }
    checkpoint(net, cfg.steps)?;
    Ok(logs)
}
