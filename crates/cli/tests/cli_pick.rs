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
