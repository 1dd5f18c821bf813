//! Registration: closed-form alignment of corresponding points (`kabsch.rs`) and ICP refinement
//! (`icp/point_to_point.rs`, `icp/point_to_plane.rs`), and global registration by RANSAC on
//! feature correspondences (`ransac.rs`) or by point-pair feature voting (`ppf.rs`). Naming: one file per estimator.
//! Transforms are `Isometry3<f64>` mapping source (model) coordinates into the target (scene).

pub mod icp;
pub mod kabsch;
pub mod pipeline;
pub mod ppf;
pub mod principal;
pub mod ransac;

pub use icp::{Icp, IcpMethod, IcpResult, IcpTarget, RobustKernel, icp, icp_to};
pub use kabsch::kabsch;
pub use pipeline::{
    GlobalMethod, ModelTargets, RegisterParams, Registration, model_targets, register,
    register_model, register_model_to,
};
pub use ppf::{Hypothesis, PpfMatch, PpfModel, PpfParams};
pub use principal::{PrincipalBox, principal_hypotheses};
pub use ransac::{Matching, Ransac, RansacResult, correspondences, match_features, ransac};
