//! `binpick features` and `binpick register` against PCL's data and ground truth.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{bin, fixture, json, tmp};

fn transform(v: &serde_json::Value) -> Vec<Vec<f64>> {
    serde_json::from_value(v["transform"].clone()).unwrap()
}

/// Rotation (degrees) and translation (metres) between two row-major 4x4 transforms.
fn errors(a: &[Vec<f64>], b: &[Vec<f64>]) -> (f64, f64) {
    let tr: f64 = (0..3)
        .map(|i| (0..3).map(|k| a[k][i] * b[k][i]).sum::<f64>())
        .sum();
    let ang = ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
    let dt = (0..3)
        .map(|i| (a[i][3] - b[i][3]).powi(2))
        .sum::<f64>()
        .sqrt();
    (ang, dt)
}

fn gt() -> Vec<Vec<f64>> {
    let v: Vec<f64> = std::fs::read_to_string(fixture("pcl/gt_bun0_to_bun4_pcl.txt"))
        .unwrap()
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    v.chunks(4).take(4).map(|r| r.to_vec()).collect()
}

#[test]
fn register_bun0_to_bun4_and_refine_from_init() {
    let v = json(&[
        "register",
        "--model",
        &fixture("pcl/bun0.pcd"),
        "--scene",
        &fixture("pcl/bun4.pcd"),
        "--voxel",
        "0.01",
        "--json",
    ]);
    for k in ["fitness", "inlier_rmse", "compute_ms"] {
        assert!(v[k].is_number(), "{k}");
    }
    for k in ["preprocess", "features", "ransac", "icp"] {
        assert!(v["stages_ms"][k].is_number(), "stages_ms.{k}");
    }
    assert!(v["ransac"]["iterations"].as_u64().unwrap() > 0 && v["icp"]["converged"] == true);
    let (dr, dt) = errors(&transform(&v), &gt());
    assert!(dr < 2.5 && dt < 0.005, "{dr} deg {dt} m");
    let init = tmp("init.json");
    std::fs::write(&init, v.to_string()).unwrap();
    let w = json(&[
        "register",
        "--model",
        &fixture("pcl/bun0.pcd"),
        "--scene",
        &fixture("pcl/bun4.pcd"),
        "--voxel",
        "0.01",
        "--init",
        &init,
        "--json",
    ]);
    assert_eq!(w["ransac"]["skipped"], true);
    let (dr, dt) = errors(&transform(&w), &transform(&v));
    assert!(
        dr < 0.01 && dt < 1e-4,
        "refining the result again moves it by {dr} deg {dt} m"
    );
}

#[test]
fn features_csv_matches_pcl() {
    let out = tmp("f.csv");
    let v = json(&[
        "features",
        &fixture("pcl/bunny.pcd"),
        &out,
        "--normal-radius",
        "0.03",
        "--fpfh-radius",
        "0.05",
        "--json",
    ]);
    assert_eq!(v["output_points"], 397);
    let ours: Vec<Vec<f32>> = std::fs::read_to_string(&out)
        .unwrap()
        .lines()
        .map(|l| l.split(',').map(|t| t.parse().unwrap()).collect())
        .collect();
    let pcl: Vec<f32> = std::fs::read_to_string(fixture("oracles/pcl113_bunny_fpfh_n003_f005.csv"))
        .unwrap()
        .lines()
        .map(|l| l.trim().parse().unwrap())
        .collect();
    assert!(ours.iter().all(|r| r.len() == 33));
    let within = ours
        .iter()
        .zip(pcl.chunks(33))
        .filter(|(a, b)| {
            a.iter()
                .zip(b.iter())
                .map(|(x, y)| (x - y).abs())
                .sum::<f32>()
                <= 3.0
        })
        .count();
    assert!(within as f64 >= 0.95 * 397.0, "{within} of 397 within L1 3");
}

