//! `binpick pick --rerun`: a recording for the Rerun viewer beside the same result. Without the
//! `rerun` feature the flag is an error that says how to build it. With it, the file is checked
//! by the viewer's own SDK when `BINPICK_RERUN_PYTHON` names a Python that has
//! `rerun-sdk==0.36.3` (CI sets it; `scripts/check_recording.py`).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{run, tmp};

#[cfg(not(feature = "rerun"))]
#[test]
fn pick_rerun_without_the_feature_says_how_to_build_it() {
    use common::fixture;
    let out = tmp("no-feature.rrd");
    let o = run(&[
        "pick",
        "--cell",
        &fixture("synth/fandisk/cell.toml"),
        "--frame",
        &fixture("synth/fandisk/frames/000000"),
        "--rerun",
        &out,
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--features rerun"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(!std::path::Path::new(&out).exists());
}

#[cfg(feature = "rerun")]
#[test]
fn pick_rerun_writes_a_recording_the_sdk_loads_and_the_same_json() {
    use common::{bundled_pick_args, json, sdk_check, untimed};
    let out = tmp("pick.rrd");
    let owned = bundled_pick_args();
    let args: Vec<&str> = owned.iter().map(String::as_str).collect();
    let plain = json(&args);
    let mut with = args.clone();
    with.extend(["--rerun", &out]);
    let recorded = json(&with);
    assert_eq!(untimed(plain), untimed(recorded));
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(&bytes[..3], b"RRF");
    sdk_check(&out, 1);
    // A recording that cannot be written fails the command before any pick, naming the file.
    let bad = tmp("no-such-folder/x/pick.rrd");
    let mut with = args.clone();
    with.extend(["--rerun", &bad]);
    let o = run(&with);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("no-such-folder"));
}
