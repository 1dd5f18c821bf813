//! # binpick-pose
//!
//! The 6-DoF pose of a cropped instance against a reference cloud sampled from its CAD mesh
//! (paper 2, section 4.3). So far: FPFH features with PCL's definition ([`features`]), and
//! closed-form alignment and ICP refinement ([`register`]). RANSAC on feature correspondences
//! follows.
//!
//! ```
//! use binpick_cloud::{PointCloud, Point, normals::{estimate_normals, NormalEstimation, Neighbourhood}};
//! use binpick_pose::features::{compute_fpfh, FpfhParams};
//!
//! // A 20 x 20 patch of a sphere of radius 0.1 m.
//! let pts = (0..400).map(|i| {
//!     let (a, b) = ((i % 20) as f32 * 0.03, (i / 20) as f32 * 0.03);
//!     Point::new(0.1 * a.sin() * b.cos(), 0.1 * a.sin() * b.sin(), 0.1 * a.cos())
//! }).collect();
//! let cloud = estimate_normals(&PointCloud::from_points(pts),
//!     &NormalEstimation { neighbourhood: Neighbourhood::Knn(10), ..Default::default() })?;
//! let f = compute_fpfh(&cloud, &FpfhParams { radius: 0.02 })?;
//! let s: f32 = f[210][..11].iter().sum();
//! assert!((s - 100.0).abs() < 1e-3); // each sub-histogram sums to 100
//! # Ok::<(), binpick_pose::PoseError>(())
//! ```

pub mod error;
pub mod features;
pub mod keypoints;
pub mod model;
pub mod register;
pub mod se3;
pub mod symmetry;

pub use error::{PoseError, Result};
pub use model::{Model, ModelParams};
pub use symmetry::{PoseDifference, pose_error, rotational_symmetry};
