//! Criterion benchmarks of the pose stage. So far: FPFH (PCL definition) on a voxelized
//! 100 k-point synthetic scene, radius 5 x voxel. Run: `cargo bench -p binpick-benches --bench pose`.
#![allow(clippy::unwrap_used, missing_docs)]

use binpick_benches::bin_scene;
use binpick_cloud::filter::{VoxelGrid, voxel_grid};
use binpick_cloud::normals::{Neighbourhood, NormalEstimation, estimate_normals};
use binpick_pose::features::{FpfhParams, compute_fpfh};
use criterion::{Criterion, criterion_group, criterion_main};

fn fpfh(c: &mut Criterion) {
    let (scene, _) = bin_scene(640, 480, 3).to_unorganized();
    let v = 0.004;
    let ds = voxel_grid(
        &scene,
        &VoxelGrid {
            leaf: v,
            min_points: 1,
        },
    )
    .unwrap();
    let ds = estimate_normals(
        &ds,
        &NormalEstimation {
            neighbourhood: Neighbourhood::Radius(2.0 * v),
            ..Default::default()
        },
    )
    .unwrap();
    let mut g = c.benchmark_group("pose");
    g.sample_size(10);
    g.bench_function(format!("fpfh_r5v_{}pts", ds.len()), |b| {
        b.iter(|| compute_fpfh(&ds, &FpfhParams { radius: 5.0 * v }).unwrap())
    });
    g.finish();
}

criterion_group!(benches, fpfh);
criterion_main!(benches);
