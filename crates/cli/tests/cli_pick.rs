//! `binpick synth`, `pick`, `segment --dataset` and `eval` through the CLI: the contract's JSON
//! keys, the files they write, and errors.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{fixture, json, run, tmp};

#[test]
fn pick_on_the_bundled_frame_prints_the_contract_and_writes_its_files() {
    let out = tmp("pick-out");
    let v = json(&[
        "pick",
        "--cell",
        &fixture("synth/fandisk/cell.toml"),
        "--frame",
        &fixture("synth/fandisk/frames/000000"),
        "--out",
        &out,
        "--json",
    ]);
    assert!(v["instance_id"].as_u64().is_some(), "{v}");
    let pose = v["pose"].as_array().unwrap();
    assert_eq!(pose.len(), 4);
    assert_eq!(pose[3], serde_json::json!([0.0, 0.0, 0.0, 1.0]));
    assert!(v["fitness"].as_f64().unwrap() > 0.3);
    let g = &v["grasp"];
    assert!(g["name"].as_str().unwrap().starts_with("suction-"));
    assert_eq!(g["pose"].as_array().unwrap().len(), 4);
    assert!(g["cost"].as_f64().is_some() && g["terms"].is_object());
    // The same grasp for the robot, in the cell's base frame: the fandisk cell's base sits at
    // (-0.5, 0, 0.7) m in the camera frame, turned a half turn about x, so the base-frame grasp
    // is the camera-frame one moved and turned by exactly that.
    let rows = |m: &serde_json::Value| -> Vec<Vec<f64>> {
        m.as_array()
            .unwrap()
            .iter()
            .map(|r| {
                r.as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect()
            })
            .collect()
    };
    let cam = rows(&g["pose"]);
    let base = rows(&g["in_base"]["grasp"]);
    for key in ["pre_grasp", "retreat"] {
        let p = rows(&g["in_base"][key]);
        // 5 cm back along the approach (the tool's z, third column), to 10 nm: the cell's
        // distances are f32.
        for r in 0..3 {
            let want = base[r][3] - 0.05 * base[r][2];
            assert!(
                (p[r][3] - want).abs() < 1e-8,
                "{key} row {r}: {} vs {want}",
                p[r][3]
            );
        }
    }
    // x_base = x_cam + 0.5; y_base = -y_cam; z_base = 0.7 - z_cam (to 1e-7: the file's floats).
    assert!(
        (base[0][3] - (cam[0][3] + 0.5)).abs() < 1e-7,
        "{base:?} {cam:?}"
    );
    assert!((base[1][3] + cam[1][3]).abs() < 1e-7);
    assert!((base[2][3] - (0.7 - cam[2][3])).abs() < 1e-7);
    // The tool's approach (z column) turns the same way.
    for r in 0..3 {
        let sign = if r == 0 { 1.0 } else { -1.0 };
        assert!((base[r][2] - sign * cam[r][2]).abs() < 1e-7);
    }
    assert!(v["alternatives"].is_array());
    for k in ["segment", "choose", "crop", "filter", "pose", "grasp"] {
        assert!(v["stages_ms"][k].as_f64().is_some(), "stages_ms.{k}");
    }
    assert!(v["compute_ms"].as_f64().unwrap() > 0.0);
    for f in ["overlay.png", "aligned.ply", "result.json"] {
        assert!(std::path::Path::new(&out).join(f).exists(), "{f}");
    }
    let bad = run(&[
        "pick",
        "--cell",
        &fixture("synth/fandisk/cell.toml"),
        "--frame",
        &fixture("cells"),
    ]);
    assert!(!bad.status.success());
    let msg = String::from_utf8_lossy(&bad.stderr);
    assert!(msg.contains("intensity.png"), "{msg}");
}

#[test]
fn synth_then_segment_eval_seg_and_eval_on_the_data_set() {
    let d = tmp("synth-ds");
    let _ = std::fs::remove_dir_all(&d);
    let s = json(&[
        "synth",
        "--count",
        "2",
        "--objects",
        "5",
        "--width",
        "240",
        "--height",
        "180",
        "--seed",
        "4",
        "--out",
        &d,
        "--json",
    ]);
    assert_eq!(s["frames"], 2);
    assert_eq!(s["preset"], "procedural");
    for f in [
        "coco.json",
        "cell.toml",
        "frames/000001/gt.json",
        "frames/000001/raw.png",
        "frames/000001/rgb.png",
        "frames/000000/normals.npy",
    ] {
        assert!(std::path::Path::new(&d).join(f).exists(), "{f}");
    }
    let pred = tmp("synth-pred.json");
    let v = json(&[
        "segment",
        "--dataset",
        &d,
        "--segmenter",
        "depth",
        "--out",
        &pred,
        "--json",
    ]);
    assert_eq!(v["images"], 2);
    let m = json(&["eval-seg", "--dataset", &d, "--pred", &pred, "--json"]);
    let ap = m["segm"]["mAP_50_70"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&ap));
    let rep = tmp("synth-report");
    let e = json(&[
        "eval",
        "--cell",
        &format!("{d}/cell.toml"),
        "--dataset",
        &d,
        "--report",
        &rep,
        "--json",
    ]);
    assert_eq!(e["frames"], 2);
    for k in [
        "precision",
        "recall",
        "f1",
        "mask_iou",
        "mask_map_50_70",
        "pose_success",
        "pick_success",
    ] {
        assert!(e[k].as_f64().is_some(), "{k}: {e}");
    }
    assert!(e["stages_ms"]["pose"]["median"].as_f64().is_some());
    assert!(std::path::Path::new(&rep).join("report.md").exists());
    // Bad synth settings fail with a reason.
    let bad = run(&[
        "synth",
        "--count",
        "1",
        "--width",
        "4",
        "--out",
        &tmp("bad-synth"),
    ]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("camera"));
}

