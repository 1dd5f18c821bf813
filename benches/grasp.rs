//! Criterion benchmarks of the grasp stage: 1,000 candidates (one taught pinch expanded by a
//! continuous symmetry every 0.36°) of a box in the example cell, against a 300 k-point scene
//! (the bin floor, 40 neighbouring boxes and the target). The scene index is built once per
//! frame (`index_300k`); `plan_1000` is the per-object work.
//! Run: `cargo bench -p binpick-benches --bench grasp`.
#![allow(clippy::unwrap_used, missing_docs)]

use binpick_cloud::Point;
use binpick_cloud::io::TriMesh;
use binpick_cloud::sample::{MeshSampling, sample_mesh};
use binpick_grasp::{Cell, Planner};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

const FIX: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/");

fn boxes(cell: &Cell, at: &Isometry3<f64>, n: usize, seed: u64) -> Vec<Point> {
    let s = sample_mesh(
        &TriMesh::cuboid(0.04, 0.025, 0.015),
        &MeshSampling {
            points: n,
            seed,
            ..Default::default()
        },
    )
    .unwrap();
    let _ = cell;
    s.points
        .iter()
        .map(|p| (at * p.cast::<f64>()).cast::<f32>())
        .collect()
}

fn grasp(c: &mut Criterion) {
    let text = std::fs::read_to_string(format!("{FIX}cells/example.toml")).unwrap();
    let text = text.replacen(
        "symmetry = { axis = [0.0, 0.0, 1.0], order = 2 }",
        "symmetry = { axis = [0.0, 0.0, 1.0], continuous = true, step_deg = 0.36 }",
        1,
    );
    let cell = Cell::from_toml(&text, "bench.toml").unwrap();
    assert_eq!(cell.grasps["box"].len(), 1001);
    let at = |x: f64, y: f64, yaw: f64| {
        cell.bin_pose
            * Isometry3::from_parts(
                Translation3::new(x, y, 0.015),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
            )
    };
    let pose = at(0.0, 0.0, 0.4);
    let mut pts = boxes(&cell, &pose, 8000, 1);
    let mut mask = vec![true; pts.len()];
    // 40 neighbours on a jittered grid around it, and the floor, to 300 k points.
    let mut k = 0u64;
    for i in -4..4 {
        for j in -2..3 {
            if (i, j) == (0, 0) {
                continue;
            }
            let o = boxes(
                &cell,
                &at(i as f64 * 0.09 + 0.045, j as f64 * 0.1, k as f64),
                5000,
                10 + k,
            );
            mask.extend(std::iter::repeat_n(false, o.len()));
            pts.extend(o);
            k += 1;
        }
    }
    let (lx, ly) = (0.4, 0.3);
    let floor_n = 300_000 - pts.len();
    let side = (floor_n as f64).sqrt().ceil() as usize;
    for a in 0..side {
        for b in 0..side {
            if pts.len() >= 300_000 {
                break;
            }
            let p = Point3::new(
                -lx / 2.0 + lx * a as f64 / side as f64,
                -ly / 2.0 + ly * b as f64 / side as f64,
                0.0,
            );
            pts.push((cell.bin_pose * p).cast::<f32>());
            mask.push(false);
        }
    }
    let planner = Planner::new(&cell, &pts, &mask).unwrap();
    let r = planner.plan("box", &pose).unwrap();
    eprintln!(
        "{} points, {} candidates, {} feasible",
        pts.len(),
        r.len(),
        r.iter().filter(|x| x.feasible).count()
    );
    let mut g = c.benchmark_group("grasp");
    g.sample_size(20);
    g.bench_function("index_300k", |b| {
        b.iter(|| Planner::new(&cell, &pts, &mask).unwrap())
    });
    g.bench_function("plan_1000_candidates_300k", |b| {
        b.iter(|| planner.plan("box", &pose).unwrap())
    });
    // The pipeline's target mask: which of the 300 k scene points lie within 3 mm of the
    // posed model's 20 000 points.
    let model = boxes(&cell, &pose, 20_000, 99);
    g.bench_function("target_mask_300k", |b| {
        b.iter(|| binpick_grasp::target_mask(&pts, &model, 0.003).unwrap())
    });
    g.finish();
}

criterion_group!(benches, grasp);
criterion_main!(benches);
