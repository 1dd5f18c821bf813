//! `binpick train` and `binpick segment --weights / --attention` through the CLI (feature
//! `torch`): the files training writes, resuming, the architecture recorded in the weights,
//! attention maps, and errors. Tiny networks on the bundled frames, one libtorch thread.
#![cfg(feature = "torch")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{bin, fixture, tmp};

fn run1(args: &[&str]) -> std::process::Output {
    bin()
        .args(args)
        .env("OMP_NUM_THREADS", "1")
        .env("OMP_WAIT_POLICY", "PASSIVE")
        .output()
        .unwrap()
}

fn json1(args: &[&str]) -> serde_json::Value {
    let o = run1(args);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let s = String::from_utf8(o.stdout).unwrap();
    assert_eq!(s.trim().lines().count(), 1, "one JSON object: {s}");
    serde_json::from_str(s.trim()).unwrap()
}

const TINY: [&str; 6] = ["--widths", "8,8,16,16", "--fpn", "16", "--threads", "1"];

/// `binpick train` on a tiny network, then `extra`.
fn tiny_train<'a>(
    arch: &'a str,
    data: &'a str,
    out: &'a str,
    steps: &'a str,
    extra: &[&'a str],
) -> Vec<&'a str> {
    let mut a = vec![
        "train",
        "--arch",
        arch,
        "--dataset",
        data,
        "--out",
        out,
        "--steps",
        steps,
    ];
    a.extend_from_slice(extra);
    a.extend(TINY);
    a
}

fn csv_rows(p: &str) -> usize {
    std::fs::read_to_string(p).unwrap().lines().count() - 1
}

#[test]
fn train_writes_weights_log_and_curve_and_resumes() {
    let w = tmp("train-i/w.safetensors");
    let data = fixture("synth/fandisk");
    let v = json1(&tiny_train(
        "intensity",
        &data,
        &w,
        "6",
        &["--checkpoint-every", "2", "--json"],
    ));
    for k in [
        "arch",
        "weights",
        "steps",
        "images",
        "parameters",
        "loss_first100",
        "loss_last100",
        "train_s",
        "loss_csv",
        "loss_png",
    ] {
        assert!(!v[k].is_null(), "{k}: {v}");
    }
    assert_eq!(v["arch"], "intensity");
    let csv = v["loss_csv"].as_str().unwrap().to_string();
    assert_eq!(csv_rows(&csv), 6);
    assert!(std::path::Path::new(v["loss_png"].as_str().unwrap()).exists());
    // Resume to 9 steps: three more rows, the same file.
    json1(&tiny_train(
        "intensity",
        &data,
        &w,
        "9",
        &["--resume", "--json"],
    ));
    assert_eq!(csv_rows(&csv), 9);
    let head = std::fs::read_to_string(&csv).unwrap();
    assert!(head.lines().nth(7).unwrap().starts_with("7,"));
    // Nothing left to resume; and the weights are not a polarized network.
    let o = run1(&[
        "train",
        "--arch",
        "intensity",
        "--dataset",
        &data,
        "--out",
        &w,
        "--steps",
        "9",
        "--resume",
    ]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("step 9"));
    let o = run1(&[
        "train",
        "--arch",
        "polarized",
        "--dataset",
        &fixture("synth/transparent"),
        "--out",
        &w,
        "--steps",
        "20",
        "--resume",
    ]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("intensity") && e.contains("polarized"),
        "{e}"
    );
    // --weights alone picks the network; the frame's masks come out as instances.png.
    let out = tmp("seg-i");
    let v = json1(&[
        "segment",
        "--weights",
        &w,
        "--frame",
        &fixture("synth/fandisk/frames/000000"),
        "--out",
        &out,
        "--json",
    ]);
    assert_eq!(v["segmenter"], "mask-rcnn");
    assert!(std::path::Path::new(&out).join("instances.png").exists());
    // Attention maps only come from the polarized network.
    let o = run1(&[
        "segment",
        "--weights",
        &w,
        "--frame",
        &fixture("synth/fandisk/frames/000000"),
        "--out",
        &out,
        "--attention",
        &tmp("att-i"),
    ]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("only the polarized"));
}

