//! AoLP-aware augmentation against an analytic scene: a smooth field of s0, DoLP and AoLP,
//! rendered through ideal polarizers, transformed, compared with rendering the transformed field.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use binpick_image::augment::{
    Transform, transform_aolp, transform_channels, transform_image, transform_mask,
};
use binpick_image::image::Image;
use binpick_image::polar::{Channels, products};
use std::f64::consts::PI;

const W: usize = 96;
const H: usize = 80;

/// The scene at image point (x, y): (s0, DoLP, AoLP).
fn field(x: f64, y: f64) -> (f64, f64, f64) {
    let (u, v) = (x / W as f64, y / H as f64);
    (
        100.0 + 30.0 * (3.0 * u).sin(),
        0.3 + 0.4 * v,
        (0.8 * u + 0.5 * v + 0.2).rem_euclid(PI),
    )
}

/// Channels of a scene given as a function of the pixel centre.
fn render(f: impl Fn(f64, f64) -> Option<(f64, f64, f64)>) -> Channels {
    let plane = |theta: f64| {
        let data = (0..H * W)
            .map(|k| {
                let (x, y) = ((k % W) as f64, (k / W) as f64);
                f(x, y).map_or(0.0, |(s0, p, a)| {
                    (s0 / 2.0 * (1.0 + p * (2.0 * (theta - a)).cos())) as f32
                })
            })
            .collect();
        Image::new(W, H, data).unwrap()
    };
    Channels {
        i0: plane(0.0),
        i45: plane(PI / 4.0),
        i90: plane(PI / 2.0),
        i135: plane(3.0 * PI / 4.0),
    }
}

fn circ(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(PI);
    d.min(PI - d)
}

#[test]
fn rotating_channels_equals_rendering_the_rotated_scene() {
    let (cx, cy) = ((W as f64 - 1.0) / 2.0, (H as f64 - 1.0) / 2.0);
    for deg in [10.0f64, -35.0, 90.0, 137.0] {
        let t = deg.to_radians();
        let moved = transform_channels(
            &render(|x, y| Some(field(x, y))),
            &Transform::Rotate { degrees: deg },
        );
        // The rotated scene: what was at the inverse-rotated point, with its angle turned by -t.
        let want = render(|x, y| {
            let (dx, dy) = (x - cx, y - cy);
            let (sx, sy) = (
                cx + dx * t.cos() - dy * t.sin(),
                cy + dx * t.sin() + dy * t.cos(),
            );
            (sx >= 0.0 && sy >= 0.0 && sx <= W as f64 - 1.0 && sy <= H as f64 - 1.0).then(|| {
                let (s0, p, a) = field(sx, sy);
                (s0, p, (a - t).rem_euclid(PI))
            })
        });
        let (pm, pw) = (products(&moved).unwrap(), products(&want).unwrap());
        let mut worst = (0.0f64, 0.0f64);
        for k in 0..W * H {
            let (x, y) = ((k % W) as f64, (k / W) as f64);
            // Away from the edges of the rotated frame.
            let (dx, dy) = (x - cx, y - cy);
            let (sx, sy) = (
                cx + dx * t.cos() - dy * t.sin(),
                cy + dx * t.sin() + dy * t.cos(),
            );
            if !(sx >= 2.0 && sy >= 2.0 && sx <= W as f64 - 3.0 && sy <= H as f64 - 3.0) {
                continue;
            }
            worst.0 = worst
                .0
                .max(circ(pm.aolp.data[k] as f64, pw.aolp.data[k] as f64));
            worst.1 = worst
                .1
                .max((pm.dolp.data[k] - pw.dolp.data[k]).abs() as f64);
        }
        eprintln!("{deg}°: worst AoLP {:.5} rad, DoLP {:.5}", worst.0, worst.1);
        assert!(worst.0 < 1e-3 && worst.1 < 1e-3, "{deg}: {worst:?}");
        // Moving the channels without turning their angles would be off by the rotation.
        let src = render(|x, y| Some(field(x, y)));
        let t_ = Transform::Rotate { degrees: deg };
        let naive = Channels {
            i0: transform_image(&src.i0, &t_),
            i45: transform_image(&src.i45, &t_),
            i90: transform_image(&src.i90, &t_),
            i135: transform_image(&src.i135, &t_),
        };
        let pn = products(&naive).unwrap();
        let k = (H / 2) * W + W / 2;
        assert!(
            (circ(pn.aolp.data[k] as f64, pw.aolp.data[k] as f64) - circ(t, 0.0)).abs() < 1e-3,
            "{deg}"
        );
        // AoLP transformed directly agrees with the AoLP of the transformed channels.
        let direct = transform_aolp(
            &products(&render(|x, y| Some(field(x, y)))).unwrap().aolp,
            &Transform::Rotate { degrees: deg },
        );
        let mut bad = 0;
        for k in 0..W * H {
            if pw.dolp.data[k] > 0.0 && circ(direct.data[k] as f64, pm.aolp.data[k] as f64) > 0.02 {
                bad += 1;
            }
        }
        assert!(bad < W * H / 50, "{deg}: {bad} pixels disagree");
    }
}

