//! Symmetric objects: a pose is only defined up to the object's symmetries, so an estimate equal
//! to the ground truth composed with a symmetry is not an error.
//!
//! A symmetry `S` is a rigid motion of the model frame that maps the object onto itself; poses
//! `T` and `T·S` look the same. [`pose_error`] reports the error against the closest equivalent.

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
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
