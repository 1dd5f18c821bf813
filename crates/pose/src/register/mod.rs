//! Registration: closed-form alignment of corresponding points (`kabsch.rs`) and ICP refinement
//! (`icp/point_to_point.rs`, `icp/point_to_plane.rs`), and global registration by RANSAC on
//! feature correspondences (`ransac.rs`). Naming: one file per estimator.
//! Transforms are `Isometry3<f64>` mapping source (model) coordinates into the target (scene).

pub mod icp;
pub mod kabsch;
pub mod pipeline;
pub mod ransac;

pub use icp::{Icp, IcpMethod, IcpResult, RobustKernel, icp};
pub use kabsch::kabsch;
pub use pipeline::{RegisterParams, Registration, register, register_model};
pub use ransac::{Matching, Ransac, RansacResult, correspondences, match_features, ransac};
