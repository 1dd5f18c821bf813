//! Point-to-plane ICP step: one Gauss-Newton step on `Σ w ((R p + t - q) · n)²`, linearised in a
//! small rotation `(α, β, γ)` (Low 2004).

use nalgebra::{Isometry3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3, Vector6};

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
    let x = a.cholesky()?.solve(&b);
    if !x.iter().all(|v| v.is_finite()) {
        return None;
    }
    let rot = UnitQuaternion::from_scaled_axis(Vector3::new(x[0], x[1], x[2]));
    Some(Isometry3::from_parts(
        Translation3::new(x[3], x[4], x[5]),
        rot,
    ))
}
