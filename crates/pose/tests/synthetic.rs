//! Known poses: the fandisk CAD part (fixtures/meshes) sampled, moved by random poses and seen
//! by a sensor at the origin (back faces culled), with noise, crops, outliers and clutter, then
//! registered against a model built once from the mesh.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{Rng, fandisk, view, with_outliers};

use binpick_cloud::PointCloud;
use binpick_cloud::sample::MeshSampling;
use binpick_pose::register::{
    GlobalMethod, Icp, IcpMethod, RegisterParams, RobustKernel, icp, register_model,
};
use binpick_pose::{Model, ModelParams, pose_error};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

const VOXEL: f32 = 0.004;

fn model() -> Model {
    Model::from_mesh(
        &fandisk(),
        &MeshSampling {
            points: 20_000,
            seed: 1,
            ..Default::default()
        },
        &ModelParams {
            voxel: VOXEL,
            ..Default::default()
        },
    )
    .unwrap()
}

fn params(seed: u64) -> RegisterParams {
    RegisterParams {
        voxel: VOXEL,
        seed,
        ..Default::default()
    }
}

#[test]
fn noise_free_views_are_recovered_within_1_deg_and_1_mm() {
    let m = model();
    let mut r = Rng(11);
    let mut worst = (0.0f64, 0.0f64);
    for k in 0..6 {
        let gt = r.pose();
        let scene = view(&fandisk(), &gt, 40_000, 100 + k, 0.0);
        let reg = register_model(&m, &scene, &params(k), None).unwrap();
        let e = pose_error(&reg.transform, &gt, &[]);
        eprintln!(
            "pose {k}: {:.3} deg {:.3} mm, fitness {:.3}",
            e.rotation_deg,
            e.translation_m * 1e3,
            reg.icp.fitness
        );
        worst = (worst.0.max(e.rotation_deg), worst.1.max(e.translation_m));
    }
    assert!(worst.0 < 1.0 && worst.1 < 1e-3, "worst {worst:?}");
}

#[test]
fn noisy_cropped_views_with_outliers_and_clutter_within_2_deg_and_2_mm() {
    let m = model();
    let mut r = Rng(23);
    let mut worst = (0.0f64, 0.0f64);
    for k in 0..6 {
        let gt = r.pose();
        let mut scene = view(&fandisk(), &gt, 40_000, 200 + k, 0.0003);
        // A crop: drop the points on one side of a plane through the part (about a quarter).
        let c = scene
            .points
            .iter()
            .fold(Vector3::zeros(), |s, p| s + p.coords)
            / scene.len() as f32;
        let dir = Vector3::new(r.f() as f32 - 0.5, r.f() as f32 - 0.5, 0.0).normalize();
        let keep: Vec<usize> = (0..scene.len())
            .filter(|&i| (scene.points[i].coords - c).dot(&dir) < 0.02)
            .collect();
        scene = scene.select(&keep);
        // Clutter: part of a second instance beside it.
        let other = Isometry3::from_parts(
            Translation3::from(gt.translation.vector + Vector3::new(0.09, 0.0, 0.03)),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.3, 2.0, -0.4)),
        );
        let o = view(&fandisk(), &other, 20_000, 300 + k, 0.0003);
        let near: Vec<usize> = (0..o.len())
            .filter(|&i| (o.points[i].coords - c).norm() < 0.09)
            .collect();
        scene.points.extend(o.select(&near).points);
        let scene = with_outliers(&PointCloud::from_points(scene.points), 0.05, 0.01, 400 + k);
        let reg = register_model(&m, &scene, &params(k), None).unwrap();
        let e = pose_error(&reg.transform, &gt, &[]);
        eprintln!(
            "pose {k}: {} points, {:.3} deg {:.3} mm, fitness {:.3}",
            scene.len(),
            e.rotation_deg,
            e.translation_m * 1e3,
            reg.icp.fitness
        );
        worst = (worst.0.max(e.rotation_deg), worst.1.max(e.translation_m));
    }
    assert!(worst.0 < 2.0 && worst.1 < 2e-3, "worst {worst:?}");
}

