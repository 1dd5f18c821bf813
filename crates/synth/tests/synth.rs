//! Physics, ground truth, determinism and bad input of the synthetic bins.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::sync::Arc;

use binpick_cloud::io::mesh::TriMesh;
use binpick_synth::dataset::{FrameTruth, frame_dir, write_dataset};
use binpick_synth::generate::{Preset, SynthConfig, build_frame};
use binpick_synth::model::Model;
use binpick_synth::physics::{aolp_distance, diffuse_dolp, specular_dolp};
use binpick_synth::render::{RenderOptions, Rendered, render};
use binpick_synth::scene::{Camera, Environment, Instance, Material, Role, Scene, Texture};
use nalgebra::{Isometry3, Matrix4, Point3, Vector3};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("binpick-synth-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn quiet() -> RenderOptions {
    RenderOptions {
        image_noise: false,
        scanner_noise: false,
        ..RenderOptions::default()
    }
}

fn sphere_scene(material: Material) -> Scene {
    let ball = Arc::new(Model::ball("ball", 0.05).expect("ball"));
    Scene {
        camera: Camera {
            fx: 300.0,
            fy: 300.0,
            cx: 64.0,
            cy: 64.0,
            width: 128,
            height: 128,
        },
        instances: vec![Instance {
            model: ball,
            pose: Isometry3::translation(0.0, 0.0, 0.4),
            material,
            texture: Texture::Plain,
            tint: [1.0; 3],
            role: Role::Object(1),
        }],
        light: Vector3::new(0.0, 0.0, 0.0),
        light_power: 0.8,
        ambient: 0.2,
        light_color: [1.0; 3],
        env: Environment {
            base: 0.5,
            panel: 0.5,
            period: 1.0,
            offset: [0.0, 0.0],
        },
    }
}

/// Zenith (angle between normal and the direction to the camera) and azimuth per pixel, from
/// the normal map and the camera.
fn angles(r: &Rendered, cam: &Camera, i: usize) -> Option<(f64, f64)> {
    let n = Vector3::from(r.normals[i]).cast::<f64>();
    if !n.iter().all(|v| v.is_finite()) {
        return None;
    }
    let v = -cam.ray_dir(i % r.width, i / r.width).normalize();
    Some((n.dot(&v).clamp(-1.0, 1.0).acos(), n.y.atan2(n.x)))
}

fn dolp_aolp(s: &[f32; 3]) -> (f64, f64) {
    let (s0, s1, s2) = (s[0] as f64, s[1] as f64, s[2] as f64);
    (
        if s0 > 0.0 { s1.hypot(s2) / s0 } else { 0.0 },
        (0.5 * s2.atan2(s1)).rem_euclid(std::f64::consts::PI),
    )
}

#[test]
fn sphere_dolp_and_aolp_follow_the_fresnel_curves() {
    let n = 1.5;
    // Diffuse only: DoLP on the diffuse curve, AoLP = azimuth.
    let diffuse = Material {
        ks: 0.0,
        env: 0.0,
        ..Material::plastic(0.7)
    };
    let sc = sphere_scene(diffuse);
    let r = render(&sc, &quiet());
    let mut checked = 0;
    for i in 0..r.ids.len() {
        if r.ids[i] != 1 {
            continue;
        }
        let Some((th, az)) = angles(&r, &sc.camera, i) else {
            continue;
        };
        let (rho, phi) = dolp_aolp(&r.stokes[i]);
        assert!(
            (rho - diffuse_dolp(th, n)).abs() < 1e-4,
            "pixel {i}: {rho} vs {}",
            diffuse_dolp(th, n)
        );
        if rho > 0.01 {
            assert!(
                aolp_distance(phi, az) < 1e-3,
                "pixel {i}: AoLP {phi} vs azimuth {az}"
            );
        }
        checked += 1;
    }
    assert!(
        checked > 3000,
        "the ball should cover the image's centre ({checked} px)"
    );
    // Specular only (the environment's reflection): the specular curve, AoLP = azimuth + 90°.
    let specular = Material {
        albedo: 0.0,
        ks: 0.0,
        env: 1.0,
        ..Material::metal(0.0)
    };
    let sc = sphere_scene(specular);
    let r = render(&sc, &quiet());
    let mut max_rho: f64 = 0.0;
    for i in 0..r.ids.len() {
        let Some((th, az)) = angles(&r, &sc.camera, i).filter(|_| r.ids[i] == 1) else {
            continue;
        };
        let (rho, phi) = dolp_aolp(&r.stokes[i]);
        assert!((rho - specular_dolp(th, n)).abs() < 1e-4, "pixel {i}");
        if rho > 0.01 {
            let want = az + std::f64::consts::FRAC_PI_2;
            assert!(
                aolp_distance(phi, want) < 1e-3,
                "pixel {i}: {phi} vs {want}"
            );
        }
        max_rho = max_rho.max(rho);
    }
    // Brewster's angle (56.3°) lies on the sphere's silhouette band: DoLP close to 1 there.
    assert!(max_rho > 0.98, "max DoLP {max_rho}");
}

fn frame(
    preset: Preset,
    models: Vec<Arc<Model>>,
    objects: usize,
    seed: u64,
) -> (SynthConfig, Rendered, binpick_synth::generate::FrameScene) {
    let mut cfg = SynthConfig::new(preset, models).expect("config");
    cfg.width = 240;
    cfg.height = 180;
    cfg.objects = objects;
    cfg.seed = seed;
    cfg.render = quiet();
    let fs = build_frame(&cfg, 0).expect("frame");
    let r = render(&fs.scene, &cfg.render);
    (cfg, r, fs)
}

#[test]
fn no_pixel_is_more_polarized_than_its_specular_or_diffuse_curve() {
    for preset in [Preset::Procedural, Preset::TransparentSpoofs] {
        let (cfg, r, _) = frame(preset, vec![], 10, 3);
        let cam = cfg.camera();
        let mut n = 0;
        for i in 0..r.ids.len() {
            let Some((th, _)) = angles(&r, &cam, i) else {
                continue;
            };
            let (rho, _) = dolp_aolp(&r.stokes[i]);
            // A mix of specular and diffuse light is at most as polarized as the more polarized
            // part: the specular curve, except at grazing angles (above about 83° for n = 1.5) where the diffuse
            // curve overtakes it.
            let bound = specular_dolp(th, 1.5).max(diffuse_dolp(th, 1.5));
            assert!(rho <= bound + 1e-4, "{preset:?} pixel {i}: {rho} at {th}");
            n += 1;
        }
        assert!(n > r.ids.len() / 2);
        // And the polarizer images obey I0 + I90 = I45 + I135 (= s0).
        for i in 0..r.ids.len() {
            let c = |k: usize| r.channels[k][i] as f64;
            assert!((c(0) + c(2) - c(1) - c(3)).abs() < 1e-3 * (1.0 + c(0) + c(2)));
            assert!((c(0) + c(2) - r.stokes[i][0] as f64).abs() < 1e-3 * (1.0 + c(0) + c(2)));
        }
    }
}

fn point_triangle_distance(
    p: &Vector3<f64>,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    c: &Vector3<f64>,
) -> f64 {
    // Ericson's closest point on a triangle.
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return (p - a).norm();
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return (p - b).norm();
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (p - (a + ab * v)).norm();
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return (p - c).norm();
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (p - (a + ac * w)).norm();
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (p - (b + (c - b) * w)).norm();
    }
    let denom = 1.0 / (va + vb + vc);
    let (v, w) = (vb * denom, vc * denom);
    (p - (a + ab * v + ac * w)).norm()
}

