//! Mesh sampling: samples lie on the surface, follow area, carry face normals; Poisson-disk
//! samples are better spread than uniform ones.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use binpick_cloud::io::TriMesh;
use binpick_cloud::sample::{sample_poisson_disk, sample_uniform};
use binpick_cloud::{KdTree, Point};

/// Two triangles: a unit square in z = 0 (area 1) and a 1 x 3 rectangle in x = 5 (area 3).
fn two_rects() -> TriMesh {
    TriMesh {
        vertices: vec![
            Point::new(0.0, 0.0, 0.0),
            Point::new(1.0, 0.0, 0.0),
            Point::new(1.0, 1.0, 0.0),
            Point::new(0.0, 1.0, 0.0),
            Point::new(5.0, 0.0, 0.0),
            Point::new(5.0, 1.0, 0.0),
            Point::new(5.0, 1.0, 3.0),
            Point::new(5.0, 0.0, 3.0),
        ],
        faces: vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7], [0, 0, 1]], // last face degenerate
    }
}

#[test]
fn uniform_samples_follow_area_and_lie_on_faces_with_their_normals() {
    let c = sample_uniform(&two_rects(), 40_000, 3).unwrap();
    let n = c.normals.as_ref().unwrap();
    let mut on_big = 0;
    for (p, nv) in c.points.iter().zip(n) {
        if (p.x - 5.0).abs() < 1e-6 {
            on_big += 1;
            assert!((nv.x.abs() - 1.0).abs() < 1e-6);
            assert!(p.y >= -1e-6 && p.y <= 1.0 + 1e-6 && p.z >= -1e-6 && p.z <= 3.0 + 1e-6);
        } else {
            assert!(
                p.z.abs() < 1e-6 && (nv.z - 1.0).abs() < 1e-6,
                "{p:?} {nv:?}"
            );
            assert!(p.x >= -1e-6 && p.x <= 1.0 + 1e-6 && p.y >= -1e-6 && p.y <= 1.0 + 1e-6);
        }
    }
    let frac = on_big as f64 / 40_000.0;
    assert!((frac - 0.75).abs() < 0.015, "area fraction {frac}");
}

fn min_nn_distance(pts: &[Point]) -> (f32, f32) {
    let t = KdTree::build(pts).unwrap();
    let d: Vec<f32> = pts
        .iter()
        .map(|p| t.nearest_k(p, 2)[1].dist2.sqrt())
        .collect();
    let min = d.iter().cloned().fold(f32::INFINITY, f32::min);
    let mean = d.iter().sum::<f32>() / d.len() as f32;
    (min, mean)
}

#[test]
fn poisson_disk_is_better_spread_than_uniform() {
    let m = two_rects();
    let u = sample_uniform(&m, 2000, 5).unwrap();
    let p = sample_poisson_disk(&m, 2000, 5, 5).unwrap();
    assert_eq!(p.len(), 2000);
    let (umin, umean) = min_nn_distance(&u.points);
    let (pmin, pmean) = min_nn_distance(&p.points);
    eprintln!("uniform min {umin} mean {umean}; poisson min {pmin} mean {pmean}");
    assert!(
        pmin > 5.0 * umin,
        "poisson min spacing {pmin} vs uniform {umin}"
    );
    assert!(pmean > umean);
    assert!(p.normals.is_some());
}
