//! Scenes built in code for the grasp tests: the example cell's bin seen from above, boxes
//! resting on its floor, the floor itself.
#![allow(dead_code, clippy::unwrap_used)]

use binpick_cloud::Point;
use binpick_cloud::io::TriMesh;
use binpick_cloud::sample::{MeshSampling, sample_mesh};
use binpick_grasp::Cell;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

pub fn fixture(rel: &str) -> String {
    format!("{}/../../fixtures/{rel}", env!("CARGO_MANIFEST_DIR"))
}

pub fn cell() -> Cell {
    Cell::load(fixture("cells/example.toml")).unwrap()
}

/// The example cell's TOML with `from` replaced by `to` (for variants).
pub fn cell_with(from: &str, to: &str) -> Cell {
    let text = std::fs::read_to_string(fixture("cells/example.toml")).unwrap();
    assert!(text.contains(from), "{from}");
    Cell::from_toml(&text.replacen(from, to, 1), "variant.toml").unwrap()
}

/// The 8 x 5 x 3 cm box resting on the bin floor at (x, y) of the bin frame, turned by `yaw`
/// degrees about the bin's z (object frame: centre, z up).
pub fn box_pose(cell: &Cell, x: f64, y: f64, yaw: f64) -> Isometry3<f64> {
    cell.bin_pose
        * Isometry3::from_parts(
            Translation3::new(x, y, 0.015),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw.to_radians()),
        )
}

/// Surface points of a box of half extents `h` at `pose`.
pub fn box_points(pose: &Isometry3<f64>, h: [f32; 3], n: usize, seed: u64) -> Vec<Point> {
    let s = sample_mesh(
        &TriMesh::cuboid(h[0], h[1], h[2]),
        &MeshSampling {
            points: n,
            seed,
            ..Default::default()
        },
    )
    .unwrap();
    s.points
        .iter()
        .map(|p| (pose * p.cast::<f64>()).cast::<f32>())
        .collect()
}

/// The target box's points.
pub fn target(pose: &Isometry3<f64>) -> Vec<Point> {
    box_points(pose, [0.04, 0.025, 0.015], 6000, 1)
}

/// The bin floor as a grid of points every `step` metres (bin z = 0), camera frame.
pub fn floor(cell: &Cell, step: f64) -> Vec<Point> {
    let (lx, ly) = (cell.file.bin.inner_size[0], cell.file.bin.inner_size[1]);
    let (nx, ny) = ((lx / step) as i64, (ly / step) as i64);
    let mut out = Vec::new();
    for i in 0..=nx {
        for j in 0..=ny {
            let p = nalgebra::Point3::new(
                -lx / 2.0 + i as f64 * step,
                -ly / 2.0 + j as f64 * step,
                0.0,
            );
            out.push((cell.bin_pose * p).cast::<f32>());
        }
    }
    out
}

/// Scene = target + others; mask = the target's.
pub fn scene(target: &[Point], others: &[Point]) -> (Vec<Point>, Vec<bool>) {
    let mut pts = target.to_vec();
    pts.extend_from_slice(others);
    let mut mask = vec![true; target.len()];
    mask.extend(std::iter::repeat_n(false, others.len()));
    (pts, mask)
}
