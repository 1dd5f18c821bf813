//! Point-to-point ICP step: Kabsch on the current correspondences.

use nalgebra::{Isometry3, Point3};

/// The increment (applied on the left of `t`) that best aligns `t·src[i]` with `tgt[j]`.
pub(super) fn step(
    src: &[Point3<f64>],
    tgt: &[Point3<f64>],
    pairs: &[(usize, usize, f64)],
    t: &Isometry3<f64>,
) -> Option<Isometry3<f64>> {
    let a: Vec<Point3<f64>> = pairs.iter().map(|&(i, _, _)| t * src[i]).collect();
    let b: Vec<Point3<f64>> = pairs.iter().map(|&(_, j, _)| tgt[j]).collect();
    crate::register::kabsch(&a, &b, None)
}
