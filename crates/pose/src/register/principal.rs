//! Pose hypotheses from principal axes: the model's box of principal axes laid on the crop's.
//!
//! Point-pair features say little when a crop is one flat face (a box or a plate seen from
//! above): every pair in it has the same angles, so the votes do not tell the face's rotation in
//! its plane nor where along it the part lies. The face's outline does. [`principal_hypotheses`]
//! lays the model's principal axes onto the crop's in each of the 24 proper ways, the model's
//! box centred on the crop's in its plane and its near side on the crop's surface, and keeps
//! one of each set equal under the model's symmetries. Each is a start for ICP; the visibility
//! score tells the right one.

use binpick_cloud::{Point, is_finite};
use nalgebra::{
    Isometry3, Matrix3, Rotation3, SymmetricEigen, Translation3, UnitQuaternion, Vector3,
};

/// The principal frame of a point set: its centroid, its axes (columns, largest spread first,
/// right-handed) and the centre and half extents of its bounding box along them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PrincipalBox {
    /// The points' mean.
    pub centroid: Vector3<f64>,
    /// The axes as columns, largest variance first; a rotation.
    pub axes: Matrix3<f64>,
    /// The bounding box's centre (the frame's coordinates).
    pub centre: Vector3<f64>,
    /// Half the box's extent along each axis.
    pub half: Vector3<f64>,
}

impl PrincipalBox {
    /// The principal box of the finite points, or `None` for fewer than 3.
    pub fn of(points: &[Point]) -> Option<PrincipalBox> {
        let pts: Vec<Vector3<f64>> = points
            .iter()
            .filter(|p| is_finite(p))
            .map(|p| p.coords.cast::<f64>())
            .collect();
        if pts.len() < 3 {
            return None;
        }
        let c = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
        let cov = pts
            .iter()
            .map(|p| (p - c) * (p - c).transpose())
            .sum::<Matrix3<f64>>();
        let eig = SymmetricEigen::new(cov);
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let mut axes = Matrix3::from_columns(&[
            eig.eigenvectors.column(order[0]).into_owned(),
            eig.eigenvectors.column(order[1]).into_owned(),
            eig.eigenvectors.column(order[2]).into_owned(),
        ]);
        if axes.determinant() < 0.0 {
            axes.set_column(2, &(-axes.column(2)));
        }
        let (mut lo, mut hi) = (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        );
        for p in &pts {
            let q = axes.transpose() * p;
            lo = lo.inf(&q);
            hi = hi.sup(&q);
        }
        Some(PrincipalBox {
            centroid: c,
            axes,
            centre: axes * ((lo + hi) / 2.0),
            half: (hi - lo) / 2.0,
        })
    }
}