fn mesh_distance(m: &TriMesh, p: &Vector3<f64>) -> f64 {
    m.faces
        .iter()
        .map(|f| {
            let v = |k: usize| m.vertices[f[k] as usize].coords.cast::<f64>();
            point_triangle_distance(p, &v(0), &v(1), &v(2))
        })
        .fold(f64::INFINITY, f64::min)
}

fn fandisk() -> Arc<Model> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/meshes/fandisk.obj");
    let m =
        binpick_cloud::io::read_mesh(&path, &binpick_cloud::io::mesh::MeshOptions { scale: 0.02 })
            .expect("fandisk fixture");
    Arc::new(Model::from_mesh("fandisk", m).expect("model"))
}

/// Every valid point of instance k, moved by the inverse of its pose, lies on its mesh: exactly
/// without scanner noise, within the noise model with it.
#[test]
fn cloud_points_lie_on_their_meshes() {
    for noisy in [false, true] {
        let mut cfg = SynthConfig::new(Preset::Parts, vec![fandisk()]).expect("config");
        cfg.width = 200;
        cfg.height = 150;
        cfg.objects = 6;
        cfg.render.scanner_noise = noisy;
        let fs = build_frame(&cfg, 0).expect("frame");
        let r = render(&fs.scene, &cfg.render);
        let mut dists = Vec::new();
        for (i, p) in r.points.iter().enumerate().step_by(3) {
            let id = r.ids[i];
            if id == 0 || !p[0].is_finite() {
                continue;
            }
            let &(k, _, _) = fs
                .objects
                .iter()
                .find(|o| o.1 == id)
                .expect("id of an object");
            let inst = &fs.scene.instances[k];
            let local = inst.pose.inverse() * Point3::from(Vector3::from(*p).cast::<f64>());
            dists.push(mesh_distance(&inst.model.mesh, &local.coords));
        }
        assert!(dists.len() > 200, "too few object points ({})", dists.len());
        dists.sort_by(f64::total_cmp);
        let q = |f: f64| dists[((dists.len() - 1) as f64 * f) as usize];
        if noisy {
            // sigma = 0.2 mm + 0.4 mm z^2 at ~0.7 m: about 0.4 mm; 0.2 % outliers.
            assert!(q(0.5) < 0.0006, "median {}", q(0.5));
            assert!(q(0.98) < 0.002, "98th percentile {}", q(0.98));
        } else {
            assert!(q(1.0) < 2e-5, "worst {}", q(1.0));
        }
    }
}

fn read_ids(path: &Path) -> (usize, usize, Vec<u16>) {
    let l = binpick_image::image::read_png(path).expect("ids png");
    assert_eq!(l.bit_depth, 16);
    (
        l.image.width,
        l.image.height,
        l.image.data.iter().map(|&v| v as u16).collect(),
    )
}

