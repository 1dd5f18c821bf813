//! Checking a pose against what the camera sees, and the hypotheses to try when it fails.
//!
//! A registration can fit the visible face of a part perfectly (fitness 1) and still be wrong:
//! the model, so posed, may stand where the camera sees through to something farther away.
//! [`free_space_violation`] measures that (the fraction of the posed model in front of the
//! observed surface), and [`half_turns`] gives the flipped hypotheses a one-face crop admits
//! (a flange or a lid fits upside down as well). [`visibility_score`] is the one score a pose
//! hypothesis is ranked by: the crop's points the rendered model explains, less the model's
//! surface in front of what the camera sees and where it sees nothing.

use binpick_cloud::camera::CameraIntrinsics;
use binpick_cloud::{OrganizedCloud, Point, PointCloud, is_finite};
use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion};

use crate::register::PrincipalBox;
use serde::Serialize;

/// The fraction of the posed model's points (every 10th of `model_points`, model frame) that
/// project into the image onto a pixel whose observed point lies more than `tol` metres farther
/// than the model point: there the camera sees through where the model would be, so the pose is
/// wrong. Points behind the camera, outside the image or on pixels with no reading are not
/// counted; 0 when no point is counted.
pub fn free_space_violation(
    scene: &OrganizedCloud,
    camera: &CameraIntrinsics,
    model_points: &[Point],
    model_to_camera: &Isometry3<f64>,
    tol: f32,
) -> f64 {
    let (w, h) = (scene.width(), scene.height());
    let p32 = model_to_camera.cast::<f32>();
    let (mut seen, mut bad) = (0usize, 0usize);
    for p in model_points.iter().step_by(10) {
        let q = p32 * p;
        let Some((u, v)) = camera.pixel(&q, w, h) else {
            continue;
        };
        let o = scene.cloud().points[v * w + u];
        if !is_finite(&o) {
            continue;
        }
        seen += 1;
        if o.z > q.z + tol {
            bad += 1;
        }
    }
    if seen == 0 {
        0.0
    } else {
        bad as f64 / seen as f64
    }
}

/// How well a posed model agrees with what the camera sees: the one score every pose
/// hypothesis is ranked by ([`visibility_score`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Visibility {
    /// `explained · (1 - in_front - unseen / 4)`, clamped to `[0, 1]`.
    pub score: f64,
    /// The fraction of the crop's points whose depth the rendered model matches (within the
    /// tolerance, on their pixel or a neighbour).
    pub explained: f64,
    /// The fraction of the model's rendered pixels where the camera sees farther than the
    /// model's surface: free space the model would fill.
    pub in_front: f64,
    /// The fraction of the model's rendered pixels where the camera has no reading.
    pub unseen: f64,
    /// The model's rendered pixels that were not occluded by something nearer (the
    /// denominator of `in_front` and `unseen`).
    pub visible_pixels: usize,
    /// The fraction of the model's rendered pixels (in the image) where the camera sees
    /// something nearer: how much of the posed part other things hide. Reported only: it is
    /// not in the score and the pipeline does not rank by it (on rendered box piles it did not
    /// tell wrong poses from right ones).
    pub occluded: f64,
    /// The fraction of the model's camera-facing points that fall outside the image (or
    /// behind the camera): how much of the posed part the camera cannot see at all. Not in
    /// the score (the true pose of a part cut by the image's edge hangs out too); the pick
    /// does not verify a pose with more than half of it out of view (its
    /// `max_out_of_view`): a box posed 81 % outside the image, its visible end fitted, scored
    /// 0.93. Stop 37's bar of 2-5 % held back true poses too and did not pick better.
    pub out_of_view: f64,
    /// The fraction of the crop set aside before scoring, as another part's: the pick's split
    /// of a crop two touching parts share (what another part's pose explains). 0 from
    /// [`visibility_score`] itself.
    pub set_aside: f64,
}

/// The most rendered pixels [`visibility_score`] compares one by one; a part that renders over
/// more is compared on a regular grid of them (every second pixel each way for up to four
/// times as many, and so on).
pub const MAX_COMPARED: usize = 16_000;

