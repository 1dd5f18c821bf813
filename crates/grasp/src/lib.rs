//! # binpick-grasp
//!
//! Given an object's estimated pose, the scene cloud and the cell (bin, robot, gripper, taught
//! grasps), every candidate grasp ranked by cost, each rejected one with the reasons it failed
//! (paper 2, section 4.3; MoveIt Grasps' weighted scoring).
//!
//! - [`cell`]: the TOML cell description, validated on load;
//! - [`plan`]: candidates from taught grasps (symmetry-expanded), named feasibility checks, the
//!   weighted cost with its per-term breakdown, ranking and non-maximum suppression;
//! - [`occupancy`]: the scene's points in a BVH for the point queries;
//! - [`collision`]: the bin against the gripper's shapes in parry3d;
//! - [`geometry`]: the gripper's solids (boxes, cylinders).

pub mod cell;
pub mod collision;
pub mod error;
pub mod geometry;
pub mod occupancy;
pub mod plan;

pub use cell::Cell;
pub use error::{GraspError, Result};
pub use plan::{Candidate, Planner, Terms, non_maximum_suppression, target_mask};