#[test]
fn coco_masks_boxes_and_visible_fractions_agree_with_the_id_image() {
    let dir = tmp("coco");
    let mut cfg = SynthConfig::new(Preset::Procedural, vec![]).expect("config");
    cfg.width = 200;
    cfg.height = 150;
    cfg.objects = 12;
    let sum = write_dataset(&dir, &cfg, 2, &mut |_, _| {}).expect("dataset");
    let coco = binpick_seg2d::coco::CocoDataset::load(dir.join("coco.json")).expect("coco loads");
    assert_eq!(coco.images.len(), 2);
    assert_eq!(coco.annotations.len(), sum.annotations);
    assert_eq!(coco.categories.len(), 3);
    let raw: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("coco.json")).expect("read"))
            .expect("json");
    for (f, img) in coco.images.iter().enumerate() {
        let fd = frame_dir(&dir, f);
        let (w, h, ids) = read_ids(&fd.join("instances.png"));
        assert_eq!((w, h), (img.width, img.height));
        let rgb = std::fs::read(fd.join("rgb.png")).expect("rgb.png beside intensity.png");
        let grey = binpick_image::image::decode_intensity(&rgb, "rgb.png").expect("rgb.png");
        assert_eq!((grey.width, grey.height), (w, h));
        let gt: FrameTruth =
            serde_json::from_str(&std::fs::read_to_string(fd.join("gt.json")).expect("gt"))
                .expect("gt json");
        let anns: Vec<(usize, &binpick_seg2d::coco::CocoAnnotation)> = coco
            .annotations
            .iter()
            .enumerate()
            .filter(|(_, a)| a.image_id == img.id)
            .collect();
        let mut covered = 0u64;
        for (j, a) in &anns {
            let id = raw["annotations"][*j]["instance_id"]
                .as_u64()
                .expect("instance_id") as u16;
            let mask = binpick_seg2d::coco::segmentation_mask(a, "coco.json").expect("mask");
            let want: Vec<bool> = ids.iter().map(|&v| v == id).collect();
            assert_eq!(mask.bits, want, "mask of instance {id}");
            assert_eq!(a.bbox, Some(mask.bbox()));
            assert_eq!(a.area, mask.area() as f64);
            let o = gt.instances.iter().find(|o| o.id == id).expect("in gt");
            assert_eq!(o.visible_pixels, mask.area());
            assert!(o.visible_fraction > 0.0 && o.visible_fraction <= 1.0);
            covered += mask.area();
        }
        assert_eq!(covered, ids.iter().filter(|&&v| v != 0).count() as u64);
        // Hidden objects have no annotation, visible ones one each.
        let visible = gt.instances.iter().filter(|o| o.visible_pixels > 0).count();
        assert_eq!(anns.len(), visible);
        // Poses are rigid.
        for o in &gt.instances {
            let m = Matrix4::from_fn(|i, j| o.pose[i][j]);
            let r = m.fixed_view::<3, 3>(0, 0);
            assert!((r.transpose() * r - nalgebra::Matrix3::identity()).norm() < 1e-6);
        }
    }
    // The cell is written with a mesh per model.
    let cell = std::fs::read_to_string(dir.join("cell.toml")).expect("cell");
    assert!(cell.contains("[models.ball]") && cell.contains("suction-00"));
    assert!(dir.join("models/cup.stl").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

fn all_bytes(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let mut es: Vec<_> = std::fs::read_dir(&d)
            .expect("dir")
            .flatten()
            .map(|e| e.path())
            .collect();
        es.sort();
        for p in es {
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).expect("prefix").display().to_string();
                out.push((rel, std::fs::read(&p).expect("file")));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn same_seed_same_bytes_on_one_or_many_threads_and_other_seeds_differ() {
    let mut cfg = SynthConfig::new(Preset::TransparentSpoofs, vec![]).expect("config");
    cfg.width = 160;
    cfg.height = 120;
    cfg.objects = 6;
    let write = |dir: &Path, cfg: &SynthConfig, threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        pool.install(|| write_dataset(dir, cfg, 1, &mut |_, _| {}))
            .expect("dataset");
        all_bytes(dir)
    };
    let (a, b, c) = (tmp("det-a"), tmp("det-b"), tmp("det-c"));
    let one = write(&a, &cfg, 1);
    let three = write(&b, &cfg, 3);
    assert_eq!(one.len(), three.len());
    for (x, y) in one.iter().zip(&three) {
        assert_eq!(x.0, y.0);
        assert!(x.1 == y.1, "{} differs between 1 and 3 threads", x.0);
    }
    cfg.seed = 2;
    let other = write(&c, &cfg, 2);
    let gt = |v: &[(String, Vec<u8>)]| {
        v.iter()
            .find(|(n, _)| n.ends_with("gt.json"))
            .map(|(_, b)| b.clone())
            .expect("gt.json")
    };
    assert_ne!(
        gt(&one),
        gt(&other),
        "another seed should give another pile"
    );
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn piled_balls_rest_in_contact_without_interpenetrating() {
    let ball = Arc::new(Model::ball("ball", 0.03).expect("ball"));
    let r = 0.03f64;
    let mut cfg = SynthConfig::new(Preset::Parts, vec![ball]).expect("config");
    cfg.objects = 25;
    cfg.width = 64;
    cfg.height = 48;
    let fs = build_frame(&cfg, 0).expect("frame");
    assert!(
        fs.max_penetration < 0.001,
        "penetration {}",
        fs.max_penetration
    );
    let centres: Vec<Vector3<f64>> = fs
        .objects
        .iter()
        .map(|&(k, _, _)| fs.scene.instances[k].pose.translation.vector)
        .collect();
    assert!(
        centres.len() >= 23,
        "{} of 25 stayed in the bin",
        centres.len()
    );
    let bin_from_cam = cfg.bin_pose().inverse();
    let mut touching = 0;
    for (i, a) in centres.iter().enumerate() {
        let mut nearest = f64::INFINITY;
        for (j, b) in centres.iter().enumerate() {
            if i != j {
                let d = (a - b).norm();
                assert!(
                    d > 2.0 * r - 0.002,
                    "balls {i} and {j} overlap: centres {d:.4} m apart"
                );
                nearest = nearest.min(d);
            }
        }
        let z = (bin_from_cam * Point3::from(*a)).z;
        // Resting: on the floor (z = r) or on another ball.
        if (z - r).abs() < 0.003 || nearest < 2.0 * r + 0.003 {
            touching += 1;
        }
    }
    assert_eq!(
        touching,
        centres.len(),
        "every ball rests on the floor or on another ball"
    );
}

#[test]
fn bad_settings_are_refused_with_a_reason() {
    let mut cfg = SynthConfig::new(Preset::Procedural, vec![]).expect("config");
    cfg.width = 4;
    assert!(build_frame(&cfg, 0).is_err());
    cfg.width = 64;
    cfg.objects = 10_000;
    let e = build_frame(&cfg, 0).map(|_| ()).map_err(|e| e.to_string());
    assert!(
        e.as_ref().is_err_and(|m| m.contains("at most 200")),
        "{e:?}"
    );
    cfg.objects = 3;
    cfg.camera_height = 0.1;
    assert!(build_frame(&cfg, 0).is_err());
    // A mesh in millimetres read as metres is too big for the bin.
    let big = Arc::new(Model::cuboid("big", [5.0, 5.0, 5.0]).expect("box"));
    let cfg = SynthConfig::new(Preset::Parts, vec![big]).expect("config");
    let e = build_frame(&cfg, 0).map(|_| ()).map_err(|e| e.to_string());
    assert!(
        e.as_ref().is_err_and(|m| m.contains("millimetres")),
        "{e:?}"
    );
    assert!(SynthConfig::new(Preset::Parts, vec![]).is_err());
    assert!(Preset::parse("glass").is_err());
    let dir = tmp("count0");
    let cfg = SynthConfig::new(Preset::Procedural, vec![]).expect("config");
    assert!(write_dataset(&dir, &cfg, 0, &mut |_, _| {}).is_err());
}

/// A cell for `synth --cell`: the example cell's robot and gripper, a 60 x 45 x 25 cm bin seen
/// at a slant, and a 160 x 120 camera (or none).
fn big_bin_cell(dir: &Path, camera: bool, bin_z: f64) -> PathBuf {
    let example = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/cells/example.toml"),
    )
    .expect("example cell");
    let start = example.find("[bin]").expect("[bin]");
    let end = example.find("[robot]").expect("[robot]");
    let mut text = format!(
        "{}[bin]\ninner_size = [0.60, 0.45, 0.25]\nwall_thickness = 0.012\n\
         pose = {{ position = [0.03, -0.02, {bin_z}], rpy_deg = [165.0, 8.0, 20.0] }}\n\n{}",
        &example[..start],
        &example[end..]
    );
    if camera {
        text.push_str(
            "\n[camera]\nfx = 150.0\nfy = 152.0\ncx = 81.5\ncy = 58.0\nwidth = 160\nheight = 120\n",
        );
    }
    std::fs::create_dir_all(dir).expect("dir");
    let p = dir.join("cell.toml");
    std::fs::write(&p, text).expect("cell");
    p
}

/// `synth --cell`: the cell's camera and bin replace the built-in ones, so a part wider than the
/// built-in bin's 30 cm floor (refused there) is dropped into the cell's bin, inside its walls,
/// seen through its camera, and the data set's cell.toml keeps that camera and bin.
#[test]
fn a_cells_camera_and_bin_take_parts_the_built_in_bin_refuses() {
    use binpick_synth::generate::{CellView, SynthOptions};
    let dir = tmp("cell");
    let cell_path = big_bin_cell(&dir, true, 1.3);
    // A 34 x 8 x 4 cm slab: 0.35 m across.
    let slab = Arc::new(Model::cuboid("slab", [0.17, 0.04, 0.02]).expect("slab"));
    let mut built_in = SynthConfig::new(Preset::Parts, vec![slab.clone()]).expect("config");
    built_in.objects = 4;
    let e = build_frame(&built_in, 0)
        .map(|_| ())
        .map_err(|e| e.to_string());
    assert!(e.as_ref().is_err_and(|m| m.contains("floor")), "{e:?}");

    let view = CellView::load(&cell_path).expect("cell view");
    let mut cfg = built_in
        .with_cell(view.clone())
        .expect("the cell's bin takes it");
    cfg.render.image_noise = false;
    cfg.render.scanner_noise = false;
    assert_eq!((cfg.width, cfg.height), (160, 120));
    assert_eq!(cfg.camera(), view.camera);
    assert_eq!(cfg.bin_pose(), view.bin_pose);
    assert_eq!(cfg.bin.inner, [0.60, 0.45, 0.25]);

    let out = dir.join("set");
    write_dataset(&out, &cfg, 1, &mut |_, _| {}).expect("rendered");
    let gt: FrameTruth = serde_json::from_str(
        &std::fs::read_to_string(frame_dir(&out, 0).join("gt.json")).expect("truth"),
    )
    .expect("truth json");
    assert_eq!(gt.camera, view.camera);
    let to_bin = view.bin_pose.inverse();
    let mut seen = 0;
    for o in &gt.instances {
        let m = Matrix4::from_fn(|i, j| o.pose[i][j]);
        let c = to_bin * Point3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
        assert!(
            c.x.abs() < 0.30 && c.y.abs() < 0.225 && c.z > 0.0 && c.z < 0.25 + 0.35,
            "instance {} at {c:?} in the bin frame, outside the cell's bin",
            o.id
        );
        seen += usize::from(o.visible_pixels > 50);
    }
    assert_eq!(gt.instances.len(), 4);
    assert!(seen >= 2, "{seen} of 4 slabs seen by the cell's camera");
    // The data set's cell keeps the camera and the bin.
    let written = binpick_grasp::Cell::load(out.join("cell.toml")).expect("written cell");
    assert_eq!(written.file.camera, Some(view.camera));
    assert_eq!(written.file.bin.inner_size, [0.60, 0.45, 0.25]);
    let d = written.bin_pose.inverse() * view.bin_pose;
    assert!(d.translation.vector.norm() < 1e-9 && d.rotation.angle() < 1e-9);

    // Through the options, as `binpick synth --cell` builds it: the same configuration.
    let mesh = dir.join("slab.stl");
    std::fs::write(
        &mesh,
        binpick_cloud::io::mesh::encode_stl_binary(&slab.mesh),
    )
    .expect("stl");
    let opts = SynthOptions {
        meshes: vec![mesh],
        cell: Some(cell_path),
        ..Default::default()
    };
    let c = opts.config().expect("options with a cell");
    assert_eq!((c.width, c.height, c.camera()), (160, 120, view.camera));
}

/// A cell the camera cannot see the bin from, or with no camera, is refused with what to fix.
#[test]
fn a_cell_without_a_camera_or_with_the_bin_behind_it_is_refused() {
    use binpick_synth::generate::CellView;
    let dir = tmp("badcell");
    let e = CellView::load(&big_bin_cell(&dir.join("a"), false, 1.3))
        .map(|_| ())
        .map_err(|e| e.to_string());
    assert!(e.as_ref().is_err_and(|m| m.contains("[camera]")), "{e:?}");
    let behind = CellView::load(&big_bin_cell(&dir.join("b"), true, -1.0)).expect("parses");
    let cfg = SynthConfig::new(Preset::Procedural, vec![]).expect("config");
    let e = cfg.with_cell(behind).map(|_| ()).map_err(|e| e.to_string());
    assert!(
        e.as_ref()
            .is_err_and(|m| m.contains("does not see the bin")),
        "{e:?}"
    );
    let missing = CellView::load(&dir.join("none.toml"))
        .map(|_| ())
        .map_err(|e| e.to_string());
    assert!(
        missing.as_ref().is_err_and(|m| m.contains("none.toml")),
        "{missing:?}"
    );
}

/// A 6 cm cube 0.4 m ahead, one vertex colour for all its corners, under quiet rendering.
fn cube_scene(color: Option<[u8; 3]>, tint: [f32; 3]) -> Scene {
    let mut m = Model::cuboid("cube", [0.03; 3]).unwrap();
    if let Some(c) = color {
        m = m.with_vertex_colors(&[c; 8]).unwrap();
    }
    let mut s = sphere_scene(Material::plastic(0.8));
    s.instances[0].model = Arc::new(m);
    s.instances[0].pose = Isometry3::new(Vector3::new(0.0, 0.0, 0.4), Vector3::new(0.3, 0.4, 0.0));
    s.instances[0].tint = tint;
    s
}

/// Mean (R, G, B, intensity) over the object's pixels.
fn object_means(r: &Rendered) -> [f64; 4] {
    let mut sum = [0.0f64; 4];
    let mut n = 0.0;
    for (i, &id) in r.ids.iter().enumerate() {
        if id == 1 {
            for (s, &v) in sum.iter_mut().zip(&r.rgb[i]) {
                *s += v as f64;
            }
            sum[3] += 0.5 * r.stokes[i][0] as f64;
            n += 1.0;
        }
    }
    assert!(n > 100.0, "the cube covers {n} pixels");
    sum.map(|v| v / n)
}

#[test]
fn vertex_colours_tint_rgb_and_their_luminance_darkens_the_grey_images() {
    let opts = quiet();
    let white = object_means(&render(&cube_scene(None, [1.0; 3]), &opts));
    // A colourless surface: R = G = B = the intensity.
    for c in 0..3 {
        assert!((white[c] - white[3]).abs() < 1e-3 * white[3], "{white:?}");
    }
    // Pure red vertices (sRGB 255, 0, 0): rgb is red, the grey images see its luminance.
    let red = object_means(&render(&cube_scene(Some([255, 0, 0]), [1.0; 3]), &opts));
    assert!(red[1] < 0.2 * red[0] && red[2] < 0.2 * red[0], "{red:?}");
    // The grey image is the rgb's luminance (the highlights are white, so not quite 0.2126).
    let lum = |m: &[f64; 4]| 0.2126 * m[0] + 0.7152 * m[1] + 0.0722 * m[2];
    assert!((lum(&red) - red[3]).abs() < 1e-3 * red[3], "{red:?}");
    assert!(
        red[3] / white[3] > 0.2126 && red[3] / white[3] < 0.3,
        "grey ratio {}",
        red[3] / white[3]
    );
    // A tint of luminance 1 colours rgb and leaves the grey images exactly as they were.
    let tint = [1.6f32, 0.85, 0.6];
    let l = 0.2126 * tint[0] + 0.7152 * tint[1] + 0.0722 * tint[2];
    let tint = tint.map(|v| v / l);
    let tinted = render(&cube_scene(None, tint), &opts);
    assert_eq!(
        tinted.stokes,
        render(&cube_scene(None, [1.0; 3]), &opts).stokes
    );
    let t = object_means(&tinted);
    assert!(t[0] > 1.3 * t[1] && t[1] > t[2], "{t:?}");
    assert!((lum(&t) - t[3]).abs() < 1e-3 * t[3], "{t:?}");
}

#[test]
fn a_coloured_light_colours_what_it_lights_and_not_the_grey_images() {
    let opts = quiet();
    let white = cube_scene(None, [1.0; 3]);
    let mut warm = white.clone();
    let c = [1.4f32, 0.95, 0.6];
    let l = 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2];
    warm.light_color = c.map(|v| v / l);
    let (rw, rc) = (render(&white, &opts), render(&warm, &opts));
    assert_eq!(rw.stokes, rc.stokes, "the grey images see white light");
    let (w, t) = (object_means(&rw), object_means(&rc));
    assert!(t[0] > 1.15 * w[0] && t[2] < 0.85 * w[2], "{w:?} {t:?}");
    // The ambient light stays white: the shift is less than the light's own.
    assert!(t[0] / t[2] < c[0] as f64 / c[2] as f64, "{t:?}");
}