/// Model-to-camera poses that lay the model's principal box (`model`, model frame) onto the
/// crop's (`crop`, camera frame, the camera at the origin): each of the 24 proper rotations
/// taking the model's axes onto the crop's up to sign, the model's box centred on the crop's
/// along the crop's first two axes and its near side on the crop's mean surface along the
/// third (the crop is what the camera sees of the part: the box lies behind it). Poses equal
/// under `symmetries` (model frame) are given once, the first found; those whose model axes
/// match the crop's extents in order come first.
pub fn principal_hypotheses(
    model: &PrincipalBox,
    crop: &PrincipalBox,
    symmetries: &[Isometry3<f64>],
) -> Vec<Isometry3<f64>> {
    // The crop's third axis, from the camera away.
    let mut s_axes = crop.axes;
    if s_axes.column(2).dot(&crop.centre) < 0.0 {
        s_axes.set_column(2, &(-s_axes.column(2)));
        s_axes.set_column(1, &(-s_axes.column(1)));
    }
    let perms = [
        [0, 1, 2],
        [1, 0, 2],
        [0, 2, 1],
        [2, 0, 1],
        [1, 2, 0],
        [2, 1, 0],
    ];
    let signs = [[1.0, 1.0], [-1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]];
    let mut out: Vec<Isometry3<f64>> = Vec::new();
    let mut kept: Vec<UnitQuaternion<f64>> = Vec::new();
    for p in perms {
        for s in signs {
            // Crop axis i is model axis p[i] times a sign; the third's sign makes it proper.
            let mut m = Matrix3::from_columns(&[
                model.axes.column(p[0]) * s[0],
                model.axes.column(p[1]) * s[1],
                model.axes.column(p[2]).into_owned(),
            ]);
            if m.determinant() < 0.0 {
                m.set_column(2, &(-m.column(2)));
            }
            // R takes model axis p[i] (signed) to crop axis i.
            let r = s_axes * m.transpose();
            let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
            let equal = kept.iter().any(|k| {
                symmetries
                    .iter()
                    .map(|g| g.rotation)
                    .chain(std::iter::once(UnitQuaternion::identity()))
                    .any(|g| k.angle_to(&(q * g)) < 1e-3)
            });
            if equal {
                continue;
            }
            kept.push(q);
            let depth = model.half[p[2]];
            let c_crop = crop.centre;
            // The crop's box centre in its plane, its mean surface along the third axis.
            let target = c_crop + s_axes.column(2) * depth;
            let t = target - r * model.centre;
            out.push(Isometry3::from_parts(Translation3::from(t), q));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    type TestResult = Result<(), Box<dyn std::error::Error>>;

    /// A box's six faces sampled every 5 mm, 0.17 x 0.09 x 0.04 m, centred at the origin.
    fn box_points() -> Vec<Point> {
        let (a, b, c) = (0.085f32, 0.045f32, 0.02f32);
        let mut v = Vec::new();
        let n = |h: f32| ((2.0 * h) / 0.005).round() as i32;
        for i in 0..=n(a) {
            for j in 0..=n(b) {
                let (x, y) = (-a + 0.005 * i as f32, -b + 0.005 * j as f32);
                v.push(Point::new(x, y, -c));
                v.push(Point::new(x, y, c));
            }
            for j in 0..=n(c) {
                let (x, z) = (-a + 0.005 * i as f32, -c + 0.005 * j as f32);
                v.push(Point::new(x, -b, z));
                v.push(Point::new(x, b, z));
            }
        }
        for i in 0..=n(b) {
            for j in 0..=n(c) {
                let (y, z) = (-b + 0.005 * i as f32, -c + 0.005 * j as f32);
                v.push(Point::new(-a, y, z));
                v.push(Point::new(a, y, z));
            }
        }
        v
    }

    #[test]
    fn a_box_seen_from_above_is_among_its_hypotheses() -> TestResult {
        let model = box_points();
        let truth = Isometry3::from_parts(
            Translation3::new(0.03, -0.02, 0.7),
            UnitQuaternion::from_euler_angles(0.1, -0.05, 0.7),
        );
        // What the camera sees: the face nearest it (model z = -c).
        let top: Vec<Point> = model
            .iter()
            .filter(|p| (p.z + 0.02).abs() < 1e-6)
            .map(|p| (truth.cast::<f32>()) * p)
            .collect();
        let mb = PrincipalBox::of(&model).ok_or("model box")?;
        let cb = PrincipalBox::of(&top).ok_or("crop box")?;
        let hyps = principal_hypotheses(&mb, &cb, &[]);
        assert_eq!(hyps.len(), 24);
        let best = hyps
            .iter()
            .map(|h| {
                let d = h.inverse() * truth;
                (d.translation.vector.norm(), d.rotation.angle())
            })
            .min_by(|a, b| (a.0 + a.1).total_cmp(&(b.0 + b.1)))
            .ok_or("no hypothesis")?;
        // The box's symmetry about its normal makes two such; either is within a millimetre.
        assert!(best.0 < 1e-3 && best.1 < 1e-2, "{best:?}");
        Ok(())
    }

    #[test]
    fn symmetric_hypotheses_are_given_once_and_too_few_points_give_none() -> TestResult {
        let model = box_points();
        let mb = PrincipalBox::of(&model).ok_or("model box")?;
        let half = |x: f64, y: f64, z: f64| {
            Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(
                    &nalgebra::Unit::new_normalize(Vector3::new(x, y, z)),
                    std::f64::consts::PI,
                ),
            )
        };
        let syms = [
            half(1.0, 0.0, 0.0),
            half(0.0, 1.0, 0.0),
            half(0.0, 0.0, 1.0),
        ];
        assert_eq!(principal_hypotheses(&mb, &mb, &syms).len(), 6);
        assert!(PrincipalBox::of(&[Point::new(0.0, 0.0, 1.0); 2]).is_none());
        assert!(PrincipalBox::of(&[Point::new(f32::NAN, 0.0, 1.0); 5]).is_none());
        Ok(())
    }
}
