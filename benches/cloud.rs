//! Criterion benchmarks of the cloud stage: every filter and normal estimation at 100 k and
//! 2 M points (synthetic organized bin scenes, 400x250 and 1920x1080), plus IO and sampling.
//! The voxel grid also on five scenes of different extent and density (`voxel_scenes`, the
//! scenes of `benches/peers/compare_voxel.sh`; the two real scans here as read, NaN included).
//! Run: `cargo bench -p binpick-benches --bench cloud`.
#![allow(clippy::unwrap_used, missing_docs)]

use binpick_benches::{bin_scene, lidar_scene};
use binpick_cloud::filter::*;
use binpick_cloud::io::{PcdEncoding, TriMesh, pcd};
use binpick_cloud::normals::*;
use binpick_cloud::sample::{sample_poisson_disk, sample_uniform};
use binpick_cloud::{Axis, Point, PointCloud, io};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};

fn filters(c: &mut Criterion) {
    for (label, w, h) in [("100k", 400, 250), ("2M", 1920, 1080)] {
        let org = bin_scene(w, h, 1);
        let (cloud, _) = org.to_unorganized();
        let mut g = c.benchmark_group(format!("cloud_{label}"));
        g.sample_size(10);
        g.bench_function(BenchmarkId::new("passthrough_z", label), |b| {
            b.iter(|| {
                passthrough_indices(
                    &cloud,
                    &PassThrough {
                        axis: Axis::Z,
                        min: 0.9,
                        max: 0.99,
                        negative: false,
                    },
                )
                .unwrap()
            })
        });
        for leaf in [0.002f32, 0.005] {
            g.bench_function(
                BenchmarkId::new(format!("voxel_{}mm", leaf * 1000.0), label),
                |b| {
                    b.iter(|| {
                        voxel_grid(
                            &cloud,
                            &VoxelGrid {
                                leaf,
                                min_points: 1,
                            },
                        )
                        .unwrap()
                    })
                },
            );
        }
        g.bench_function(BenchmarkId::new("sor_k50", label), |b| {
            b.iter(|| statistical_outlier_indices(&cloud, &StatisticalOutlier::default()).unwrap())
        });
        g.bench_function(BenchmarkId::new("radius_outlier_5mm_5", label), |b| {
            b.iter(|| {
                radius_outlier_indices(
                    &cloud,
                    &RadiusOutlier {
                        radius: 0.005,
                        min_neighbors: 5,
                        negative: false,
                    },
                )
                .unwrap()
            })
        });
        g.bench_function(BenchmarkId::new("normals_knn30", label), |b| {
            b.iter(|| {
                estimate_normals(
                    &cloud,
                    &NormalEstimation {
                        neighbourhood: Neighbourhood::Knn(30),
                        ..Default::default()
                    },
                )
                .unwrap()
            })
        });
        g.bench_function(BenchmarkId::new("normals_organized_r3", label), |b| {
            b.iter(|| {
                estimate_normals_organized(&org, &OrganizedNormalEstimation::default()).unwrap()
            })
        });
        g.finish();
    }
}

fn io_and_sampling(c: &mut Criterion) {
    let org = bin_scene(640, 480, 2);
    let mut g = c.benchmark_group("cloud_io");
    g.sample_size(10);
    for enc in [PcdEncoding::Binary, PcdEncoding::BinaryCompressed] {
        let bytes = pcd::encode_pcd(org.cloud(), enc, Some((640, 480))).unwrap();
        g.bench_function(format!("parse_pcd_{enc:?}_640x480"), |b| {
            b.iter(|| pcd::parse_pcd(&bytes, "<bench>".as_ref()).unwrap())
        });
        g.bench_function(format!("encode_pcd_{enc:?}_640x480"), |b| {
            b.iter(|| pcd::encode_pcd(org.cloud(), enc, Some((640, 480))).unwrap())
        });
    }
    g.finish();
    let mesh = TriMesh {
        vertices: vec![
            Point::origin(),
            Point::new(0.1, 0.0, 0.0),
            Point::new(0.0, 0.1, 0.0),
            Point::new(0.0, 0.0, 0.1),
        ],
        faces: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
    };
    let mut g = c.benchmark_group("cloud_sampling");
    g.sample_size(10);
    g.bench_function("uniform_20k", |b| {
        b.iter(|| sample_uniform(&mesh, 20_000, 1).unwrap())
    });
    g.bench_function("poisson_disk_5k", |b| {
        b.iter(|| sample_poisson_disk(&mesh, 5_000, 1, 5).unwrap())
    });
    g.finish();
}

