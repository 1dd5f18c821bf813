//! Symmetric objects: a pose is only defined up to the object's symmetries, so an estimate equal
//! to the ground truth composed with a symmetry is not an error.
//!
//! A symmetry `S` is a rigid motion of the model frame that maps the object onto itself; poses
//! `T` and `T·S` look the same. [`pose_error`] reports the error against the closest equivalent.

use binpick_cloud::{KdTree, Point};
use nalgebra::{
    Isometry3, Matrix3, Point3, SymmetricEigen, Translation3, Unit, UnitQuaternion, Vector3,
};
use serde::Serialize;

use crate::error::{PoseError, Result};

/// The `order`-fold rotational symmetry about the line through `point` along `axis` (model
/// frame): the `order - 1` rotations by multiples of `360° / order` (the identity left out).
pub fn rotational_symmetry(
    axis: &Vector3<f64>,
    point: &Point3<f64>,
    order: usize,
) -> Result<Vec<Isometry3<f64>>> {
    let Some(axis) = Unit::try_new(*axis, 1e-12).filter(|a| a.iter().all(|v| v.is_finite())) else {
        return Err(PoseError::InvalidParameter {
            name: "axis",
            value: format!("({}, {}, {})", axis.x, axis.y, axis.z),
            reason: "a symmetry axis must be a finite, non-zero vector".into(),
        });
    };
    if !(2..=3600).contains(&order) || !point.iter().all(|v| v.is_finite()) {
        return Err(PoseError::InvalidParameter {
            name: "order",
            value: order.to_string(),
            reason: "a rotational symmetry has order 2..=3600 about a finite point (sample a \
                     continuous one with a large order)"
                .into(),
        });
    }
    let to = Translation3::from(point.coords);
    Ok((1..order)
        .map(|k| {
            let r = UnitQuaternion::from_axis_angle(
                &axis,
                k as f64 * std::f64::consts::TAU / order as f64,
            );
            to * Isometry3::from_parts(Translation3::identity(), r) * to.inverse()
        })
        .collect())
}

/// Orders tried by [`detect_rotational_symmetries`], largest first; 36 stands for a continuous
/// symmetry (a lathe part), sampled every 10 degrees.
const ORDERS: [usize; 8] = [36, 12, 8, 6, 5, 4, 3, 2];

/// The rotational symmetries a model's points have about the principal axes through their
/// centroid: for each axis, the largest order in 36 (continuous), 12, 8, 6, 5, 4, 3, 2 whose
/// rotations map the points onto themselves (mean distance from each of 500 rotated points to
/// the nearest point under `tol` metres, at every multiple); empty for fewer than 10 finite
/// points. A shape whose principal axes are not unique (equal extents) may keep symmetries
/// about other axes unfound.
pub fn detect_rotational_symmetries(points: &[Point], tol: f32) -> Vec<Isometry3<f64>> {
    let pts: Vec<Point> = points
        .iter()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .copied()
        .collect();
    if pts.len() < 10 || !(tol.is_finite() && tol > 0.0) {
        return vec![];
    }
    let Ok(tree) = KdTree::build(&pts) else {
        return vec![];
    };
    let n = pts.len() as f64;
    let c = pts
        .iter()
        .map(|p| p.coords.cast::<f64>())
        .sum::<Vector3<f64>>()
        / n;
    let cov = pts
        .iter()
        .map(|p| {
            let d = p.coords.cast::<f64>() - c;
            d * d.transpose()
        })
        .sum::<Matrix3<f64>>()
        / n;
    let eig = SymmetricEigen::new(cov);
    let probe = symmetry_probe(&pts);
    let maps_onto = |r: &Isometry3<f64>| mean_displacement(&tree, &probe, r) < tol;
    let mut out = Vec::new();
    for i in 0..3 {
        let axis = eig.eigenvectors.column(i).into_owned();
        for order in ORDERS {
            let Ok(rots) = rotational_symmetry(&axis, &Point3::from(c), order) else {
                continue;
            };
            if rots.iter().all(&maps_onto) {
                out.extend(rots);
                break;
            }
        }
    }
    out
}

/// About 500 of `points`, evenly strided: what [`mean_displacement`] moves.
pub fn symmetry_probe(points: &[Point]) -> Vec<Point> {
    points
        .iter()
        .step_by((points.len() / 500).max(1))
        .copied()
        .collect()
}

