//! Point-to-plane ICP step: one Gauss-Newton step on `Σ w ((R p + t - q) · n)²`, linearised in a
//! small rotation `(α, β, γ)` (Low 2004).

use nalgebra::{Isometry3, Matrix6, Point3, Vector3, Vector6};

use super::{Pair, RobustKernel};

/// The increment (applied on the left of `t`) from one linearised least-squares step.
pub(super) fn step(
    src: &[Point3<f64>],
    tgt: &[Point3<f64>],
    normals: &[Vector3<f64>],
    pairs: &[Pair],
    t: &Isometry3<f64>,
    kernel: &RobustKernel,
) -> Option<Isometry3<f64>> {
    let (mut a, mut b) = (Matrix6::<f64>::zeros(), Vector6::<f64>::zeros());
    for &(i, j, _) in pairs {
        let p = t * src[i];
        let (q, n) = (tgt[j], normals[j]);
        if !n.iter().all(|v| v.is_finite()) {
            continue;
        }
        let c = p.coords.cross(&n);
        let row = Vector6::new(c.x, c.y, c.z, n.x, n.y, n.z);
        let r = (q - p).dot(&n);
        let w = kernel.weight(r);
        if w == 0.0 {
            continue;
        }
        a += row * row.transpose() * w;
        b += row * (r * w);
    }
    super::solve_increment(a, b)
}
