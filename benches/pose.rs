//! Criterion benchmarks of the pose stage: FPFH on a voxelized 100 k-point synthetic scene
//! (radius 5 x voxel), building a model from the fandisk mesh, correspondences, RANSAC, each ICP
//! metric (scene -> model, from a 5 deg / 1 cm perturbation) and the whole registration of a
//! fandisk view against the prebuilt model and of PCL's bun0 -> bun4; point-pair features (the
//! table, the voting, the registration by them) and ICP against a target prepared once.
//! Run: `cargo bench -p binpick-benches --bench pose`.
#![allow(clippy::unwrap_used, missing_docs)]

use binpick_benches::bin_scene;
use binpick_cloud::filter::{VoxelGrid, voxel_grid};
use binpick_cloud::io::{self, MeshOptions, read_mesh};
use binpick_cloud::normals::{Neighbourhood, NormalEstimation, estimate_normals};
use binpick_cloud::sample::{MeshSampling, sample_mesh};
use binpick_cloud::{Point, PointCloud};
use binpick_pose::features::{FpfhParams, compute_fpfh};
use binpick_pose::register::{
    GlobalMethod, Icp, IcpMethod, IcpTarget, Matching, PpfMatch, PpfModel, PpfParams, Ransac,
    RegisterParams, icp, icp_to, match_features, ransac, register, register_model,
};
use binpick_pose::{Model, ModelParams};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

const FIX: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/");

/// Voxel grid at `v` with normals at radius 2v, as registration prepares a scene.
fn voxel_normals(c: &PointCloud, v: f32) -> PointCloud {
    let ds = voxel_grid(
        c,
        &VoxelGrid {
            leaf: v,
            min_points: 1,
        },
    )
    .unwrap();
    estimate_normals(
        &ds,
        &NormalEstimation {
            neighbourhood: Neighbourhood::Radius(2.0 * v),
            ..Default::default()
        },
    )
    .unwrap()
}

fn fpfh(c: &mut Criterion) {
    let (scene, _) = bin_scene(640, 480, 3).to_unorganized();
    let v = 0.004;
    let ds = voxel_normals(&scene, v);
    let mut g = c.benchmark_group("pose");
    g.sample_size(10);
    g.bench_function(format!("fpfh_r5v_{}pts", ds.len()), |b| {
        b.iter(|| compute_fpfh(&ds, &FpfhParams { radius: 5.0 * v }).unwrap())
    });
    g.finish();
}

/// The fandisk part (about 10 cm) seen from the origin at a fixed pose, back faces culled.
fn fandisk_view() -> (PointCloud, Isometry3<f64>, Model) {
    let mesh = read_mesh(
        format!("{FIX}meshes/fandisk.obj"),
        &MeshOptions { scale: 0.02 },
    )
    .unwrap();
    let gt = Isometry3::from_parts(
        Translation3::new(0.02, -0.03, 0.5),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.4, -1.1, 0.7)),
    );
    let s = sample_mesh(
        &mesh,
        &MeshSampling {
            points: 40_000,
            seed: 9,
            ..Default::default()
        },
    )
    .unwrap();
    let n = s.normals.as_ref().unwrap();
    let pts: Vec<Point> = s
        .points
        .iter()
        .zip(n)
        .map(|(p, n)| {
            (
                (gt * p.cast::<f64>()).cast::<f32>(),
                gt.rotation * n.cast::<f64>(),
            )
        })
        .filter(|(p, n)| n.dot(&(-p.coords.cast::<f64>())) > 0.0)
        .map(|(p, _)| p)
        .collect();
    let model = Model::from_mesh(
        &mesh,
        &MeshSampling {
            points: 20_000,
            seed: 1,
            ..Default::default()
        },
        &ModelParams {
            voxel: 0.004,
            ..Default::default()
        },
    )
    .unwrap();
    (PointCloud::from_points(pts), gt, model)
}

