//! Frames from a depth camera: a `depth.png` (16-bit) with BOP's `camera.json` instead of
//! `cloud.pcd`. The bundled rendered frame's cloud is quantised to a depth image at 0.1 mm, as a
//! camera would send it; back-projected, it lies on the same pixel rays within half a unit, and
//! the whole pick on it finds what the pick on the PCD finds.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use binpick::cell::Cell;
use binpick::cloud::camera::BopCamera;
use binpick::image::image::{Image, write_gray_png};
use binpick::pipeline::{Frame, Pipeline};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("binpick-depth-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/synth/fandisk")
}

const SCALE: f64 = 1e-4; // metres per unit: 0.1 mm, 6.5 m of range

/// The bundled frame as a depth camera's folder: intensity, instances, depth.png, camera.json.
fn depth_folder(name: &str) -> (PathBuf, Frame) {
    let src = fixtures().join("frames/000000");
    let pcd = Frame::load(&src).unwrap();
    let cell = Cell::load(fixtures().join("cell.toml")).unwrap();
    let cam = cell
        .grasp
        .file
        .camera
        .expect("the synth cell has its camera");
    let dir = tmp(name);
    for f in ["intensity.png", "instances.png"] {
        std::fs::copy(src.join(f), dir.join(f)).unwrap();
    }
    let z: Vec<f32> = pcd
        .cloud
        .cloud()
        .points
        .iter()
        .map(|p| {
            if p.z.is_finite() {
                (p.z as f64 / SCALE).round() as f32
            } else {
                0.0
            }
        })
        .collect();
    let img = Image::new(cam.width, cam.height, z).unwrap();
    write_gray_png(dir.join("depth.png"), &img, 16).unwrap();
    let bop = BopCamera::from_intrinsics(&cam, SCALE);
    std::fs::write(
        dir.join("camera.json"),
        serde_json::to_string(&bop).unwrap(),
    )
    .unwrap();
    (dir, pcd)
}

#[test]
fn a_depth_png_frame_back_projects_onto_the_pcd_frames_rays() {
    let (dir, pcd) = depth_folder("rays");
    let f = Frame::load(&dir).unwrap();
    assert_eq!(
        (f.cloud.width(), f.cloud.height()),
        (pcd.cloud.width(), pcd.cloud.height())
    );
    let (mut n, mut worst) = (0usize, 0.0f64);
    for (a, b) in f.cloud.cloud().points.iter().zip(&pcd.cloud.cloud().points) {
        assert_eq!(a.z.is_finite(), b.z.is_finite(), "{a:?} vs {b:?}");
        if !b.z.is_finite() {
            continue;
        }
        n += 1;
        // Half a depth unit along z, so |ray| / ray.z times that in 3-D (plus float rounding).
        let ray = b.coords.cast::<f64>() / b.z as f64;
        let tol = 0.5 * SCALE * ray.norm() + 2e-6;
        let d = (a.coords - b.coords).cast::<f64>().norm();
        assert!(d <= tol, "{a:?} vs {b:?}: {d} > {tol}");
        worst = worst.max(d);
    }
    assert!(n > 30_000, "{n} points");
    assert!(worst > 0.0, "quantised depth differs somewhere");
}

#[test]
fn the_pick_on_a_depth_frame_finds_what_the_pick_on_its_pcd_finds() {
    let (dir, pcd) = depth_folder("pick");
    let cell = Cell::load(fixtures().join("cell.toml")).unwrap();
    let pipe = Pipeline::from_cell(&cell).unwrap();
    let a = pipe.pick(&Frame::load(&dir).unwrap()).unwrap();
    let b = pipe.pick(&pcd).unwrap();
    assert_eq!(a.instance_id(), b.instance_id());
    let (pa, pb) = (a.pose().unwrap(), b.pose().unwrap());
    let dt = (pa.translation.vector - pb.translation.vector).norm();
    let dr = pa.rotation.angle_to(&pb.rotation).to_degrees();
    assert!(dt < 0.002 && dr < 1.0, "pose differs by {dt} m, {dr} deg");
    assert_eq!(a.grasp().unwrap().name, b.grasp().unwrap().name);
}

