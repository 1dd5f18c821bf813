//! Timing tool for the side-by-side runs against PCL and Open3D (`benches/peers/compare.sh`):
//! the same operations as `pcl_bench.cpp` and `bench_open3d.py`, on the same file, JSON lines
//! out with median/min/max ms (file IO excluded).
//!
//! ```text
//! peer_ops gen-scene OUT.pcd WIDTH HEIGHT [SEED]     dense synthetic bin scene (NaN dropped)
//! peer_ops dense IN OUT.pcd                          IN without its NaN points, xyz only
//! peer_ops filters FILE LEAF REPS [skip_full_sor,skip_fpfh,voxel_only] [VOXEL_OUT.pcd]  voxel, SOR, normals k30, FPFH r 5 leaf
//! peer_ops voxel-rss FILE LEAF                       peak RSS of one voxel pass vs the cloud
//! peer_ops gen-lidar OUT.pcd [SEED]                 sparse LiDAR-like scan: 64 rings x 1800, 2-60 m
//! peer_ops with-outlier IN OUT.pcd X Y Z             IN (NaN dropped) plus one far point
//! peer_ops nlm IN.png H REPS [OUT.png]               NLM (template 7, search 21) of an 8- or 16-bit PNG
//! peer_ops icp SRC TGT VOXEL GT.txt ITERS REPS       point-to-plane ICP, exactly ITERS iterations
//! ```
//!
//! `icp` is `bench_open3d.py icp`'s twin: both clouds voxelized at VOXEL with normals (hybrid,
//! 2 x VOXEL, 30), ICP from the truth perturbed in the source frame by 5 degrees about the
//! source's centroid and (1, -1, 0.5) x VOXEL, correspondences within 1.5 x VOXEL, no convergence test; the time includes
//! the target's kd-tree, as Open3D's `registration_icp` builds its own per call.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Instant;

use binpick_benches::{bin_scene, median};
use binpick_cloud::filter::{StatisticalOutlier, VoxelGrid, statistical_outlier, voxel_grid};
use binpick_cloud::io::{self, PcdEncoding};
use binpick_cloud::normals::{Neighbourhood, NormalEstimation, estimate_normals};
use binpick_cloud::{PointCloud, filter};
use serde_json::json;

fn time<T>(reps: usize, mut f: impl FnMut() -> T) -> (Vec<f64>, T) {
    let mut ts = Vec::new();
    let mut out = None;
    for _ in 0..reps {
        let t = Instant::now();
        out = Some(f());
        ts.push(t.elapsed().as_secs_f64() * 1e3);
    }
    (ts, out.unwrap())
}

fn emit(op: &str, ts: &[f64], extra: serde_json::Value) {
    let mut v = json!({"lib": "binpick", "op": op, "median_ms": median(ts.to_vec()),
        "min_ms": ts.iter().cloned().fold(f64::INFINITY, f64::min), "max_ms": ts.iter().cloned().fold(0.0, f64::max),
        "reps": ts.len(), "threads": rayon_threads()});
    v.as_object_mut()
        .unwrap()
        .extend(extra.as_object().unwrap().clone());
    println!("{v}");
}