#[test]
fn a_flip_mirrors_pixels_and_maps_aolp_to_pi_minus_aolp_exactly() {
    let ch = render(|x, y| Some(field(x, y)));
    let f = Transform::FlipHorizontal;
    let (p, q) = (
        products(&ch).unwrap(),
        products(&transform_channels(&ch, &f)).unwrap(),
    );
    for y in 0..H {
        for x in 0..W {
            let (a, b) = (
                p.aolp.data[y * W + x] as f64,
                q.aolp.data[y * W + (W - 1 - x)] as f64,
            );
            assert!(circ(b, PI - a) < 1e-5, "({x}, {y}): {b} vs {}", PI - a);
            assert!((p.dolp.data[y * W + x] - q.dolp.data[y * W + (W - 1 - x)]).abs() < 1e-5);
        }
    }
    let twice = transform_channels(&transform_channels(&ch, &f), &f);
    for (a, b) in ch.i45.data.iter().zip(&twice.i45.data) {
        assert!((a - b).abs() < 1e-3);
    }
    assert_eq!(f.aolp(0.25), std::f32::consts::PI - 0.25);
    assert_eq!(f.aolp(0.0), 0.0);
}

#[test]
fn masks_and_boxes_move_with_the_image() {
    // A 20 x 10 block of id 7 at x 30..50, y 20..30.
    let data = (0..W * H)
        .map(|k| {
            let (x, y) = (k % W, k / W);
            if (30..50).contains(&x) && (20..30).contains(&y) {
                7.0
            } else {
                0.0
            }
        })
        .collect();
    let mask = Image::new(W, H, data).unwrap();
    for t in [
        Transform::FlipHorizontal,
        Transform::Rotate { degrees: 90.0 },
        Transform::Rotate { degrees: 30.0 },
    ] {
        let m = transform_mask(&mask, &t);
        assert!(
            m.data.iter().all(|&v| v == 0.0 || v == 7.0),
            "ids are never blended"
        );
        let b = t.bbox([30.0, 20.0, 49.0, 29.0], W, H).unwrap();
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for k in (0..W * H).filter(|&k| m.data[k] == 7.0) {
            let (x, y) = ((k % W) as f64, (k / W) as f64);
            lo = [lo[0].min(x), lo[1].min(y)];
            hi = [hi[0].max(x), hi[1].max(y)];
        }
        // The moved mask lies inside the moved box (to a pixel of rounding).
        assert!(
            lo[0] >= b[0] - 1.0
                && lo[1] >= b[1] - 1.0
                && hi[0] <= b[2] + 1.0
                && hi[1] <= b[3] + 1.0,
            "{t:?}: {lo:?} {hi:?} vs {b:?}"
        );
        let area = m.data.iter().filter(|&&v| v == 7.0).count();
        assert!((area as f64 - 200.0).abs() < 30.0, "{t:?}: area {area}");
    }
    assert_eq!(
        Transform::FlipHorizontal.bbox([30.0, 20.0, 49.0, 29.0], W, H),
        Some([46.0, 20.0, 65.0, 29.0])
    );
    assert!(
        Transform::Rotate { degrees: 0.0 }
            .bbox([-50.0, -50.0, -10.0, -10.0], W, H)
            .is_none()
    );
    // Rotating a plain image by 0 changes nothing; by 360 it comes back.
    let img = transform_image(&mask, &Transform::Rotate { degrees: 0.0 });
    assert_eq!(img, mask);
}
