//! seg2d's AoLP-aware augmentation against physics: rotating (or mirroring) the rendered
//! polarization images must give what rendering the rotated (mirrored) scene gives, AoLP
//! included (issue 6: "rotation and flip of a rendered polarization frame agree with rendering
//! the rotated scene").
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;

use binpick_image::augment::{Transform, transform_channels, transform_mask};
use binpick_image::image::Image;
use binpick_image::polar::{Channels, products};
use binpick_synth::model::Model;
use binpick_synth::physics::aolp_distance;
use binpick_synth::render::{RenderOptions, Rendered, render};
use binpick_synth::scene::{Camera, Environment, Instance, Material, Role, Scene, Texture};
use nalgebra::{Isometry3, Vector3};

const N: usize = 160;

/// Two shiny balls (diffuse and specular parts, so AoLP flips between azimuth and azimuth + 90°
/// across each), lit from beside the camera, in a uniform environment.
fn scene(centres: &[Vector3<f64>], light: Vector3<f64>) -> Scene {
    let ball = Arc::new(Model::ball("ball", 0.04).unwrap());
    Scene {
        camera: Camera {
            fx: 220.0,
            fy: 220.0,
            cx: N as f64 / 2.0,
            cy: N as f64 / 2.0,
            width: N,
            height: N,
        },
        instances: centres
            .iter()
            .enumerate()
            .map(|(k, c)| Instance {
                model: ball.clone(),
                pose: Isometry3::translation(c.x, c.y, c.z),
                material: Material {
                    env: 0.8,
                    ..Material::plastic(0.5)
                },
                texture: Texture::Plain,
                tint: [1.0; 3],
                role: Role::Object(k as u16 + 1),
            })
            .collect(),
        light,
        light_power: 0.8,
        ambient: 0.2,
        light_color: [1.0; 3],
        env: Environment {
            base: 0.6,
            panel: 0.6,
            period: 1.0,
            offset: [0.0, 0.0],
        },
    }
}

fn channels(r: &Rendered) -> Channels {
    let img = |k: usize| Image::new(r.width, r.height, r.channels[k].clone()).unwrap();
    Channels {
        i0: img(0),
        i45: img(1),
        i90: img(2),
        i135: img(3),
    }
}

fn ids(r: &Rendered) -> Image {
    Image::new(
        r.width,
        r.height,
        r.ids.iter().map(|&v| f32::from(v.min(1))).collect(),
    )
    .unwrap()
}

/// Compares the transformed render with the render of the transformed scene on pixels well
/// inside both balls: returns (mask IoU, median AoLP error, 95th percentile, median DoLP error).
fn compare(a: &Rendered, t: &Transform, b: &Rendered) -> (f64, f64, f64, f64) {
    let moved = products(&transform_channels(&channels(a), t)).unwrap();
    let want = products(&channels(b)).unwrap();
    let ma = transform_mask(&ids(a), t);
    let mb = ids(b);
    let (mut inter, mut uni) = (0usize, 0usize);
    for (x, y) in ma.data.iter().zip(&mb.data) {
        inter += usize::from(*x > 0.5 && *y > 0.5);
        uni += usize::from(*x > 0.5 || *y > 0.5);
    }
    // Interior: both masks on over a 5x5 neighbourhood.
    let inside = |m: &Image, x: usize, y: usize| {
        (x.saturating_sub(2)..(x + 3).min(N))
            .all(|i| (y.saturating_sub(2)..(y + 3).min(N)).all(|j| m.data[j * N + i] > 0.5))
    };
    let (mut da, mut dd) = (Vec::new(), Vec::new());
    for y in 0..N {
        for x in 0..N {
            let i = y * N + x;
            if inside(&ma, x, y) && inside(&mb, x, y) && want.dolp.data[i] > 0.02 {
                da.push(aolp_distance(
                    moved.aolp.data[i] as f64,
                    want.aolp.data[i] as f64,
                ));
                dd.push((moved.dolp.data[i] - want.dolp.data[i]).abs() as f64);
            }
        }
    }
    assert!(da.len() > 500, "too few interior pixels ({})", da.len());
    da.sort_by(f64::total_cmp);
    dd.sort_by(f64::total_cmp);
    let q = |v: &[f64], f: f64| v[((v.len() - 1) as f64 * f) as usize];
    (
        inter as f64 / uni.max(1) as f64,
        q(&da, 0.5),
        q(&da, 0.95),
        q(&dd, 0.5),
    )
}

#[test]
fn rotating_the_images_equals_rendering_the_rotated_scene() {
    let centres = [
        Vector3::new(0.03, -0.02, 0.5),
        Vector3::new(-0.05, 0.04, 0.55),
    ];
    let light = Vector3::new(0.08, -0.03, 0.0);
    let opts = RenderOptions {
        image_noise: false,
        scanner_noise: false,
        ..RenderOptions::default()
    };
    let a = render(&scene(&centres, light), &opts);
    for deg in [30.0f64, -50.0] {
        // Content counterclockwise on screen by t = the scene turned by -t about the optical
        // axis (camera frame: x right, y down).
        let rz = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), -deg.to_radians());
        let moved: Vec<Vector3<f64>> = centres.iter().map(|c| rz * c).collect();
        let b = render(&scene(&moved, rz * light), &opts);
        let (iou, med, p95, dd) = compare(&a, &Transform::Rotate { degrees: deg }, &b);
        assert!(iou > 0.97, "{deg}°: masks IoU {iou}");
        assert!(
            med < 0.02 && p95 < 0.15,
            "{deg}°: AoLP error median {med}, p95 {p95} rad"
        );
        assert!(dd < 0.01, "{deg}°: DoLP error median {dd}");
        // Without the AoLP correction the angles would be off by t.
        assert!(med < deg.to_radians().abs() / 4.0);
    }
}

#[test]
fn flipping_the_images_equals_rendering_the_mirrored_scene() {
    let centres = [
        Vector3::new(0.03, -0.02, 0.5),
        Vector3::new(-0.05, 0.04, 0.55),
    ];
    let light = Vector3::new(0.08, -0.03, 0.0);
    let opts = RenderOptions {
        image_noise: false,
        scanner_noise: false,
        ..RenderOptions::default()
    };
    let a = render(&scene(&centres, light), &opts);
    // Balls are mirror-symmetric: mirroring the scene across the camera's y-z plane moves
    // their centres and the light to -x.
    let mirror = |v: &Vector3<f64>| Vector3::new(-v.x, v.y, v.z);
    let b = render(&scene(&centres.map(|c| mirror(&c)), mirror(&light)), &opts);
    let (iou, med, p95, dd) = compare(&a, &Transform::FlipHorizontal, &b);
    assert!(iou > 0.97, "masks IoU {iou}");
    assert!(
        med < 0.02 && p95 < 0.15,
        "AoLP error median {med}, p95 {p95} rad"
    );
    assert!(dd < 0.01, "DoLP error median {dd}");
}