#[test]
fn icp_converges_from_5_deg_and_1_cm_with_every_metric_and_kernel() {
    let mesh = fandisk();
    let gt = Rng(5).pose();
    let scene = view(&mesh, &gt, 40_000, 9, 0.0);
    let m = model();
    let perturb = Isometry3::from_parts(
        Translation3::new(0.006, -0.006, 0.005),
        UnitQuaternion::from_scaled_axis(
            Vector3::new(1.0, -1.0, 0.5).normalize() * 5f64.to_radians(),
        ),
    );
    for method in [
        IcpMethod::PointToPoint,
        IcpMethod::PointToPlane,
        IcpMethod::Generalized,
    ] {
        for kernel in [
            RobustKernel::None,
            RobustKernel::Huber(0.005),
            RobustKernel::Tukey(0.02),
        ] {
            let p = Icp {
                method,
                kernel,
                max_correspondence_distance: 0.02,
                max_iterations: 200,
                ..Default::default()
            };
            // Scene to model, as the pipeline runs it; the model's dense cloud has face normals.
            let r = icp(&scene, &m.dense, &(gt * perturb).inverse(), &p).unwrap();
            let e = pose_error(&r.transform.inverse(), &gt, &[]);
            eprintln!(
                "{method:?} {kernel:?}: {:.3} deg {:.3} mm, {} iterations, converged {}",
                e.rotation_deg,
                e.translation_m * 1e3,
                r.iterations,
                r.converged
            );
            assert!(r.converged, "{method:?} {kernel:?}: {r:?}");
            assert!(
                e.rotation_deg < 0.5 && e.translation_m < 5e-4,
                "{method:?} {kernel:?}: {e:?}"
            );
        }
    }
}

#[test]
fn tukey_kernel_holds_against_a_wall_of_outliers_inside_the_gate() {
    // A plane of points 4 mm beside the part's visible side, inside the 1 cm gate: plain
    // point-to-point ICP is pulled towards it, Tukey (k = 3 mm) ignores it.
    let mesh = fandisk();
    let gt = Rng(8).pose();
    let scene = view(&mesh, &gt, 30_000, 3, 0.0);
    let (lo, hi) = scene.bounds().unwrap();
    let mut pts = scene.points.clone();
    let mut r = Rng(99);
    for _ in 0..scene.len() / 2 {
        pts.push(binpick_cloud::Point::new(
            lo.x + (hi.x - lo.x) * r.f() as f32,
            lo.y + (hi.y - lo.y) * r.f() as f32,
            lo.z - 0.004,
        ));
    }
    let scene = PointCloud::from_points(pts);
    let m = model();
    let start = gt * Isometry3::translation(0.002, 0.0, 0.0);
    let run = |kernel| {
        let p = Icp {
            method: IcpMethod::PointToPoint,
            kernel,
            max_correspondence_distance: 0.01,
            max_iterations: 200,
            ..Default::default()
        };
        pose_error(
            &icp(&m.dense, &scene, &start, &p).unwrap().transform,
            &gt,
            &[],
        )
    };
    let (plain, tukey) = (run(RobustKernel::None), run(RobustKernel::Tukey(0.003)));
    eprintln!("plain {plain:?}\ntukey {tukey:?}");
    assert!(
        tukey.translation_m < 5e-4 && tukey.rotation_deg < 0.5,
        "{tukey:?}"
    );
    assert!(
        plain.translation_m > 2.0 * tukey.translation_m,
        "the wall should bias plain ICP"
    );
}

#[test]
fn a_symmetric_box_is_scored_against_its_equivalent_poses() {
    // A 8 x 5 x 3 cm box: 180 degree turns about each axis leave it unchanged.
    let mesh = binpick_cloud::io::TriMesh::cuboid(0.04, 0.025, 0.015);
    let mut syms = Vec::new();
    for axis in [Vector3::x(), Vector3::y(), Vector3::z()] {
        syms.extend(
            binpick_pose::rotational_symmetry(&axis, &nalgebra::Point3::origin(), 2).unwrap(),
        );
    }
    let m = Model::from_mesh(
        &mesh,
        &MeshSampling {
            points: 20_000,
            seed: 2,
            ..Default::default()
        },
        &ModelParams {
            voxel: 0.003,
            ..Default::default()
        },
    )
    .unwrap()
    .with_symmetries(syms);
    let mut r = Rng(31);
    let mut good = 0;
    let mut used = [false; 4];
    for k in 0..8 {
        let gt = r.pose();
        let scene = view(&mesh, &gt, 40_000, 50 + k, 0.0);
        let reg = register_model(
            &m,
            &scene,
            &RegisterParams {
                voxel: 0.003,
                matching: binpick_pose::register::Matching {
                    mutual: std::env::var("MUT").is_ok(),
                    ratio: std::env::var("RATIO").ok().map(|v| v.parse().unwrap()),
                },
                seed: k,
                ..Default::default()
            },
            None,
        )
        .unwrap();
        let plain = pose_error(&reg.transform, &gt, &[]);
        let e = pose_error(&reg.transform, &gt, &m.symmetries);
        eprintln!(
            "pose {k}: {} scene points, fitness {:.3}, ransac {:?}",
            scene.len(),
            reg.icp.fitness,
            reg.ransac.map(|r| (r.iterations, r.inliers, r.fitness))
        );
        eprintln!(
            "pose {k}: plain {:.1} deg, symmetric {:.3} deg {:.3} mm (symmetry {})",
            plain.rotation_deg,
            e.rotation_deg,
            e.translation_m * 1e3,
            e.symmetry
        );
        assert!(e.rotation_deg <= plain.rotation_deg);
        if e.rotation_deg < 1.0 && e.translation_m < 1e-3 {
            used[e.symmetry] = true;
            good += 1;
        } else {
            // A box's faces give FPFH little to hold on to: a wrong pose may win RANSAC, but
            // never silently: it leaves part of the view unexplained.
            assert!(
                reg.icp.fitness < 0.9,
                "a wrong pose with fitness {}",
                reg.icp.fitness
            );
        }
    }
    assert!(good >= 6, "only {good} of 8 box poses recovered");
    assert!(
        used.iter().filter(|&&u| u).count() >= 2,
        "8 random poses should land on more than one equivalent: {used:?}"
    );
}