#[test]
fn randomised_backdrops_draw_each_frames_intrinsics_about_the_cells() {
    use binpick_synth::generate::Backdrop;
    let mut cfg = SynthConfig::new(Preset::Parts, vec![fandisk()]).expect("config");
    cfg.width = 160;
    cfg.height = 120;
    cfg.objects = 3;
    let base = cfg.camera();
    assert_eq!(
        build_frame(&cfg, 0).unwrap().scene.camera,
        base,
        "standard: the cell's"
    );
    cfg.backdrop = Backdrop::Tabletop;
    let mut focals = Vec::new();
    for f in 0..6 {
        let cam = build_frame(&cfg, f).unwrap().scene.camera;
        assert_eq!(cam, build_frame(&cfg, f).unwrap().scene.camera, "seeded");
        let k = cam.fx / base.fx;
        assert!((0.85..=1.15).contains(&k), "frame {f}: {cam:?}");
        assert!((cam.fy / base.fy / k - 1.0).abs() <= 0.0101, "{cam:?}");
        assert!((cam.cx - base.cx).abs() <= 0.03 * 160.0 + 1e-9, "{cam:?}");
        assert!((cam.cy - base.cy).abs() <= 0.03 * 120.0 + 1e-9, "{cam:?}");
        assert_eq!((cam.width, cam.height), (160, 120));
        focals.push(cam.fx);
    }
    focals.dedup();
    assert!(focals.len() > 3, "{focals:?}");
}

#[test]
fn a_mesh_files_vertex_colours_are_read_and_a_wrong_count_is_refused() {
    // A PLY tetrahedron with one colour per vertex, through the mesh reader.
    let d = tmp("colours");
    std::fs::create_dir_all(&d).unwrap();
    let ply = d.join("tetra.ply");
    std::fs::write(
        &ply,
        "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\nelement face 4\n\
         property list uchar int vertex_indices\nend_header\n\
         0 0 0 0 0 255\n60 0 0 0 0 255\n0 60 0 0 0 255\n0 0 60 0 0 255\n\
         3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n",
    )
    .unwrap();
    let m = Model::from_mesh_file(&ply, 0.001).unwrap();
    let c = m.colors.as_ref().unwrap();
    assert_eq!(c.len(), 4);
    assert!(c.iter().all(|v| v[2] == 1.0 && v[0] == 0.0));
    let e = Model::cuboid("cube", [0.03; 3])
        .unwrap()
        .with_vertex_colors(&[[1, 2, 3]; 3])
        .unwrap_err()
        .to_string();
    assert!(e.contains("3 vertex colours for 8 vertices"), "{e}");
}