#[test]
fn regression_segment_frame_reads_a_depth_camera_folder() {
    // `segment --frame` read cloud.pcd itself, so a folder with depth.png and camera.json (as
    // `pick`, `eval` and the library read) segmented without a cloud and the depth segmenter
    // refused it.
    let out = common::synth_depth("segment-depth", 5, 200, 150, 3);
    let frame = format!("{out}/frames/000000");
    let seg = |name: &str| {
        json(&[
            "segment",
            "--segmenter",
            "depth",
            "--frame",
            &frame,
            "--out",
            &tmp(name),
            "--json",
        ])
    };
    let with_pcd = seg("seg-pcd");
    std::fs::remove_file(format!("{frame}/cloud.pcd")).unwrap();
    let with_depth = seg("seg-depth");
    assert!(with_pcd["instances"].as_u64().unwrap() > 0, "{with_pcd}");
    assert_eq!(with_depth["instances"], with_pcd["instances"]);
    assert_eq!(
        std::fs::read(tmp("seg-depth") + "/instances.png").unwrap(),
        std::fs::read(tmp("seg-pcd") + "/instances.png").unwrap()
    );
}

/// `synth --cell`: frames are rendered through the cell's camera (its resolution, not the
/// default 640 x 480) and bin; `--width` beside `--cell` is refused, since the cell sets it.
#[test]
fn synth_renders_through_a_cells_camera_and_bin() {
    let example = std::fs::read_to_string(fixture("cells/example.toml")).unwrap();
    let cell = tmp("synth-cell.toml");
    std::fs::write(
        &cell,
        format!(
            "{example}\n[camera]\nfx = 180.0\nfy = 180.0\ncx = 99.5\ncy = 74.5\nwidth = 200\nheight = 150\n"
        ),
    )
    .unwrap();
    let d = tmp("synth-cell-ds");
    let _ = std::fs::remove_dir_all(&d);
    let s = json(&[
        "synth",
        "--cell",
        &cell,
        "--count",
        "1",
        "--objects",
        "3",
        "--out",
        &d,
        "--json",
    ]);
    assert_eq!(s["frames"], 1);
    let gt: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(std::path::Path::new(&d).join("frames/000000/gt.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(gt["camera"]["width"], 200);
    assert_eq!(gt["camera"]["fx"], 180.0);
    // The example's bin: 1 m below the camera, straight down.
    assert!((gt["bin_pose"][2][3].as_f64().unwrap() - 1.0).abs() < 1e-9);
    let manifest: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(std::path::Path::new(&d).join("synth.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(manifest["settings"]["cell"]["camera"]["height"], 150);
    let o = run(&[
        "synth", "--cell", &cell, "--width", "320", "--out", &d, "--json",
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--width") && err.contains("--cell"), "{err}");
    // --intrinsics replaces the cell camera's (LM-O's cam_K here), and the manifest says so.
    let k = "572.4114,573.57043,325.2611,242.04899";
    let d2 = tmp("synth-cell-k");
    let _ = std::fs::remove_dir_all(&d2);
    json(&[
        "synth",
        "--cell",
        &cell,
        "--intrinsics",
        k,
        "--count",
        "1",
        "--objects",
        "2",
        "--out",
        &d2,
        "--json",
    ]);
    let read = |p: std::path::PathBuf| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let d2 = std::path::Path::new(&d2);
    let gt = read(d2.join("frames/000000/gt.json"));
    assert_eq!(gt["camera"]["fx"], 572.4114);
    assert_eq!(gt["camera"]["cy"], 242.04899);
    assert_eq!(
        gt["camera"]["width"], 200,
        "the resolution stays the cell's"
    );
    assert_eq!(
        read(d2.join("synth.json"))["settings"]["intrinsics"][1],
        573.57043
    );
    for bad in ["572,573,325", "572,-1,325,242", "a,b,c,d"] {
        let o = run(&["synth", "--intrinsics", bad, "--out", &d, "--json"]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains("FX,FY,CX,CY"),
            "{bad}: {err}"
        );
    }
}
