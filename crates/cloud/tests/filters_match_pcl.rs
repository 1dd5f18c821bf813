//! PCL's own unit-test answers (test/filters/test_filters.cpp, PCL 1.13) on bun0.pcd and the
//! organized milk scene, reproduced by binpick's filters.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use binpick_cloud::filter::*;
use binpick_cloud::{Axis, io};
use common::*;

#[test]
fn passthrough_z_005_01_gives_42_and_355_negative() {
    let c = load("pcl/bun0.pcd");
    let mut p = PassThrough {
        axis: Axis::Z,
        min: 0.05,
        max: 0.1,
        negative: false,
    };
    let out = passthrough(&c, &p).unwrap();
    assert_eq!(out.len(), 42);
    assert_close(&out.points[0], [-0.074556, 0.13415, 0.051046], 1e-5);
    assert_close(&out.points[41], [-0.030331, 0.039749, 0.052133], 1e-5);
    p.negative = true;
    let out = passthrough(&c, &p).unwrap();
    assert_eq!(out.len(), 355);
    assert_close(&out.points[0], [0.0054216, 0.11349, 0.040749], 1e-5);
    assert_close(&out.points[354], [-0.07793, 0.17516, -0.0444], 1e-5);
}

#[test]
fn voxel_grid_002_gives_103() {
    let c = load("pcl/bun0.pcd");
    assert_eq!(
        voxel_grid(
            &c,
            &VoxelGrid {
                leaf: 0.02,
                min_points: 1
            }
        )
        .unwrap()
        .len(),
        103
    );
}

#[test]
fn voxel_grid_with_z_limits_gives_14_in_pcl_order() {
    // PCL's VoxelGrid with filter limits z in [0.05, 0.1] = pass-through, then the grid.
    let c = load("pcl/bun0.pcd");
    let pt = passthrough(
        &c,
        &PassThrough {
            axis: Axis::Z,
            min: 0.05,
            max: 0.1,
            negative: false,
        },
    )
    .unwrap();
    let out = voxel_grid(
        &pt,
        &VoxelGrid {
            leaf: 0.02,
            min_points: 1,
        },
    )
    .unwrap();
    assert_eq!(out.len(), 14);
    assert_close(&out.points[0], [-0.026125, 0.039788, 0.052827], 1e-4);
    assert_close(&out.points[13], [-0.073202, 0.1296, 0.051333], 1e-4);
    let neg = passthrough(
        &c,
        &PassThrough {
            axis: Axis::Z,
            min: 0.05,
            max: 0.1,
            negative: true,
        },
    )
    .unwrap();
    assert_eq!(
        voxel_grid(
            &neg,
            &VoxelGrid {
                leaf: 0.02,
                min_points: 1
            }
        )
        .unwrap()
        .len(),
        100
    );
}

#[test]
fn sor_50_1_gives_352_with_pcl_last_point_and_45_negative() {
    let c = load("pcl/bun0.pcd");
    let mut p = StatisticalOutlier {
        k: 50,
        std_mul: 1.0,
        negative: false,
    };
    let out = statistical_outlier(&c, &p).unwrap();
    assert_eq!(out.len(), 352);
    assert_close(
        out.points.last().unwrap(),
        [-0.034667, 0.15131, -0.00071029],
        1e-4,
    );
    p.negative = true;
    let out = statistical_outlier(&c, &p).unwrap();
    assert_eq!(out.len(), 45);
    assert_close(
        out.points.last().unwrap(),
        [-0.07793, 0.17516, -0.0444],
        1e-4,
    );
}

#[test]
fn radius_outlier_002_14_gives_307_and_90_negative() {
    let c = load("pcl/bun0.pcd");
    let mut p = RadiusOutlier {
        radius: 0.02,
        min_neighbors: 14,
        negative: false,
    };
    let out = radius_outlier(&c, &p).unwrap();
    assert_eq!(out.len(), 307);
    assert_close(
        out.points.last().unwrap(),
        [-0.077893, 0.16039, -0.021299],
        1e-4,
    );
    p.negative = true;
    assert_eq!(radius_outlier(&c, &p).unwrap().len(), 90);
}

#[test]
fn radius_outlier_organized_milk_scene_gives_240801_and_606_negative() {
    let c = io::read_cloud(fixture("pcl/milk_cartoon_all_small_clorox.pcd")).unwrap();
    assert_eq!((c.width, c.height), (640, 480));
    let mut p = RadiusOutlier {
        radius: 0.02,
        min_neighbors: 14,
        negative: false,
    };
    assert_eq!(radius_outlier_indices(&c.cloud, &p).unwrap().len(), 240_801);
    p.negative = true;
    assert_eq!(radius_outlier_indices(&c.cloud, &p).unwrap().len(), 606);
}

#[test]
fn voxel_min_points_drops_sparse_voxels() {
    // 13 points as in PCL's VoxelGridMinPoints: 4 + 6 + 3 points in three voxels of 0.02.
    let mut pts = Vec::new();
    for i in 0..4 {
        pts.push(binpick_cloud::Point::new(0.001 * i as f32, 0.001, 0.001));
    }
    for i in 0..6 {
        pts.push(binpick_cloud::Point::new(
            0.021 + 0.001 * i as f32,
            0.001,
            0.001,
        ));
    }
    for i in 0..3 {
        pts.push(binpick_cloud::Point::new(
            0.041 + 0.001 * i as f32,
            0.001,
            0.001,
        ));
    }
    let c = binpick_cloud::PointCloud::from_points(pts);
    assert_eq!(
        voxel_grid(
            &c,
            &VoxelGrid {
                leaf: 0.02,
                min_points: 4
            }
        )
        .unwrap()
        .len(),
        2
    );
    assert_eq!(
        voxel_grid(
            &c,
            &VoxelGrid {
                leaf: 0.02,
                min_points: 6
            }
        )
        .unwrap()
        .len(),
        1
    );
    assert_eq!(
        voxel_grid(
            &c,
            &VoxelGrid {
                leaf: 0.02,
                min_points: 7
            }
        )
        .unwrap()
        .len(),
        0
    );
}
