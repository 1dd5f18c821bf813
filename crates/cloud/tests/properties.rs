//! Property tests (proptest) of geometric invariants of the filters.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::HashSet;

use binpick_cloud::filter::*;
use binpick_cloud::{Axis, Point, PointCloud};
use proptest::prelude::*;

fn cloud_strategy() -> impl Strategy<Value = Vec<Point>> {
    prop::collection::vec(
        (-2.0f32..2.0, -2.0f32..2.0, -2.0f32..2.0).prop_map(|(x, y, z)| Point::new(x, y, z)),
        1..400,
    )
}

fn voxel_of(p: &Point, leaf: f32) -> (i64, i64, i64) {
    let inv = 1.0 / leaf;
    (
        (p.x * inv).floor() as i64,
        (p.y * inv).floor() as i64,
        (p.z * inv).floor() as i64,
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn voxel_output_has_at_most_one_point_per_voxel_and_stays_in_bounds(pts in cloud_strategy(), leaf in 0.01f32..1.0) {
        let c = PointCloud::from_points(pts.clone());
        let out = voxel_grid(&c, &VoxelGrid { leaf, min_points: 1 }).unwrap();
        let occupied: HashSet<_> = pts.iter().map(|p| voxel_of(p, leaf)).collect();
        prop_assert_eq!(out.len(), occupied.len());
        let (lo, hi) = c.bounds().unwrap();
        let mut seen = HashSet::new();
        for p in &out.points {
            prop_assert!((0..3).all(|k| p[k] >= lo[k] - 1e-5 && p[k] <= hi[k] + 1e-5));
            // A centroid of points of one voxel lies in that voxel (up to rounding at its faces).
            let v = voxel_of(p, leaf);
            prop_assert!(occupied.contains(&v) || occupied.iter().any(|o| (o.0 - v.0).abs() <= 1 && (o.1 - v.1).abs() <= 1 && (o.2 - v.2).abs() <= 1));
            prop_assert!(seen.insert((p.x.to_bits(), p.y.to_bits(), p.z.to_bits())));
        }
    }

    #[test]
    fn index_filters_never_invent_points(pts in cloud_strategy(), k in 1usize..20, std in -1.0f32..3.0, r in 0.05f32..1.0, m in 0usize..10, lo in -2.0f32..2.0, w in 0.0f32..2.0) {
        let c = PointCloud::from_points(pts.clone());
        let n = pts.len();
        let sets = [
            if n >= 2 { statistical_outlier_indices(&c, &StatisticalOutlier { k, std_mul: std, negative: false }).unwrap() } else { vec![] },
            radius_outlier_indices(&c, &RadiusOutlier { radius: r, min_neighbors: m, negative: false }).unwrap(),
            passthrough_indices(&c, &PassThrough { axis: Axis::Y, min: lo, max: lo + w, negative: false }).unwrap(),
        ];
        for s in &sets {
            prop_assert!(s.windows(2).all(|w| w[0] < w[1]), "indices ascend, no duplicates");
            prop_assert!(s.iter().all(|&i| i < n));
        }
        // A filter and its negative partition the finite points.
        let pos = passthrough_indices(&c, &PassThrough { axis: Axis::Y, min: lo, max: lo + w, negative: false }).unwrap();
        let neg = passthrough_indices(&c, &PassThrough { axis: Axis::Y, min: lo, max: lo + w, negative: true }).unwrap();
        prop_assert_eq!(pos.len() + neg.len(), n);
        let rpos = radius_outlier_indices(&c, &RadiusOutlier { radius: r, min_neighbors: m, negative: false }).unwrap();
        let rneg = radius_outlier_indices(&c, &RadiusOutlier { radius: r, min_neighbors: m, negative: true }).unwrap();
        prop_assert_eq!(rpos.len() + rneg.len(), n);
    }

    #[test]
    fn voxel_is_invariant_to_input_order(pts in cloud_strategy(), leaf in 0.05f32..1.0, rot in 0usize..400) {
        let mut shuffled = pts.clone();
        let len = shuffled.len();
        shuffled.rotate_left(rot % len);
        let a = voxel_grid(&PointCloud::from_points(pts), &VoxelGrid { leaf, min_points: 1 }).unwrap();
        let b = voxel_grid(&PointCloud::from_points(shuffled), &VoxelGrid { leaf, min_points: 1 }).unwrap();
        prop_assert_eq!(a.len(), b.len());
        for (p, q) in a.points.iter().zip(&b.points) {
            prop_assert!((p - q).norm() < 1e-5);
        }
    }
}
