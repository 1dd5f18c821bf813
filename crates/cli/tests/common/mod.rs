//! Helpers shared by the CLI tests: the binary, fixtures, scratch files, JSON output.
#![allow(dead_code, clippy::unwrap_used)]

use std::path::PathBuf;
use std::process::{Command, Output};

pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_binpick"))
}

pub fn fixture(rel: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures")
        .join(rel)
        .display()
        .to_string()
}

pub fn tmp(name: &str) -> String {
    let d = std::env::temp_dir().join(format!("binpick-cli-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name).display().to_string()
}

pub fn run(args: &[&str]) -> Output {
    bin().args(args).output().unwrap()
}

pub fn json(args: &[&str]) -> serde_json::Value {
    let o = run(args);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let s = String::from_utf8(o.stdout).unwrap();
    assert_eq!(
        s.trim().lines().count(),
        1,
        "exactly one JSON object on stdout: {s}"
    );
    serde_json::from_str(s.trim()).unwrap()
}

/// A one-frame fandisk data set rendered with `synth --depth-png` into a fresh `tmp(name)`;
/// returns the folder.
pub fn synth_depth(name: &str, objects: usize, width: usize, height: usize, seed: u64) -> String {
    let out = tmp(name);
    let _ = std::fs::remove_dir_all(&out);
    let (k, w, h, s) = (
        objects.to_string(),
        width.to_string(),
        height.to_string(),
        seed.to_string(),
    );
    let o = run(&[
        "synth",
        "--mesh",
        &fixture("meshes/fandisk.obj"),
        "--mesh-scale",
        "0.02",
        "--count",
        "1",
        "--objects",
        &k,
        "--width",
        &w,
        "--height",
        &h,
        "--seed",
        &s,
        "--depth-png",
        "--out",
        &out,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

/// Loads a recording with the Rerun viewer's own SDK (`scripts/check_recording.py`) and checks
/// it holds `picks` picks, when `BINPICK_RERUN_PYTHON` names a Python with rerun-sdk 0.36.3
/// (CI sets it); says so and returns otherwise.
pub fn sdk_check(rrd: &str, picks: usize) {
    let Ok(py) = std::env::var("BINPICK_RERUN_PYTHON") else {
        eprintln!("BINPICK_RERUN_PYTHON unset: {rrd} not loaded with rerun-sdk");
        return;
    };
    let o = Command::new(py)
        .args([
            &fixture("../scripts/check_recording.py"),
            rrd,
            "--picks",
            &picks.to_string(),
        ])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Sends SIGTERM to a child process.
pub fn sigterm(child: &std::process::Child) {
    let pid = child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .unwrap()
            .success()
    );
}

/// `pick --json` on the bundled fandisk frame, as arguments (append more).
pub fn bundled_pick_args() -> Vec<String> {
    vec![
        "pick".into(),
        "--cell".into(),
        fixture("synth/fandisk/cell.toml"),
        "--frame".into(),
        fixture("synth/fandisk/frames/000000"),
        "--json".into(),
    ]
}

/// A pick's JSON without its timings (the only keys two runs may differ in).
pub fn untimed(mut v: serde_json::Value) -> serde_json::Value {
    let o = v.as_object_mut().unwrap();
    assert!(o.remove("compute_ms").is_some() && o.remove("stages_ms").is_some());
    v
}
