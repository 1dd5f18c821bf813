//! Keypoints and feature matching against brute force, and FPFH at keypoints against FPFH
//! everywhere.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::fixture;

use binpick_cloud::normals::{Neighbourhood, NormalEstimation, estimate_normals};
use binpick_cloud::sample::{MeshSampling, sample_mesh};
use binpick_cloud::{Point, PointCloud, io};
use binpick_pose::features::{FpfhParams, compute_fpfh, compute_fpfh_at};
use binpick_pose::keypoints::{IssParams, iss_keypoints, voxel_keypoints};
use binpick_pose::register::{Matching, match_features};

fn bunny() -> PointCloud {
    io::read_cloud(fixture("pcl/bunny.pcd")).unwrap().cloud
}

#[test]
fn voxel_keypoints_are_the_points_nearest_each_voxel_centroid() {
    let c = bunny();
    let leaf = 0.01f32;
    let k = voxel_keypoints(&c, leaf).unwrap();
    // Brute force: group by voxel (same floor as the grid), centroid, nearest point.
    let mut groups: std::collections::BTreeMap<(i64, i64, i64), Vec<usize>> = Default::default();
    for (i, p) in c.points.iter().enumerate() {
        let key = |v: f32| (v * (1.0 / leaf)).floor() as i64; // PCL: floor(p * (1 / leaf)) in f32
        groups
            .entry((key(p.x), key(p.y), key(p.z)))
            .or_default()
            .push(i);
    }
    let mut want: Vec<usize> = groups
        .values()
        .map(|g| {
            let cen = g.iter().fold(nalgebra::Vector3::<f64>::zeros(), |s, &i| {
                s + c.points[i].coords.cast::<f64>()
            }) / g.len() as f64;
            let cen = nalgebra::Point3::from(cen.cast::<f32>());
            let d = |i: usize| (c.points[i] - cen).norm_squared();
            (0..c.len())
                .min_by(|&a, &b| d(a).total_cmp(&d(b)).then(a.cmp(&b)))
                .unwrap()
        })
        .collect();
    want.sort_unstable();
    want.dedup();
    // A voxel of two points has its centroid exactly between them: ties go to the smaller index.
    assert_eq!(k, want);
    assert!(k.windows(2).all(|w| w[0] < w[1]) && *k.last().unwrap() < c.len());
}

fn box_surface() -> PointCloud {
    let mesh = io::TriMesh::cuboid(0.05, 0.03, 0.02);
    let s = sample_mesh(
        &mesh,
        &MeshSampling {
            points: 30_000,
            seed: 4,
            ..Default::default()
        },
    )
    .unwrap();
    PointCloud::from_points(s.points)
}

/// ISS by brute force: O(n²) neighbourhoods, eigenvalues of the mean-centred scatter.
fn iss_brute(c: &PointCloud, p: &IssParams) -> (Vec<usize>, Vec<Option<f64>>) {
    let pts: Vec<nalgebra::Vector3<f64>> = c.points.iter().map(|q| q.coords.cast()).collect();
    let within = |i: usize, r: f32| -> Vec<usize> {
        (0..pts.len())
            .filter(|&j| (c.points[i] - c.points[j]).norm_squared() <= r * r)
            .collect()
    };
    let sal: Vec<Option<f64>> = (0..pts.len())
        .map(|i| {
            let nb = within(i, p.salient_radius);
            if nb.len() < p.min_neighbours {
                return None;
            }
            let m = nb
                .iter()
                .fold(nalgebra::Vector3::zeros(), |s, &j| s + pts[j])
                / nb.len() as f64;
            let cov = nb.iter().fold(nalgebra::Matrix3::zeros(), |s, &j| {
                s + (pts[j] - m) * (pts[j] - m).transpose()
            }) / nb.len() as f64;
            let mut e: Vec<f64> = cov.symmetric_eigenvalues().iter().copied().collect();
            e.sort_by(|a, b| b.total_cmp(a));
            (e[1] / e[0] < p.gamma_21 && e[2] / e[1] < p.gamma_32).then_some(e[2])
        })
        .collect();
    let keep = (0..pts.len())
        .filter(|&i| {
            sal[i].is_some_and(|s| {
                within(i, p.non_max_radius)
                    .iter()
                    .all(|&j| j == i || sal[j].is_none_or(|t| s > t || (s == t && i < j)))
            })
        })
        .collect();
    (keep, sal)
}

#[test]
fn iss_keypoints_match_brute_force_and_the_most_salient_sit_on_box_edges() {
    let full = box_surface();
    let c = full.select(&(0..full.len()).step_by(6).collect::<Vec<_>>());
    let p = IssParams {
        salient_radius: 0.008,
        non_max_radius: 0.008,
        ..Default::default()
    };
    let k = iss_keypoints(&c, &p).unwrap();
    let (want, sal) = iss_brute(&c, &p);
    let shared = k.iter().filter(|i| want.binary_search(i).is_ok()).count();
    eprintln!(
        "{} keypoints, {} by brute force, {shared} shared",
        k.len(),
        want.len()
    );
    // Eigenvalues summed in another order may flip a threshold or a near-tie: allow 3 %.
    assert!(
        shared as f64 >= 0.97 * want.len() as f64
            && k.len().abs_diff(want.len()) <= 1 + want.len() / 33,
        "{} vs {} ({shared} shared)",
        k.len(),
        want.len()
    );
    for w in k.windows(2) {
        assert!(w[0] < w[1]);
    }
    // The eight most salient keypoints lie on edges (two coordinates at their extremes).
    let mut by_sal: Vec<usize> = k.clone();
    by_sal.sort_by(|&i, &j| sal[j].unwrap_or(0.0).total_cmp(&sal[i].unwrap_or(0.0)));
    let (a, b, cc) = (0.05f32, 0.03f32, 0.02f32);
    for &i in by_sal.iter().take(8) {
        let q = c.points[i];
        let mut g = [a - q.x.abs(), b - q.y.abs(), cc - q.z.abs()];
        g.sort_by(f32::total_cmp);
        assert!(
            g[1] < p.salient_radius,
            "salient keypoint {q:?} is {:.4} m from every edge",
            g[1]
        );
    }
}