/// Renders the posed model's depth with a point z-buffer (its points whose normals face the
/// camera, each splatted over the pixels half its `spacing`, the mean distance between
/// neighbouring model points in metres, covers) and compares it with the observed depth: which of the `crop`'s
/// points it explains (camera frame, within `tol` metres), and where its surface would stand in
/// front of the observed surface or where the camera sees nothing. Pixels where the scene is
/// nearer than the model (occluders) count neither way; each rendered pixel is compared with
/// the observed 3 x 3 around it. Missing readings weigh a quarter of free space: a
/// structured-light scanner loses the projector's shadows and grazing surfaces of true poses
/// too. A part rendered over more than [`MAX_COMPARED`] pixels is compared on a regular grid of
/// them (`visible_pixels` then counts the grid's pixels times the cells they stand for).
/// `model` needs normals (model frame).
pub fn visibility_score(
    scene: &OrganizedCloud,
    camera: &CameraIntrinsics,
    model: &PointCloud,
    model_to_camera: &Isometry3<f64>,
    crop: &[Point],
    spacing: f32,
    tol: f32,
) -> Visibility {
    score_compared(
        scene,
        camera,
        model,
        model_to_camera,
        crop,
        (spacing, tol),
        MAX_COMPARED,
    )
}

/// [`visibility_score`] comparing at most about `max_compared` rendered pixels.
fn score_compared(
    scene: &OrganizedCloud,
    camera: &CameraIntrinsics,
    model: &PointCloud,
    model_to_camera: &Isometry3<f64>,
    crop: &[Point],
    (spacing, tol): (f32, f32),
    max_compared: usize,
) -> Visibility {
    let (w, h) = (scene.width(), scene.height());
    let r = match RenderedDepth::of(camera, model, model_to_camera, spacing, (w, h)) {
        Ok(r) => r,
        Err(out_of_view) => {
            return Visibility {
                out_of_view,
                ..Visibility::default()
            };
        }
    };
    let out_of_view = r.out_of_view;
    let RenderedDepth {
        ref zbuf,
        u0,
        v0,
        ww,
        ..
    } = r;
    let obs = &scene.cloud().points;
    // Each rendered pixel against the observed 3 x 3 around it, so that a pose a pixel off at
    // a thin part's silhouette is not judged by the background beside it: matched if any
    // reading there matches, occluded if any is nearer, in front if the centre sees farther,
    // unseen if the centre has no reading.
    // A part that fills much of the image is compared on every `stride`-th pixel each way, a
    // regular sample of at most about `max_compared` of its pixels: the fractions are what
    // score, and a large part's 70,000 pixels cost 2 ms a hypothesis.
    let rendered = zbuf.iter().filter(|z| z.is_finite()).count();
    let stride = ((rendered as f64 / max_compared.max(1) as f64).sqrt().ceil() as usize).max(1);
    let (mut matched, mut front, mut none, mut hidden) = (0usize, 0usize, 0usize, 0usize);
    for (i, &zm) in zbuf.iter().enumerate() {
        if !zm.is_finite() {
            continue;
        }
        let (u, v) = (u0 + i % ww, v0 + i / ww);
        if stride > 1 && ((u - u0) % stride != 0 || (v - v0) % stride != 0) {
            continue;
        }
        let (mut hit, mut nearer) = (false, false);
        for y in v.saturating_sub(1)..(v + 2).min(h) {
            for x in u.saturating_sub(1)..(u + 2).min(w) {
                let o = obs[y * w + x];
                if is_finite(&o) {
                    hit |= (o.z - zm).abs() <= tol;
                    nearer |= o.z < zm - tol;
                }
            }
        }
        let o = obs[v * w + u];
        if hit {
            matched += 1;
        } else if nearer {
            hidden += 1;
        } else if !is_finite(&o) {
            none += 1;
        } else if o.z > zm + tol {
            front += 1;
        }
    }
    let visible = matched + front + none;
    let mut explained = 0usize;
    let mut counted = 0usize;
    // At most about 4000 of the crop's points: the fraction, not the count, is the score.
    for c in crop.iter().step_by(crop.len().div_ceil(4000).max(1)) {
        if let Some(ok) = r.explains(camera, c, tol) {
            counted += 1;
            explained += usize::from(ok);
        }
    }
    let frac = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    let (explained, in_front, unseen) = (
        frac(explained, counted),
        frac(front, visible),
        frac(none, visible),
    );
    Visibility {
        score: (explained * (1.0 - in_front - 0.25 * unseen)).clamp(0.0, 1.0),
        explained,
        in_front,
        unseen,
        visible_pixels: visible * stride * stride,
        occluded: frac(hidden, visible + hidden),
        out_of_view,
        set_aside: 0.0,
    }
}

