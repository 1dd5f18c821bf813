//! The segmenter interface: a frame (intensity image, optionally the polarization channels and
//! the organized cloud) in, instances (mask, box, score, class) out. Plugins are chosen by name
//! ([`by_name`]); the network segmenters of the Mask R-CNN issue implement the same trait.
//!
//! Plugins here: `masks` ([`IdImage`]), instances read from an id image another tool wrote
//! (16- or 8-bit PNG, 0 = background). The `depth` plugin (region growing on the organized
//! cloud) is still to come.

use std::path::Path;

use crate::error::{Result, Seg2dError};
use crate::image::{Image, read_png};
use crate::mask::Mask;
use crate::polar::Channels;

/// An organized cloud as seg2d sees it (seg2d depends on no sibling crate): `width x height`
/// camera-frame points in metres, NaN where the scanner saw nothing.
#[derive(Debug, Clone, Copy)]
pub struct Points<'a> {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Row-major `[x, y, z]`.
    pub xyz: &'a [[f32; 3]],
}

/// One frame.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    /// The intensity image (or I0..I135's mean).
    pub intensity: &'a Image,
    /// The polarization channels, when the camera has them.
    pub polar: Option<&'a Channels>,
    /// The structured-light scanner's organized cloud, when there is one.
    pub cloud: Option<Points<'a>>,
}

/// One instance found.
#[derive(Debug, Clone, PartialEq)]
pub struct Instance {
    /// Its pixels (the frame's size).
    pub mask: Mask,
    /// COCO box `[x, y, w, h]`.
    pub bbox: [f64; 4],
    /// Confidence in `[0, 1]`.
    pub score: f32,
    /// Category id (COCO's `category_id`).
    pub class: u32,
}

/// A 2D instance segmenter.
pub trait Segmenter: Send + Sync + std::fmt::Debug {
    /// The name it is chosen by.
    fn name(&self) -> &str;
    /// The instances in `frame`, best first.
    fn segment(&self, frame: &Frame<'_>) -> Result<Vec<Instance>>;
}

/// The `masks` plugin: instances from an id image (one id per instance, 0 = background), each
/// with score 1 and class `class`, in increasing id order.
#[derive(Debug, Clone)]
pub struct IdImage {
    ids: Image,
    class: u32,
}

impl IdImage {
    /// From an id image already in memory (integer values).
    pub fn new(ids: Image, class: u32) -> Result<IdImage> {
        if let Some(v) = ids
            .data
            .iter()
            .find(|v| !(v.is_finite() && **v >= 0.0 && v.fract() == 0.0))
        {
            return Err(Seg2dError::BadInput {
                op: "masks segmenter",
                msg: format!("id {v} is not a non-negative integer"),
            });
        }
        Ok(IdImage { ids, class })
    }

    /// From an 8- or 16-bit PNG id image.
    pub fn load(path: impl AsRef<Path>, class: u32) -> Result<IdImage> {
        IdImage::new(read_png(path)?.image, class)
    }
}

impl Segmenter for IdImage {
    fn name(&self) -> &str {
        "masks"
    }

    fn segment(&self, frame: &Frame<'_>) -> Result<Vec<Instance>> {
        let (w, h) = (self.ids.width, self.ids.height);
        if (frame.intensity.width, frame.intensity.height) != (w, h) {
            return Err(Seg2dError::BadInput {
                op: "masks segmenter",
                msg: format!(
                    "the id image is {w} x {h} but the frame is {} x {}",
                    frame.intensity.width, frame.intensity.height
                ),
            });
        }
        let mut ids: Vec<u32> = self
            .ids
            .data
            .iter()
            .map(|&v| v as u32)
            .filter(|&v| v != 0)
            .collect();
        ids.sort_unstable();
        ids.dedup();
        Ok(ids
            .into_iter()
            .map(|id| {
                let mask = Mask {
                    width: w,
                    height: h,
                    bits: self.ids.data.iter().map(|&v| v as u32 == id).collect(),
                };
                Instance {
                    bbox: mask.bbox(),
                    mask,
                    score: 1.0,
                    class: self.class,
                }
            })
            .collect())
    }
}

/// What [`by_name`] needs to build a plugin.
#[derive(Debug, Clone, Default)]
pub struct PluginConfig {
    /// `masks`: the id image file.
    pub ids: Option<std::path::PathBuf>,
    /// `masks`: the category id given to every instance (default 1).
    pub class: Option<u32>,
}

/// The segmenter called `name` (as a cell config names it).
pub fn by_name(name: &str, cfg: &PluginConfig) -> Result<Box<dyn Segmenter>> {
    match name {
        "masks" => {
            let Some(p) = &cfg.ids else {
                return Err(Seg2dError::BadInput {
                    op: "segmenter",
                    msg: "the `masks` segmenter needs an id image (a PNG of instance ids, 0 = background)".into(),
                });
            };
            Ok(Box::new(IdImage::load(p, cfg.class.unwrap_or(1))?))
        }
        other => Err(Seg2dError::BadInput {
            op: "segmenter",
            msg: format!(
                "no segmenter `{other}`; available: masks (depth and the Mask R-CNN ones are to come)"
            ),
        }),
    }
}
