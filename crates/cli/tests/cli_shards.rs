//! Shards through the CLI: `synth --first-frame`, `dataset merge`, `eval --frames` and
//! `eval merge` (the contract's lines), and their errors.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{fixture, json, run, tmp};

const SYNTH: &[&str] = &[
    "synth",
    "--mesh",
    "",
    "--mesh-scale",
    "0.02",
    "--width",
    "128",
    "--height",
    "96",
    "--objects",
    "4",
    "--seed",
    "21",
];

fn synth(extra: &[&str]) -> serde_json::Value {
    let mesh = fixture("meshes/fandisk.obj");
    let mut args: Vec<&str> = SYNTH.to_vec();
    args[2] = &mesh;
    args.extend_from_slice(extra);
    args.push("--json");
    json(&args)
}

fn tree(dir: &str) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![std::path::PathBuf::from(dir)];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            if e.path().is_dir() {
                stack.push(e.path());
            } else {
                let rel = e.path().strip_prefix(dir).unwrap().display().to_string();
                out.push((rel, std::fs::read(e.path()).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn synth_shards_merge_into_one_runs_bytes_and_eval_ranges_into_one_runs_totals() {
    let (one, a, b, merged) = (tmp("sh-one"), tmp("sh-a"), tmp("sh-b"), tmp("sh-merged"));
    for d in [&one, &a, &b, &merged] {
        let _ = std::fs::remove_dir_all(d);
    }
    synth(&["--count", "4", "--out", &one]);
    let v = synth(&["--first-frame", "1", "--count", "3", "--out", &b]);
    assert_eq!(
        (v["first_frame"].as_u64(), v["frames"].as_u64()),
        (Some(1), Some(3))
    );
    synth(&["--count", "1", "--out", &a]);
    let m = json(&["dataset", "merge", &b, &a, "--out", &merged, "--json"]);
    assert_eq!(
        (m["shards"].as_u64(), m["frames"].as_u64()),
        (Some(2), Some(4))
    );
    assert!(
        tree(&one) == tree(&merged),
        "merged shards differ from one run"
    );

    // A shard of other settings: the error names it and the setting.
    let other = tmp("sh-other");
    let _ = std::fs::remove_dir_all(&other);
    synth(&[
        "--first-frame",
        "1",
        "--count",
        "1",
        "--backdrop",
        "novel",
        "--out",
        &other,
    ]);
    let o = run(&["dataset", "merge", &a, &other, "--out", &tmp("sh-x")]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        e.contains(&format!("shard {other}")) && e.contains("backdrop = \"novel\""),
        "{e}"
    );

    // Eval: two ranges merged give one run's totals.
    let cell = format!("{one}/cell.toml");
    let (r0, r1, rm) = (tmp("ev-r0"), tmp("ev-r1"), tmp("ev-rm"));
    let all = json(&["eval", "--cell", &cell, "--dataset", &one, "--json"]);
    // One range by --frames, the other by --first-frame (to the end).
    for (range, report) in [(["--frames", "0..3"], &r0), (["--first-frame", "3"], &r1)] {
        let mut args = vec!["eval", "--cell", &cell, "--dataset", &one, "--json"];
        args.extend(range);
        args.extend(["--report", report.as_str()]);
        json(&args);
    }
    let mv = json(&[
        "eval",
        "merge",
        &r1,
        &format!("{r0}/report.json"),
        "--dataset",
        &one,
        "--report",
        &rm,
        "--json",
    ]);
    for k in [
        "frames",
        "picked",
        "pose_success",
        "pick_success",
        "precision",
        "recall",
        "mask_ap",
        "mask_iou",
    ] {
        assert_eq!(mv[k], all[k], "{k}");
    }
    assert!(std::path::Path::new(&rm).join("report.md").exists());
    let o = run(&["eval", "merge", &r0, &r0, "--dataset", &one]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("is named twice"));
    for (range, says) in [
        (["--frames", "3..2"], "holds no frame"),
        (["--first-frame", "9"], "lists 4 frames (0-3)"),
    ] {
        let mut args = vec!["eval", "--cell", &cell, "--dataset", &one];
        args.extend(range);
        let o = run(&args);
        assert!(
            String::from_utf8_lossy(&o.stderr).contains(says),
            "{range:?}"
        );
    }
    for d in [one, a, b, merged, other, r0, r1, rm] {
        let _ = std::fs::remove_dir_all(d);
    }
}
