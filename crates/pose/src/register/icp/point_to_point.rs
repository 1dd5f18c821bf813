//! Point-to-point ICP step: (weighted) Kabsch on the current correspondences.

use nalgebra::{Isometry3, Point3};

use super::{Pair, RobustKernel};

/// The increment (applied on the left of `t`) that best aligns `t·src[i]` with `tgt[j]`.
pub(super) fn step(
    src: &[Point3<f64>],
    tgt: &[Point3<f64>],
    pairs: &[Pair],
    t: &Isometry3<f64>,
    kernel: &RobustKernel,
) -> Option<Isometry3<f64>> {
    let a: Vec<Point3<f64>> = pairs.iter().map(|&(i, _, _)| t * src[i]).collect();
    let b: Vec<Point3<f64>> = pairs.iter().map(|&(_, j, _)| tgt[j]).collect();
    if *kernel == RobustKernel::None {
        return crate::register::kabsch(&a, &b, None);
    }
    let w: Vec<f64> = pairs.iter().map(|p| kernel.weight(p.2.sqrt())).collect();
    crate::register::kabsch(&a, &b, Some(&w))
}