fn rayon_threads() -> usize {
    std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

fn xyz_only(c: &PointCloud) -> PointCloud {
    PointCloud::from_points(
        c.points
            .iter()
            .filter(|p| binpick_cloud::is_finite(p))
            .copied()
            .collect(),
    )
}

fn status_kib(key: &str) -> u64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    s.lines()
        .find(|l| l.starts_with(key))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    match a.get(1).map(String::as_str) {
        Some("gen-scene") => {
            let (w, h) = (a[3].parse().unwrap(), a[4].parse().unwrap());
            let seed = a.get(5).map_or(1, |s| s.parse().unwrap());
            let c = xyz_only(bin_scene(w, h, seed).cloud());
            io::write_pcd(&a[2], &c, PcdEncoding::Binary, None).unwrap();
            eprintln!("wrote {} points to {}", c.len(), a[2]);
        }
        Some("gen-pose") => {
            // OUTDIR N: fandisk (x0.02) model.pcd with normals, and N cluttered, noisy, cropped
            // views scene_K.pcd with their ground truth gt_K.txt (model -> scene, 4x4).
            let dir = std::path::Path::new(&a[2]);
            let n: u64 = a[3].parse().unwrap();
            std::fs::create_dir_all(dir).unwrap();
            let fix = concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../fixtures/meshes/fandisk.obj"
            );
            let mesh = io::read_mesh(fix, &io::MeshOptions { scale: 0.02 }).unwrap();
            let model = binpick_cloud::sample::sample_mesh(
                &mesh,
                &binpick_cloud::sample::MeshSampling {
                    points: 20_000,
                    seed: 1,
                    ..Default::default()
                },
            )
            .unwrap();
            io::write_pcd(dir.join("model.pcd"), &model, PcdEncoding::Binary, None).unwrap();
            let mut rng = binpick_benches::Rng(2024);
            for k in 0..n {
                let gt = binpick_benches::random_pose(&mut rng);
                let view = binpick_benches::mesh_view(&mesh, &gt, 40_000, 200 + k, 0.0003);
                let c = view
                    .points
                    .iter()
                    .fold(nalgebra::Vector3::zeros(), |s, p| s + p.coords)
                    / view.len() as f32;
                let dir2 = nalgebra::Vector3::new(
                    rng.next_f64() as f32 - 0.5,
                    rng.next_f64() as f32 - 0.5,
                    0.0,
                )
                .normalize();
                let mut pts: Vec<binpick_cloud::Point> = view
                    .points
                    .iter()
                    .filter(|p| (p.coords - c).dot(&dir2) < 0.02)
                    .copied()
                    .collect();
                let other = nalgebra::Isometry3::from_parts(
                    nalgebra::Translation3::from(
                        gt.translation.vector + nalgebra::Vector3::new(0.09, 0.0, 0.03),
                    ),
                    nalgebra::UnitQuaternion::from_scaled_axis(nalgebra::Vector3::new(
                        0.3, 2.0, -0.4,
                    )),
                );
                let o = binpick_benches::mesh_view(&mesh, &other, 20_000, 300 + k, 0.0003);
                pts.extend(o.points.iter().filter(|p| (p.coords - c).norm() < 0.09));
                let (lo, hi) = PointCloud::from_points(pts.clone()).bounds().unwrap();
                let m = 0.01f32;
                for _ in 0..pts.len() / 20 {
                    let mut u = |a: f32, b: f32| a - m + (b - a + 2.0 * m) * rng.next_f64() as f32;
                    let p = binpick_cloud::Point::new(u(lo.x, hi.x), u(lo.y, hi.y), u(lo.z, hi.z));
                    pts.push(p);
                }
                let scene = PointCloud::from_points(pts);
                io::write_pcd(
                    dir.join(format!("scene_{k}.pcd")),
                    &scene,
                    PcdEncoding::Binary,
                    None,
                )
                .unwrap();
                let h = gt.to_homogeneous();
                let text: String = (0..4)
                    .map(|i| {
                        (0..4)
                            .map(|j| format!("{:.12}", h[(i, j)]))
                            .collect::<Vec<_>>()
                            .join(" ")
                            + "\n"
                    })
                    .collect();
                std::fs::write(dir.join(format!("gt_{k}.txt")), text).unwrap();
                eprintln!("scene {k}: {} points", scene.len());
            }
        }
        Some("dense") => {
            let c = xyz_only(&io::read_cloud(&a[2]).unwrap().cloud);
            io::write_pcd(&a[3], &c, PcdEncoding::Binary, None).unwrap();
            eprintln!("wrote {} points to {}", c.len(), a[3]);
        }
        Some("filters") => {
            let c = xyz_only(&io::read_cloud(&a[2]).unwrap().cloud);
            let leaf: f32 = a[3].parse().unwrap();
            let reps: usize = a[4].parse().unwrap();
            let full_sor = !a.get(5).is_some_and(|o| o.contains("skip_full_sor"));
            let vg = VoxelGrid {
                leaf,
                min_points: 1,
            };
            let (ts, ds) = time(reps, || voxel_grid(&c, &vg).unwrap());
            emit(
                "voxel_grid",
                &ts,
                json!({"in": c.len(), "out": ds.len(), "leaf": leaf}),
            );
            if a.get(5).is_some_and(|o| o.contains("voxel_only")) {
                if let Some(o) = a.get(6) {
                    io::write_pcd(o, &ds, PcdEncoding::Binary, None).unwrap();
                }
                return;
            }
            let sor = StatisticalOutlier {
                k: 50,
                std_mul: 1.0,
                negative: false,
            };
            if full_sor {
                let (ts, o) = time(reps, || {
                    filter::statistical_outlier_indices(&c, &sor).unwrap()
                });
                emit(
                    "sor_full",
                    &ts,
                    json!({"in": c.len(), "out": o.len(), "k": 50, "std": 1.0}),
                );
            }
            let (ts, o) = time(reps, || statistical_outlier(&ds, &sor).unwrap());
            emit(
                "sor_voxelized",
                &ts,
                json!({"in": ds.len(), "out": o.len(), "k": 50, "std": 1.0}),
            );
            let ne = NormalEstimation {
                neighbourhood: Neighbourhood::Knn(30),
                ..Default::default()
            };
            let (ts, _) = time(reps, || estimate_normals(&ds, &ne).unwrap());
            emit("normals_k30", &ts, json!({"in": ds.len(), "k": 30}));
            if !a.get(5).is_some_and(|o| o.contains("skip_fpfh")) {
                let with_n = estimate_normals(&ds, &ne).unwrap();
                let fp = binpick_pose::features::FpfhParams { radius: 5.0 * leaf };
                let (ts, _) = time(reps, || {
                    binpick_pose::features::compute_fpfh(&with_n, &fp).unwrap()
                });
                emit(
                    "fpfh_r5v",
                    &ts,
                    json!({"in": ds.len(), "radius": 5.0 * leaf}),
                );
            }
        }
        Some("voxel-rss") => {
            let c = xyz_only(&io::read_cloud(&a[2]).unwrap().cloud);
            let leaf: f32 = a[3].parse().unwrap();
            let cloud_bytes = c.len() * std::mem::size_of::<binpick_cloud::Point>();
            // Reset the peak-RSS mark so that only the resident cloud and the pass count.
            std::fs::write("/proc/self/clear_refs", "5").ok();
            let before = status_kib("VmHWM:");
            let out = voxel_grid(
                &c,
                &VoxelGrid {
                    leaf,
                    min_points: 1,
                },
            )
            .unwrap();
            let peak = status_kib("VmHWM:") * 1024;
            println!(
                "{}",
                json!({"lib": "binpick", "op": "voxel_peak_rss", "in": c.len(), "out": out.len(), "leaf": leaf, "cloud_bytes": cloud_bytes,
                       "rss_before_bytes": before * 1024, "peak_rss_bytes": peak, "peak_over_cloud": peak as f64 / cloud_bytes as f64})
            );
        }
        Some("gen-lidar") => {
            let seed: u64 = a.get(3).map_or(7, |s| s.parse().unwrap());
            let c = binpick_benches::lidar_scene(seed);
            io::write_pcd(&a[2], &c, PcdEncoding::Binary, None).unwrap();
            eprintln!("wrote {} points to {}", c.len(), a[2]);
        }
        Some("with-outlier") => {
            let mut c = xyz_only(&io::read_cloud(&a[2]).unwrap().cloud);
            let p: Vec<f32> = a[4..7].iter().map(|v| v.parse().unwrap()).collect();
            c.points.push(binpick_cloud::Point::new(p[0], p[1], p[2]));
            io::write_pcd(&a[3], &c, PcdEncoding::Binary, None).unwrap();
            eprintln!("wrote {} points to {}", c.len(), a[3]);
        }
        Some("nlm") => {
            use binpick_image::preprocess::{Nlm, nlm};
            let png = binpick_image::image::read_png(&a[2]).unwrap();
            let h: f64 = a[3].parse().unwrap();
            let reps: usize = a[4].parse().unwrap();
            let p = Nlm {
                h,
                template: 7,
                search: 21,
            };
            let (ts, out) = time(reps, || nlm(&png.image, png.bit_depth, &p).unwrap());
            if let Some(o) = a.get(5) {
                binpick_image::image::write_gray_png(o, &out, png.bit_depth).unwrap();
            }
            emit(
                &format!("nlm{}", png.bit_depth),
                &ts,
                json!({"file": a[2], "width": out.width, "height": out.height, "h": h, "template": 7, "search": 21}),
            );
        }
        Some("icp") => icp_bench(&a),
        _ => {
            eprintln!("usage: see the doc comment at the top of benches/src/bin/peer_ops.rs");
            std::process::exit(2);
        }
    }
}

