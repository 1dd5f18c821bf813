//! FPFH and registration (RANSAC and PPF) are bit-identical on 1 and 3 threads.
#![allow(clippy::unwrap_used)]

use binpick_cloud::filter::{VoxelGrid, voxel_grid};
use binpick_cloud::io;
use binpick_cloud::normals::{Neighbourhood, NormalEstimation, estimate_normals};
use binpick_pose::features::{FpfhParams, compute_fpfh};

/// `f` run in a rayon pool of `t` threads.
fn on_threads<R: Send>(t: usize, f: impl FnOnce() -> R + Send) -> R {
    rayon::ThreadPoolBuilder::new()
        .num_threads(t)
        .build()
        .unwrap()
        .install(f)
}

#[test]
fn fpfh_identical_on_1_and_3_threads() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../fixtures/pcl/milk_cartoon_all_small_clorox.pcd"
    );
    let c = voxel_grid(
        &io::read_cloud(path).unwrap().cloud,
        &VoxelGrid {
            leaf: 0.01,
            min_points: 1,
        },
    )
    .unwrap();
    let c = estimate_normals(
        &c,
        &NormalEstimation {
            neighbourhood: Neighbourhood::Radius(0.02),
            ..Default::default()
        },
    )
    .unwrap();
    let run = |t| {
        on_threads(t, || {
            compute_fpfh(&c, &FpfhParams { radius: 0.05 }).unwrap()
        })
    };
    let bits = |f: Vec<[f32; 33]>| {
        f.iter()
            .flat_map(|h| h.map(f32::to_bits))
            .collect::<Vec<u32>>()
    };
    assert_eq!(bits(run(1)), bits(run(3)));
}

#[test]
fn registration_is_identical_on_1_and_3_threads_for_every_icp_metric() {
    use binpick_pose::register::{IcpMethod, RegisterParams, RobustKernel, register};
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/pcl/");
    let src = io::read_cloud(format!("{dir}bun0.pcd")).unwrap().cloud;
    let tgt = io::read_cloud(format!("{dir}bun4.pcd")).unwrap().cloud;
    for icp in [
        IcpMethod::PointToPoint,
        IcpMethod::PointToPlane,
        IcpMethod::Generalized,
    ] {
        let p = RegisterParams {
            voxel: 0.01,
            seed: 7,
            icp,
            kernel: RobustKernel::Huber(0.005),
            ..Default::default()
        };
        let run = |t| on_threads(t, || register(&src, &tgt, &p, None).unwrap());
        let (a, b) = (run(1), run(3));
        assert_eq!(a.transform, b.transform, "{icp:?}");
        assert_eq!(a.icp.iterations, b.icp.iterations);
        assert_eq!(
            a.ransac.map(|r| (r.inliers, r.iterations)),
            b.ransac.map(|r| (r.inliers, r.iterations))
        );
    }
}

/// `register` by point-pair features refines its hypotheses in parallel; the pose is the same
/// on 1 and 3 threads.
#[test]
fn ppf_registration_is_identical_on_1_and_3_threads() {
    use binpick_pose::register::{GlobalMethod, RegisterParams, register};
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/pcl/");
    let src = io::read_cloud(format!("{dir}bun0.pcd")).unwrap().cloud;
    let tgt = io::read_cloud(format!("{dir}bun4.pcd")).unwrap().cloud;
    let p = RegisterParams {
        voxel: 0.01,
        method: GlobalMethod::Ppf,
        ..Default::default()
    };
    let run = |t| on_threads(t, || register(&src, &tgt, &p, None).unwrap());
    let (a, b) = (run(1), run(3));
    assert_eq!(a.transform, b.transform);
    assert_eq!(a.icp.iterations, b.icp.iterations);
    assert_eq!(a.icp.fitness, b.icp.fitness);
}