#[test]
fn register_bad_input() {
    let o = bin()
        .args([
            "register",
            "--model",
            &fixture("pcl/bun0.pcd"),
            "--scene",
            &fixture("pcl/bun4.pcd"),
            "--voxel",
            "0",
        ])
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("voxel"));
    let bad = tmp("bad.json");
    std::fs::write(
        &bad,
        r#"{"transform": [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}"#,
    )
    .unwrap();
    let o = bin()
        .args([
            "register",
            "--model",
            &fixture("pcl/bun0.pcd"),
            "--scene",
            &fixture("pcl/bun4.pcd"),
            "--voxel",
            "0.01",
            "--init",
            &bad,
        ])
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("not a rotation"));
    // A model that does not match the scene is flagged, never a silent pose.
    let v = json(&[
        "register",
        "--model",
        &fixture("pcl/cube.ply"),
        "--scene",
        &fixture("pcl/bun4.pcd"),
        "--voxel",
        "0.01",
        "--json",
    ]);
    assert!(
        v["fitness"].as_f64().unwrap() < 0.1 && v["icp"]["converged"] == false,
        "{v}"
    );
}

#[test]
fn a_saved_model_registers_like_the_cloud_it_was_built_from() {
    let m = tmp("bun0.bpm");
    let built = json(&[
        "model",
        &fixture("pcl/bun0.pcd"),
        &m,
        "--voxel",
        "0.01",
        "--json",
    ]);
    assert_eq!(built["dense_points"], 397);
    assert!(built["keypoints"].as_u64().unwrap() > 100);
    let args = |model: &str, icp: &str| {
        json(&[
            "register",
            "--model",
            model,
            "--scene",
            &fixture("pcl/bun4.pcd"),
            "--voxel",
            "0.01",
            "--icp",
            icp,
            "--json",
        ])
    };
    let (a, b) = (
        args(&m, "point-to-plane"),
        args(&fixture("pcl/bun0.pcd"), "point-to-plane"),
    );
    assert_eq!(
        a["transform"], b["transform"],
        "the .bpm model and the cloud give one answer"
    );
    // A loaded model's ICP targets are prepared once, outside compute_ms, and said apart.
    assert!(a["model_targets_ms"].as_f64().is_some_and(|t| t >= 0.0));
    assert!(b.get("model_targets_ms").is_none());
    for icp in ["gicp", "point-to-point"] {
        let (dr, dt) = errors(&transform(&args(&m, icp)), &gt());
        assert!(dr < 2.5 && dt < 0.005, "{icp}: {dr} deg {dt} m");
    }
}

#[test]
fn model_and_register_errors_say_what_to_do() {
    let m = tmp("bun0-v01.bpm");
    json(&[
        "model",
        &fixture("pcl/bun0.pcd"),
        &m,
        "--voxel",
        "0.01",
        "--json",
    ]);
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![
                "register".into(),
                "--model".into(),
                m.clone(),
                "--scene".into(),
                fixture("pcl/bun4.pcd"),
                "--voxel".into(),
                "0.02".into(),
            ],
            "rebuild the model",
        ),
        (
            vec![
                "register".into(),
                "--model".into(),
                fixture("pcl/bun0.pcd"),
                "--scene".into(),
                fixture("pcl/bun4.pcd"),
                "--voxel".into(),
                "0.01".into(),
                "--kernel".into(),
                "cauchy:1".into(),
            ],
            "expected none, huber:K or tukey:K",
        ),
        (
            vec![
                "model".into(),
                fixture("pcl/bun0.pcd"),
                tmp("x.bpm"),
                "--voxel".into(),
                "0.01".into(),
                "--keypoints".into(),
                "iss".into(),
            ],
            "expected all, voxel:LEAF or iss:RADIUS",
        ),
        (
            vec![
                "model".into(),
                fixture("pcl/bun0.pcd"),
                tmp("x.bpm"),
                "--voxel".into(),
                "0".into(),
            ],
            "voxel",
        ),
        (
            vec![
                "model".into(),
                fixture("pcl/bun0.pcd"),
                tmp("x.bpm"),
                "--voxel".into(),
                "0.01".into(),
                "--symmetry".into(),
                "0,0,1".into(),
            ],
            "AXIS_X,AXIS_Y,AXIS_Z:ORDER",
        ),
    ];
    for (args, want) in cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = common::run(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(want), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    }
    // A truncated model file.
    let bytes = std::fs::read(&m).unwrap();
    let cut = tmp("cut.bpm");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let o = common::run(&[
        "register",
        "--model",
        &cut,
        "--scene",
        &fixture("pcl/bun4.pcd"),
        "--voxel",
        "0.01",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("not a usable binpick model file"),
        "{err}"
    );
}