/// Which of `crop`'s points the posed model explains, as [`visibility_score`] counts them (the
/// rendered depth on the point's pixel or a neighbour within `tol`), one flag a point (false
/// for a point outside the image or not finite). The pick splits a crop two parts share with
/// it: what one pose explains is set aside before the rest is registered.
pub fn explained_points(
    camera: &CameraIntrinsics,
    (width, height): (usize, usize),
    model: &PointCloud,
    model_to_camera: &Isometry3<f64>,
    crop: &[Point],
    spacing: f32,
    tol: f32,
) -> Vec<bool> {
    match RenderedDepth::of(camera, model, model_to_camera, spacing, (width, height)) {
        Ok(r) => crop
            .iter()
            .map(|c| is_finite(c) && r.explains(camera, c, tol) == Some(true))
            .collect(),
        Err(_) => vec![false; crop.len()],
    }
}

/// A posed model's depth rendered by a point z-buffer over its pixel window
/// (`u0..=u1`, `v0..=v1`; infinity where it does not render).
struct RenderedDepth {
    zbuf: Vec<f32>,
    u0: usize,
    v0: usize,
    u1: usize,
    v1: usize,
    ww: usize,
    /// The fraction of the camera-facing points outside the image.
    out_of_view: f64,
    /// The image's size.
    size: (usize, usize),
}

impl RenderedDepth {
    /// Projects the camera-facing points, each a square splat of half the model's point
    /// spacing there (at most 9 x 9 pixels: bleeding past the silhouette stays within the
    /// 3 x 3 the observed depth is compared over); the window is their pixel bounds. `Err`
    /// holds the out-of-view fraction when no point lands in the image.
    fn of(
        camera: &CameraIntrinsics,
        model: &PointCloud,
        model_to_camera: &Isometry3<f64>,
        spacing: f32,
        (w, h): (usize, usize),
    ) -> std::result::Result<RenderedDepth, f64> {
        let pose = model_to_camera.cast::<f32>();
        let normals = model.normals.as_deref();
        let focal = camera.fx.max(camera.fy) as f32;
        let mut hits: Vec<(usize, usize, f32, usize)> = Vec::with_capacity(model.len() / 2);
        let mut facing = 0usize;
        for (k, p) in model.points.iter().enumerate() {
            let q = pose * p;
            if let Some(n) = normals.and_then(|n| n.get(k))
                && (pose.rotation * n).dot(&q.coords) >= 0.0
            {
                continue;
            }
            facing += 1;
            if let Some((u, v)) = camera.pixel(&q, w, h) {
                let k = (0.5 * spacing.max(0.0) * focal / q.z)
                    .round()
                    .clamp(0.0, 4.0) as usize;
                hits.push((u, v, q.z, k));
            }
        }
        if hits.is_empty() {
            return Err(if facing > 0 { 1.0 } else { 0.0 });
        }
        let out_of_view = (facing - hits.len()) as f64 / facing as f64;
        let (mut u0, mut v0, mut u1, mut v1) = (usize::MAX, usize::MAX, 0, 0);
        for &(u, v, _, k) in &hits {
            u0 = u0.min(u.saturating_sub(k));
            v0 = v0.min(v.saturating_sub(k));
            u1 = u1.max((u + k).min(w - 1));
            v1 = v1.max((v + k).min(h - 1));
        }
        let ww = u1 - u0 + 1;
        let mut zbuf = vec![f32::INFINITY; ww * (v1 - v0 + 1)];
        for &(u, v, z, k) in &hits {
            for y in v.saturating_sub(k)..=(v + k).min(h - 1) {
                for x in u.saturating_sub(k)..=(u + k).min(w - 1) {
                    let c = &mut zbuf[(y - v0) * ww + (x - u0)];
                    *c = c.min(z);
                }
            }
        }
        Ok(RenderedDepth {
            zbuf,
            u0,
            v0,
            u1,
            v1,
            ww,
            out_of_view,
            size: (w, h),
        })
    }

