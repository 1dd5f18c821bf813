//! The one place where nalgebra meets parry3d (which is built on glam, in f32): the bin's walls
//! and floor as parry cuboids, and the gripper's solids converted to parry shapes for
//! intersection and distance tests.

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use parry3d::math::{Pose, Rot3, Vec3};
use parry3d::query;
use parry3d::shape::{Cuboid, Cylinder, Shape};

use crate::cell::Cell;
use crate::geometry::Solid;

/// nalgebra (f64) to parry (glam, f32).
fn to_parry(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector.cast::<f32>();
    let q = iso.rotation.quaternion().coords.cast::<f32>(); // i, j, k, w
    Pose::from_parts(
        Vec3::new(t.x, t.y, t.z),
        Rot3::from_xyzw(q.x, q.y, q.z, q.w).normalize(),
    )
}

fn solid_shape(s: &Solid) -> (Pose, Box<dyn Shape>) {
    match *s {
        Solid::Box { pose, half } => {
            let h = half.cast::<f32>();
            (
                to_parry(&pose),
                Box::new(Cuboid::new(Vec3::new(h.x, h.y, h.z))),
            )
        }
        Solid::Cylinder {
            pose,
            radius,
            half_height,
        } => {
            // parry's cylinders run along y; ours along z: turn y onto z.
            let turn =
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2);
            (
                to_parry(&(pose * turn)),
                Box::new(Cylinder::new(half_height as f32, radius as f32)),
            )
        }
    }
}

/// The bin's floor and four walls, named.
pub struct BinWalls {
    walls: Vec<(&'static str, Pose, Cuboid)>,
    /// The same walls in nalgebra, for the bounding-sphere pre-check.
    boxes: Vec<Solid>,
}

/// A lower bound on the distance between `wall` and `s`: from the wall to the centre of `s`'s
/// bounding sphere, less its radius (0 when they may touch).
fn sphere_gap(wall: &Solid, s: &Solid) -> f64 {
    let b = s.aabb();
    let c = nalgebra::Point3::from((b.min.coords + b.max.coords) / 2.0);
    let r = (b.max - b.min).norm() / 2.0;
    (wall.distance(&c) - r).max(0.0)
}

impl BinWalls {
    /// The walls of `cell`'s bin, in the camera frame.
    pub fn new(cell: &Cell) -> BinWalls {
        let b = &cell.file.bin;
        let (lx, ly, lz) = (b.inner_size[0], b.inner_size[1], b.inner_size[2]);
        let t = b.wall_thickness;
        let parts: [(&'static str, [f64; 3], [f64; 3]); 5] = [
            (
                "floor",
                [0.0, 0.0, -t / 2.0],
                [lx / 2.0 + t, ly / 2.0 + t, t / 2.0],
            ),
            (
                "wall -x",
                [-(lx + t) / 2.0, 0.0, lz / 2.0],
                [t / 2.0, ly / 2.0 + t, lz / 2.0],
            ),
            (
                "wall +x",
                [(lx + t) / 2.0, 0.0, lz / 2.0],
                [t / 2.0, ly / 2.0 + t, lz / 2.0],
            ),
            (
                "wall -y",
                [0.0, -(ly + t) / 2.0, lz / 2.0],
                [lx / 2.0, t / 2.0, lz / 2.0],
            ),
            (
                "wall +y",
                [0.0, (ly + t) / 2.0, lz / 2.0],
                [lx / 2.0, t / 2.0, lz / 2.0],
            ),
        ];
        let mut walls = Vec::with_capacity(parts.len());
        let mut boxes = Vec::with_capacity(parts.len());
        for (name, c, h) in &parts {
            let pose = cell.bin_pose * Isometry3::translation(c[0], c[1], c[2]);
            let half = Vector3::new(h[0], h[1], h[2]);
            let hf = half.cast::<f32>();
            walls.push((
                *name,
                to_parry(&pose),
                Cuboid::new(Vec3::new(hf.x, hf.y, hf.z)),
            ));
            boxes.push(Solid::Box { pose, half });
        }
        BinWalls { walls, boxes }
    }

    /// The names of the walls any of `solids` intersects, in wall order.
    pub fn hits(&self, solids: &[Solid]) -> Vec<&'static str> {
        let shapes: Vec<(Pose, Box<dyn Shape>)> = solids.iter().map(solid_shape).collect();
        self.walls
            .iter()
            .zip(&self.boxes)
            .filter(|((_, wp, w), wb)| {
                shapes.iter().zip(solids).any(|((sp, s), solid)| {
                    // Unsupported pairs cannot happen for cuboids and cylinders; count them as hits.
                    sphere_gap(wb, solid) == 0.0
                        && query::intersection_test(wp, w, sp, s.as_ref())
                            .map_or(true, |r| r.intersecting)
                })
            })
            .map(|((n, _, _), _)| *n)
            .collect()
    }

    /// The smallest distance from `solids` to any wall (0 when touching), or `None` when every
    /// wall is farther than `max`.
    pub fn distance_within(&self, solids: &[Solid], max: f64) -> Option<f64> {
        let shapes: Vec<(Pose, Box<dyn Shape>)> = solids.iter().map(solid_shape).collect();
        let mut best: Option<f64> = None;
        for ((_, wp, w), wb) in self.walls.iter().zip(&self.boxes) {
            for ((sp, s), solid) in shapes.iter().zip(solids) {
                if sphere_gap(wb, solid) > max {
                    continue;
                }
                if let Ok(d) = query::distance(wp, w, sp, s.as_ref()) {
                    let d = d.distance as f64;
                    if d <= max && best.is_none_or(|b| d < b) {
                        best = Some(d);
                    }
                }
            }
        }
        best
    }

    /// The smallest distance from `solids` to any wall (0 when touching).
    pub fn distance(&self, solids: &[Solid]) -> f64 {
        self.distance_within(solids, f64::INFINITY)
            .unwrap_or(f64::INFINITY)
    }
}