#[test]
fn fpfh_at_keypoints_equals_fpfh_everywhere_at_those_points() {
    let c = estimate_normals(
        &bunny(),
        &NormalEstimation {
            neighbourhood: Neighbourhood::Radius(0.03),
            ..Default::default()
        },
    )
    .unwrap();
    let p = FpfhParams { radius: 0.05 };
    let all = compute_fpfh(&c, &p).unwrap();
    let k = voxel_keypoints(&c, 0.02).unwrap();
    let at = compute_fpfh_at(&c, &k, &p).unwrap();
    assert_eq!(at.len(), k.len());
    for (f, &i) in at.iter().zip(&k) {
        assert_eq!(
            f.map(f32::to_bits),
            all[i].map(f32::to_bits),
            "keypoint {i}"
        );
    }
    // Unsorted and repeated keypoints come back in the order given.
    let k2 = [k[3], k[0], k[3]];
    let at2 = compute_fpfh_at(&c, &k2, &p).unwrap();
    for (f, &i) in at2.iter().zip(&k2) {
        assert_eq!(f.map(f32::to_bits), all[i].map(f32::to_bits));
    }
    let e = compute_fpfh_at(&c, &[c.len()], &p).unwrap_err();
    assert!(e.to_string().contains("past the cloud"), "{e}");
}

#[test]
fn matching_agrees_with_brute_force_mutual_and_ratio() {
    let c = estimate_normals(
        &bunny(),
        &NormalEstimation {
            neighbourhood: Neighbourhood::Radius(0.03),
            ..Default::default()
        },
    )
    .unwrap();
    let f = compute_fpfh(&c, &FpfhParams { radius: 0.05 }).unwrap();
    let (a, b) = (&f[..150], &f[150..]);
    let d = |x: &[f32; 33], y: &[f32; 33]| -> f32 {
        x.iter().zip(y).map(|(p, q)| (p - q) * (p - q)).sum()
    };
    let nearest = |x: &[f32; 33], set: &[[f32; 33]]| -> (usize, f32, f32) {
        let mut ds: Vec<(f32, usize)> = set.iter().enumerate().map(|(j, y)| (d(x, y), j)).collect();
        ds.sort_by(|p, q| p.0.total_cmp(&q.0).then(p.1.cmp(&q.1)));
        (ds[0].1, ds[0].0, ds[1].0)
    };
    let plain = match_features(a, b, &Matching::default());
    assert_eq!(plain.len(), a.len());
    for &(i, j) in &plain {
        assert_eq!(j, nearest(&a[i], b).0);
    }
    let mutual = match_features(
        a,
        b,
        &Matching {
            mutual: true,
            ratio: None,
        },
    );
    assert!(!mutual.is_empty() && mutual.len() < plain.len());
    for &(i, j) in &mutual {
        assert_eq!(nearest(&b[j], a).0, i, "pair ({i}, {j}) is not mutual");
    }
    let ratio = match_features(
        a,
        b,
        &Matching {
            mutual: false,
            ratio: Some(0.8),
        },
    );
    let want: Vec<(usize, usize)> = (0..a.len())
        .filter_map(|i| {
            let (j, d1, d2) = nearest(&a[i], b);
            (d1 < 0.64 * d2).then_some((i, j))
        })
        .collect();
    assert_eq!(ratio, want);
    // NaN descriptors never match.
    let mut a2 = a.to_vec();
    a2[0] = [f32::NAN; 33];
    assert!(
        match_features(&a2, b, &Matching::default())
            .iter()
            .all(|p| p.0 != 0)
    );
}

#[test]
fn bad_keypoint_parameters_are_typed_errors() {
    let c = bunny();
    for r in [0.0, -1.0, f32::NAN, f32::INFINITY] {
        assert!(voxel_keypoints(&c, r).is_err());
        let p = IssParams {
            salient_radius: r,
            ..Default::default()
        };
        assert!(iss_keypoints(&c, &p).is_err());
    }
    let p = IssParams {
        gamma_21: 1.5,
        ..Default::default()
    };
    assert!(
        iss_keypoints(&c, &p)
            .unwrap_err()
            .to_string()
            .contains("gamma_21")
    );
    let empty = PointCloud::from_points(vec![]);
    assert!(voxel_keypoints(&empty, 0.01).is_err());
    let nan = PointCloud::from_points(vec![Point::new(f32::NAN, 0.0, 0.0); 10]);
    assert!(iss_keypoints(&nan, &IssParams::default()).is_err());
}
