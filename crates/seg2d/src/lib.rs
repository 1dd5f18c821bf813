//! # binpick-seg2d
//!
//! Everything between the camera's images and instance masks: polarization ([`polar`]: demosaicing quarter and bilinear, Stokes, intensity, DoLP,
//! AoLP), AoLP-aware geometric augmentation ([`augment`]), NLM denoising and CLAHE at 8 and 16
//! bits ([`preprocess`]), COCO masks and RLE ([`mask`], equal to pycocotools'), the
//! [`segment::Segmenter`] interface with the `masks` and `depth` plugins ([`segment`]), COCO
//! files and metrics ([`coco`], [`metrics`]), image files ([`image`]: 8/16-bit PNG, `.npy`) and
//! preview colour maps ([`colormap`]). With the feature `torch`, `net`: Mask R-CNN (intensity,
//! concatenated and polarized with attention fusion) on libtorch, its training and weights.
//!
//! ```
//! use binpick_seg2d::image::Image;
//! use binpick_seg2d::polar::{Demosaic, Layout, demosaic, products};
//!
//! // One super-pixel (row 0 = [90, 45], row 1 = [135, 0]) of light polarized at 0 degrees.
//! let raw = Image::new(2, 2, vec![0.0, 50.0, 50.0, 100.0])?;
//! let p = products(&demosaic(&raw, &Layout::default(), Demosaic::Quarter)?)?;
//! assert_eq!((p.s0.data[0], p.dolp.data[0], p.aolp.data[0]), (100.0, 1.0, 0.0));
//! # Ok::<(), binpick_seg2d::Seg2dError>(())
//! ```

pub mod augment;
pub mod coco;
pub mod colormap;
pub mod error;
pub mod image;
pub mod mask;
pub mod metrics;
#[cfg(feature = "torch")]
pub mod net;
pub mod polar;
pub mod preprocess;
pub mod segment;

pub use error::{Result, Seg2dError};
