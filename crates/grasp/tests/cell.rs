//! The cell file: the example loads, symmetric expansion counts, orientation terms, and every
//! kind of bad input gives an error naming the file, the key and the problem.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::*;

use binpick_grasp::{Cell, GraspError, Planner};

fn example() -> String {
    std::fs::read_to_string(fixture("cells/example.toml")).unwrap()
}

fn err(text: &str) -> String {
    Cell::from_toml(text, "bad.toml").unwrap_err().to_string()
}

#[test]
fn the_example_cell_loads_with_its_documented_values() {
    let c = cell();
    assert_eq!(c.file.bin.inner_size, [0.40, 0.30, 0.20]);
    assert_eq!(c.grasps["box"].len(), 3);
    assert!(
        (c.rim_height() - (-1.0 + 0.2)).abs() < 1e-12,
        "rim {}",
        c.rim_height()
    );
    assert_eq!(c.up.into_inner(), nalgebra::Vector3::new(0.0, 0.0, -1.0));
    // Defaults fill the optional tables.
    let text = example();
    let cut = text.find("[checks]").unwrap();
    let end = text.find("# One table per object model").unwrap();
    let bare = format!("{}{}", &text[..cut], &text[end..]);
    let d = Cell::from_toml(&bare, "bare.toml").unwrap();
    assert_eq!(d.file.checks, binpick_grasp::cell::Checks::default());
    assert_eq!(d.file.weights, binpick_grasp::cell::Weights::default());
}

#[test]
fn symmetric_expansion_gives_the_expected_number_of_equivalent_grasps() {
    for (sym, n) in [
        ("order = 2 }", 2),
        ("order = 4 }", 4),
        ("order = 1 }", 1),
        ("continuous = true, step_deg = 30 }", 12),
        ("continuous = true, step_deg = 7.5 }", 48),
    ] {
        let c = cell_with("order = 2 }", sym);
        let pinch: Vec<_> = c.grasps["box"]
            .iter()
            .filter(|g| g.name.starts_with("pinch") && g.name != "pinch-long")
            .collect();
        assert_eq!(pinch.len(), n, "{sym}");
        assert_eq!(pinch[0].name, "pinch");
        // Each copy is the first turned about the object's z by k * 360 / n degrees.
        for (k, g) in pinch.iter().enumerate() {
            let rel = pinch[0].tool.rotation.inverse() * g.tool.rotation;
            let want = (k as f64 * 360.0 / n as f64) % 360.0;
            let ang = rel.angle().to_degrees();
            assert!(
                (ang - want.min(360.0 - want)).abs() < 1e-9,
                "{sym} #{k}: {ang}"
            );
            assert!((g.tool.translation.vector - pinch[0].tool.translation.vector).norm() < 1e-12);
        }
    }
}

#[test]
fn orientation_terms_are_the_roll_pitch_yaw_from_the_preferred_orientation() {
    let cell = cell();
    let pose = box_pose(&cell, 0.0, 0.0, 23.0);
    let t = target(&pose);
    let c = Planner::new(&cell, &t, &vec![true; t.len()])
        .unwrap()
        .plan("box", &pose)
        .unwrap();
    let p = c.iter().find(|x| x.name == "pinch").unwrap();
    // Tool z straight down, turned 23 + 90 degrees about it from the preferred orientation.
    assert!(p.raw.roll < 1e-9 && p.raw.pitch < 1e-9, "{:?}", p.raw);
    assert!(
        (p.raw.yaw - 113f64.to_radians()).abs() < 1e-9,
        "{:?}",
        p.raw
    );
    let q = c.iter().find(|x| x.name == "pinch#1").unwrap();
    assert!((q.raw.yaw - 67f64.to_radians()).abs() < 1e-9, "{:?}", q.raw);
    assert!(
        q.cost < p.cost,
        "the half-turned copy is closer to the preferred yaw"
    );
}

#[test]
fn an_unknown_model_lists_the_known_ones() {
    let e = cell().model_grasps("fandisk").unwrap_err();
    assert!(matches!(e, GraspError::UnknownModel { .. }));
    assert_eq!(e.to_string(), "no model `fandisk` in the cell; it has: box");
}

