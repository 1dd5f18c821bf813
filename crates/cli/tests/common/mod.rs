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