fn voxel_scenes(c: &mut Criterion) {
    let fixture = |f: &str| {
        let path = format!("{}/../fixtures/pcl/{f}", env!("CARGO_MANIFEST_DIR"));
        io::read_cloud(path).unwrap().cloud
    };
    let (bin, _) = bin_scene(1920, 1080, 1).to_unorganized();
    let mut far = bin.clone();
    far.points.push(Point::new(0.0, 0.0, 10.0));
    let scenes: [(&str, PointCloud, f32); 5] = [
        ("bin_2M_2mm", bin, 0.002),
        ("bin_2M_far_outlier_2mm", far, 0.002),
        (
            "kinect_milk_2mm",
            fixture("milk_cartoon_all_small_clorox.pcd"),
            0.002,
        ),
        (
            "stereo_mug_5mm",
            fixture("table_scene_mug_stereo_textured.pcd"),
            0.005,
        ),
        ("lidar_5cm", lidar_scene(7), 0.05),
    ];
    let mut g = c.benchmark_group("voxel_scenes");
    g.sample_size(20);
    for (name, cloud, leaf) in &scenes {
        g.bench_function(*name, |b| {
            b.iter(|| {
                voxel_grid(
                    cloud,
                    &VoxelGrid {
                        leaf: *leaf,
                        min_points: 1,
                    },
                )
                .unwrap()
            })
        });
    }
    g.finish();
}

/// ICP's correspondence search: the kd-tree's unbounded nearest point (then gated) against the
/// grid's nearest within the gate, on an L-shaped sheet of 20 k points (a bracket's sampled
/// model, 0.5 mm apart), 2 000 queries 0.5 mm and 1 cm off it, a 6 mm gate.
fn nearest_gated(c: &mut Criterion) {
    let mut s = 12345u64;
    let mut r = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s % 1_000_000) as f32 / 1e6
    };
    let pts: Vec<Point> = (0..20_000)
        .map(|i| {
            if i % 2 == 0 {
                Point::new(r() * 0.08, r() * 0.04, 0.0)
            } else {
                Point::new(r() * 0.08, 0.0, r() * 0.025)
            }
        })
        .collect();
    let tree = binpick_cloud::KdTree::build(&pts).unwrap();
    let grid = binpick_cloud::nearest::NearestGrid::build(&pts, 0.0015).unwrap();
    let gate = 0.006f32;
    let mut g = c.benchmark_group("nearest_gated_20k");
    for (label, off) in [("near", 0.0005f32), ("off_1cm", 0.01)] {
        let qs: Vec<Point> = (0..2000)
            .map(|_| {
                Point::new(
                    r() * 0.1 - 0.01,
                    r() * 0.05 - 0.005,
                    (r() - 0.5) * 2.0 * off,
                )
            })
            .collect();
        g.bench_function(BenchmarkId::new("kdtree", label), |b| {
            b.iter(|| {
                qs.iter()
                    .filter(|q| tree.nearest_one(q).dist2 <= gate * gate)
                    .count()
            })
        });
        g.bench_function(BenchmarkId::new("grid", label), |b| {
            b.iter(|| {
                qs.iter()
                    .filter(|q| grid.nearest_within(q, gate).is_some())
                    .count()
            })
        });
    }
    g.finish();
}

criterion_group!(
    benches,
    filters,
    io_and_sampling,
    voxel_scenes,
    nearest_gated
);
criterion_main!(benches);
