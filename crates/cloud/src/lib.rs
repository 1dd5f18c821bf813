//! # binpick-cloud
//!
//! Point clouds for bin picking: types, file IO, filters with PCL's semantics, normals, the
//! shared kd-tree, mesh sampling and paper 2's instance crop.
//!
//! - [`PointCloud`] / [`OrganizedCloud`]: positions (nalgebra `Point3<f32>`, metres) with
//!   optional normals, curvature, intensity and colour; organized grids keep NaN where the
//!   sensor saw nothing.
//! - [`io`]: PCD (ascii, binary, binary_compressed), PLY (ascii, binary LE/BE), meshes (OBJ,
//!   PLY, STL).
//! - [`filter`]: pass-through, voxel grid, statistical and radius outlier removal.
//! - [`normals`]: PCA normals (k-NN, radius, hybrid) and an integral-image organized path.
//! - [`sample`]: uniform and Poisson-disk reference clouds from meshes.
//! - [`instance`]: the instance closest to the sensor and its crop.
//! - [`camera`]: the pinhole camera of an organized cloud.
//! - [`KdTree`]: kiddo 6 behind a deterministic interface.
//!
//! Every random step takes a seed, and every parallel step gives the same result on 1 or N
//! threads. Bad input is a [`CloudError`], never a panic.
//!
//! ```
//! use binpick_cloud::{PointCloud, Point, filter::{voxel_grid, VoxelGrid}};
//!
//! // A 10 x 10 x 10 lattice of points 1 mm apart, and one NaN the filters drop.
//! let mut pts: Vec<Point> = (0..1000)
//!     .map(|i| Point::new((i % 10) as f32, ((i / 10) % 10) as f32, (i / 100) as f32) * 0.001)
//!     .collect();
//! pts.push(Point::new(f32::NAN, 0.0, 0.0));
//! let cloud = PointCloud::from_points(pts);
//!
//! let down = voxel_grid(&cloud, &VoxelGrid { leaf: 0.005, min_points: 1 })?;
//! assert_eq!(down.len(), 8); // 2 x 2 x 2 voxels of 5 mm
//! assert!(down.is_dense());
//! # Ok::<(), binpick_cloud::CloudError>(())
//! ```

pub mod camera;
pub mod cloud;
pub mod error;
pub mod filter;
pub mod instance;
pub mod io;
pub mod kdtree;
pub mod nearest;
pub mod normals;
mod radix;
pub mod rng;
pub mod sample;

pub use cloud::{Axis, OrganizedCloud, Point, PointCloud, is_finite};
pub use error::{CloudError, Result};
pub use kdtree::{KdTree, Neighbour};
