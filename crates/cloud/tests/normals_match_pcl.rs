//! Normals against PCL (test/features/test_normal_estimation.cpp and PCL 1.13's output on
//! bunny.pcd in fixtures/oracles).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use binpick_cloud::normals::{Neighbourhood, NormalEstimation, estimate_normals};
use binpick_cloud::{Point, PointCloud};
use common::*;
use nalgebra::Point3;

#[test]
fn all_points_pca_equals_pcl_flipped_plane() {
    let c = load("pcl/bun0.pcd");
    let out = estimate_normals(
        &c,
        &NormalEstimation {
            neighbourhood: Neighbourhood::Knn(397),
            viewpoint: Point3::origin(),
        },
    )
    .unwrap();
    let (n, k) = (out.normals.unwrap(), out.curvature.unwrap());
    for i in 0..397 {
        let v = n[i];
        for (a, b) in [v.x, v.y, v.z]
            .iter()
            .zip([-0.035592f32, -0.369596, -0.928511])
        {
            assert!((a - b).abs() < 1e-4, "point {i}: {v:?}");
        }
        assert!((k[i] - 0.0693136).abs() < 1e-4, "curvature {}", k[i]);
    }
}

#[test]
fn radius_003_matches_pcl_113_on_bunny() {
    let c = load("pcl/bunny.pcd");
    let out = estimate_normals(
        &c,
        &NormalEstimation {
            neighbourhood: Neighbourhood::Radius(0.03),
            viewpoint: Point3::origin(),
        },
    )
    .unwrap();
    let text = std::fs::read_to_string(fixture("oracles/pcl113_bunny_normals_n003.csv")).unwrap();
    let rows: Vec<Vec<f32>> = text
        .lines()
        .map(|l| l.split(',').map(|t| t.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), out.len());
    let (n, k) = (out.normals.unwrap(), out.curvature.unwrap());
    let mut worst_dot = 1.0f32;
    for (i, r) in rows.iter().enumerate() {
        let dot = n[i].x * r[0] + n[i].y * r[1] + n[i].z * r[2];
        worst_dot = worst_dot.min(dot);
        assert!(dot > 0.9999, "point {i}: ours {:?} pcl {:?}", n[i], r);
        assert!(
            (k[i] - r[3]).abs() < 1e-4,
            "point {i}: curvature {} vs {}",
            k[i],
            r[3]
        );
    }
    eprintln!("worst cos(angle) to PCL: {worst_dot}");
}

#[test]
fn far_from_origin_invariance_k15() {
    let c = load("pcl/bun0.pcd");
    let off = nalgebra::Vector3::new(123.0f32, -45.0, 98.0);
    let moved = PointCloud::from_points(c.points.iter().map(|p| p + off).collect());
    let a = estimate_normals(
        &c,
        &NormalEstimation {
            neighbourhood: Neighbourhood::Knn(15),
            viewpoint: Point3::origin(),
        },
    )
    .unwrap();
    let b = estimate_normals(
        &moved,
        &NormalEstimation {
            neighbourhood: Neighbourhood::Knn(15),
            viewpoint: Point::origin() + off,
        },
    )
    .unwrap();
    let (na, nb) = (a.normals.unwrap(), b.normals.unwrap());
    for i in 0..na.len() {
        // f32 coordinates near 100 m carry ~8 µm of rounding: PCL asserts 5e-4 per component.
        assert!(
            (na[i] - nb[i]).abs().max() < 5e-3,
            "point {i}: {:?} vs {:?}",
            na[i],
            nb[i]
        );
        assert!((na[i].dot(&nb[i]).abs() - 1.0).abs() < 1e-4);
    }
}
