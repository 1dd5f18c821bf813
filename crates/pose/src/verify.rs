//! Checking a pose against what the camera sees, and the hypotheses to try when it fails.
//!
//! A registration can fit the visible face of a part perfectly (fitness 1) and still be wrong:
//! the model, so posed, may stand where the camera sees through to something farther away.
//! [`free_space_violation`] measures that (the fraction of the posed model in front of the
//! observed surface), and [`half_turns`] gives the flipped hypotheses a one-face crop admits
//! (a flange or a lid fits upside down as well).

use binpick_cloud::camera::CameraIntrinsics;
use binpick_cloud::{OrganizedCloud, Point, PointCloud, is_finite};
use nalgebra::{Isometry3, Matrix3, SymmetricEigen, Translation3, Unit, UnitQuaternion, Vector3};

/// The fraction of the posed model's points (every 10th of `model_points`, model frame) that
/// project into the image onto a pixel whose observed point lies more than `tol` metres farther
/// than the model point: there the camera sees through where the model would be, so the pose is
/// wrong. Points behind the camera, outside the image or on pixels with no reading are not
/// counted; 0 when no point is counted.
pub fn free_space_violation(
    scene: &OrganizedCloud,
    camera: &CameraIntrinsics,
    model_points: &[Point],
    model_to_camera: &Isometry3<f64>,
    tol: f32,
) -> f64 {
    let (w, h) = (scene.width(), scene.height());
    let p32 = model_to_camera.cast::<f32>();
    let (mut seen, mut bad) = (0usize, 0usize);
    for p in model_points.iter().step_by(10) {
        let q = p32 * p;
        let Some((u, v)) = camera.pixel(&q, w, h) else {
            continue;
        };
        let o = scene.cloud().points[v * w + u];
        if !is_finite(&o) {
            continue;
        }
        seen += 1;
        if o.z > q.z + tol {
            bad += 1;
        }
    }
    if seen == 0 {
        0.0
    } else {
        bad as f64 / seen as f64
    }
}

/// Half turns about the two largest principal axes of a crop, through its centroid: left-
/// multiplied onto a pose, each turns the posed model over within the crop's plane. Empty for
/// fewer than 3 finite points.
pub fn half_turns(crop: &PointCloud) -> Vec<Isometry3<f64>> {
    let pts: Vec<Vector3<f64>> = crop
        .points
        .iter()
        .filter(|p| is_finite(p))
        .map(|p| p.coords.cast::<f64>())
        .collect();
    if pts.len() < 3 {
        return vec![];
    }
    let c = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
    let cov = pts
        .iter()
        .map(|p| (p - c) * (p - c).transpose())
        .sum::<Matrix3<f64>>();
    let eig = SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    order[..2]
        .iter()
        .filter_map(|&i| {
            let axis = Unit::try_new(eig.eigenvectors.column(i).into_owned(), 1e-9)?;
            let rot = UnitQuaternion::from_axis_angle(&axis, std::f64::consts::PI);
            // Rotate about the axis through c: x -> R (x - c) + c.
            Some(Isometry3::from_parts(Translation3::from(c - rot * c), rot))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    const CAM: CameraIntrinsics = CameraIntrinsics {
        fx: 100.0,
        fy: 100.0,
        cx: 20.0,
        cy: 15.0,
        width: 40,
        height: 30,
    };

    /// A 40 x 30 organized cloud of a plane at depth `z` (NaN where `hole` says).
    fn wall(z: f32, hole: impl Fn(usize, usize) -> bool) -> OrganizedCloud {
        let pts = (0..40 * 30)
            .map(|i| {
                let (u, v) = (i % 40, i / 40);
                if hole(u, v) {
                    Point::new(f32::NAN, f32::NAN, f32::NAN)
                } else {
                    let x = (u as f32 + 0.5 - 20.0) * z / 100.0;
                    let y = (v as f32 + 0.5 - 15.0) * z / 100.0;
                    Point::new(x, y, z)
                }
            })
            .collect();
        OrganizedCloud::new(40, 30, PointCloud::from_points(pts)).unwrap() // ok: the sizes agree
    }

    /// A 2 cm square of points in the model's z = 0 plane.
    fn square() -> Vec<Point> {
        (0..400)
            .map(|i| Point::new((i % 20) as f32 * 0.001, (i / 20) as f32 * 0.001, 0.0))
            .collect()
    }

    #[test]
    fn a_model_in_front_of_the_seen_surface_violates_free_space_and_one_on_it_does_not() {
        let scene = wall(1.0, |_, _| false);
        let on = Isometry3::translation(0.0, 0.0, 1.0);
        assert_eq!(
            free_space_violation(&scene, &CAM, &square(), &on, 0.003),
            0.0
        );
        let before = Isometry3::translation(0.0, 0.0, 0.9);
        assert_eq!(
            free_space_violation(&scene, &CAM, &square(), &before, 0.003),
            1.0
        );
        // Behind the surface is hidden, not free: no violation.
        let behind = Isometry3::translation(0.0, 0.0, 1.1);
        assert_eq!(
            free_space_violation(&scene, &CAM, &square(), &behind, 0.003),
            0.0
        );
    }

    #[test]
    fn pixels_without_a_reading_and_points_outside_the_image_are_not_counted() {
        let none = wall(1.0, |_, _| true);
        let before = Isometry3::translation(0.0, 0.0, 0.9);
        assert_eq!(
            free_space_violation(&none, &CAM, &square(), &before, 0.003),
            0.0
        );
        let scene = wall(1.0, |_, _| false);
        let far_left = Isometry3::translation(-5.0, 0.0, 0.9);
        assert_eq!(
            free_space_violation(&scene, &CAM, &square(), &far_left, 0.003),
            0.0
        );
        let behind_camera = Isometry3::translation(0.0, 0.0, -0.5);
        assert_eq!(
            free_space_violation(&scene, &CAM, &square(), &behind_camera, 0.003),
            0.0
        );
    }

    #[test]
    fn half_turns_keep_the_centroid_and_flip_the_plane_normal() {
        // A 4 x 2 cm plate in z = 0.5, longest along x.
        let pts: Vec<Point> = (0..800)
            .map(|i| Point::new((i % 40) as f32 * 0.001, (i / 40) as f32 * 0.001, 0.5))
            .collect();
        let crop = PointCloud::from_points(pts.clone());
        let turns = half_turns(&crop);
        assert_eq!(turns.len(), 2);
        let c = pts
            .iter()
            .map(|p| p.coords.cast::<f64>())
            .sum::<Vector3<f64>>()
            / 800.0;
        for t in &turns {
            let moved = t * nalgebra::Point3::from(c);
            assert!((moved.coords - c).norm() < 1e-9);
            // The plate's normal (z) is reversed; the turn is a half turn.
            let n = t.rotation * Vector3::z();
            assert!((n.z + 1.0).abs() < 1e-9, "{n}");
            assert!((t.rotation.angle() - std::f64::consts::PI).abs() < 1e-9);
        }
        // The first turn is about the longest axis (x): x stays, y flips.
        let x = turns[0].rotation * Vector3::x();
        assert!((x.x.abs() - 1.0).abs() < 1e-9, "{x}");
        assert!(half_turns(&PointCloud::from_points(pts[..2].to_vec())).is_empty());
    }
}