#[test]
fn the_random_backdrop_varies_view_bin_and_distractors_and_the_standard_keeps_the_cells_view() {
    use binpick_synth::generate::Backdrop;
    let mut cfg = SynthConfig::new(Preset::Parts, vec![fandisk()]).expect("config");
    cfg.width = 160;
    cfg.height = 120;
    cfg.objects = 4;
    let standard: Vec<_> = (0..3).map(|f| build_frame(&cfg, f).unwrap()).collect();
    cfg.backdrop = Backdrop::Random;
    let (mut bins, mut views) = (0, Vec::new());
    for f in 0..8 {
        let fs = build_frame(&cfg, f).unwrap();
        let again = build_frame(&cfg, f).unwrap();
        assert_eq!(fs.bin_pose, again.bin_pose, "seeded");
        let count = |r: Role| fs.scene.instances.iter().filter(|i| i.role == r).count();
        assert!((2..=9).contains(&count(Role::Distractor)), "frame {f}");
        assert_eq!(fs.objects.len(), 4, "distractors are not objects");
        let ids: Vec<u16> = fs.objects.iter().map(|o| o.1).collect();
        assert_eq!(ids, vec![1, 2, 3, 4]);
        bins += count(Role::Bin);
        // The viewpoint: tilted and moved, but the camera still looks at the floor's centre
        // from 0.7-1.25 times the cell's distance.
        let z = fs.bin_pose.translation.vector.norm() / cfg.bin_pose().translation.vector.norm();
        assert!((0.69..=1.26).contains(&z), "distance ratio {z}");
        views.push(fs.bin_pose);
    }
    assert!(
        (1..8).contains(&bins),
        "the bin is drawn in some frames, not all: {bins}"
    );
    assert!(views.windows(2).all(|w| w[0] != w[1]));
    // The standard backdrop's frames are what they were before: the same bin pose, no
    // distractors.
    cfg.backdrop = Backdrop::Standard;
    for (f, s) in standard.iter().enumerate() {
        let fs = build_frame(&cfg, f).unwrap();
        assert_eq!(fs.bin_pose, cfg.bin_pose());
        assert_eq!(fs.scene.instances.len(), s.scene.instances.len());
        assert!(
            fs.scene
                .instances
                .iter()
                .all(|i| i.role != Role::Distractor)
        );
    }
}

#[test]
fn sensor_effects_are_seeded_and_keep_a_flat_image_flat_in_the_centre() {
    use binpick_synth::dataset::{Tone, sensor_effects};
    let flat = vec![[100.0f32; 3]; 40 * 30];
    let (a, ta) = sensor_effects(&flat, 40, 30, 9);
    let (b, tb) = sensor_effects(&flat, 40, 30, 9);
    assert_eq!((a.clone(), ta), (b, tb));
    assert!((0.8..=1.25).contains(&ta.gamma));
    assert!((0.0..=Tone::MAX_CONTRAST).contains(&ta.contrast));
    // Vignetting only darkens towards the corners; blur keeps a flat field flat.
    let centre = a[15 * 40 + 20];
    let corner = a[0];
    for c in 0..3 {
        assert!(corner[c] <= centre[c] + 1e-3, "{corner:?} {centre:?}");
        // Metered to 18 % grey (45.9 of 255), then exposure 0.6-1.5 and white balance 0.8-1.2.
        assert!(
            (0.18 * 255.0 * 0.48..=0.18 * 255.0 * 1.8).contains(&centre[c]),
            "{centre:?}"
        );
    }
    // Auto-exposure: a scene four times darker comes out the same.
    let dark = vec![[25.0f32; 3]; 40 * 30];
    let (d, _) = sensor_effects(&dark, 40, 30, 9);
    for (p, q) in a.iter().zip(&d) {
        for c in 0..3 {
            assert!((p[c] - q[c]).abs() < 1e-2 * p[c].max(1.0), "{p:?} {q:?}");
        }
    }
    // Saturation scales the colour about its luminance, one factor of 0.8-1.5 for all three
    // channels, drawn per seed: a colour of the grey's luminance, divided by the grey, shows it.
    let colour = [
        150.0f32,
        90.0,
        (100.0 - 0.2126 * 150.0 - 0.7152 * 90.0) / 0.0722,
    ];
    let mut factors = Vec::new();
    for seed in 0..8 {
        let (g, _) = sensor_effects(&flat, 40, 30, seed);
        let (s, _) = sensor_effects(&vec![colour; 40 * 30], 40, 30, seed);
        let (g, s) = (g[15 * 40 + 20], s[15 * 40 + 20]);
        let k = [0, 1, 2].map(|c| (s[c] / g[c] * 100.0 - 100.0) / (colour[c] - 100.0));
        for c in 0..3 {
            assert!(
                (0.8..=1.5).contains(&k[c]) && (k[c] - k[0]).abs() < 1e-3,
                "{k:?}"
            );
        }
        factors.push(k[0]);
    }
    let spread = factors.iter().cloned().fold(f32::MIN, f32::max)
        - factors.iter().cloned().fold(f32::MAX, f32::min);
    assert!(spread > 0.2, "{factors:?}");
    let (other, _) = sensor_effects(&flat, 40, 30, 10);
    assert_ne!(a, other);
}

#[test]
fn a_cameras_tone_curve_keeps_black_white_and_mid_grey_and_steepens_the_mid_tones() {
    use binpick_synth::dataset::Tone;
    // Linear 54.6 of 255 is sRGB 0.5, mid grey.
    let mid = 0.2140f32 * 255.0;
    let bare = Tone::IDENTITY;
    assert_eq!((bare.encode(0.0), bare.encode(255.0)), (0, 255));
    assert!((f32::from(bare.encode(mid)) - 127.5).abs() <= 1.0);
    let ramp: Vec<f32> = (0..=255).map(|i| i as f32).collect();
    let levels = |t: &Tone| {
        ramp.iter()
            .map(|&v| f32::from(t.encode(v)))
            .collect::<Vec<_>>()
    };
    let bare_levels = levels(&bare);
    for k in [2.0f32, 4.0, Tone::MAX_CONTRAST] {
        let t = Tone {
            gamma: 1.0,
            contrast: k,
        };
        let l = levels(&t);
        assert_eq!((l[0], l[255]), (0.0, 255.0), "k {k}");
        assert!((f32::from(t.encode(mid)) - 127.5).abs() <= 1.0, "k {k}");
        assert!(l.windows(2).all(|w| w[0] <= w[1]), "not monotonic at k {k}");
        // Darker below mid grey and lighter above it than the bare encoding.
        for (i, (&a, &b)) in l.iter().zip(&bare_levels).enumerate() {
            if b < 120.0 {
                assert!(a <= b, "k {k}: level {i} {a} > {b}");
            } else if b > 136.0 {
                assert!(a >= b, "k {k}: level {i} {a} < {b}");
            }
        }
        // The slope at mid grey, in sRGB levels over sRGB levels, is k / (4 (2 s(k/2) - 1)).
        let s = |x: f32| 1.0 / (1.0 + (-x).exp());
        let want = k / (4.0 * (2.0 * s(k / 2.0) - 1.0));
        let at = |srgb: f32| {
            // The linear value of an sRGB level.
            let v = srgb / 255.0;
            255.0 * ((v + 0.055) / 1.055).powf(2.4)
        };
        let slope = (f32::from(t.encode(at(148.0))) - f32::from(t.encode(at(108.0)))) / 40.0;
        assert!(
            (slope - want).abs() < 0.08,
            "k {k}: slope {slope}, want {want}"
        );
    }
}

