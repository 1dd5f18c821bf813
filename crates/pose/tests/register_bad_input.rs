//! Bad input to registration: typed errors with a message, or a result flagged as failed, never
//! a panic or a silent pose.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::fixture;

use binpick_cloud::{Point, PointCloud, io};
use binpick_pose::register::{
    Icp, IcpMethod, Ransac, RegisterParams, RobustKernel, icp, ransac, register,
};
use binpick_pose::{Model, ModelParams, PoseError};
use nalgebra::Isometry3;

fn bun(n: u8) -> PointCloud {
    io::read_cloud(fixture(&format!("pcl/bun{n}.pcd")))
        .unwrap()
        .cloud
}

fn p(v: f32) -> RegisterParams {
    RegisterParams {
        voxel: v,
        ..Default::default()
    }
}

#[test]
fn absurd_voxels_are_refused_by_name() {
    for v in [0.0, -0.01, f32::NAN, f32::INFINITY] {
        let e = register(&bun(0), &bun(4), &p(v), None).unwrap_err();
        assert!(
            matches!(e, PoseError::InvalidParameter { name: "voxel", .. }),
            "{v}: {e}"
        );
        assert!(
            Model::from_cloud(
                &bun(0),
                &ModelParams {
                    voxel: v,
                    ..Default::default()
                }
            )
            .is_err()
        );
    }
}

#[test]
fn empty_tiny_and_all_nan_clouds_are_typed_errors() {
    let empty = PointCloud::from_points(vec![]);
    let two = PointCloud::from_points(vec![Point::new(0.0, 0.0, 0.0), Point::new(0.01, 0.0, 0.0)]);
    let nan = PointCloud::from_points(vec![Point::new(f32::NAN, 0.0, 0.0); 100]);
    for bad in [&empty, &two, &nan] {
        let e = register(bad, &bun(4), &p(0.01), None).unwrap_err();
        assert!(!e.to_string().is_empty());
        let e = register(&bun(0), bad, &p(0.01), None).unwrap_err();
        assert!(
            e.to_string().contains("finite points") || e.to_string().contains("point"),
            "{e}"
        );
    }
}

#[test]
fn nan_points_in_a_scene_are_skipped_not_propagated() {
    let mut s = bun(4);
    let n = s.len();
    for i in (0..n).step_by(7) {
        s.points[i] = Point::new(f32::NAN, f32::NAN, f32::NAN);
    }
    let r = register(&bun(0), &s, &p(0.01), None).unwrap();
    assert!(r.transform.to_homogeneous().iter().all(|v| v.is_finite()));
    let gt = common::gt_bun0_to_bun4();
    let (dr, dt) = common::errors(&r.transform, &gt);
    assert!(dr < 3.0 && dt < 0.005, "{dr} deg {dt} m");
}

#[test]
fn clouds_far_apart_give_a_failed_result_not_a_pose() {
    // A scene that is a plane far away: whatever RANSAC proposes, ICP finds (almost) nothing and
    // says so.
    let plane = PointCloud::from_points(
        (0..4000)
            .map(|i| Point::new((i % 64) as f32 * 0.005, (i / 64) as f32 * 0.005, 3.0))
            .collect(),
    );
    let r = register(&bun(0), &plane, &p(0.01), None).unwrap();
    assert!(r.icp.fitness < 0.5 || !r.icp.converged, "{:?}", r.icp);
}

