//! Property tests of the SE(3) helpers: Kabsch, the 4x4 conversions, pose errors, symmetries,
//! robust kernels, and the model file round trip.
#![allow(clippy::unwrap_used)]

use binpick_pose::register::{RobustKernel, kabsch};
use binpick_pose::{pose_error, rotational_symmetry, se3};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;

fn iso() -> impl Strategy<Value = Isometry3<f64>> {
    (
        prop::array::uniform3(-2.0..2.0f64),
        prop::array::uniform4(-1.0..1.0f64),
    )
        .prop_filter("a quaternion needs a length", |(_, q)| {
            q.iter().map(|v| v * v).sum::<f64>() > 1e-3
        })
        .prop_map(|(t, q)| {
            Isometry3::from_parts(
                Translation3::new(t[0], t[1], t[2]),
                UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3])),
            )
        })
}

fn points(n: usize) -> impl Strategy<Value = Vec<Point3<f64>>> {
    prop::collection::vec(prop::array::uniform3(-1.0..1.0f64), n..n + 20).prop_map(|v| {
        v.into_iter()
            .map(|p| Point3::new(p[0], p[1], p[2]))
            .collect()
    })
}

proptest! {
    #[test]
    fn kabsch_recovers_any_motion_of_a_non_degenerate_set(t in iso(), src in points(4)) {
        let dst: Vec<Point3<f64>> = src.iter().map(|p| t * p).collect();
        // Skip (near-)collinear sets, whose rotation about the line is not determined.
        let c = src.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / src.len() as f64;
        let cov = src.iter().fold(nalgebra::Matrix3::zeros(), |s, p| s + (p.coords - c) * (p.coords - c).transpose());
        let e = cov.symmetric_eigenvalues();
        let mut e: Vec<f64> = e.iter().copied().collect();
        e.sort_by(f64::total_cmp);
        prop_assume!(e[1] > 1e-3);
        let est = kabsch(&src, &dst, None).unwrap();
        let d = pose_error(&est, &t, &[]);
        prop_assert!(d.rotation_deg < 1e-5 && d.translation_m < 1e-8, "{d:?}");
    }

    #[test]
    fn kabsch_is_equivariant(t in iso(), g in iso(), src in points(4), noise in points(4)) {
        // Noisy targets: the optimum moves with a rigid change of the target frame.
        let n = src.len().min(noise.len());
        let dst: Vec<Point3<f64>> = (0..n).map(|i| t * src[i] + noise[i].coords * 0.05).collect();
        let a = kabsch(&src[..n], &dst, None).unwrap();
        let moved: Vec<Point3<f64>> = dst.iter().map(|p| g * p).collect();
        let b = kabsch(&src[..n], &moved, None).unwrap();
        let d = pose_error(&b, &(g * a), &[]);
        prop_assert!(d.rotation_deg < 1e-6 && d.translation_m < 1e-9, "{d:?}");
    }

    #[test]
    fn rows_round_trip(t in iso()) {
        let back = se3::from_rows(&se3::to_rows(&t)).unwrap();
        let d = pose_error(&back, &t, &[]);
        prop_assert!(d.rotation_deg < 1e-9 && d.translation_m < 1e-12);
    }

    #[test]
    fn non_rotations_are_refused(t in iso(), k in 0usize..3, s in 1.1..3.0f64) {
        let mut m = se3::to_rows(&t);
        for r in m.iter_mut().take(3) {
            r[k] *= s; // scale one axis
        }
        prop_assert!(se3::from_rows(&m).is_err());
        let mut m = se3::to_rows(&t);
        for r in m.iter_mut().take(3) {
            r[k] = -r[k]; // a reflection
        }
        prop_assert!(se3::from_rows(&m).is_err());
    }

    #[test]
    fn pose_error_is_a_metric_on_poses(a in iso(), b in iso(), c in iso()) {
        let (ab, ba) = (pose_error(&a, &b, &[]), pose_error(&b, &a, &[]));
        prop_assert!((ab.rotation_deg - ba.rotation_deg).abs() < 1e-6);
        prop_assert!(pose_error(&a, &a, &[]).rotation_deg < 1e-6);
        let ac = pose_error(&a, &c, &[]);
        let bc = pose_error(&b, &c, &[]);
        prop_assert!(ac.rotation_deg <= ab.rotation_deg + bc.rotation_deg + 1e-6);
        // Left-invariant in rotation: the same change of the world frame on both.
        let g = c;
        prop_assert!((pose_error(&(g * a), &(g * b), &[]).rotation_deg - ab.rotation_deg).abs() < 1e-6);
    }

    #[test]
    fn a_pose_composed_with_a_symmetry_has_zero_error(t in iso(), order in 2usize..9, k in 0usize..8,
            axis in prop::array::uniform3(-1.0..1.0f64), at in prop::array::uniform3(-0.1..0.1f64)) {
        let axis = Vector3::new(axis[0], axis[1], axis[2]);
        prop_assume!(axis.norm() > 0.1);
        let syms = rotational_symmetry(&axis, &Point3::new(at[0], at[1], at[2]), order).unwrap();
        prop_assert_eq!(syms.len(), order - 1);
        let s = syms[k % syms.len()];
        // S^order is the identity.
        let mut p = Isometry3::identity();
        for _ in 0..order { p *= s; }
        prop_assert!(pose_error(&p, &Isometry3::identity(), &[]).rotation_deg < 1e-6);
        let d = pose_error(&(t * s), &t, &syms);
        prop_assert!(d.rotation_deg < 1e-6 && d.translation_m < 1e-9, "{d:?}");
        prop_assert!(d.symmetry >= 1);
        // Symmetries never make an error larger.
        let other = t * Isometry3::rotation(Vector3::new(0.3, 0.1, 0.0));
        prop_assert!(pose_error(&other, &t, &syms).rotation_deg <= pose_error(&other, &t, &[]).rotation_deg + 1e-9);
    }

    #[test]
    fn kernel_weights_are_in_0_1_and_non_increasing(k in 1e-4..1.0f64, r1 in 0.0..2.0f64, r2 in 0.0..2.0f64) {
        let (lo, hi) = if r1 <= r2 { (r1, r2) } else { (r2, r1) };
        for kern in [RobustKernel::None, RobustKernel::Huber(k), RobustKernel::Tukey(k)] {
            let (a, b) = (kern.weight(lo), kern.weight(hi));
            prop_assert!((0.0..=1.0).contains(&a) && (0.0..=1.0).contains(&b));
            prop_assert!(b <= a + 1e-12, "{kern:?} {lo} {hi}");
            prop_assert_eq!(kern.weight(-lo), a);
        }
    }
}
