//! `binpick grasp` on a scene written here: the example cell's box in its bin, a neighbour, the
//! floor; the target told by its crop or by the model's mesh.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{fixture, json, run, tmp};

use binpick::cloud::io::{self, PcdEncoding, TriMesh};
use binpick::cloud::sample::{MeshSampling, sample_mesh};
use binpick::cloud::{Point, PointCloud};
use binpick::grasp::Cell;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

fn surface(pose: &Isometry3<f64>, h: [f32; 3], seed: u64) -> Vec<Point> {
    let s = sample_mesh(
        &TriMesh::cuboid(h[0], h[1], h[2]),
        &MeshSampling {
            points: 5000,
            seed,
            ..Default::default()
        },
    )
    .unwrap();
    s.points
        .iter()
        .map(|p| (pose * p.cast::<f64>()).cast::<f32>())
        .collect()
}

/// Writes scene.pcd, target.pcd and pose.json; returns their paths.
fn write_scene(tag: &str) -> (String, String, String) {
    let cell = Cell::load(fixture("cells/example.toml")).unwrap();
    let at = |x: f64, y: f64| {
        cell.bin_pose
            * Isometry3::from_parts(
                Translation3::new(x, y, 0.015),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3),
            )
    };
    let pose = at(0.0, 0.0);
    let target = surface(&pose, [0.04, 0.025, 0.015], 1);
    let mut pts = target.clone();
    pts.extend(surface(&at(0.12, 0.0), [0.04, 0.025, 0.015], 2));
    let (scene, crop, pj) = (
        tmp(&format!("{tag}-scene.pcd")),
        tmp(&format!("{tag}-target.pcd")),
        tmp(&format!("{tag}-pose.json")),
    );
    io::write_pcd(
        &scene,
        &PointCloud::from_points(pts),
        PcdEncoding::Binary,
        None,
    )
    .unwrap();
    io::write_pcd(
        &crop,
        &PointCloud::from_points(target),
        PcdEncoding::Binary,
        None,
    )
    .unwrap();
    let rows = binpick::pose::se3::to_rows(&pose);
    std::fs::write(&pj, serde_json::json!({"transform": rows}).to_string()).unwrap();
    (scene, crop, pj)
}

#[test]
fn grasp_ranks_the_example_cells_grasps_with_reasons() {
    let (scene, crop, pose) = write_scene("a");
    let v = json(&[
        "grasp",
        "--cell",
        &fixture("cells/example.toml"),
        "--model",
        "box",
        "--pose",
        &pose,
        "--scene",
        &scene,
        "--target",
        &crop,
        "--json",
    ]);
    assert_eq!(v["evaluated"], 3);
    assert_eq!(v["feasible"], 2);
    assert!(v["best"].as_str().unwrap().starts_with("pinch"));
    let c = v["candidates"].as_array().unwrap();
    // The two pinch copies are a half turn apart, so suppression keeps both.
    assert_eq!(c.len(), 3);
    for k in ["name", "pose", "cost", "terms", "feasible", "reasons"] {
        assert!(c[0].get(k).is_some(), "{k}");
    }
    let m: Vec<Vec<f64>> = serde_json::from_value(c[0]["pose"].clone()).unwrap();
    assert_eq!(m.len(), 4);
    assert_eq!(m[3], vec![0.0, 0.0, 0.0, 1.0]);
    let t = &c[0]["terms"];
    let sum: f64 = ["distance", "depth", "roll", "pitch", "yaw", "clearance"]
        .iter()
        .map(|k| t[k].as_f64().unwrap())
        .sum();
    assert!((sum - c[0]["cost"].as_f64().unwrap()).abs() < 1e-9);
    let last = &c[2];
    assert_eq!(last["name"], "pinch-long");
    assert_eq!(last["feasible"], false);
    assert!(last["reasons"][0].as_str().unwrap().starts_with("width:"));
    // --top 1 keeps the best only.
    let v1 = json(&[
        "grasp",
        "--cell",
        &fixture("cells/example.toml"),
        "--model",
        "box",
        "--pose",
        &pose,
        "--scene",
        &scene,
        "--target",
        &crop,
        "--top",
        "1",
        "--json",
    ]);
    assert_eq!(v1["candidates"].as_array().unwrap().len(), 1);
    assert_eq!(v1["candidates"][0]["name"], v["best"]);
}

#[test]
fn grasp_tells_the_target_by_the_cells_mesh() {
    let (scene, _, pose) = write_scene("b");
    let dir = std::path::Path::new(&scene).parent().unwrap().to_path_buf();
    // The box as an OBJ next to a copy of the cell that names it.
    let m = TriMesh::cuboid(0.04, 0.025, 0.015);
    let mut obj = String::new();
    for v in &m.vertices {
        obj += &format!("v {} {} {}\n", v.x, v.y, v.z);
    }
    for f in &m.faces {
        obj += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    std::fs::write(dir.join("box.obj"), obj).unwrap();
    let text = std::fs::read_to_string(fixture("cells/example.toml")).unwrap();
    let cell = dir.join("cell.toml");
    std::fs::write(
        &cell,
        text.replacen("[models.box]", "[models.box]\nmesh = \"box.obj\"", 1),
    )
    .unwrap();
    let v = json(&[
        "grasp",
        "--cell",
        cell.to_str().unwrap(),
        "--model",
        "box",
        "--pose",
        &pose,
        "--scene",
        &scene,
        "--json",
    ]);
    assert_eq!(v["feasible"], 2);
    let t = v["target_points"].as_u64().unwrap();
    assert!((4900..=5000).contains(&t), "{t} target points of 5000");
}

#[test]
fn grasp_errors_name_what_is_wrong() {
    let (scene, crop, pose) = write_scene("c");
    let cell = fixture("cells/example.toml");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec![
                "grasp", "--cell", &cell, "--model", "fandisk", "--pose", &pose, "--scene", &scene,
                "--target", &crop,
            ],
            "no model `fandisk` in the cell; it has: box",
        ),
        (
            vec![
                "grasp", "--cell", &cell, "--model", "box", "--pose", &pose, "--scene", &scene,
            ],
            "names no mesh",
        ),
        (
            vec![
                "grasp",
                "--cell",
                "/nonexistent.toml",
                "--model",
                "box",
                "--pose",
                &pose,
                "--scene",
                &scene,
            ],
            "/nonexistent.toml",
        ),
        (
            vec![
                "grasp", "--cell", &cell, "--model", "box", "--pose", &scene, "--scene", &scene,
                "--target", &crop,
            ],
            "c-scene.pcd: stream did not contain valid UTF-8",
        ),
    ];
    for (args, want) in cases {
        let o = run(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(want), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    }
}