    /// The rendered depth at pixel (u, v); infinity off the model.
    fn at(&self, u: isize, v: isize) -> f32 {
        if u < self.u0 as isize
            || v < self.v0 as isize
            || u > self.u1 as isize
            || v > self.v1 as isize
        {
            return f32::INFINITY;
        }
        self.zbuf[(v as usize - self.v0) * self.ww + (u as usize - self.u0)]
    }

    /// Whether the rendered depth on point `c`'s pixel or a neighbour matches it within
    /// `tol`; `None` when `c` is outside the image.
    fn explains(&self, camera: &CameraIntrinsics, c: &Point, tol: f32) -> Option<bool> {
        let (u, v) = camera.pixel(c, self.size.0, self.size.1)?;
        let (u, v) = (u as isize, v as isize);
        Some((-1..=1).any(|dv| (-1..=1).any(|du| (self.at(u + du, v + dv) - c.z).abs() <= tol)))
    }
}

/// Half turns about the principal axes of a crop, through its centroid, largest first: left-
/// multiplied onto a pose, the first two turn the posed model over within the crop's plane (a
/// flange or a lid upside down), the third turns it end for end about the crop's normal (a
/// tube seen from the side, its flange at the other end). Empty for fewer than 3 finite points.
pub fn half_turns(crop: &PointCloud) -> Vec<Isometry3<f64>> {
    let Some(b) = PrincipalBox::of(&crop.points) else {
        return vec![];
    };
    let c = b.centroid;
    (0..3)
        .filter_map(|i| {
            let axis = Unit::try_new(b.axes.column(i).into_owned(), 1e-9)?;
            let rot = UnitQuaternion::from_axis_angle(&axis, std::f64::consts::PI);
            // Rotate about the axis through c: x -> R (x - c) + c.
            Some(Isometry3::from_parts(Translation3::from(c - rot * c), rot))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use nalgebra::Vector3;

    const CAM: CameraIntrinsics = CameraIntrinsics {
        fx: 100.0,
        fy: 100.0,
        cx: 20.0,
        cy: 15.0,
        width: 40,
        height: 30,
    };

    /// A 40 x 30 organized cloud of a plane at depth `z` (NaN where `hole` says).
    fn wall(z: f32, hole: impl Fn(usize, usize) -> bool) -> OrganizedCloud {
        let pts = (0..40 * 30)
            .map(|i| {
                let (u, v) = (i % 40, i / 40);
                if hole(u, v) {
                    Point::new(f32::NAN, f32::NAN, f32::NAN)
                } else {
                    let x = (u as f32 + 0.5 - 20.0) * z / 100.0;
                    let y = (v as f32 + 0.5 - 15.0) * z / 100.0;
                    Point::new(x, y, z)
                }
            })
            .collect();
        OrganizedCloud::new(40, 30, PointCloud::from_points(pts)).unwrap() // ok: the sizes agree
    }

    /// A 2 cm square of points in the model's z = 0 plane.
    fn square() -> Vec<Point> {
        (0..400)
            .map(|i| Point::new((i % 20) as f32 * 0.001, (i / 20) as f32 * 0.001, 0.0))
            .collect()
    }

    #[test]
    fn a_model_in_front_of_the_seen_surface_violates_free_space_and_one_on_it_does_not() {
        let scene = wall(1.0, |_, _| false);
        let on = Isometry3::translation(0.0, 0.0, 1.0);
        assert_eq!(
            free_space_violation(&scene, &CAM, &square(), &on, 0.003),
            0.0
        );
        let before = Isometry3::translation(0.0, 0.0, 0.9);
        assert_eq!(
            free_space_violation(&scene, &CAM, &square(), &before, 0.003),
            1.0
        );
        // Behind the surface is hidden, not free: no violation.
        let behind = Isometry3::translation(0.0, 0.0, 1.1);
        assert_eq!(
            free_space_violation(&scene, &CAM, &square(), &behind, 0.003),
            0.0
        );
    }

    #[test]
    fn pixels_without_a_reading_and_points_outside_the_image_are_not_counted() {
        let none = wall(1.0, |_, _| true);
        let before = Isometry3::translation(0.0, 0.0, 0.9);
        assert_eq!(
            free_space_violation(&none, &CAM, &square(), &before, 0.003),
            0.0
        );
        let scene = wall(1.0, |_, _| false);
        let far_left = Isometry3::translation(-5.0, 0.0, 0.9);
        assert_eq!(
            free_space_violation(&scene, &CAM, &square(), &far_left, 0.003),
            0.0
        );
        let behind_camera = Isometry3::translation(0.0, 0.0, -0.5);
        assert_eq!(
            free_space_violation(&scene, &CAM, &square(), &behind_camera, 0.003),
            0.0
        );
    }

    #[test]
    fn a_part_filling_the_image_is_scored_on_a_grid_of_its_pixels_as_on_all_of_them() {
        // A 400 x 300 camera over a plane at 1 m; the model a 1.2 x 0.9 m sheet of points 3 mm
        // apart (fills ~97,000 pixels), tilted so that one side stands in front of the plane
        // and the other behind it, with a hole in the readings and a strip of the plane pushed
        // back, so that every fraction is neither 0 nor 1.
        let cam = CameraIntrinsics {
            fx: 300.0,
            fy: 300.0,
            cx: 200.0,
            cy: 150.0,
            width: 400,
            height: 300,
        };
        let pts = (0..400 * 300)
            .map(|i| {
                let (u, v) = (i % 400, i / 400);
                if (100..160).contains(&u) && (50..120).contains(&v) {
                    return Point::new(f32::NAN, f32::NAN, f32::NAN);
                }
                let z = if u > 300 { 1.05 } else { 1.0 };
                Point::new(
                    (u as f32 + 0.5 - 200.0) * z / 300.0,
                    (v as f32 + 0.5 - 150.0) * z / 300.0,
                    z,
                )
            })
            .collect();
        let scene = OrganizedCloud::new(400, 300, PointCloud::from_points(pts)).unwrap(); // ok: 400 x 300 points
        let (nx, ny) = (400, 300);
        let mut model = PointCloud::from_points(
            (0..nx * ny)
                .map(|i| {
                    Point::new(
                        (i % nx) as f32 * 0.003 - 0.6,
                        (i / nx) as f32 * 0.003 - 0.45,
                        0.0,
                    )
                })
                .collect(),
        );
        model.normals = Some(vec![Vector3::new(0.0, 0.0, -1.0); nx * ny]);
        let pose = Isometry3::from_parts(
            nalgebra::Translation3::new(0.0, 0.0, 1.0),
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.008, 0.0),
        );
        let crop: Vec<Point> = scene
            .cloud()
            .points
            .iter()
            .filter(|p| p.z.is_finite())
            .copied()
            .collect();
        let all = score_compared(
            &scene,
            &cam,
            &model,
            &pose,
            &crop,
            (0.001, 0.003),
            usize::MAX,
        );
        let grid = visibility_score(&scene, &cam, &model, &pose, &crop, 0.001, 0.003);
        assert!(all.visible_pixels > 4 * MAX_COMPARED, "{all:?}");
        for (a, g, what) in [
            (all.score, grid.score, "score"),
            (all.explained, grid.explained, "explained"),
            (all.in_front, grid.in_front, "in front"),
            (all.unseen, grid.unseen, "unseen"),
        ] {
            assert!(
                a > 0.02 && a < 0.98,
                "{what} {a}: the case must not be trivial"
            );
            assert!((a - g).abs() < 0.01, "{what}: all pixels {a}, a grid {g}");
        }
        let ratio = grid.visible_pixels as f64 / all.visible_pixels as f64;
        assert!(
            (ratio - 1.0).abs() < 0.05,
            "visible pixels {} against {}",
            grid.visible_pixels,
            all.visible_pixels
        );
    }

    /// The square as a model cloud, normals towards -z (facing a camera on the -z side).
    fn square_model() -> PointCloud {
        let mut c = PointCloud::from_points(square());
        c.normals = Some(vec![Vector3::new(0.0, 0.0, -1.0); 400]);
        c
    }

    /// The wall's points that lie within the square's footprint at depth `z`.
    fn crop_of(scene: &OrganizedCloud, z: f32) -> Vec<Point> {
        scene
            .cloud()
            .points
            .iter()
            .filter(|p| {
                is_finite(p) && p.x >= 0.0 && p.x <= 0.019 * z && p.y >= 0.0 && p.y <= 0.019 * z
            })
            .copied()
            .collect()
    }

    #[test]
    fn a_model_on_the_seen_surface_explains_it_and_one_in_front_scores_nothing() {
        let scene = wall(1.0, |_, _| false);
        let crop = crop_of(&scene, 1.0);
        assert!(crop.len() >= 4);
        let m = square_model();
        let on = visibility_score(
            &scene,
            &CAM,
            &m,
            &Isometry3::translation(0.0, 0.0, 1.0),
            &crop,
            0.001,
            0.003,
        );
        assert!(
            on.explained > 0.99 && on.in_front == 0.0 && on.unseen == 0.0,
            "{on:?}"
        );
        assert!(on.score > 0.99 && on.visible_pixels > 0 && on.occluded == 0.0);
        let before = visibility_score(
            &scene,
            &CAM,
            &m,
            &Isometry3::translation(0.0, 0.0, 0.9),
            &crop,
            0.001,
            0.003,
        );
        assert_eq!(
            (before.explained, before.in_front, before.score),
            (0.0, 1.0, 0.0),
            "{before:?}"
        );
        // Behind the wall: hidden, so nothing is explained and nothing contradicts.
        let behind = visibility_score(
            &scene,
            &CAM,
            &m,
            &Isometry3::translation(0.0, 0.0, 1.1),
            &crop,
            0.001,
            0.003,
        );
        assert_eq!(
            (
                behind.explained,
                behind.in_front,
                behind.visible_pixels,
                behind.occluded
            ),
            (0.0, 0.0, 0, 1.0)
        );
    }

    /// `explained_points` flags exactly the crop points the score counts as explained: all of
    /// the square's own crop on it, none off it; the wall's other points never; the crop's
    /// points in front of the model neither.
    #[test]
    fn explained_points_flag_what_the_score_counts_as_explained() {
        let scene = wall(1.0, |_, _| false);
        let crop = crop_of(&scene, 1.0);
        let all: Vec<Point> = scene.cloud().points.clone();
        let m = square_model();
        let on = Isometry3::translation(0.0, 0.0, 1.0);
        let flags = explained_points(&CAM, (40, 30), &m, &on, &crop, 0.001, 0.003);
        assert!(flags.iter().all(|&f| f), "{flags:?}");
        let score = visibility_score(&scene, &CAM, &m, &on, &all, 0.001, 0.003);
        let flags = explained_points(&CAM, (40, 30), &m, &on, &all, 0.001, 0.003);
        let share = flags.iter().filter(|&&f| f).count() as f64 / all.len() as f64;
        assert!(
            (share - score.explained).abs() < 1e-9 && share > 0.0 && share < 0.2,
            "{share} against {score:?}"
        );
        let before = Isometry3::translation(0.0, 0.0, 0.9);
        let flags = explained_points(&CAM, (40, 30), &m, &before, &crop, 0.001, 0.003);
        assert!(flags.iter().all(|&f| !f));
        let mut bad = crop.clone();
        bad.push(Point::new(f32::NAN, 0.0, 1.0));
        let flags = explained_points(&CAM, (40, 30), &m, &on, &bad, 0.001, 0.003);
        assert_eq!((flags.len(), flags.last()), (bad.len(), Some(&false)));
    }

    /// `out_of_view`: none of a model in the image, half of one across its right edge, all of
    /// one beside it (which then renders and scores nothing).
    #[test]
    fn a_model_across_the_images_edge_reports_the_share_the_camera_cannot_see() {
        let scene = wall(1.0, |_, _| false);
        let crop = crop_of(&scene, 1.0);
        let m = square_model();
        let at = |x: f64| {
            visibility_score(
                &scene,
                &CAM,
                &m,
                &Isometry3::translation(x, 0.0, 1.0),
                &crop,
                0.001,
                0.003,
            )
        };
        assert_eq!(at(0.0).out_of_view, 0.0);
        // Columns at x + 0..0.019 m land on pixel 100 x + 20; the image ends at pixel 40.
        let half = at(0.2 - 0.0095);
        assert!((half.out_of_view - 0.5).abs() <= 0.05, "{half:?}");
        assert!(half.visible_pixels > 0);
        let beside = at(1.0);
        assert_eq!(
            (beside.out_of_view, beside.score, beside.visible_pixels),
            (1.0, 0.0, 0)
        );
    }

    #[test]
    fn a_model_facing_away_renders_nothing_and_holes_count_as_unseen() {
        let scene = wall(1.0, |u, _| (19..22).contains(&u));
        let crop = crop_of(&scene, 1.0);
        let mut m = square_model();
        let on = Isometry3::translation(0.0, 0.0, 1.0);
        let v = visibility_score(&scene, &CAM, &m, &on, &crop, 0.001, 0.003);
        assert!(
            v.unseen > 0.0 && v.unseen < 1.0 && v.in_front == 0.0,
            "{v:?}"
        );
        assert!(v.score < 1.0);
        m.normals = Some(vec![Vector3::new(0.0, 0.0, 1.0); 400]);
        assert_eq!(
            visibility_score(&scene, &CAM, &m, &on, &crop, 0.001, 0.003),
            Visibility::default()
        );
    }

    #[test]
    fn half_turns_keep_the_centroid_and_flip_the_plane_normal() {
        // A 4 x 2 cm plate in z = 0.5, longest along x.
        let pts: Vec<Point> = (0..800)
            .map(|i| Point::new((i % 40) as f32 * 0.001, (i / 40) as f32 * 0.001, 0.5))
            .collect();
        let crop = PointCloud::from_points(pts.clone());
        let turns = half_turns(&crop);
        assert_eq!(turns.len(), 3);
        let c = pts
            .iter()
            .map(|p| p.coords.cast::<f64>())
            .sum::<Vector3<f64>>()
            / 800.0;
        for t in &turns {
            let moved = t * nalgebra::Point3::from(c);
            assert!((moved.coords - c).norm() < 1e-9);
            assert!((t.rotation.angle() - std::f64::consts::PI).abs() < 1e-9);
        }
        // The third turns the plate end for end within its plane: its normal stays.
        assert!(((turns[2].rotation * Vector3::z()).z - 1.0).abs() < 1e-9);
        for t in &turns[..2] {
            // The plate's normal (z) is reversed; the turn is a half turn.
            let n = t.rotation * Vector3::z();
            assert!((n.z + 1.0).abs() < 1e-9, "{n}");
            assert!((t.rotation.angle() - std::f64::consts::PI).abs() < 1e-9);
        }
        // The first turn is about the longest axis (x): x stays, y flips.
        let x = turns[0].rotation * Vector3::x();
        assert!((x.x.abs() - 1.0).abs() < 1e-9, "{x}");
        assert!(half_turns(&PointCloud::from_points(pts[..2].to_vec())).is_empty());
    }
}
