//! # binpick-pose
//!
//! The 6-DoF pose of a cropped instance against a reference cloud sampled from its CAD mesh
//! (paper 2, section 4.3): FPFH features with PCL's definition ([`features`]) at all points or
//! at [`keypoints`], feature matching and RANSAC, then ICP refinement (point-to-point,
//! point-to-plane, generalized; robust kernels) ([`register`]); a [`Model`] built once per
//! object and saved; symmetry-aware pose errors ([`symmetry`]); and the check of a pose against
//! what the camera sees, with the flipped hypotheses to try when it fails ([`verify`]).
//!
//! ```
//! use binpick_cloud::{io, sample::MeshSampling};
//! use binpick_pose::{Model, ModelParams, pose_error};
//! use binpick_pose::register::{RegisterParams, register_model};
//! use nalgebra::{Isometry3, Vector3};
//!
//! let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/");
//! let mesh = io::read_mesh(format!("{dir}meshes/fandisk.obj"), &io::MeshOptions { scale: 0.02 })?;
//! let params = ModelParams { voxel: 0.004, ..Default::default() };
//! let model = Model::from_mesh(&mesh, &MeshSampling::default(), &params)?;
//! // A scene: the model's points moved by a known pose.
//! let truth = Isometry3::new(Vector3::new(0.05, -0.02, 0.5), Vector3::new(0.3, -1.0, 0.4));
//! let scene = binpick_cloud::PointCloud::from_points(
//!     model.dense.points.iter().map(|p| (truth * p.cast::<f64>()).cast::<f32>()).collect());
//! let r = register_model(&model, &scene, &RegisterParams { voxel: 0.004, ..Default::default() }, None)?;
//! let e = pose_error(&r.transform, &truth, &model.symmetries);
//! assert!(e.rotation_deg < 0.1 && e.translation_m < 1e-4 && r.icp.fitness > 0.99);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! FPFH on its own:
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
pub mod timing;
pub mod verify;

pub use error::{PoseError, Result};
pub use model::{Model, ModelParams};
pub use symmetry::{PoseDifference, pose_error, rotational_symmetry};