#[test]
fn a_saved_model_loads_identically_and_registers_the_same() {
    let m = model();
    let dir = std::env::temp_dir().join(format!("binpick-model-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("fandisk.bpm");
    m.save(&path).unwrap();
    let back = Model::load(&path).unwrap();
    assert_eq!(back.to_bytes(), m.to_bytes());
    assert_eq!(back.keypoints, m.keypoints);
    let gt = Rng(3).pose();
    let scene = view(&fandisk(), &gt, 30_000, 7, 0.0);
    let a = register_model(&m, &scene, &params(1), None).unwrap();
    let b = register_model(&back, &scene, &params(1), None).unwrap();
    assert_eq!(a.transform, b.transform);
    // A model registered at another voxel is refused with what to do.
    let e = register_model(
        &m,
        &scene,
        &RegisterParams {
            voxel: 0.005,
            ..params(1)
        },
        None,
    )
    .unwrap_err();
    assert!(e.to_string().contains("rebuild the model"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn truncated_or_corrupt_model_files_are_refused() {
    let mut m = model();
    m.symmetries =
        binpick_pose::rotational_symmetry(&Vector3::z(), &nalgebra::Point3::origin(), 3).unwrap();
    let bytes = m.to_bytes();
    assert_eq!(
        Model::from_bytes(&bytes, "m").unwrap(),
        Model::from_bytes(&bytes, "m").unwrap()
    );
    for cut in [
        0,
        3,
        8,
        12,
        20,
        bytes.len() / 2,
        bytes.len() - 9,
        bytes.len() - 1,
    ] {
        let e = Model::from_bytes(&bytes[..cut], "m.bpm").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("m.bpm: not a usable binpick model file"),
            "{cut}: {e}"
        );
    }
    let mut bad = bytes.clone();
    bad[bytes.len() / 3] ^= 0x40;
    let e = Model::from_bytes(&bad, "m.bpm").unwrap_err();
    assert!(e.to_string().contains("checksum"), "{e}");
    let e = Model::from_bytes(b"ply\nformat ascii 1.0\n", "x.ply").unwrap_err();
    assert!(e.to_string().contains("BPMODEL"), "{e}");
    let e = Model::load("/nonexistent/model.bpm").unwrap_err();
    assert!(e.to_string().contains("/nonexistent/model.bpm"), "{e}");
}

#[test]
fn point_pair_features_recover_noisy_views_within_1_deg_and_1_mm() {
    let m = model()
        .with_ppf(&binpick_pose::register::PpfParams::default())
        .unwrap();
    let mut r = Rng(23);
    let mut worst = (0.0f64, 0.0f64);
    for k in 0..6 {
        let gt = r.pose();
        let scene = view(&fandisk(), &gt, 40_000, 300 + k, 0.0005);
        let p = RegisterParams {
            method: GlobalMethod::Ppf,
            ..params(k)
        };
        let reg = register_model(&m, &scene, &p, None).unwrap();
        assert!(reg.ransac.is_none());
        let e = pose_error(&reg.transform, &gt, &[]);
        eprintln!(
            "ppf pose {k}: {:.3} deg {:.3} mm, fitness {:.3}, {:?}",
            e.rotation_deg,
            e.translation_m * 1e3,
            reg.icp.fitness,
            reg.stages_ms
        );
        worst = (worst.0.max(e.rotation_deg), worst.1.max(e.translation_m));
    }
    assert!(worst.0 < 1.0 && worst.1 < 1e-3, "worst {worst:?}");
}

#[test]
fn a_model_saved_with_its_ppf_table_loads_identically_and_one_without_says_how_to_build_it() {
    let plain = model();
    let m = plain
        .clone()
        .with_ppf(&binpick_pose::register::PpfParams::default())
        .unwrap();
    let bytes = m.to_bytes();
    let back = Model::from_bytes(&bytes, "m.bpm").unwrap();
    assert!(back.to_bytes() == bytes, "the round trip changed the bytes");
    assert!(back.ppf == m.ppf, "the table changed");
    assert!(back.ppf.as_ref().is_some_and(|p| p.validate().is_ok()));
    // Truncations inside the table are refused like any other.
    for cut in [bytes.len() - 100, bytes.len() - 5000] {
        let e = Model::from_bytes(&bytes[..cut], "m.bpm").unwrap_err();
        assert!(
            e.to_string().contains("not a usable binpick model file"),
            "{e}"
        );
    }
    let scene = view(&fandisk(), &Rng(5).pose(), 20_000, 9, 0.0);
    let p = RegisterParams {
        method: GlobalMethod::Ppf,
        ..params(1)
    };
    let e = register_model(&plain, &scene, &p, None).unwrap_err();
    assert!(e.to_string().contains("binpick model --ppf"), "{e}");
    // With an initial pose, PPF is not needed: ICP starts there.
    assert!(register_model(&plain, &scene, &p, Some(Rng(5).pose())).is_ok());
}

/// FNV-1a, the `.bpm` checksum, so that a test can hand the parser a mutated body.
fn with_checksum(body: &[u8]) -> Vec<u8> {
    let sum = body.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &x| {
        (h ^ x as u64).wrapping_mul(0x0100_0000_01b3)
    });
    let mut b = body.to_vec();
    b.extend_from_slice(&sum.to_le_bytes());
    b
}

/// Regression (CI's fuzz run at stop 35, `fuzz/artifacts/bpm/crash-1a546d29`): a PPF table
/// whose step is far below its diameter quantised its distances into `u32::MAX` bins and
/// overflowed (a panic in debug builds, a wrapped, wrong table size in release ones) before
/// the step was checked at all.
#[test]
fn regression_a_ppf_table_with_an_absurd_step_is_refused_before_it_is_quantised() {
    let m = model()
        .with_ppf(&binpick_pose::register::PpfParams::default())
        .unwrap();
    let good = m.ppf.clone().unwrap();
    assert!(good.validate().is_ok());
    for (diameter, step) in [
        (good.diameter, 1e-30),
        (1e30, good.step),
        (good.diameter, f32::NAN),
        (f32::INFINITY, good.step),
        (good.diameter, 0.0),
        (good.diameter, good.step * 2.0),
        // A subnormal diameter: its step underflows to the zero that `distance_step` times it
        // gives, and its bins to infinity (the fuzzer's second input).
        (1e-44, 0.0),
        (1e-44, 1e-45),
    ] {
        let mut t = good.clone();
        (t.diameter, t.step) = (diameter, step);
        let e = t.validate().unwrap_err();
        assert!(e.contains("out of range"), "{diameter} {step}: {e}");
    }
    // The fuzzer's input itself, with a checksum that passes outside fuzzing builds.
    let crash: [u8; 182] = [
        66, 80, 77, 79, 68, 69, 76, 0, 2, 0, 0, 0, 26, 0, 0, 0, 0, 0, 0, 0, 13, 10, 10, 10, 13, 91,
        13, 13, 13, 13, 13, 13, 13, 10, 10, 10, 93, 10, 10, 10, 10, 10, 13, 13, 13, 13, 0, 0, 0, 0,
        0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 26,
        0, 0, 0, 0, 0, 0, 0, 13, 10, 10, 10, 13, 91, 13, 13, 13, 13, 13, 13, 13, 10, 10, 10, 93,
        10, 10, 10, 10, 10, 13, 13, 13, 13, 13, 13, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
        0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 26, 0, 0, 0, 0, 0, 0, 0, 13, 10, 10, 10,
        13, 91, 13, 13, 13, 13, 13, 13, 13, 10, 10, 10, 93, 10, 10, 10, 10, 10, 13, 13, 0, 0,
    ];
    let e = Model::from_bytes(&with_checksum(&crash), "crash.bpm").unwrap_err();
    assert!(e.to_string().starts_with("crash.bpm: "), "{e}");
}
