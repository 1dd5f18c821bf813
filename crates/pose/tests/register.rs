//! Closed-form alignment and ICP: exact recovery on synthetic motions, PCL's ICP_translated
//! test, bun0 -> bun4 from a perturbed ground truth, and bad input.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{fixture, moved};

use binpick_cloud::normals::{Neighbourhood, NormalEstimation, estimate_normals};
use binpick_cloud::{Point, PointCloud, io};
use binpick_pose::register::{Icp, IcpMethod, icp, kabsch};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

struct Rng(u64);
impl Rng {
    fn f(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }
}

#[test]
fn kabsch_recovers_random_motions_exactly() {
    let mut r = Rng(77);
    for _ in 0..200 {
        let t = Isometry3::from_parts(
            Translation3::new(r.f(), r.f(), r.f()),
            UnitQuaternion::from_scaled_axis(Vector3::new(r.f(), r.f(), r.f()) * 6.0),
        );
        let src: Vec<Point3<f64>> = (0..20).map(|_| Point3::new(r.f(), r.f(), r.f())).collect();
        let dst: Vec<Point3<f64>> = src.iter().map(|p| t * p).collect();
        let est = kabsch(&src, &dst, None).unwrap();
        let (dr, dt) = common::errors(&est, &t);
        assert!(dr < 1e-6 && dt < 1e-9, "{dr} deg {dt} m");
    }
    let p = [Point3::origin(); 2];
    assert!(
        kabsch(&p, &p, None).is_none(),
        "two pairs do not fix a rotation"
    );
    let nan = [Point3::new(f64::NAN, 0.0, 0.0); 3];
    assert!(kabsch(&nan, &nan, None).is_none());
}

#[test]
fn icp_translated_like_pcl() {
    // PCL test_registration.cpp ICP_translated: bun0 against bun0 + 0.2 m in z.
    let c = io::read_cloud(fixture("pcl/bun0.pcd")).unwrap().cloud;
    let gt = Isometry3::translation(0.0, 0.0, 0.2);
    let target = moved(&c, &gt);
    let p = Icp {
        method: IcpMethod::PointToPoint,
        max_correspondence_distance: 1.0,
        max_iterations: 100,
        ..Default::default()
    };
    let r = icp(&c, &target, &Isometry3::identity(), &p).unwrap();
    assert!(
        (r.transform.translation.vector - Vector3::new(0.0, 0.0, 0.2)).norm() < 2e-3,
        "{:?}",
        r.transform.translation
    );
    assert!(r.inlier_rmse < 1e-3 && r.fitness == 1.0, "{r:?}");
}

#[test]
fn point_to_plane_recovers_a_5_deg_1_cm_perturbation() {
    let c = io::read_cloud(fixture("pcl/bun0.pcd")).unwrap().cloud;
    let gt = Isometry3::from_parts(
        Translation3::new(0.3, -0.1, 0.8),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.2, -0.5, 0.3)),
    );
    let target = moved(&c, &gt);
    let perturb = Isometry3::from_parts(
        Translation3::new(0.006, -0.006, 0.005),
        UnitQuaternion::from_scaled_axis(
            Vector3::new(1.0, 1.0, 0.0).normalize() * 5f64.to_radians(),
        ),
    );
    for method in [IcpMethod::PointToPlane, IcpMethod::PointToPoint] {
        let p = Icp {
            method,
            max_correspondence_distance: 0.05,
            max_iterations: 100,
            ..Default::default()
        };
        let r = icp(&c, &target, &(gt * perturb), &p).unwrap();
        let (dr, dt) = common::errors(&r.transform, &gt);
        eprintln!(
            "{method:?}: {dr:.5} deg, {dt:.6} m, {} iterations, converged {}",
            r.iterations, r.converged
        );
        assert!(dr < 0.05 && dt < 5e-4, "{method:?}: {dr} deg {dt} m");
        assert!(r.fitness > 0.99);
    }
}

#[test]
fn bun0_to_bun4_from_perturbed_ground_truth() {
    let gt = common::gt_bun0_to_bun4();
    let src = io::read_cloud(fixture("pcl/bun0.pcd")).unwrap().cloud;
    let tgt = io::read_cloud(fixture("pcl/bun4.pcd")).unwrap().cloud;
    let tgt = estimate_normals(
        &tgt,
        &NormalEstimation {
            neighbourhood: Neighbourhood::Radius(0.02),
            ..Default::default()
        },
    )
    .unwrap();
    let perturb = Isometry3::from_parts(
        Translation3::new(0.005, -0.005, 0.0025),
        UnitQuaternion::from_scaled_axis(
            Vector3::new(1.0, 1.0, 0.0).normalize() * 5f64.to_radians(),
        ),
    );
    let p = Icp {
        method: IcpMethod::PointToPlane,
        max_correspondence_distance: 0.01,
        max_iterations: 100,
        ..Default::default()
    };
    let r = icp(
        &PointCloud::from_points(src.points.clone()),
        &tgt,
        &(gt * perturb),
        &p,
    )
    .unwrap();
    let (dr, dt) = common::errors(&r.transform, &gt);
    eprintln!(
        "bun0->bun4: {dr:.3} deg, {dt:.5} m from PCL's ground truth, fitness {:.3}, rmse {:.5}",
        r.fitness, r.inlier_rmse
    );
    // The scans' own ICP optimum sits ~1-3 degrees from PCL's ground truth (PCL_TEST_EXPECTATIONS.md).
    assert!(dr < 3.0 && dt < 0.005, "{dr} deg {dt} m");
}

#[test]
fn bad_input() {
    let c = io::read_cloud(fixture("pcl/bun0.pcd")).unwrap().cloud;
    let bare = PointCloud::from_points(c.points.clone());
    let e = icp(&bare, &bare, &Isometry3::identity(), &Icp::default()).unwrap_err();
    assert!(e.to_string().contains("no normals"), "{e}");
    for d in [0.0, -1.0, f64::NAN] {
        assert!(
            icp(
                &c,
                &c,
                &Isometry3::identity(),
                &Icp {
                    max_correspondence_distance: d,
                    ..Default::default()
                }
            )
            .is_err()
        );
    }
    let two = PointCloud::from_points(vec![Point::origin(); 2]);
    assert!(
        icp(
            &two,
            &c,
            &Isometry3::identity(),
            &Icp {
                method: IcpMethod::PointToPoint,
                ..Default::default()
            }
        )
        .is_err()
    );
    // Clouds 10 m apart with a 1 cm gate: no correspondences, flagged, never a silent pose.
    let far = moved(&c, &Isometry3::translation(10.0, 0.0, 0.0));
    let r = icp(&c, &far, &Isometry3::identity(), &Icp::default()).unwrap();
    assert!(!r.converged && r.fitness == 0.0, "{r:?}");
}
