//! The same input gives bit-identical output on 1 and N threads, and the same seed the same samples.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use binpick_cloud::filter::*;
use binpick_cloud::io::{self, MeshOptions, TriMesh};
use binpick_cloud::normals::*;
use binpick_cloud::sample::{sample_poisson_disk, sample_uniform};
use binpick_cloud::{Point, PointCloud};
use common::*;

fn on_threads<T: Send>(n: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .unwrap()
        .install(f)
}

fn bits(c: &PointCloud) -> Vec<u32> {
    let mut v: Vec<u32> = c
        .points
        .iter()
        .flat_map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
        .collect();
    if let Some(n) = &c.normals {
        v.extend(
            n.iter()
                .flat_map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()]),
        );
    }
    if let Some(k) = &c.curvature {
        v.extend(k.iter().map(|x| x.to_bits()));
    }
    v
}

fn tetra() -> TriMesh {
    TriMesh {
        vertices: vec![
            Point::origin(),
            Point::new(0.1, 0.0, 0.0),
            Point::new(0.0, 0.1, 0.0),
            Point::new(0.0, 0.0, 0.1),
        ],
        faces: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
    }
}

#[test]
fn filters_normals_and_sampling_are_identical_on_1_and_3_threads() {
    let scene = io::read_cloud(fixture("pcl/milk_cartoon_all_small_clorox.pcd")).unwrap();
    let org = scene.clone().into_organized().unwrap();
    let run = || {
        let v = voxel_grid(
            &scene.cloud,
            &VoxelGrid {
                leaf: 0.004,
                min_points: 1,
            },
        )
        .unwrap();
        let s = statistical_outlier(&v, &StatisticalOutlier::default()).unwrap();
        let r = radius_outlier(
            &v,
            &RadiusOutlier {
                radius: 0.01,
                min_neighbors: 5,
                negative: false,
            },
        )
        .unwrap();
        let n = estimate_normals(
            &v,
            &NormalEstimation {
                neighbourhood: Neighbourhood::Knn(30),
                ..Default::default()
            },
        )
        .unwrap();
        let o = estimate_normals_organized(&org, &OrganizedNormalEstimation::default()).unwrap();
        let u = sample_uniform(&tetra(), 50_000, 9).unwrap();
        let p = sample_poisson_disk(&tetra(), 2_000, 9, 5).unwrap();
        [
            bits(&v),
            bits(&s),
            bits(&r),
            bits(&n),
            bits(o.cloud()),
            bits(&u),
            bits(&p),
        ]
    };
    let one = on_threads(1, run);
    let many = on_threads(3, run);
    for (i, (a, b)) in one.iter().zip(&many).enumerate() {
        assert!(a == b, "output {i} differs between 1 and 3 threads");
    }
}

#[test]
fn seeds_repeat_and_differ() {
    let a = sample_uniform(&tetra(), 1000, 1).unwrap();
    let b = sample_uniform(&tetra(), 1000, 1).unwrap();
    let c = sample_uniform(&tetra(), 1000, 2).unwrap();
    assert_eq!(bits(&a), bits(&b));
    assert_ne!(bits(&a), bits(&c));
    let _ = MeshOptions::default();
}