#[test]
fn ransac_without_usable_samples_is_flagged() {
    let line = PointCloud::from_points(
        (0..50)
            .map(|i| Point::new(i as f32 * 0.01, 0.0, 0.0))
            .collect(),
    );
    // Collinear correspondences: every sample is degenerate.
    let corr: Vec<(usize, usize)> = (0..50).map(|i| (i, i)).collect();
    let r = ransac(&line, &line, &corr, &Ransac::default()).unwrap();
    assert_eq!(r.inliers, 0);
    assert_eq!(r.fitness, 0.0);
    // Too few correspondences, an index past the cloud, NaN points, bad parameters.
    assert!(ransac(&line, &line, &corr[..2], &Ransac::default()).is_err());
    assert!(ransac(&line, &line, &[(0, 0), (1, 1), (99, 2)], &Ransac::default()).is_err());
    let mut nan = line.clone();
    nan.points[3].x = f32::NAN;
    assert!(ransac(&nan, &line, &corr, &Ransac::default()).is_err());
    for bad in [
        Ransac {
            confidence: 1.0,
            ..Default::default()
        },
        Ransac {
            max_iterations: 0,
            ..Default::default()
        },
        Ransac {
            max_correspondence_distance: -1.0,
            ..Default::default()
        },
        Ransac {
            normal_angle_deg: Some(0.0),
            ..Default::default()
        },
    ] {
        assert!(ransac(&line, &line, &corr, &bad).is_err(), "{bad:?}");
    }
    let e = ransac(
        &line,
        &line,
        &corr,
        &Ransac {
            normal_angle_deg: Some(30.0),
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("normals"), "{e}");
}

#[test]
fn icp_parameters_and_inputs_are_checked() {
    let c = bun(0);
    let id = Isometry3::identity();
    for bad in [
        Icp {
            kernel: RobustKernel::Huber(0.0),
            ..Default::default()
        },
        Icp {
            kernel: RobustKernel::Tukey(f64::NAN),
            ..Default::default()
        },
        Icp {
            method: IcpMethod::Generalized,
            covariance_neighbours: 2,
            ..Default::default()
        },
        Icp {
            method: IcpMethod::Generalized,
            covariance_epsilon: 0.0,
            ..Default::default()
        },
        Icp {
            rotation_epsilon: -1.0,
            ..Default::default()
        },
    ] {
        assert!(
            matches!(
                icp(&c, &c, &id, &bad),
                Err(PoseError::InvalidParameter { .. })
            ),
            "{bad:?}"
        );
    }
    let mut nan_init = id;
    nan_init.translation.vector.x = f64::NAN;
    assert!(icp(&c, &c, &nan_init, &Icp::default()).is_err());
    // GICP on a degenerate (collinear) target still returns, flagged or not, without NaNs.
    let line = PointCloud::from_points(
        (0..100)
            .map(|i| Point::new(i as f32 * 0.001, 0.0, 0.0))
            .collect(),
    );
    let r = icp(
        &line,
        &line,
        &id,
        &Icp {
            method: IcpMethod::Generalized,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(
        r.transform.to_homogeneous().iter().all(|v| v.is_finite()),
        "{r:?}"
    );
}

#[test]
fn keypoint_and_kernel_names_parse_or_say_what_is_expected() {
    use binpick_pose::keypoints::KeypointMethod;
    assert_eq!(
        "all".parse::<KeypointMethod>().unwrap(),
        KeypointMethod::All
    );
    assert_eq!(
        "voxel:0.005".parse::<KeypointMethod>().unwrap(),
        KeypointMethod::Voxel { leaf: 0.005 }
    );
    let KeypointMethod::Iss(p) = "iss:0.01".parse::<KeypointMethod>().unwrap() else {
        panic!("iss:0.01 is ISS");
    };
    assert_eq!((p.salient_radius, p.non_max_radius), (0.01, 0.01));
    for bad in ["", "some", "voxel:", "voxel:x", "iss"] {
        let e = bad.parse::<KeypointMethod>().unwrap_err();
        assert!(e.to_string().contains("keypoints"), "{bad}: {e}");
    }
    assert_eq!("none".parse::<RobustKernel>().unwrap(), RobustKernel::None);
    assert_eq!(
        "huber:0.01".parse::<RobustKernel>().unwrap(),
        RobustKernel::Huber(0.01)
    );
    assert_eq!(
        "tukey:2".parse::<RobustKernel>().unwrap(),
        RobustKernel::Tukey(2.0)
    );
    for bad in ["cauchy:1", "huber", ""] {
        let e = bad.parse::<RobustKernel>().unwrap_err();
        assert!(
            e.to_string().contains("expected none, huber:K or tukey:K"),
            "{bad}: {e}"
        );
    }
    let e = "huber:k".parse::<RobustKernel>().unwrap_err();
    assert!(e.to_string().contains("must be metres"), "{e}");
}