#[test]
fn bad_cells_name_the_file_the_key_and_the_problem() {
    let text = example();
    let cases: Vec<(String, &str)> = vec![
        // An empty grasp list.
        (
            text[..text.find("[[models.box.grasps]]").unwrap()].to_string() + "grasps = []\n",
            "bad.toml: `models.box.grasps`: the grasp list is empty",
        ),
        // A non-orthonormal rotation.
        (
            text.replacen("rpy_deg = [180.0, 0.0, 90.0]", "rotation = [[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 1.0]]", 1),
            "bad.toml: `models.box.grasps[0]`: rotation is not orthonormal",
        ),
        // A reflection.
        (
            text.replacen("rpy_deg = [180.0, 0.0, 90.0]", "rotation = [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]", 1),
            "det = -1.0000",
        ),
        // Negative sizes.
        (text.replacen("inner_size = [0.40, 0.30, 0.20]", "inner_size = [0.40, -0.30, 0.20]", 1), "`bin.inner_size[1]`: -0.3 is not a positive"),
        (text.replacen("finger = [0.01, 0.02, 0.06]", "finger = [0.01, 0.02, -0.06]", 1), "`gripper.finger[2]`"),
        (text.replacen("wall_thickness = 0.01", "wall_thickness = 0.0", 1), "`bin.wall_thickness`"),
        // Inconsistent values.
        (text.replacen("stroke = 0.07", "stroke = 0.09", 1), "`gripper.stroke`: a stroke of 0.09 m exceeds"),
        (text.replacen("depth = 0.02 ", "depth = 0.08 ", 1), "`gripper.depth`: depth 0.08 m is longer than the fingers"),
        (text.replacen("workspace_max = [0.2, 0.6, 0.8]", "workspace_max = [0.2, -0.7, 0.8]", 1), "`robot.workspace_min[1]`"),
        (text.replacen("up = [0.0, 0.0, -1.0]", "up = [0.0, 0.0, 0.0]", 1), "`robot.up`"),
        (text.replacen("order = 2 }", "order = 0 }", 1), "`models.box.grasps[0].symmetry`"),
        (text.replacen("approach_cone_deg = 30.0", "approach_cone_deg = 200.0", 1), "`checks.approach_cone_deg`"),
        (text.replacen("distance = 1.0 ", "distance = -1.0 ", 1), "`weights.distance`"),
        (text.replacen("scene_spacing = 0.001", "scene_spacing = 0.005", 1), "`checks.scene_spacing`: 0.005 m is coarser than checks.target_distance"),
        (text.replacen("scene_spacing = 0.001", "scene_spacing = -0.001", 1), "`checks.scene_spacing`: -0.001 is not a non-negative"),
        // Both rotation forms at once.
        (text.replacen("rpy_deg = [180.0, 0.0, 90.0]", "rpy_deg = [180.0, 0.0, 90.0]\nrotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]", 1), "not both"),
        // Malformed TOML lines: the parser's line and the key.
        (text.replacen("wall_thickness = 0.01", "wall_thickness = 0.01 0.02", 1), "bad.toml: TOML parse error at line 8"),
        (text.replacen("wall_thickness = 0.01", "wall_thicknes = 0.01", 1), "wall_thicknes"),
        (text.replacen("max_opening = 0.08", "max_opening = \"wide\"", 1), "max_opening"),
        (text.replacen("type = \"parallel-jaw\"", "type = \"vacuum\"", 1), "vacuum"),
    ];
    for (t, want) in cases {
        let e = err(&t);
        assert!(e.contains(want), "want {want:?} in: {e}");
        assert!(e.starts_with("bad.toml: "), "{e}");
        assert!(!e.contains('\n'), "one line: {e}");
    }
    let e = Cell::load("/nonexistent/cell.toml")
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("/nonexistent/cell.toml: "), "{e}");
}

#[test]
fn planning_bad_input_is_a_typed_error() {
    let cell = cell();
    let nan = vec![binpick_cloud::Point::new(f32::NAN, 0.0, 0.0); 10];
    assert!(Planner::new(&cell, &nan, &[false; 10]).is_err());
    assert!(Planner::new(&cell, &[], &[]).is_err());
    let t = target(&box_pose(&cell, 0.0, 0.0, 0.0));
    assert!(
        Planner::new(&cell, &t, &[true; 3]).is_err(),
        "mask length mismatch"
    );
    let p = Planner::new(&cell, &t, &vec![true; t.len()]).unwrap();
    let mut bad = box_pose(&cell, 0.0, 0.0, 0.0);
    bad.translation.vector.x = f64::NAN;
    assert!(p.plan("box", &bad).is_err());
    assert!(p.plan("nope", &box_pose(&cell, 0.0, 0.0, 0.0)).is_err());
    assert!(binpick_grasp::target_mask(&t, &[], 0.003).is_err());
}

