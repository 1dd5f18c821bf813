//! Rigid transforms as 4x4 row-major matrices (the JSON form `binpick register` prints and
//! `--init` reads) and back, with the checks a file from elsewhere needs.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion};

use crate::error::{PoseError, Result};

/// Row-major 4x4 homogeneous matrix of `t`.
pub fn to_rows(t: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let m = t.to_homogeneous();
    std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
}

/// The isometry of a row-major 4x4 matrix. Refused: non-finite entries, a last row other than
/// `0 0 0 1`, or an upper-left block more than `1e-3` (Frobenius) from a rotation (reflections
/// included). Within that tolerance the block is projected to the nearest rotation.
pub fn from_rows(rows: &[[f64; 4]; 4]) -> Result<Isometry3<f64>> {
    let bad = |msg: &str| PoseError::BadInput {
        op: "transform",
        msg: msg.into(),
    };
    if rows.iter().flatten().any(|x| !x.is_finite()) {
        return Err(bad("the 4x4 matrix has non-finite entries"));
    }
    if (rows[3][0], rows[3][1], rows[3][2], rows[3][3]) != (0.0, 0.0, 0.0, 1.0) {
        return Err(bad("the last row of a rigid transform must be 0 0 0 1"));
    }
    let r = Matrix3::from_fn(|i, j| rows[i][j]);
    if (r.transpose() * r - Matrix3::identity()).norm() > 1e-3 || r.determinant() <= 0.0 {
        return Err(bad("the upper-left 3x3 block is not a rotation"));
    }
    let svd = r.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Err(bad("the rotation block is degenerate"));
    };
    Ok(Isometry3::from_parts(
        Translation3::new(rows[0][3], rows[1][3], rows[2][3]),
        UnitQuaternion::from_matrix(&(u * vt)),
    ))
}