#[test]
fn a_meshs_own_colours_are_not_darkened_again_on_randomised_backdrops() {
    use binpick_synth::generate::Backdrop;
    use binpick_synth::scene::MaterialKind;
    // The regression: LM-O's scanned colours were drawn as metal (dark, mirror-like) three
    // parts in ten and at albedo 0.35-0.85 otherwise, so a white can rendered mid grey.
    let coloured = Arc::new(
        Model::cuboid("painted", [0.02, 0.015, 0.01])
            .unwrap()
            .with_vertex_colors(&[[200, 60, 40]; 8])
            .unwrap(),
    );
    let plain = Arc::new(Model::cuboid("plain", [0.02, 0.015, 0.01]).unwrap());
    for backdrop in [Backdrop::Random, Backdrop::Tabletop] {
        let mut cfg =
            SynthConfig::new(Preset::Parts, vec![coloured.clone(), plain.clone()]).expect("config");
        cfg.width = 160;
        cfg.height = 120;
        cfg.objects = 6;
        cfg.backdrop = backdrop;
        let (mut n_coloured, mut plain_metal) = (0, 0);
        for frame in 0..12 {
            let fs = build_frame(&cfg, frame).expect("frame");
            for inst in &fs.scene.instances {
                if !matches!(inst.role, Role::Object(_)) {
                    continue;
                }
                if inst.model.name == "painted" {
                    n_coloured += 1;
                    let m = &inst.material;
                    assert_eq!(m.kind, MaterialKind::Plastic, "{backdrop:?}");
                    assert!((0.8..=1.0).contains(&m.albedo), "{backdrop:?} {m:?}");
                    assert!(m.ks <= 0.25 && m.env <= 0.12, "{backdrop:?} {m:?}");
                } else if inst.material.kind == MaterialKind::Metal {
                    plain_metal += 1;
                }
            }
        }
        assert!(n_coloured > 10, "{backdrop:?}: {n_coloured} coloured parts");
        // Colourless parts still draw plastic or metal.
        assert!(plain_metal > 0, "{backdrop:?}");
    }
}

#[test]
fn the_tabletop_backdrop_stands_and_lays_parts_on_the_table_seen_from_all_heights() {
    use binpick_synth::generate::Backdrop;
    // A tall box (stable standing on its end) and fandisk; 8 parts a frame.
    let tall = Arc::new(Model::cuboid("tall", [0.02, 0.015, 0.04]).expect("box"));
    let mut cfg = SynthConfig::new(Preset::Parts, vec![tall, fandisk()]).expect("config");
    cfg.width = 160;
    cfg.height = 120;
    cfg.objects = 8;
    cfg.backdrop = Backdrop::Tabletop;
    let up = Vector3::z();
    let (mut standing, mut boxes, mut elevations) = (0, 0, Vec::new());
    let mut distractors = 0;
    for f in 0..8 {
        let fs = build_frame(&cfg, f).unwrap();
        assert_eq!(
            fs.bin_pose,
            build_frame(&cfg, f).unwrap().bin_pose,
            "seeded"
        );
        let count = |r: Role| fs.scene.instances.iter().filter(|i| i.role == r).count();
        assert_eq!(count(Role::Bin), 0, "frame {f}: no bin on a desk");
        distractors += count(Role::Distractor);
        assert!(
            fs.objects.len() >= 4,
            "frame {f}: {} parts",
            fs.objects.len()
        );
        let table_from_cam = fs.bin_pose.inverse();
        // The table's top is the plane z = 0 the parts rest on.
        let table = fs.scene.instances.iter().find(|i| i.role == Role::Table);
        let top = (table_from_cam * table.expect("a table").pose)
            .translation
            .z
            + 0.01;
        assert!(top.abs() < 1e-9, "frame {f}: table top at {top}");
        let mut lowest_overall = f64::INFINITY;
        for &(k, _, mi) in &fs.objects {
            let inst = &fs.scene.instances[k];
            let pose = table_from_cam * inst.pose;
            let low = inst
                .model
                .mesh
                .vertices
                .iter()
                .map(|v| (pose * v.cast::<f64>()).z)
                .fold(f64::INFINITY, f64::min);
            assert!(
                low > -0.002,
                "frame {f}: part {k} sinks {low:.4} m into the table"
            );
            lowest_overall = lowest_overall.min(low);
            if mi == 0 {
                boxes += 1;
                if (pose.rotation * up).dot(&up) > 0.995 {
                    standing += 1;
                }
            }
        }
        assert!(
            lowest_overall < 0.002,
            "frame {f}: something rests on the table"
        );
        assert!(
            fs.max_penetration < 0.002,
            "frame {f}: {}",
            fs.max_penetration
        );
        // The camera is above the table, 0.4-1.5 m from a point near the parts, and looks at it.
        let eye = table_from_cam.translation.vector;
        assert!(eye.z > 0.0, "frame {f}: camera under the table");
        let centre = fs.bin_pose * Point3::origin();
        assert!(
            centre.z > 0.2 && centre.z < 1.9,
            "frame {f}: centre at depth {}",
            centre.z
        );
        elevations.push((eye.z / eye.norm()).asin().to_degrees());
    }
    // Distractors fill what room the parts leave (a crowded frame has none).
    assert!(distractors >= 8, "{distractors} distractors in 8 frames");
    // 60 % start upright: most boxes stand on their end, not all.
    assert!(
        standing * 10 >= boxes * 3 && standing < boxes,
        "{standing} of {boxes} boxes standing"
    );
    assert!(
        elevations.iter().any(|&e| e < 45.0) && elevations.iter().any(|&e| e > 45.0),
        "views from low and high: {elevations:?}"
    );
}

/// `--upright`: every tall box stands on its end at a share of 1; at 0 they fall from random
/// orientations and most lie; a share outside [0, 1], or one given for a bin, is refused.
#[test]
fn the_desks_upright_share_stands_every_part_at_one_and_is_refused_for_a_bin() {
    use binpick_synth::generate::Backdrop;
    let tall = Arc::new(Model::cuboid("tall", [0.02, 0.015, 0.04]).expect("box"));
    let mut cfg = SynthConfig::new(Preset::Parts, vec![tall]).expect("config");
    cfg.width = 160;
    cfg.height = 120;
    cfg.objects = 6;
    cfg.backdrop = Backdrop::Tabletop;
    let standing = |cfg: &SynthConfig| {
        let (mut up, mut all) = (0, 0);
        for f in 0..4 {
            let fs = build_frame(cfg, f).expect("frame");
            let table_from_cam = fs.bin_pose.inverse();
            for &(k, _, _) in &fs.objects {
                let pose = table_from_cam * fs.scene.instances[k].pose;
                all += 1;
                if (pose.rotation * Vector3::z()).dot(&Vector3::z()) > 0.995 {
                    up += 1;
                }
            }
        }
        (up, all)
    };
    cfg.upright = Some(1.0);
    let (up, all) = standing(&cfg);
    assert!(all >= 12 && up == all, "{up} of {all} standing at 1");
    cfg.upright = Some(0.0);
    let (up, all) = standing(&cfg);
    assert!(all >= 12 && up * 2 < all, "{up} of {all} standing at 0");
    for bad in [-0.1, 1.5, f64::NAN] {
        cfg.upright = Some(bad);
        let e = build_frame(&cfg, 0).map(|_| ()).expect_err("refused");
        assert!(e.to_string().contains("[0, 1]"), "{e}");
    }
    cfg.upright = Some(0.5);
    cfg.backdrop = Backdrop::Random;
    let e = build_frame(&cfg, 0).map(|_| ()).expect_err("a bin");
    assert!(e.to_string().contains("tabletop"), "{e}");
}