/// `peer_ops icp SRC TGT VOXEL GT.txt ITERS REPS` (see the module doc).
fn icp_bench(a: &[String]) {
    use binpick_pose::register::{Icp, IcpMethod, IcpTarget, icp, icp_to};
    use nalgebra::{Isometry3, Matrix4, Translation3, Unit, UnitQuaternion, Vector3};
    let v: f32 = a[4].parse().unwrap();
    let iters: usize = a[6].parse().unwrap();
    let reps: usize = a[7].parse().unwrap();
    let prep = |path: &str| {
        let c = xyz_only(&io::read_cloud(path).unwrap().cloud);
        let d = voxel_grid(
            &c,
            &VoxelGrid {
                leaf: v,
                min_points: 1,
            },
        )
        .unwrap();
        let ne = NormalEstimation {
            neighbourhood: Neighbourhood::Hybrid {
                k: 30,
                radius: 2.0 * v,
            },
            ..Default::default()
        };
        estimate_normals(&d, &ne).unwrap()
    };
    let (src, tgt) = (prep(&a[2]), prep(&a[3]));
    let text = std::fs::read_to_string(&a[5]).unwrap();
    let g: Vec<f64> = text
        .split_whitespace()
        .map(|x| x.parse().unwrap())
        .collect();
    let gm = Matrix4::from_row_slice(&g);
    let rot = nalgebra::Rotation3::from_matrix(&gm.fixed_view::<3, 3>(0, 0).into_owned());
    let gt = Isometry3::from_parts(
        Translation3::new(gm[(0, 3)], gm[(1, 3)], gm[(2, 3)]),
        UnitQuaternion::from_rotation_matrix(&rot),
    );
    let axis = Unit::new_normalize(Vector3::new(1.0, 1.0, 0.0));
    // About the source's centroid, so that a model in scene coordinates moves as a centred one.
    let c = src
        .points
        .iter()
        .fold(Vector3::zeros(), |s, p| s + p.coords.cast::<f64>())
        / src.len() as f64;
    let rot = UnitQuaternion::from_axis_angle(&axis, 5f64.to_radians());
    let perturb = Isometry3::from_parts(
        Translation3::from(c - rot * c + Vector3::new(1.0, -1.0, 0.5) * v as f64),
        rot,
    );
    let init = gt * perturb;
    let params = Icp {
        method: IcpMethod::PointToPlane,
        max_correspondence_distance: 1.5 * v as f64,
        max_iterations: iters,
        rotation_epsilon: 0.0,
        translation_epsilon: 0.0,
        fitness_change: 0.0,
        rmse_change: 0.0,
        ..Default::default()
    };
    let err = |t: &Isometry3<f64>| {
        let r = (t.rotation.inverse() * gt.rotation).angle().to_degrees();
        let d = (t.translation.vector - gt.translation.vector).norm();
        (r, d)
    };
    let (ts, res) = time(reps, || icp(&src, &tgt, &init, &params).unwrap());
    let (r, d) = err(&res.transform);
    let med = median(ts.clone());
    emit(
        "icp_point_to_plane_fixed",
        &ts,
        json!({"src": src.len(), "tgt": tgt.len(), "iterations": res.iterations,
            "ms_per_iteration": med / res.iterations.max(1) as f64, "rot_err_deg": r,
            "trans_err": d, "fitness": res.fitness, "inlier_rmse": res.inlier_rmse}),
    );
    let (ts, target) = time(reps, || IcpTarget::new(&tgt, &params).unwrap());
    emit("icp_target_build", &ts, json!({"tgt": tgt.len()}));
    let (ts, res) = time(reps, || icp_to(&src, &target, &init, &params).unwrap());
    let med = median(ts.clone());
    emit(
        "icp_point_to_plane_fixed_prepared",
        &ts,
        json!({"iterations": res.iterations,
            "ms_per_iteration": med / res.iterations.max(1) as f64}),
    );
}
