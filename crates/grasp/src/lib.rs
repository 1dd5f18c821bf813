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
//!
//! ```
//! use binpick_cloud::{io::TriMesh, sample::{MeshSampling, sample_mesh}};
//! use binpick_grasp::{Cell, Planner, Rejection};
//! use nalgebra::Isometry3;
//!
//! let cell = Cell::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/cells/example.toml"))?;
//! // The example's 8 x 5 x 3 cm box resting on the middle of the bin floor.
//! let pose = cell.bin_pose * Isometry3::translation(0.0, 0.0, 0.015);
//! let surface = sample_mesh(&TriMesh::cuboid(0.04, 0.025, 0.015), &MeshSampling::default())?;
//! let scene: Vec<_> = surface.points.iter().map(|p| (pose * p.cast::<f64>()).cast::<f32>()).collect();
//! let target = vec![true; scene.len()]; // every point is the target's own
//! let ranked = Planner::new(&cell, &scene, &target)?.plan("box", &pose)?;
//! assert!(ranked[0].feasible && ranked[0].name.starts_with("pinch"));
//! let long = ranked.iter().find(|c| c.name == "pinch-long").ok_or("no pinch-long")?;
//! assert!(matches!(long.reasons[0], Rejection::TooWide { .. })); // 8 cm does not fit the 8 cm opening
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod cell;
pub mod collision;
pub mod error;
pub mod geometry;
pub mod occupancy;
pub mod plan;

pub use cell::{Cell, Motion};
pub use error::{GraspError, Result};
pub use plan::{Candidate, Planner, Rejection, Terms, non_maximum_suppression, target_mask};
