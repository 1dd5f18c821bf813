//! # binpick
//!
//! The pipeline that turns what a bin-picking cell sees into the next pick: [`pipeline`] ties
//! the stages together (segment, choose the closest instance, crop and filter, register and
//! verify, plan grasps), [`eval`] scores it over a data set with ground truth. The stage crates
//! are re-exported: [`cloud`], [`image`], [`pose`], [`grasp`], [`seg2d`], [`synth`]. The `binpick` command
//! line is the `binpick-cli` crate, over this library.
//!
//! ```
//! use binpick::cloud::{PointCloud, Point, filter::{passthrough, PassThrough}, Axis};
//! let c = PointCloud::from_points(vec![Point::new(0.0, 0.0, 0.5), Point::new(0.0, 0.0, 2.0)]);
//! let near = passthrough(&c, &PassThrough { axis: Axis::Z, min: 0.0, max: 1.0, negative: false })?;
//! assert_eq!(near.len(), 1);
//! # Ok::<(), binpick::cloud::CloudError>(())
//! ```

pub mod cell;
pub mod eval;
pub mod pipeline;

pub use binpick_cloud as cloud;
pub use binpick_grasp as grasp;
pub use binpick_image as image;
pub use binpick_pose as pose;
pub use binpick_seg2d as seg2d;
pub use binpick_synth as synth;
