//! Global registration on real scans: PCL's bun0 -> bun4 (about 34 degrees apart, ground truth
//! from PCL's registration tests) at voxel 0.01, for every seed 1..10: FPFH correspondences,
//! RANSAC, then point-to-plane ICP at full resolution, within 2.5 degrees and 5 mm.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::fixture;

use binpick_cloud::filter::{VoxelGrid, voxel_grid};
use binpick_cloud::normals::{Neighbourhood, NormalEstimation, estimate_normals};
use binpick_cloud::{PointCloud, io};
use binpick_pose::features::{FpfhParams, compute_fpfh};
use binpick_pose::register::{Icp, IcpMethod, Ransac, correspondences, icp, ransac};

fn prep(c: &PointCloud, v: f32) -> PointCloud {
    let d = voxel_grid(
        &PointCloud::from_points(c.points.clone()),
        &VoxelGrid {
            leaf: v,
            min_points: 1,
        },
    )
    .unwrap();
    estimate_normals(
        &d,
        &NormalEstimation {
            neighbourhood: Neighbourhood::Radius(2.0 * v),
            ..Default::default()
        },
    )
    .unwrap()
}

#[test]
fn bun0_to_bun4_every_seed_within_2_5_deg_and_5_mm() {
    let v = 0.01f32;
    let src_full = io::read_cloud(fixture("pcl/bun0.pcd")).unwrap().cloud;
    let tgt_full = io::read_cloud(fixture("pcl/bun4.pcd")).unwrap().cloud;
    let (src, tgt) = (prep(&src_full, v), prep(&tgt_full, v));
    let fp = FpfhParams { radius: 5.0 * v };
    let (fs, ft) = (
        compute_fpfh(&src, &fp).unwrap(),
        compute_fpfh(&tgt, &fp).unwrap(),
    );
    let corr = correspondences(&fs, &ft, false);
    let tgt_n = estimate_normals(
        &tgt_full,
        &NormalEstimation {
            neighbourhood: Neighbourhood::Radius(0.02),
            ..Default::default()
        },
    )
    .unwrap();
    let g = common::gt_bun0_to_bun4();
    let mut worst = (0.0f64, 0.0f64);
    for seed in 1..=10u64 {
        let r = ransac(
            &PointCloud::from_points(src.points.clone()),
            &PointCloud::from_points(tgt.points.clone()),
            &corr,
            &Ransac {
                max_correspondence_distance: 1.5 * v as f64,
                seed,
                ..Default::default()
            },
        )
        .unwrap();
        let fine = icp(
            &PointCloud::from_points(src_full.points.clone()),
            &tgt_n,
            &r.transform,
            &Icp {
                method: IcpMethod::PointToPlane,
                max_correspondence_distance: 0.01,
                max_iterations: 100,
                ..Default::default()
            },
        )
        .unwrap();
        let dr = (fine.transform.rotation.inverse() * g.rotation)
            .angle()
            .to_degrees();
        let dt = (fine.transform.translation.vector - g.translation.vector).norm();
        eprintln!(
            "seed {seed}: ransac {} iterations, {} inliers; final {dr:.3} deg {:.2} mm",
            r.iterations,
            r.inliers,
            dt * 1e3
        );
        worst = (worst.0.max(dr), worst.1.max(dt));
        assert!(dr < 2.5 && dt < 0.005, "seed {seed}: {dr} deg {dt} m");
    }
    eprintln!(
        "worst over seeds 1..10: {:.3} deg, {:.2} mm",
        worst.0,
        worst.1 * 1e3
    );
}

#[test]
fn ransac_is_identical_on_1_and_3_threads_and_rejects_bad_input() {
    let v = 0.01f32;
    let src = prep(&io::read_cloud(fixture("pcl/bun0.pcd")).unwrap().cloud, v);
    let tgt = prep(&io::read_cloud(fixture("pcl/bun4.pcd")).unwrap().cloud, v);
    let fp = FpfhParams { radius: 5.0 * v };
    let corr = correspondences(
        &compute_fpfh(&src, &fp).unwrap(),
        &compute_fpfh(&tgt, &fp).unwrap(),
        false,
    );
    let p = Ransac {
        max_correspondence_distance: 0.015,
        seed: 7,
        ..Default::default()
    };
    let run = |t| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .unwrap()
            .install(|| ransac(&src, &tgt, &corr, &p).unwrap())
    };
    let (a, b) = (run(1), run(3));
    assert_eq!(a.transform.to_homogeneous(), b.transform.to_homogeneous());
    assert_eq!((a.inliers, a.iterations), (b.inliers, b.iterations));
    assert!(ransac(&src, &tgt, &corr[..2], &p).is_err());
    assert!(
        ransac(
            &src,
            &tgt,
            &corr,
            &Ransac {
                max_correspondence_distance: 0.0,
                ..p
            }
        )
        .is_err()
    );
    assert!(
        ransac(
            &src,
            &tgt,
            &corr,
            &Ransac {
                confidence: 1.0,
                ..p
            }
        )
        .is_err()
    );
}