fn registration(c: &mut Criterion) {
    let (scene, gt, model) = fandisk_view();
    let v = 0.004f32;
    let mesh = read_mesh(
        format!("{FIX}meshes/fandisk.obj"),
        &MeshOptions { scale: 0.02 },
    )
    .unwrap();
    let mut g = c.benchmark_group("pose");
    g.sample_size(10);
    g.bench_function("model_fandisk_20k_v4mm", |b| {
        b.iter(|| {
            Model::from_mesh(
                &mesh,
                &MeshSampling {
                    points: 20_000,
                    seed: 1,
                    ..Default::default()
                },
                &ModelParams {
                    voxel: v,
                    ..Default::default()
                },
            )
            .unwrap()
        })
    });
    // The scene side as register_model prepares it.
    let ss = voxel_normals(&scene, v);
    let sf = compute_fpfh(&ss, &FpfhParams { radius: 5.0 * v }).unwrap();
    g.bench_function(
        format!("match_{}x{}", model.features.len(), sf.len()),
        |b| b.iter(|| match_features(&model.features, &sf, &Matching::default())),
    );
    let corr = match_features(&model.features, &sf, &Matching::default());
    let bare = |c: &PointCloud| PointCloud::from_points(c.points.clone());
    let (ms, sb) = (bare(&model.sparse), bare(&ss));
    let rp = Ransac {
        max_correspondence_distance: 1.5 * v as f64,
        ..Default::default()
    };
    g.bench_function(format!("ransac_{}corr", corr.len()), |b| {
        b.iter(|| ransac(&ms, &sb, &corr, &rp).unwrap())
    });
    let perturb = Isometry3::from_parts(
        Translation3::new(0.006, -0.006, 0.005),
        UnitQuaternion::from_scaled_axis(
            Vector3::new(1.0, -1.0, 0.5).normalize() * 5f64.to_radians(),
        ),
    );
    let start = (gt * perturb).inverse();
    for (name, method) in [
        ("point_to_point", IcpMethod::PointToPoint),
        ("point_to_plane", IcpMethod::PointToPlane),
        ("gicp", IcpMethod::Generalized),
    ] {
        let p = Icp {
            method,
            max_correspondence_distance: 0.02,
            max_iterations: 100,
            ..Default::default()
        };
        g.bench_function(format!("icp_{name}_{}pts", scene.len()), |b| {
            b.iter(|| icp(&scene, &model.dense, &start, &p).unwrap())
        });
    }
    let rp = RegisterParams {
        voxel: v,
        ..Default::default()
    };
    g.bench_function("register_model_fandisk_view", |b| {
        b.iter(|| register_model(&model, &scene, &rp, None).unwrap())
    });
    let bun = |n: u8| {
        io::read_cloud(format!("{FIX}pcl/bun{n}.pcd"))
            .unwrap()
            .cloud
    };
    let (b0, b4) = (bun(0), bun(4));
    let rp = RegisterParams {
        voxel: 0.01,
        ..Default::default()
    };
    g.bench_function("register_bun0_bun4_v1cm", |b| {
        b.iter(|| register(&b0, &b4, &rp, None).unwrap())
    });
    // Point-pair features: the table once per model, then per view the voting and the whole
    // registration by them.
    g.bench_function("ppf_table_fandisk_20k", |b| {
        b.iter(|| PpfModel::build(&model.dense, &PpfParams::default()).unwrap())
    });
    let with_ppf = model.clone().with_ppf(&PpfParams::default()).unwrap();
    let table = with_ppf.ppf.as_ref().unwrap();
    g.bench_function(format!("ppf_vote_{}pts", scene.len()), |b| {
        b.iter(|| {
            table
                .match_scene(&scene, &PpfMatch::default(), &[])
                .unwrap()
        })
    });
    let rp = RegisterParams {
        voxel: v,
        method: GlobalMethod::Ppf,
        ..Default::default()
    };
    g.bench_function("register_model_ppf_fandisk_view", |b| {
        b.iter(|| register_model(&with_ppf, &scene, &rp, None).unwrap())
    });
    // ICP against a target prepared once (the pipeline's way) against building it per call.
    let p = Icp {
        max_correspondence_distance: 0.02,
        max_iterations: 100,
        ..Default::default()
    };
    let target = IcpTarget::new(&model.dense, &p).unwrap();
    g.bench_function(format!("icp_to_prepared_target_{}pts", scene.len()), |b| {
        b.iter(|| icp_to(&scene, &target, &start, &p).unwrap())
    });
    g.finish();
}

criterion_group!(benches, fpfh, registration);
criterion_main!(benches);
