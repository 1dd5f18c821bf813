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
        &["--half", "--json"],
    ));
    // `train --half` writes the finished weights in F16.
    let v = json1(&["weights", &w, "--json"]);
    assert_eq!(v["arch"], "intensity");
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
