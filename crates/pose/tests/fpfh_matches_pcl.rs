//! FPFH against PCL 1.13 (fixtures/oracles/pcl113_bunny_fpfh_n003_f005.csv: bunny.pcd, normals
//! radius 0.03, FPFH radius 0.05) and PCL's own unit test (test_pfh_estimation.cpp: bun0 with
//! the file's normals, every point a neighbour).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::fixture;

use binpick_cloud::normals::{Neighbourhood, NormalEstimation, estimate_normals};
use binpick_cloud::{PointCloud, io};
use binpick_pose::features::{Fpfh, FpfhParams, compute_fpfh};
use nalgebra::Vector3;

fn oracle() -> Vec<Fpfh> {
    let v: Vec<f32> = std::fs::read_to_string(fixture("oracles/pcl113_bunny_fpfh_n003_f005.csv"))
        .unwrap()
        .lines()
        .map(|l| l.trim().parse().unwrap())
        .collect();
    v.chunks_exact(33).map(|c| c.try_into().unwrap()).collect()
}

fn l1(a: &Fpfh, b: &Fpfh) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum()
}

fn report(ours: &[Fpfh], want: &[Fpfh], tol: f32) -> f64 {
    let d: Vec<f32> = ours.iter().zip(want).map(|(a, b)| l1(a, b)).collect();
    let within = d.iter().filter(|&&x| x <= tol).count() as f64 / d.len() as f64;
    let mut s = d.clone();
    s.sort_by(f32::total_cmp);
    eprintln!(
        "L1 to PCL: median {:.4}, 95th {:.4}, max {:.4}; within {tol}: {:.1} %",
        s[s.len() / 2],
        s[s.len() * 95 / 100],
        s[s.len() - 1],
        100.0 * within
    );
    within
}

#[test]
fn fpfh_on_pcl_normals_matches_pcl_113() {
    // PCL's own normals isolate the descriptor from normal estimation.
    let mut c = io::read_cloud(fixture("pcl/bunny.pcd")).unwrap().cloud;
    let text = std::fs::read_to_string(fixture("oracles/pcl113_bunny_normals_n003.csv")).unwrap();
    c.normals = Some(
        text.lines()
            .map(|l| {
                let v: Vec<f32> = l.split(',').map(|t| t.parse().unwrap()).collect();
                Vector3::new(v[0], v[1], v[2])
            })
            .collect(),
    );
    let f = compute_fpfh(&c, &FpfhParams { radius: 0.05 }).unwrap();
    // Half the points agree to 1e-4; float rounding near bin edges moves a few percent of
    // pair features into the neighbouring bin (measured: 95.2 % within 0.1, worst 0.95).
    assert!(report(&f, &oracle(), 0.1) >= 0.95);
    assert_eq!(report(&f, &oracle(), 1.0), 1.0);
}

#[test]
fn fpfh_end_to_end_matches_pcl_113_for_95_percent_within_l1_3() {
    let c = io::read_cloud(fixture("pcl/bunny.pcd")).unwrap().cloud;
    let c = estimate_normals(
        &c,
        &NormalEstimation {
            neighbourhood: Neighbourhood::Radius(0.03),
            ..Default::default()
        },
    )
    .unwrap();
    let f = compute_fpfh(&c, &FpfhParams { radius: 0.05 }).unwrap();
    assert_eq!(f.len(), 397);
    assert!(report(&f, &oracle(), 3.0) >= 0.95);
    for h in &f {
        for part in h.chunks(11) {
            let s: f32 = part.iter().sum();
            assert!((s - 100.0).abs() < 1e-2, "sub-histogram sums to {s}");
        }
    }
}

#[test]
fn pcl_unit_test_point_0_with_all_points_as_neighbours() {
    // test_pfh_estimation.cpp: bun0 as PointNormal (file normals), k = 397 = every point.
    let c: PointCloud = io::read_cloud(fixture("pcl/bun0.pcd")).unwrap().cloud;
    assert!(c.normals.is_some());
    let f = compute_fpfh(&c, &FpfhParams { radius: 10.0 }).unwrap();
    let want = [
        1.58591, 1.68365, 6.71, 23.0717, 33.3844, 20.4002, 7.31067, 1.02635, 0.48591, 1.47069,
        2.87061, 1.78321, 4.30795, 7.05514, 9.37615, 17.963, 18.2801, 14.2766, 10.8542, 6.07925,
        5.28565, 4.73887, 0.56984, 3.29826, 5.28156, 5.26939, 3.13191, 1.74453, 9.41971, 21.5894,
        24.6302, 17.7764, 7.28878,
    ];
    for (b, (got, w)) in f[0].iter().zip(want).enumerate() {
        assert!((got - w).abs() < 1e-2, "bin {b}: {got} vs PCL {w}");
    }
}

#[test]
fn bad_input_is_a_typed_error() {
    let c = io::read_cloud(fixture("pcl/bunny.pcd")).unwrap().cloud;
    assert!(
        compute_fpfh(&c, &FpfhParams { radius: 0.05 })
            .unwrap_err()
            .to_string()
            .contains("no normals")
    );
    let c = estimate_normals(&c, &NormalEstimation::default()).unwrap();
    for r in [0.0, -1.0, f32::NAN] {
        assert!(compute_fpfh(&c, &FpfhParams { radius: r }).is_err());
    }
    // A point alone in its radius has no feature: NaN, not garbage.
    let f = compute_fpfh(&c, &FpfhParams { radius: 1e-6 }).unwrap();
    assert!(f.iter().all(|h| h.iter().all(|v| v.is_nan())));
}
