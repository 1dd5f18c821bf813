//! Helpers shared by the pose tests.
#![allow(dead_code, clippy::unwrap_used)]

use std::path::PathBuf;

use nalgebra::{Isometry3, Matrix4, Translation3, UnitQuaternion};

pub fn fixture(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures")
        .join(rel)
}

/// PCL's ground truth bun0 -> bun4 (about 34 degrees about +Y).
pub fn gt_bun0_to_bun4() -> Isometry3<f64> {
    let v: Vec<f64> = std::fs::read_to_string(fixture("pcl/gt_bun0_to_bun4_pcl.txt"))
        .unwrap()
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    let m = Matrix4::from_row_slice(&v[..16]);
    Isometry3::from_parts(
        Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        UnitQuaternion::from_matrix(&m.fixed_view::<3, 3>(0, 0).into_owned()),
    )
}

/// Rotation (degrees) and translation (metres) between two poses.
pub fn errors(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (
        (a.rotation.inverse() * b.rotation).angle().to_degrees(),
        (a.translation.vector - b.translation.vector).norm(),
    )
}