/// The mean distance from each `probe` point moved by `rotation` to the nearest point of
/// `tree` (metres): near zero when `rotation` maps the points onto themselves. 0 for an empty
/// probe.
pub fn mean_displacement(tree: &KdTree, probe: &[Point], rotation: &Isometry3<f64>) -> f32 {
    if probe.is_empty() {
        return 0.0;
    }
    let r = rotation.cast::<f32>();
    let sum: f32 = probe
        .iter()
        .map(|p| tree.nearest_one(&(r * p)).dist2.sqrt())
        .sum();
    sum / probe.len() as f32
}

/// How far an estimated pose is from the ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseDifference {
    /// Rotation angle between the two, degrees.
    pub rotation_deg: f64,
    /// Distance between the translations, metres.
    pub translation_m: f64,
    /// Which symmetry gave the closest equivalent (0 is the identity, `k` the `k`-th given).
    pub symmetry: usize,
}

/// The error of `estimate` against `truth`, minimised over `truth · S` for the identity and each
/// of `symmetries` (closest rotation first, then closest translation).
pub fn pose_error(
    estimate: &Isometry3<f64>,
    truth: &Isometry3<f64>,
    symmetries: &[Isometry3<f64>],
) -> PoseDifference {
    let diff = |t: &Isometry3<f64>, k: usize| PoseDifference {
        rotation_deg: (estimate.rotation.inverse() * t.rotation)
            .angle()
            .to_degrees(),
        translation_m: (estimate.translation.vector - t.translation.vector).norm(),
        symmetry: k,
    };
    let mut best = diff(truth, 0);
    for (k, s) in symmetries.iter().enumerate() {
        let d = diff(&(truth * s), k + 1);
        let (a, b) = (d.rotation_deg, best.rotation_deg);
        if a < b || (a == b && d.translation_m < best.translation_m) {
            best = d;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on the surface of a box of half extents `h`, a grid on each face.
    fn box_points(h: [f32; 3]) -> Vec<Point> {
        let mut out = Vec::new();
        let k = 20;
        for axis in 0..3 {
            for sign in [-1.0f32, 1.0] {
                for i in 0..=k {
                    for j in 0..=k {
                        let (a, b) = (
                            i as f32 / k as f32 * 2.0 - 1.0,
                            j as f32 / k as f32 * 2.0 - 1.0,
                        );
                        let mut p = [0.0f32; 3];
                        p[axis] = sign * h[axis];
                        p[(axis + 1) % 3] = a * h[(axis + 1) % 3];
                        p[(axis + 2) % 3] = b * h[(axis + 2) % 3];
                        out.push(Point::new(p[0], p[1], p[2]));
                    }
                }
            }
        }
        out
    }

    #[test]
    fn a_box_has_three_half_turns_and_a_cylinder_a_continuous_symmetry()
    -> std::result::Result<(), Box<dyn std::error::Error>> {
        let b = detect_rotational_symmetries(&box_points([0.09, 0.05, 0.02]), 0.001);
        assert_eq!(b.len(), 3, "{b:?}");
        for s in &b {
            assert!((s.rotation.angle() - std::f64::consts::PI).abs() < 1e-6);
        }
        // A tube: rings of points about z.
        let tube: Vec<Point> = (0..3600)
            .map(|i| {
                let a = (i % 360) as f32 * std::f32::consts::TAU / 360.0;
                Point::new(0.02 * a.cos(), 0.02 * a.sin(), (i / 360) as f32 * 0.01)
            })
            .collect();
        let t = detect_rotational_symmetries(&tube, 0.0005);
        assert!(t.len() >= 35, "{}", t.len());
        for s in &t {
            let axis = s.rotation.axis().ok_or("a symmetry with no axis")?;
            assert!(axis.z.abs() > 0.999 || s.rotation.angle() > 3.1, "{axis:?}");
        }
        // An L: nothing.
        let mut l = box_points([0.04, 0.02, 0.002]);
        l.extend(
            box_points([0.002, 0.02, 0.012])
                .into_iter()
                .map(|p| Point::new(p.x - 0.038, p.y, p.z + 0.014)),
        );
        assert!(detect_rotational_symmetries(&l, 0.001).is_empty());
        Ok(())
    }
}