#[test]
fn a_crowded_table_leaves_out_what_has_no_room_and_nothing_overlaps() {
    use binpick_synth::pile::{PileParams, scatter_on_table};
    let ball = Model::ball("ball", 0.03).expect("ball");
    let which = vec![0; 40];
    let p = PileParams::default();
    // A 20 x 20 cm patch holds about 9 balls of 6 cm, not 40.
    let pile = scatter_on_table(&[&ball], &which, [0.1, 0.1], 0.5, &p, 3).unwrap();
    assert!(
        (4..20).contains(&pile.objects.len()),
        "{} balls placed",
        pile.objects.len()
    );
    assert!(pile.max_penetration < 0.001, "{}", pile.max_penetration);
    for (_, pose) in &pile.objects {
        assert!(
            (pose.translation.z - 0.03).abs() < 0.003,
            "a ball rests on the table"
        );
    }
    assert_eq!(
        pile,
        scatter_on_table(&[&ball], &which, [0.1, 0.1], 0.5, &p, 3).unwrap()
    );
    for (half, upright) in [([0.0, 0.1], 0.5), ([0.1, f32::NAN], 0.5), ([0.1, 0.1], 1.5)] {
        let e = scatter_on_table(&[&ball], &which, half, upright, &p, 3)
            .unwrap_err()
            .to_string();
        assert!(e.contains("half extents"), "{e}");
    }
}

/// A 10 cm square OBJ facing the camera, textured by a 4 x 1 image (red, red, blue, blue) from
/// left to right, and its MTL; `mtl` false leaves the MTL out.
fn textured_square(dir: &Path, mtl: bool) -> PathBuf {
    std::fs::create_dir_all(dir.join("tex")).unwrap();
    let obj = dir.join("square.obj");
    std::fs::write(
        &obj,
        "mtllib square.mtl\nv -0.05 -0.05 0\nv 0.05 -0.05 0\nv 0.05 0.05 0\nv -0.05 0.05 0\n\
         vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nusemtl paint\nf 1/1 4/4 3/3 2/2\n",
    )
    .unwrap();
    if mtl {
        std::fs::write(
            dir.join("square.mtl"),
            "newmtl paint\nKd 1 1 1\nmap_Kd -s 1 1 1 tex/paint.png\n",
        )
        .unwrap();
    }
    let px = [[255u8, 0, 0], [255, 0, 0], [0, 0, 255], [0, 0, 255]].concat();
    binpick_image::image::write_rgb_png(dir.join("tex/paint.png"), 4, 1, &px).unwrap();
    obj
}

