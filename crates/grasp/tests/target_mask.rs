//! `target_mask` against brute force: the cell pre-check never drops a point within the
//! distance, whatever the target's shape, size or the distance.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use binpick_cloud::Point;
use binpick_grasp::target_mask;
use proptest::prelude::*;

fn brute(scene: &[Point], target: &[Point], d: f64) -> Vec<bool> {
    let d2 = (d * d) as f32;
    scene
        .iter()
        .map(|p| {
            p.iter().all(|v| v.is_finite()) && target.iter().any(|t| (p - t).norm_squared() <= d2)
        })
        .collect()
}

fn pt() -> impl Strategy<Value = Point> {
    (-0.05f32..0.05, -0.05f32..0.05, 0.5f32..0.6).prop_map(|(x, y, z)| Point::new(x, y, z))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn target_mask_equals_brute_force(
        target in proptest::collection::vec(pt(), 1..60),
        scene in proptest::collection::vec(pt(), 0..300),
        d in prop_oneof![Just(0.0), 0.0005f64..0.02, Just(0.2)],
    ) {
        // Scene points right at the distance from a target point, along each axis.
        let mut scene = scene;
        for t in target.iter().take(5) {
            for a in 0..3 {
                let mut q = *t;
                q[a] += d as f32;
                scene.push(q);
            }
        }
        scene.push(Point::new(f32::NAN, 0.0, 0.5));
        prop_assert_eq!(target_mask(&scene, &target, d).unwrap(), brute(&scene, &target, d));
    }
}

/// A thin plate's box is mostly empty: points of a neighbour inside it are rejected, points on
/// it kept.
#[test]
fn a_neighbour_inside_a_flat_targets_box_is_not_the_target() {
    let plate: Vec<Point> = (0..2500)
        .map(|i| Point::new((i % 50) as f32 * 0.002, (i / 50) as f32 * 0.002, 0.5))
        .collect();
    // A diagonal sheet through the plate's box, 2-8 mm off the plate except where it crosses.
    let other: Vec<Point> = (0..2500)
        .map(|i| {
            let (u, v) = ((i % 50) as f32 * 0.002, (i / 50) as f32 * 0.002);
            Point::new(u, v, 0.5 + 0.01 * u / 0.1 - 0.002)
        })
        .collect();
    let scene: Vec<Point> = plate.iter().chain(&other).copied().collect();
    let m = target_mask(&scene, &plate, 0.003).unwrap();
    assert_eq!(m, brute(&scene, &plate, 0.003));
    assert!(m[..2500].iter().all(|&b| b));
    assert!(m[2500..].iter().filter(|&&b| b).count() < 2500);
}