#[test]
fn polarized_training_and_attention_maps() {
    let w = tmp("train-p/p.safetensors");
    let data = fixture("synth/transparent");
    json1(&tiny_train("polarized", &data, &w, "3", &["--json"]));
    let att = tmp("att-p");
    let frame = fixture("synth/transparent/frames/000000");
    json1(&[
        "segment",
        "--weights",
        &w,
        "--frame",
        &frame,
        "--out",
        &tmp("seg-p"),
        "--attention",
        &att,
        "--json",
    ]);
    for l in 2..=5 {
        let p = std::path::Path::new(&att).join(format!("attention_p{l}.png"));
        let img = binpick::image::image::read_png(&p);
        // RGB: read_png refuses colour by name, which proves the file is there and is RGB.
        assert!(p.exists() && img.is_err(), "attention_p{l}.png");
    }
    // A frame without I0..I135 is refused by the polarized network with the reason.
    let bare = tmp("bare-frame");
    std::fs::create_dir_all(&bare).unwrap();
    std::fs::copy(
        format!("{frame}/intensity.png"),
        format!("{bare}/intensity.png"),
    )
    .unwrap();
    let o = run1(&[
        "segment",
        "--weights",
        &w,
        "--frame",
        &bare,
        "--out",
        &tmp("seg-bare"),
    ]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("polarization"));
}

#[test]
fn bad_training_input_is_refused() {
    let w = tmp("bad/w.safetensors");
    let data = fixture("synth/fandisk");
    for (args, needle) in [
        (vec!["--arch", "deep"], "no architecture"),
        (
            vec!["--arch", "intensity", "--widths", "8,8"],
            "four values",
        ),
        (
            vec!["--arch", "intensity", "--widths", "8,12,16,16"],
            "multiples of 8",
        ),
        (vec!["--arch", "intensity", "--lr", "5"], "learning rate"),
        (
            vec!["--arch", "intensity", "--canonical", "0"],
            "--canonical 0",
        ),
        (
            vec!["--arch", "polarized", "--dataset", "/nonexistent"],
            "coco.json",
        ),
        (vec!["--arch", "intensity", "--resume"], "does not exist"),
    ] {
        let mut a = vec!["train", "--out", &w, "--steps", "2"];
        if !args.contains(&"--dataset") {
            a.extend(["--dataset", &data]);
        }
        a.extend(args.iter().copied());
        let o = run1(&a);
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && e.contains(needle), "{a:?}: {e}");
    }
    // A file that is not binpick's is refused as weights.
    let junk = tmp("junk.safetensors");
    std::fs::write(&junk, b"not a safetensors file").unwrap();
    let o = run1(&[
        "segment",
        "--weights",
        &junk,
        "--frame",
        &fixture("synth/fandisk/frames/000000"),
        "--out",
        &tmp("seg-junk"),
    ]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("junk.safetensors"));
}