#[test]
fn an_obj_texture_image_colours_rgb_where_its_coordinates_say() {
    let d = tmp("texture");
    let m = Model::from_mesh_file(&textured_square(&d, true), 1.0).unwrap();
    assert!(m.texture.is_some(), "the MTL's map_Kd is read");
    let mut s = sphere_scene(Material::paper(0.8));
    s.instances[0].model = Arc::new(m);
    s.instances[0].pose = Isometry3::translation(0.0, 0.0, 0.4);
    let r = render(&s, &quiet());
    // Left and right quarters of the square (x from -0.05 to 0.05 m: columns 26.5 to 101.5).
    let mean = |cols: std::ops::Range<usize>| {
        let mut sum = [0.0f64; 3];
        let mut n = 0.0;
        for y in 0..128 {
            for x in cols.clone() {
                let i = y * 128 + x;
                if r.ids[i] == 1 {
                    for (s, &v) in sum.iter_mut().zip(&r.rgb[i]) {
                        *s += v as f64;
                    }
                    n += 1.0;
                }
            }
        }
        assert!(n > 100.0, "{n} pixels");
        sum.map(|v| v / n)
    };
    let (left, right) = (mean(30..44), mean(84..98));
    assert!(
        left[0] > 10.0 * left[2] && left[1] < 0.1 * left[0],
        "left {left:?}"
    );
    assert!(
        right[2] > 10.0 * right[0] && right[1] < 0.1 * right[2],
        "right {right:?}"
    );
    // Without its MTL the square is read as before: no texture, white.
    let plain = Model::from_mesh_file(&textured_square(&d.join("b"), false), 1.0).unwrap();
    assert!(plain.texture.is_none() && plain.colors.is_none());
    // A texture image that is not an image is an error that names it.
    let bad = d.join("c");
    let obj = textured_square(&bad, true);
    std::fs::write(bad.join("tex/paint.png"), b"not a png").unwrap();
    let e = Model::from_mesh_file(&obj, 1.0).unwrap_err().to_string();
    assert!(e.contains("paint.png"), "{e}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn ablation_switches_drop_distractors_and_sensor_effects_and_nothing_else() {
    use binpick_synth::generate::{Ablation, Backdrop};
    let mut cfg = SynthConfig::new(Preset::Parts, vec![fandisk()]).expect("config");
    cfg.width = 96;
    cfg.height = 72;
    cfg.objects = 3;
    cfg.backdrop = Backdrop::Tabletop;
    let with = build_frame(&cfg, 0).unwrap();
    cfg.ablation = Ablation {
        no_distractors: true,
        ..Ablation::default()
    };
    let without = build_frame(&cfg, 0).unwrap();
    let count = |f: &binpick_synth::generate::FrameScene| {
        f.scene
            .instances
            .iter()
            .filter(|i| i.role == Role::Distractor)
            .count()
    };
    assert!(count(&with) > 0 && count(&without) == 0);
    // synth.json records the switch as it always has: the clutter's later switch only when set.
    let m = binpick_synth::shard::Manifest::new(&cfg, 0, 1);
    assert_eq!(
        m.settings["ablation"],
        serde_json::json!({"no_distractors": true, "no_sensor_effects": false})
    );
    assert_eq!(with.bin_pose, without.bin_pose, "the same view");
    // Sensor effects touch rgb.png only.
    let (a, b) = (tmp("abl-a"), tmp("abl-b"));
    cfg.ablation = Ablation::default();
    write_dataset(&a, &cfg, 1, &mut |_, _| {}).unwrap();
    cfg.ablation.no_sensor_effects = true;
    write_dataset(&b, &cfg, 1, &mut |_, _| {}).unwrap();
    let read = |d: &Path, f: &str| std::fs::read(frame_dir(d, 0).join(f)).unwrap();
    assert_eq!(read(&a, "intensity.png"), read(&b, "intensity.png"));
    assert_ne!(read(&a, "rgb.png"), read(&b, "rgb.png"));
    for d in [a, b] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn the_clutter_backdrop_keeps_the_desks_view_and_crowds_it_with_background_only() {
    use binpick_synth::generate::Backdrop;
    let mut cfg = SynthConfig::new(Preset::Parts, vec![fandisk()]).expect("config");
    cfg.width = 160;
    cfg.height = 120;
    cfg.objects = 6;
    let (mut boards, mut walls) = (0, 0);
    for f in 0..6 {
        cfg.backdrop = Backdrop::Tabletop;
        let desk = build_frame(&cfg, f).unwrap();
        cfg.backdrop = Backdrop::Clutter;
        let crowded = build_frame(&cfg, f).unwrap();
        // The same view and parts: clutter draws from a stream of its own.
        assert_eq!(desk.bin_pose, crowded.bin_pose, "frame {f}: the view");
        assert_eq!(
            desk.objects.iter().map(|o| o.2).collect::<Vec<_>>(),
            crowded.objects.iter().map(|o| o.2).collect::<Vec<_>>(),
            "frame {f}: the parts"
        );
        assert_eq!(
            desk.scene.light, crowded.scene.light,
            "frame {f}: the light"
        );
        let count = |fs: &binpick_synth::generate::FrameScene, r: Role| {
            fs.scene.instances.iter().filter(|i| i.role == r).count()
        };
        let extra = count(&crowded, Role::Distractor) - count(&desk, Role::Distractor);
        assert!(extra >= 10, "frame {f}: {extra} more distractors");
        // Every part is still an object (in the masks); nothing added is.
        assert_eq!(count(&desk, Role::Table), count(&crowded, Role::Table));
        let names = |n: &str| {
            crowded
                .scene
                .instances
                .iter()
                .filter(|i| i.model.name == n && i.role == Role::Distractor)
                .count()
        };
        boards += names("board");
        walls += names("wall");
        assert!((1..=2).contains(&names("wall")), "frame {f}: walls");
        // The walls stand behind the parts: no line of sight from the camera to a part's
        // centre crosses one (a slab test in the wall's frame).
        let hits = |w: &Instance, to: Point3<f64>| {
            let inv = w.pose.inverse();
            let (o, e) = (inv * Point3::origin(), inv * to);
            let half = [1.5, 0.75, 0.005];
            let (mut t0, mut t1) = (0.0f64, 1.0f64);
            for a in 0..3 {
                let d = e[a] - o[a];
                if d.abs() < 1e-12 {
                    if o[a].abs() > half[a] {
                        return false;
                    }
                    continue;
                }
                let (ta, tb) = ((-half[a] - o[a]) / d, (half[a] - o[a]) / d);
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
            t0 <= t1
        };
        for w in crowded
            .scene
            .instances
            .iter()
            .filter(|i| i.model.name == "wall")
        {
            for &(k, _, _) in &crowded.objects {
                let c = crowded.scene.instances[k].pose * Point3::origin();
                assert!(!hits(w, c), "frame {f}: a wall hides part {k}");
            }
        }
        // Seeded.
        assert_eq!(
            crowded.scene.instances.len(),
            build_frame(&cfg, f).unwrap().scene.instances.len()
        );
    }
    assert!(
        (2..6).contains(&boards),
        "{boards} marker boards in 6 frames"
    );
    assert!(walls >= 6, "{walls} walls");
    // Without its objects: the desk's distractors, and only the board and walls besides.
    cfg.ablation.no_clutter_objects = true;
    for f in 0..6 {
        let bare = build_frame(&cfg, f).unwrap();
        cfg.backdrop = Backdrop::Tabletop;
        let desk = build_frame(&cfg, f).unwrap();
        cfg.backdrop = Backdrop::Clutter;
        let names = |fs: &binpick_synth::generate::FrameScene| {
            let mut n: Vec<&str> = fs
                .scene
                .instances
                .iter()
                .filter(|i| {
                    i.role == Role::Distractor
                        && !["board", "wall"].contains(&i.model.name.as_str())
                })
                .map(|i| i.model.name.as_str())
                .collect();
            n.sort();
            n.join(",")
        };
        assert_eq!(names(&bare), names(&desk), "frame {f}");
        assert!(bare.scene.instances.iter().any(|i| i.model.name == "wall"));
    }
    cfg.ablation.no_clutter_objects = false;
    // The masks show the parts only: rendering the crowded frame, no pixel of instances.png
    // names anything but a part.
    let fs = build_frame(&cfg, 0).unwrap();
    let r = render(&fs.scene, &RenderOptions::default());
    let ids: std::collections::BTreeSet<u16> = fs.objects.iter().map(|o| o.1).collect();
    assert!(r.ids.iter().all(|&v| v == 0 || ids.contains(&v)));
    assert!(r.ids.iter().any(|&v| v != 0), "parts in view");
}

#[test]
fn a_marker_board_is_white_at_its_edge_black_framed_fiducials_in_its_ring_and_its_print_inside() {
    let inner = Texture::Checker {
        size: 0.01,
        a: 0.5,
        b: 0.25,
    };
    let (cell, half) = (0.04f32, [0.2f32, 0.15]);
    let t = Texture::Markers {
        half,
        cell,
        seed: 7,
        inner: Box::new(inner.clone()),
    };
    let at = |x: f32, y: f32| t.factor(&Vector3::new(x, y, 0.0));
    let gap = cell / 4.0;
    // The margin to the edge is white paper.
    assert_eq!(at(-half[0] + gap / 2.0, 0.0), 1.0);
    assert_eq!(at(0.0, half[1] - gap / 2.0), 1.0);
    // A fiducial's outer bit is ink, all the way round its first cell in the corner.
    let (x0, y0) = (-half[0] + gap, -half[1] + gap);
    for k in 0..12 {
        let s = (k as f32 + 0.5) / 12.0 * cell;
        for (x, y) in [(x0 + 0.02 * cell, y0 + s), (x0 + s, y0 + 0.02 * cell)] {
            assert_eq!(at(x, y), binpick_synth::scene::MARKER_INK, "({x}, {y})");
        }
    }
    // Between two fiducials of the ring: a white gap.
    assert_eq!(at(x0 + cell + gap / 2.0, y0 + cell / 2.0), 1.0);
    // Its 4 x 4 bits are both colours across the ring, and seeded.
    let bit = |t: &Texture, i: usize, b: usize| {
        let x = x0 + i as f32 * (cell + gap) + (1.5 + (b % 4) as f32) * cell / 6.0;
        let y = y0 + (1.5 + (b / 4) as f32) * cell / 6.0;
        t.factor(&Vector3::new(x, y, 0.0))
    };
    let bits: Vec<f32> = (0..6)
        .flat_map(|i| (0..16).map(move |b| (i, b)))
        .map(|(i, b)| bit(&t, i, b))
        .collect();
    let white = bits.iter().filter(|&&v| v == 1.0).count();
    assert!(white > 20 && white < 76, "{white} of 96 bits white");
    let other = Texture::Markers {
        half,
        cell,
        seed: 8,
        inner: Box::new(inner.clone()),
    };
    let other_bits: Vec<f32> = (0..6)
        .flat_map(|i| (0..16).map(move |b| (i, b)))
        .map(|(i, b)| bit(&other, i, b))
        .collect();
    assert_ne!(bits, other_bits, "another seed, other patterns");
    // Inside the ring, the board's own print.
    let p = Vector3::new(0.003, 0.004, 0.0);
    assert_eq!(t.factor(&p), inner.factor(&p));
}

/// Regression: every layer of a pile was dropped onto the same grid, so a part wider than half
/// the bin (one grid cell a layer) fell onto the one before it: piles of 16 sugar boxes stood
/// 0.6-0.8 m tall in a 0.2 m deep bin. Each layer now lands at its own random place on the
/// floor. 8 such boxes (their flat footprints about cover the floor) over 4 seeds: the highest
/// centre was 0.307 m above the floor, now 0.209 (the rim is at 0.2).
#[test]
fn a_pile_of_parts_wider_than_half_the_bin_spreads_over_the_floor_instead_of_a_tower() {
    let sugar = Arc::new(Model::cuboid("sugar", [0.085, 0.045, 0.02]).expect("box"));
    let mut cfg = SynthConfig::new(Preset::Parts, vec![sugar]).expect("config");
    cfg.objects = 8;
    cfg.width = 64;
    cfg.height = 48;
    let bin_from_cam = cfg.bin_pose().inverse();
    let mut top = 0.0f64;
    for seed in 1..=4 {
        cfg.seed = seed;
        let fs = build_frame(&cfg, 0).expect("frame");
        assert_eq!(fs.objects.len(), 8, "seed {seed}: a box left the bin");
        for &(k, _, _) in &fs.objects {
            let c = bin_from_cam * Point3::from(fs.scene.instances[k].pose.translation.vector);
            top = top.max(c.z);
        }
    }
    assert!(
        top < 0.25,
        "the highest box centre is {top:.3} m above the floor of a 0.2 m deep bin"
    );
}
