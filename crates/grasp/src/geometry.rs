//! The gripper's solid shapes in nalgebra: oriented boxes and cylinders, with exact point tests,
//! point distances and world bounding boxes. `collision.rs` hands the same shapes to parry3d for
//! shape-shape tests against the bin.

use nalgebra::{Isometry3, Point3, Vector3};

/// An axis-aligned box (world), min and max corners.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// Min corner.
    pub min: Point3<f64>,
    /// Max corner.
    pub max: Point3<f64>,
}

impl Aabb {
    /// The empty box (contains nothing, merges as identity).
    pub fn empty() -> Aabb {
        Aabb {
            min: Point3::from(Vector3::repeat(f64::INFINITY)),
            max: Point3::from(Vector3::repeat(f64::NEG_INFINITY)),
        }
    }

    /// Grown to include `p`.
    pub fn grow(&mut self, p: &Point3<f64>) {
        self.min = self.min.inf(p);
        self.max = self.max.sup(p);
    }

    /// The union of two boxes.
    pub fn merged(&self, o: &Aabb) -> Aabb {
        Aabb {
            min: self.min.inf(&o.min),
            max: self.max.sup(&o.max),
        }
    }

    /// Grown by `d` on every side.
    pub fn inflated(&self, d: f64) -> Aabb {
        Aabb {
            min: self.min - Vector3::repeat(d),
            max: self.max + Vector3::repeat(d),
        }
    }

    /// Smallest distance between a point of `self` and a point of `o` (0 when they overlap).
    pub fn distance(&self, o: &Aabb) -> f64 {
        let gap = (self.min - o.max)
            .sup(&(o.min - self.max))
            .sup(&Vector3::zeros());
        gap.norm()
    }
}

/// A solid shape in the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Solid {
    /// An oriented box: its frame (centre and axes) and half extents.
    Box {
        /// Centre and orientation.
        pose: Isometry3<f64>,
        /// Half extents along its axes, metres.
        half: Vector3<f64>,
    },
    /// A cylinder along its frame's z, centred at the frame's origin.
    Cylinder {
        /// Centre and orientation (axis = z).
        pose: Isometry3<f64>,
        /// Radius, metres.
        radius: f64,
        /// Half its height, metres.
        half_height: f64,
    },
}

impl Solid {
    fn pose(&self) -> &Isometry3<f64> {
        match self {
            Solid::Box { pose, .. } | Solid::Cylinder { pose, .. } => pose,
        }
    }

    /// Is `p` inside (or on) the shape? (One query; many go through `Prepared`.)
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        Prepared::new(self).contains(p)
    }

    /// Distance from `p` to the shape (0 inside).
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        Prepared::new(self).distance(p)
    }

    /// The world box that bounds it.
    pub fn aabb(&self) -> Aabb {
        let r = self.pose().rotation.to_rotation_matrix();
        let m = r.matrix();
        let c = self.pose().translation.vector;
        let ext = match *self {
            Solid::Box { half, .. } => m.abs() * half,
            Solid::Cylinder {
                radius,
                half_height,
                ..
            } => {
                // Per world axis: the axis' extent plus the disc's.
                let a = m.column(2);
                Vector3::from_fn(|i, _| {
                    half_height * a[i].abs() + radius * (1.0 - a[i] * a[i]).max(0.0).sqrt()
                })
            }
        };
        Aabb {
            min: Point3::from(c - ext),
            max: Point3::from(c + ext),
        }
    }
}

/// A [`Solid`] prepared for many point queries: the inverse transform as a matrix, and the
/// bounding oriented box for separating-axis tests against boxes of points.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Prepared {
    solid: Solid,
    /// World-to-local rotation (rows are the local axes in world coordinates).
    rt: nalgebra::Matrix3<f64>,
    /// Centre, world.
    c: Vector3<f64>,
    /// Half extents of the bounding oriented box (a cylinder's: radius, radius, half height).
    half: Vector3<f64>,
    /// Half extents of the world AABB about `c`.
    world_half: Vector3<f64>,
}