#[test]
fn weights_describes_and_rewrites_in_f16() {
    let w = tmp("weights-f16/w.safetensors");
    let data = fixture("synth/fandisk");
    json1(&tiny_train(
        "intensity",
        &data,
        &w,
        "2",
        &["--half", "--canonical", "112", "--json"],
    ));
    // `train --half` writes the finished weights in F16; the file keeps its network's shape.
    let v = json1(&["weights", &w, "--json"]);
    assert_eq!(v["arch"], "intensity");
    assert_eq!(v["config"]["canonical_size"], 112.0);
    assert_eq!(v["config"]["widths"], serde_json::json!([8, 8, 16, 16]));
    assert_eq!(v["precision"], "F16");
    assert_eq!(v["train"]["step"], 2);
    let params = v["parameters"].as_u64().unwrap();
    // Back to F32 and to F16 again: twice the tensor bytes, then the same file.
    let w32 = tmp("weights-f16/w32.safetensors");
    let v32 = json1(&["weights", &w, "--out", &w32, "--json"]);
    assert_eq!(v32["out"]["precision"], "F32");
    let (b16, b32) = (
        v["bytes"].as_u64().unwrap(),
        v32["out"]["bytes"].as_u64().unwrap(),
    );
    assert!(
        (b32 - b16).abs_diff(2 * params) < 1024,
        "{b16} {b32} {params}"
    );
    let w16 = tmp("weights-f16/w16.safetensors");
    json1(&["weights", &w32, "--out", &w16, "--half", "--json"]);
    assert_eq!(std::fs::read(&w16).unwrap(), std::fs::read(&w).unwrap());
    // The segmenter runs on an F16 file.
    let o = run1(&[
        "segment",
        "--weights",
        &w16,
        "--frame",
        &fixture("synth/fandisk/frames/000000"),
        "--out",
        &tmp("weights-f16/seg"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Errors: --half needs --out; a missing file is named.
    let o = run1(&["weights", &w, "--half"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--out"));
    let o = run1(&["weights", "/nonexistent.safetensors"]);
    assert!(
        !o.status.success()
            && String::from_utf8_lossy(&o.stderr).contains("/nonexistent.safetensors")
    );
}

#[test]
fn train_on_two_data_sets_joins_their_images_and_categories_by_name() {
    let w = tmp("train-two/w.safetensors");
    let (a, b) = (fixture("synth/fandisk"), fixture("synth/transparent"));
    let v = json1(&tiny_train(
        "intensity",
        &a,
        &w,
        "2",
        &["--dataset", &b, "--json"],
    ));
    assert_eq!(v["images"], 2, "{v}");
    let d = json1(&["weights", &w, "--json"]);
    assert_eq!(
        d["categories"],
        serde_json::json!(["fandisk", "ball", "cup"]),
        "{d}"
    );
}

/// A data set of plain photos (no clouds) made from the parts frames' intensity images, with
/// `categories` and box-only annotations (as BOP's photos have); returns its folder.
fn photo_set(name: &str, categories: serde_json::Value, sizes: &[(usize, usize)]) -> String {
    let src = fixture("models/frames/parts");
    let gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{src}/coco.json")).unwrap())
            .unwrap();
    let dir = tmp(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(format!("{dir}/images")).unwrap();
    let mut images = Vec::new();
    for (k, img) in gt["images"].as_array().unwrap().iter().enumerate() {
        let file = format!("images/{k:03}.png");
        let from = format!("{src}/{}", img["file_name"].as_str().unwrap());
        std::fs::copy(from, format!("{dir}/{file}")).unwrap();
        let (w, h) = sizes.get(k).copied().unwrap_or((320, 240));
        images
            .push(serde_json::json!({"id": img["id"], "file_name": file, "width": w, "height": h}));
    }
    let first = categories[0]["id"].clone();
    let anns: Vec<serde_json::Value> = gt["annotations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| {
            serde_json::json!({"id": a["id"], "image_id": a["image_id"], "category_id": first,
                               "bbox": a["bbox"], "area": a["area"], "iscrowd": 0})
        })
        .collect();
    let coco = serde_json::json!({"images": images, "annotations": anns, "categories": categories});
    std::fs::write(format!("{dir}/coco.json"), coco.to_string()).unwrap();
    dir
}

#[test]
fn segment_and_eval_seg_take_plain_photos_and_match_categories_by_name() {
    let w = fixture("models/parts-intensity.safetensors");
    // The network knows `fandisk` (id 1); this data set calls it 42 and has one it cannot know.
    let cats = serde_json::json!([{"id": 42, "name": "fandisk"}, {"id": 7, "name": "bolt"}]);
    let d = photo_set("photos", cats, &[]);
    let pred = tmp("photos-pred.json");
    let v = json1(&[
        "segment",
        "--weights",
        &w,
        "--dataset",
        &d,
        "--out",
        &pred,
        "--json",
    ]);
    assert_eq!(
        (v["images"].as_u64(), v["photos"].as_u64()),
        (Some(2), Some(2)),
        "{v}"
    );
    assert_eq!(v["categories"]["matched"], 1);
    assert_eq!(v["categories"]["unknown_to_segmenter"][0], "bolt");
    let preds: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&pred).unwrap()).unwrap();
    assert!(!preds.is_empty() && preds.iter().all(|p| p["category_id"] == 42));
    // Box-only ground truth: boxes scored, masks skipped; the network finds the fandisks.
    let e = json1(&["eval-seg", "--dataset", &d, "--pred", &pred, "--json"]);
    assert!(
        e["segm"].is_null() && e["bbox"]["AP50"].as_f64().unwrap() > 0.5,
        "{e}"
    );
    assert_eq!(e["per_category"]["bbox"]["bolt"]["AP"], -1.0);
    // The weights file's inference settings can be replaced: at most 2 detections an image.
    let v = json1(&[
        "segment",
        "--weights",
        &w,
        "--dataset",
        &d,
        "--out",
        &pred,
        "--max-detections",
        "2",
        "--score-thresh",
        "0.01",
        "--json",
    ]);
    assert!(v["predictions"].as_u64().unwrap() <= 4, "{v}");
    let o = run1(&[
        "segment",
        "--weights",
        &w,
        "--dataset",
        &d,
        "--out",
        &pred,
        "--max-detections",
        "0",
    ]);
    assert!(!o.status.success());

    // One photo alone: masks, boxes and labels drawn on it.
    let one = tmp("photo-one");
    let v = json1(&[
        "segment",
        "--weights",
        &w,
        "--frame",
        &format!("{d}/images/000.png"),
        "--out",
        &one,
        "--json",
    ]);
    assert!(v["instances"].as_u64().unwrap() > 0, "{v}");
    let overlay = std::fs::read(format!("{one}/overlay.png")).unwrap();
    let photo = std::fs::read(format!("{d}/images/000.png")).unwrap();
    let (a, b) = (
        binpick::image::image::decode_intensity(&overlay, "overlay").unwrap(),
        binpick::image::image::decode_intensity(&photo, "photo").unwrap(),
    );
    assert_eq!((a.width, a.height), (b.width, b.height));
    assert!(a.data != b.data);

    // No name in common is an error naming both sides, not an empty result.
    let d = photo_set(
        "photos-none",
        serde_json::json!([{"id": 1, "name": "ape"}]),
        &[],
    );
    let o = run1(&["segment", "--weights", &w, "--dataset", &d, "--out", &pred]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("fandisk") && err.contains("ape"),
        "{err}"
    );
    // A photo of another size than the data set says, and a missing one: the file is named.
    let cats = serde_json::json!([{"id": 1, "name": "fandisk"}]);
    let d = photo_set("photos-size", cats.clone(), &[(320, 240), (640, 480)]);
    let o = run1(&["segment", "--weights", &w, "--dataset", &d, "--out", &pred]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("001.png") && err.contains("640 x 480"),
        "{err}"
    );
    let d = photo_set("photos-missing", cats, &[]);
    std::fs::remove_file(format!("{d}/images/001.png")).unwrap();
    let o = run1(&["segment", "--weights", &w, "--dataset", &d, "--out", &pred]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("001.png"), "{err}");
    // The depth segmenter needs a cloud, which a photo does not have.
    let o = run1(&[
        "segment",
        "--segmenter",
        "depth",
        "--dataset",
        &d,
        "--out",
        &pred,
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("cloud"), "{err}");
}

#[test]
fn an_rgb_network_trains_on_synths_rgb_png_and_segments_colour_photos() {
    // Two colour frames of fandisk, rendered here (the bundled frames predate rgb.png).
    let data = tmp("rgb-data");
    let _ = std::fs::remove_dir_all(&data);
    let o = run1(&[
        "synth",
        "--mesh",
        &fixture("meshes/fandisk.obj"),
        "--mesh-scale",
        "0.02",
        "--count",
        "2",
        "--objects",
        "4",
        "--width",
        "128",
        "--height",
        "96",
        "--seed",
        "4",
        "--out",
        &data,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let w = tmp("rgb/w.safetensors");
    let v = json1(&tiny_train("rgb", &data, &w, "3", &["--json"]));
    assert_eq!(v["arch"], "rgb");
    // On 64 x 48 windows of the 128 x 96 frames; a window the network cannot take is refused.
    let wc = tmp("rgb/crop.safetensors");
    json1(&tiny_train(
        "rgb",
        &data,
        &wc,
        "3",
        &["--crop", "64x48", "--json"],
    ));
    for (bad, want) in [("16x16", "at least 32"), ("64", "WxH")] {
        let o = run1(&tiny_train("rgb", &data, &wc, "1", &["--crop", bad]));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(want), "{bad}: {err}");
    }
    // The frames' own colour images, as photos of a data set with no clouds.
    let photos = tmp("rgb-photos");
    let _ = std::fs::remove_dir_all(&photos);
    std::fs::create_dir_all(format!("{photos}/images")).unwrap();
    let mut coco: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{data}/coco.json")).unwrap())
            .unwrap();
    for (k, img) in coco["images"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .enumerate()
    {
        let frame = std::path::Path::new(img["file_name"].as_str().unwrap())
            .parent()
            .unwrap()
            .display()
            .to_string();
        let file = format!("images/{k}.png");
        std::fs::copy(
            format!("{data}/{frame}/rgb.png"),
            format!("{photos}/{file}"),
        )
        .unwrap();
        img["file_name"] = file.into();
    }
    std::fs::write(format!("{photos}/coco.json"), coco.to_string()).unwrap();
    let pred = tmp("rgb-pred.json");
    let v = json1(&[
        "segment",
        "--weights",
        &w,
        "--dataset",
        &photos,
        "--out",
        &pred,
        "--json",
    ]);
    assert_eq!(
        (v["photos"].as_u64(), v["categories"]["matched"].as_u64()),
        (Some(2), Some(1))
    );
    // A grey-only data set cannot train it, and says what is missing.
    let o = run1(&tiny_train(
        "rgb",
        &fixture("synth/fandisk"),
        &tmp("rgb/x.safetensors"),
        "1",
        &[],
    ));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("rgb.png"), "{err}");
}

#[test]
fn the_shipped_lmo_network_finds_the_duck_in_a_real_jpeg_photo() {
    // fixtures/models/lmo-rgb.safetensors was trained only on our renders of the 8 LM-O models;
    // fixtures/real/lmo is one real Kinect photo (JPEG) with its boxes. The duck (obj_000009)
    // is the object it finds best on the dev photos (AP50 0.80 over 40): here it must be found.
    let pred = tmp("lmo-smoke.json");
    let v = json1(&[
        "segment",
        "--weights",
        &fixture("models/lmo-rgb.safetensors"),
        "--dataset",
        &fixture("real/lmo"),
        "--max-detections",
        "100",
        "--score-thresh",
        "0.01",
        "--out",
        &pred,
        "--json",
    ]);
    assert_eq!(
        (v["photos"].as_u64(), v["categories"]["matched"].as_u64()),
        (Some(1), Some(8))
    );
    let e = json1(&[
        "eval-seg",
        "--dataset",
        &fixture("real/lmo"),
        "--pred",
        &pred,
        "--json",
    ]);
    let duck = e["per_category"]["bbox"]["obj_000009"]["AP50"]
        .as_f64()
        .unwrap();
    assert!(duck >= 0.5, "duck AP50 {duck}: {e}");
    assert!(e["segm"].is_null(), "box-only truth: {e}");
}

#[test]
fn train_init_starts_a_new_schedule_from_the_weights_given() {
    let data = fixture("synth/fandisk");
    let a = tmp("train-init/a.safetensors");
    json1(&tiny_train("intensity", &data, &a, "40", &["--json"]));
    // Fine-tuning A for 2 steps at a negligible rate: a new log from step 1, and from A's
    // weights, so its first loss is A's last, not a new network's first (the same image).
    let b = tmp("train-init/b.safetensors");
    json1(&tiny_train(
        "intensity",
        &data,
        &b,
        "2",
        &["--init", &a, "--lr", "1e-9", "--json"],
    ));
    let rows = |p: &str| -> Vec<(usize, f64)> {
        let csv = p.replace(".safetensors", ".loss.csv");
        std::fs::read_to_string(csv)
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| {
                let mut it = l.split(',');
                (
                    it.next().unwrap().parse().unwrap(),
                    it.next().unwrap().parse().unwrap(),
                )
            })
            .collect()
    };
    let (la, lb) = (rows(&a), rows(&b));
    assert_eq!(lb.iter().map(|r| r.0).collect::<Vec<_>>(), vec![1, 2]);
    let last_a: f64 = la[30..].iter().map(|r| r.1).sum::<f64>() / 10.0;
    assert!(
        lb[0].1 < 0.8 * la[0].1,
        "fine-tuned first loss {} vs A's first {} (A's last ten {last_a})",
        lb[0].1,
        la[0].1
    );
    // Errors: another architecture's weights, categories of another data set, --resume too.
    let transparent = fixture("synth/transparent");
    let cases: [(Vec<&str>, &str); 3] = [
        (
            tiny_train("concat", &transparent, &b, "2", &["--init", &a]),
            "concat",
        ),
        (
            tiny_train("intensity", &transparent, &b, "2", &["--init", &a]),
            "categories",
        ),
        (
            tiny_train("intensity", &data, &b, "2", &["--init", &a, "--resume"]),
            "cannot be used with",
        ),
    ];
    for (args, want) in cases {
        let o = run1(&args);
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && e.contains(want), "{args:?}: {e}");
    }
}