#[test]
fn a_cell_written_as_toml_reads_back_to_the_same_values() {
    for f in ["cells/example.toml", "synth/fandisk/cell.toml"] {
        let p = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/").to_string() + f;
        let cell = Cell::load(&p).unwrap();
        let text = cell.file.to_toml().unwrap();
        let back = Cell::from_toml(&text, "written.toml").unwrap();
        assert_eq!(back.file, cell.file, "{f}:\n{text}");
        assert_eq!(back.grasps, cell.grasps, "{f}");
        // Written again, byte for byte the same.
        assert_eq!(back.file.to_toml().unwrap(), text, "{f}");
    }
}

#[test]
fn a_models_stated_symmetries_close_into_their_group_and_bad_ones_name_their_key() {
    use nalgebra::Point3;
    let text = example();
    let with = |syms: &str| {
        text.replacen(
            "[models.box]\n",
            &format!("[models.box]\nsymmetries = {syms}\n"),
            1,
        )
    };
    // Unstated: none resolved (the pipeline finds them from the mesh).
    assert!(cell().symmetries.is_empty());
    // Stated as none: an empty group.
    let c = Cell::from_toml(&with("[]"), "c.toml").unwrap();
    assert_eq!(c.symmetries["box"], vec![]);
    // A box: half turns about z and x generate the half turn about y too (3 besides the identity).
    let c = Cell::from_toml(
        &with("[{ axis = [0.0, 0.0, 1.0], order = 2 }, { axis = [1.0, 0.0, 0.0], order = 2 }]"),
        "c.toml",
    )
    .unwrap();
    let g = &c.symmetries["box"];
    assert_eq!(g.len(), 3, "{g:?}");
    let y_half = g.iter().any(|s| {
        s.rotation.axis_angle().is_some_and(|(a, t)| {
            (a.y.abs() - 1.0).abs() < 1e-9 && (t - std::f64::consts::PI).abs() < 1e-9
        })
    });
    assert!(y_half, "{g:?}");
    // Every product stays in the group (closed), and each keeps the axis' point fixed.
    let c = Cell::from_toml(
        &with("[{ axis = [0.0, 0.0, 1.0], order = 4, point = [0.01, 0.0, 0.0] }, { axis = [1.0, 0.0, 0.0], order = 2, point = [0.01, 0.0, 0.0] }]"),
        "c.toml",
    )
    .unwrap();
    let g = &c.symmetries["box"];
    assert_eq!(g.len(), 7, "the dihedral group of order 8");
    let p = Point3::new(0.01, 0.0, 0.0);
    for a in g {
        assert!((a * p - p).norm() < 1e-12);
        for b in g {
            let ab = a * b;
            let identity = ab.rotation.angle() < 1e-9 && ab.translation.vector.norm() < 1e-9;
            let member = g.iter().any(|s| {
                s.rotation.angle_to(&ab.rotation) < 1e-9
                    && (s.translation.vector - ab.translation.vector).norm() < 1e-9
            });
            assert!(identity || member, "closed");
        }
    }
    // A lathe part sampled every 10 degrees, flipped end over end: 72 poses.
    let c = Cell::from_toml(
        &with("[{ axis = [0.0, 0.0, 1.0], continuous = true, step_deg = 10 }, { axis = [0.0, 1.0, 0.0], order = 2 }]"),
        "c.toml",
    )
    .unwrap();
    assert_eq!(c.symmetries["box"].len(), 71);
    // Bad input names the key.
    for (syms, want) in [
        (
            "[{ axis = [0.0, 0.0, 0.0], order = 2 }]",
            "`models.box.symmetries[0].axis`",
        ),
        (
            "[{ axis = [0.0, 0.0, 1.0] }]",
            "`models.box.symmetries[0]`: give `order = N`",
        ),
        (
            "[{ axis = [0.0, 0.0, 1.0], order = 2, point = [0.0, nan, 0.0] }]",
            "`models.box.symmetries[0].point`",
        ),
        // Two 5-fold turns about axes 30 degrees apart generate no finite group.
        (
            "[{ axis = [0.0, 0.0, 1.0], order = 5 }, { axis = [0.5, 0.0, 0.866], order = 5 }]",
            "`models.box.symmetries`: these rotations generate more than 720",
        ),
    ] {
        let e = err(&with(syms));
        assert!(e.contains(want), "want {want:?} in: {e}");
        assert!(!e.contains('\n'), "{e}");
    }
}