impl Prepared {
    pub(crate) fn new(solid: &Solid) -> Prepared {
        let pose = solid.pose();
        let r = *pose.rotation.to_rotation_matrix().matrix();
        let half = match *solid {
            Solid::Box { half, .. } => half,
            Solid::Cylinder {
                radius,
                half_height,
                ..
            } => Vector3::new(radius, radius, half_height),
        };
        let b = solid.aabb();
        Prepared {
            solid: *solid,
            rt: r.transpose(),
            c: pose.translation.vector,
            half,
            world_half: (b.max - b.min) / 2.0,
        }
    }

    fn local(&self, p: &Point3<f64>) -> Vector3<f64> {
        self.rt * (p.coords - self.c)
    }

    /// An oriented box holding all of `parts` (at least one), aligned with the first: a cheap
    /// first test before the parts' own (its gap never exceeds theirs).
    pub(crate) fn hull(parts: &[Prepared]) -> Prepared {
        let rt = parts[0].rt;
        let (mut lo, mut hi) = (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        );
        for p in parts {
            let r = p.rt.transpose();
            for k in 0..8 {
                let sgn = Vector3::new(
                    if k & 1 == 0 { -1.0 } else { 1.0 },
                    if k & 2 == 0 { -1.0 } else { 1.0 },
                    if k & 4 == 0 { -1.0 } else { 1.0 },
                );
                let corner = p.c + r * p.half.component_mul(&sgn);
                let q = rt * corner;
                lo = lo.inf(&q);
                hi = hi.sup(&q);
            }
        }
        let half = (hi - lo) / 2.0;
        let c = rt.transpose() * ((hi + lo) / 2.0);
        let world_half = rt.transpose().abs() * half;
        let pose = Isometry3::from_parts(
            nalgebra::Translation3::from(c),
            nalgebra::UnitQuaternion::from_matrix(&rt.transpose()),
        );
        Prepared {
            solid: Solid::Box { pose, half },
            rt,
            c,
            half,
            world_half,
        }
    }

    pub(crate) fn contains(&self, p: &Point3<f64>) -> bool {
        let q = self.local(p);
        match self.solid {
            Solid::Box { half, .. } => {
                q.x.abs() <= half.x && q.y.abs() <= half.y && q.z.abs() <= half.z
            }
            Solid::Cylinder {
                radius,
                half_height,
                ..
            } => q.z.abs() <= half_height && q.x * q.x + q.y * q.y <= radius * radius,
        }
    }

    pub(crate) fn distance(&self, p: &Point3<f64>) -> f64 {
        let q = self.local(p);
        match self.solid {
            Solid::Box { half, .. } => (q.abs() - half).sup(&Vector3::zeros()).norm(),
            Solid::Cylinder {
                radius,
                half_height,
                ..
            } => {
                let radial = (q.x * q.x + q.y * q.y).sqrt() - radius;
                let axial = q.z.abs() - half_height;
                (radial.max(0.0).powi(2) + axial.max(0.0).powi(2)).sqrt()
            }
        }
    }

    /// A lower bound on the distance between the solid and any point of `b` (0 when the
    /// separating-axis test finds no gap): the largest gap along the world axes and the solid's
    /// own axes. It stops as soon as an axis shows a gap above `t` (and returns that gap): the
    /// cheap world axes first, the solid's own only when they do not separate.
    pub(crate) fn gap_above(&self, b: &Aabb, t: f64) -> f64 {
        let nc = (b.min.coords + b.max.coords) / 2.0;
        let nh = (b.max - b.min) / 2.0;
        let d = self.c - nc;
        let mut g = 0.0f64;
        for i in 0..3 {
            g = g.max(d[i].abs() - self.world_half[i] - nh[i]);
        }
        if g > t {
            return g;
        }
        for k in 0..3 {
            let u = self.rt.row(k);
            let r = u[0].abs() * nh.x + u[1].abs() * nh.y + u[2].abs() * nh.z;
            let dk = u[0] * d.x + u[1] * d.y + u[2] * d.z;
            g = g.max(dk.abs() - self.half[k] - r);
            if g > t {
                return g;
            }
        }
        g.max(0.0)
    }
}
