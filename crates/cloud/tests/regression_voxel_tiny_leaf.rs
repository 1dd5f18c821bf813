//! Regression: PCL's VoxelGrid refuses leaves whose index range overflows i32 ("leaf size is too
//! small") and returns the input unfiltered. binpick handles them and errors only where even
//! 62-bit indices would overflow.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use binpick_cloud::filter::{VoxelGrid, voxel_grid};
use binpick_cloud::{CloudError, Point, PointCloud};
use common::*;

#[test]
fn regression_voxel_tiny_leaf_no_overflow() {
    let c = load("pcl/bun0.pcd");
    // dx*dy*dz ~ (0.15/1e-5)^3 = 3e12 cells: beyond PCL's i32, fine here (u64 keys).
    assert_eq!(
        voxel_grid(
            &c,
            &VoxelGrid {
                leaf: 1e-5,
                min_points: 1
            }
        )
        .unwrap()
        .len(),
        397
    );
    // ~ 3e24 cells: beyond u64, the tuple-sort path.
    let out = voxel_grid(
        &c,
        &VoxelGrid {
            leaf: 1e-8,
            min_points: 1,
        },
    )
    .unwrap();
    assert_eq!(out.len(), 397);
}

#[test]
fn regression_voxel_leaf_that_overflows_i64_is_a_typed_error() {
    let c = PointCloud::from_points(vec![
        Point::new(1000.0, 0.0, 0.0),
        Point::new(-1000.0, 0.0, 0.0),
    ]);
    let e = voxel_grid(
        &c,
        &VoxelGrid {
            leaf: 1e-20,
            min_points: 1,
        },
    )
    .unwrap_err();
    assert!(matches!(e, CloudError::VoxelIndexOverflow { .. }), "{e}");
    assert!(e.to_string().contains("too small"));
}