#[test]
fn depth_frames_with_bad_parts_get_errors_that_name_them() {
    let (dir, _) = depth_folder("bad");
    let err = |d: &Path| Frame::load(d).unwrap_err().to_string();
    // No camera.json.
    std::fs::rename(dir.join("camera.json"), dir.join("cam.bak")).unwrap();
    let e = err(&dir);
    assert!(e.contains("camera.json") && e.contains("fx"), "{e}");
    // camera.json without depth_scale.
    std::fs::write(
        dir.join("camera.json"),
        r#"{"fx": 500, "fy": 500, "cx": 320, "cy": 240}"#,
    )
    .unwrap();
    let e = err(&dir);
    assert!(
        e.contains("camera.json") && e.contains("depth_scale"),
        "{e}"
    );
    // A width that disagrees with the image.
    let mut bop: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("cam.bak")).unwrap()).unwrap();
    bop["width"] = 320.into();
    std::fs::write(dir.join("camera.json"), bop.to_string()).unwrap();
    let e = err(&dir);
    assert!(e.contains("width") && e.contains("320"), "{e}");
    // A zero depth scale.
    bop["width"] = serde_json::Value::Null;
    bop["depth_scale"] = 0.0.into();
    std::fs::write(dir.join("camera.json"), bop.to_string()).unwrap();
    let e = err(&dir);
    assert!(e.contains("depth_scale"), "{e}");
    // An 8-bit depth image.
    std::fs::rename(dir.join("cam.bak"), dir.join("camera.json")).unwrap();
    let img = Image::new(2, 2, vec![1.0; 4]).unwrap();
    write_gray_png(dir.join("depth.png"), &img, 8).unwrap();
    let e = err(&dir);
    assert!(e.contains("16-bit"), "{e}");
    // Neither a cloud nor a depth image.
    std::fs::remove_file(dir.join("depth.png")).unwrap();
    let e = err(&dir);
    assert!(e.contains("cloud.pcd") && e.contains("depth.png"), "{e}");
}

/// `synth --depth-png`: each frame's `depth.png` + `camera.json` and its `cloud.pcd` hold the
/// same points, so a folder with the depth files alone reads as the PCD does (to 1e-6 m).
#[test]
fn synth_depth_png_back_projects_to_its_own_cloud_pcd() {
    use binpick::synth::{dataset, generate::SynthOptions};
    let out = tmp("synth-depth");
    let opts = SynthOptions {
        meshes: vec![
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/meshes/fandisk.obj"),
        ],
        mesh_scale: 0.02,
        objects: 4,
        width: 160,
        height: 120,
        seed: 5,
        depth_png: true,
        ..Default::default()
    };
    let cfg = opts.config().unwrap();
    dataset::write_frames(&out, &cfg, 0, 2, &mut |_, _| {}).unwrap();
    for k in 0..2 {
        let src = out.join(format!("frames/{k:06}"));
        let from_pcd = Frame::load(&src).unwrap();
        let only_depth = tmp(&format!("synth-depth-only-{k}"));
        for f in ["intensity.png", "depth.png", "camera.json"] {
            std::fs::copy(src.join(f), only_depth.join(f)).unwrap();
        }
        let from_depth = Frame::load(&only_depth).unwrap();
        let (a, b) = (
            &from_pcd.cloud.cloud().points,
            &from_depth.cloud.cloud().points,
        );
        assert_eq!(a.len(), b.len());
        let mut seen = 0;
        for (p, q) in a.iter().zip(b) {
            assert_eq!(p.z.is_finite(), q.z.is_finite());
            if p.z.is_finite() {
                seen += 1;
                assert!((p - q).norm() <= 1e-6, "{p:?} vs {q:?}");
            }
        }
        assert!(seen > a.len() / 2, "{seen} readings of {}", a.len());
        assert_eq!(from_pcd.intensity, from_depth.intensity);
    }
    // The manifest says so, so that shards with and without depth files never merge.
    let m = std::fs::read_to_string(out.join("synth.json")).unwrap();
    assert!(m.contains("\"depth_png\": true"), "{m}");
}
