//! Generalized ICP step (Segal, Haehnel and Thrun 2009): one Gauss-Newton step on
//! `Σ w dᵀ (C_q + R C_p Rᵀ)⁻¹ d` with `d = q - (R p + t)`, the combined covariance held fixed
//! within the step, linearised in a small left increment `(ω, v)`: `d ≈ d₀ + [p']ₓ ω - v`.

use nalgebra::{Isometry3, Matrix3, Matrix3x6, Matrix6, Point3, Vector6};

use super::{Pair, RobustKernel};

/// The increment (applied on the left of `t`) from one linearised least-squares step.
pub(super) fn step(
    src: &[Point3<f64>],
    tgt: &[Point3<f64>],
    cov_src: &[Matrix3<f64>],
    cov_tgt: &[Matrix3<f64>],
    pairs: &[Pair],
    t: &Isometry3<f64>,
    kernel: &RobustKernel,
) -> Option<Isometry3<f64>> {
    let r = t.rotation.to_rotation_matrix().into_inner();
    let (mut h, mut g) = (Matrix6::<f64>::zeros(), Vector6::<f64>::zeros());
    for &(i, j, d2) in pairs {
        let p = t * src[i];
        let d = tgt[j] - p;
        let w = kernel.weight(d2.sqrt());
        if w == 0.0 {
            continue;
        }
        let Some(m) = (cov_tgt[j] + r * cov_src[i] * r.transpose()).try_inverse() else {
            continue;
        };
        let px = p.coords.cross_matrix();
        let mut jac = Matrix3x6::<f64>::zeros();
        jac.fixed_view_mut::<3, 3>(0, 0).copy_from(&px);
        jac.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(-Matrix3::<f64>::identity()));
        let jtm = jac.transpose() * m;
        h += jtm * jac * w;
        g += jtm * d * w;
    }
    super::solve_increment(h, -g)
}
