//! The ranking against a brute-force one, and the scene index's queries against loops over every
//! point (proptest), and the parry boundary against analytic answers.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::*;

use binpick_cloud::Point;
use binpick_grasp::collision::BinWalls;
use binpick_grasp::geometry::Solid;
use binpick_grasp::occupancy::SceneIndex;
use binpick_grasp::{Planner, Rejection};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;

#[test]
fn the_ranking_equals_a_brute_force_ranking() {
    let cell = cell_with("order = 2 }", "order = 12 }");
    let pose = box_pose(&cell, 0.05, -0.03, 23.0);
    let t = target(&pose);
    let o1 = box_points(
        &box_pose(&cell, 0.05, 0.03, 0.0),
        [0.04, 0.015, 0.015],
        3000,
        4,
    );
    let o2 = box_points(
        &box_pose(&cell, 0.14, -0.03, 60.0),
        [0.03, 0.02, 0.015],
        3000,
        5,
    );
    let others: Vec<Point> = o1.iter().chain(&o2).copied().collect();
    let (pts, mask) = scene(&t, &others);
    let planner = Planner::new(&cell, &pts, &mask).unwrap();
    let ranked = planner.plan("box", &pose).unwrap();
    // Brute force: every check that reads the scene by a loop over all points; the cost's
    // pose terms from their definitions.
    let w = &cell.file.weights;
    let ch = &cell.file.checks;
    let walls = BinWalls::new(&cell);
    let mut brute: Vec<(bool, f64, String)> = cell.grasps["box"]
        .iter()
        .map(|g| {
            let tool = pose * g.tool;
            let swept = planner.gripper_solids(&tool, ch.approach_distance);
            let inside = (0..pts.len())
                .filter(|&i| !mask[i] && swept.iter().any(|s| s.contains(&pts[i].cast())))
                .count();
            let c = planner.evaluate(&g.name, &tool);
            let scene_ok = inside <= ch.max_scene_points;
            assert_eq!(
                c.reasons
                    .iter()
                    .any(|r| matches!(r, Rejection::Scene { .. })),
                !scene_ok,
                "{}: {inside} points inside",
                g.name
            );
            let grasp = planner.gripper_solids(&tool, 0.0);
            let near = (0..pts.len())
                .filter(|&i| !mask[i])
                .map(|i| {
                    grasp
                        .iter()
                        .map(|s| s.distance(&pts[i].cast()))
                        .fold(f64::INFINITY, f64::min)
                })
                .fold(f64::INFINITY, f64::min);
            let p = Point3::from(tool.translation.vector);
            let base = cell.base_pose.inverse_transform_point(&p);
            let depth = cell.rim_height() - p.coords.dot(&cell.up);
            let clearance = near.min(walls.distance(&grasp)).min(ch.clearance_target);
            // The index computes clearance exact to CLEARANCE_TOLERANCE, never above the truth.
            let tol = binpick_grasp::plan::CLEARANCE_TOLERANCE;
            assert!(
                c.raw.clearance >= clearance - 1e-12 && c.raw.clearance <= clearance + tol,
                "{}: {} vs {clearance}",
                g.name,
                c.raw.clearance
            );
            let clearance = c.raw.clearance;
            let want = w.distance * base.coords.norm()
                + w.depth * depth
                + w.roll * c.raw.roll
                + w.pitch * c.raw.pitch
                + w.yaw * c.raw.yaw
                + w.clearance * (ch.clearance_target - clearance).max(0.0);
            assert!(
                (c.cost - want).abs() < 1e-9,
                "{}: {} vs {want}",
                g.name,
                c.cost
            );
            (c.feasible, c.cost, c.name)
        })
        .collect();
    brute.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.total_cmp(&b.1)).then(a.2.cmp(&b.2)));
    let got: Vec<(bool, f64, String)> = ranked
        .iter()
        .map(|c| (c.feasible, c.cost, c.name.clone()))
        .collect();
    assert_eq!(got, brute);
    assert!(ranked.iter().any(|c| c.feasible) && ranked.iter().any(|c| !c.feasible));
    assert!(ranked[0].feasible, "the cheapest feasible grasp wins");
}

fn solid() -> impl Strategy<Value = Solid> {
    (
        prop::array::uniform3(-0.05..0.05f64),
        prop::array::uniform3(-3.2..3.2f64),
        prop::array::uniform3(0.002..0.04f64),
        any::<bool>(),
    )
        .prop_map(|(c, r, h, cyl)| {
            let pose = Isometry3::from_parts(
                Translation3::new(c[0], c[1], c[2]),
                UnitQuaternion::from_scaled_axis(Vector3::new(r[0], r[1], r[2])),
            );
            if cyl {
                Solid::Cylinder {
                    pose,
                    radius: h[0],
                    half_height: h[1],
                }
            } else {
                Solid::Box {
                    pose,
                    half: Vector3::new(h[0], h[1], h[2]),
                }
            }
        })
}

fn cloud() -> impl Strategy<Value = (Vec<Point>, Vec<bool>)> {
    prop::collection::vec(
        (prop::array::uniform3(-0.06..0.06f32), any::<bool>()),
        1..600,
    )
    .prop_map(|v| {
        (
            v.iter()
                .map(|(p, _)| Point::new(p[0], p[1], p[2]))
                .collect(),
            v.iter().map(|(_, t)| *t).collect(),
        )
    })
}

proptest! {
    #[test]
    fn index_queries_equal_loops_over_every_point((pts, mask) in cloud(), shapes in prop::collection::vec(solid(), 1..4), limit in 0usize..50) {
        let idx = SceneIndex::new(&pts, &mask).unwrap();
        let inside = |i: usize| shapes.iter().any(|s| s.contains(&pts[i].cast()));
        let others = (0..pts.len()).filter(|&i| !mask[i] && inside(i)).count();
        prop_assert_eq!(idx.count_others_inside(&shapes, limit), others.min(limit + 1));
        let mut want: Vec<[u64; 3]> = (0..pts.len())
            .filter(|&i| mask[i] && shapes[0].contains(&pts[i].cast()))
            .map(|i| pts[i].cast::<f64>().coords.map(f64::to_bits).into())
            .collect();
        let mut got: Vec<[u64; 3]> = idx.target_points_inside(&shapes[0]).iter().map(|p| p.coords.map(f64::to_bits).into()).collect();
        want.sort_unstable();
        got.sort_unstable();
        prop_assert_eq!(got, want);
        let near = (0..pts.len())
            .filter(|&i| !mask[i])
            .map(|i| shapes.iter().map(|s| s.distance(&pts[i].cast())).fold(f64::INFINITY, f64::min))
            .fold(f64::INFINITY, f64::min);
        match idx.nearest_other(&shapes, 0.03) {
            Some(d) => prop_assert!((d - near).abs() < 1e-12, "{} vs {}", d, near),
            None => prop_assert!(near > 0.03),
        }
    }

    #[test]
    fn a_solids_box_holds_every_point_inside_it(s in solid(), u in prop::collection::vec(prop::array::uniform3(-1.0..1.0f64), 50)) {
        let b = s.aabb();
        let (pose, ext) = match s {
            Solid::Box { pose, half } => (pose, half),
            Solid::Cylinder { pose, radius, half_height } => (pose, Vector3::new(radius, radius, half_height)),
        };
        for q in u {
            let p = pose * Point3::new(q[0] * ext.x, q[1] * ext.y, q[2] * ext.z);
            if s.contains(&p) {
                prop_assert!(s.distance(&p) == 0.0);
                for k in 0..3 {
                    prop_assert!(p[k] >= b.min[k] - 1e-12 && p[k] <= b.max[k] + 1e-12);
                }
            }
        }
    }
}

#[test]
fn parry_agrees_with_analytic_wall_contacts() {
    let cell = cell();
    let walls = BinWalls::new(&cell);
    // A 1 cm cube in the bin frame (camera frame via bin_pose), slid towards the +x wall, whose
    // inner face is at x = 0.2.
    for (x, hit) in [(0.18, false), (0.194, false), (0.196, true), (0.21, true)] {
        let pose = cell.bin_pose * Isometry3::translation(x, 0.0, 0.1);
        let s = [Solid::Box {
            pose,
            half: Vector3::repeat(0.005),
        }];
        assert_eq!(
            walls.hits(&s) == ["wall +x"],
            hit,
            "x = {x}: {:?}",
            walls.hits(&s)
        );
        if !hit {
            assert!(
                (walls.distance(&s) - (0.2 - x - 0.005)).abs() < 1e-5,
                "x = {x}"
            );
        }
    }
    // A cylinder standing on the floor (axis along the bin's z) touches only the floor.
    let pose = cell.bin_pose * Isometry3::translation(0.0, 0.0, 0.009);
    let s = [Solid::Cylinder {
        pose,
        radius: 0.01,
        half_height: 0.01,
    }];
    assert_eq!(walls.hits(&s), ["floor"]);
    let pose = cell.bin_pose * Isometry3::translation(0.0, 0.0, 0.011);
    let s = [Solid::Cylinder {
        pose,
        radius: 0.01,
        half_height: 0.01,
    }];
    assert!(walls.hits(&s).is_empty());
}

proptest! {
    /// For any base pose and tool frame, the motion's grasp maps back to the tool frame and its
    /// pre-grasp is `approach_distance` from it along minus the approach axis.
    #[test]
    fn motion_round_trips_through_the_base_frame(
        t in prop::array::uniform3(-2.0f64..2.0),
        r in prop::array::uniform3(-3.0f64..3.0),
        bt in prop::array::uniform3(-2.0f64..2.0),
        br in prop::array::uniform3(-3.0f64..3.0),
    ) {
        let mut cell = common::cell();
        cell.base_pose = nalgebra::Isometry3::new(bt.into(), br.into());
        let tool = nalgebra::Isometry3::new(t.into(), r.into());
        let m = cell.motion(&tool);
        let back = cell.base_pose * m.grasp;
        prop_assert!((back.translation.vector - tool.translation.vector).norm() < 1e-9);
        prop_assert!(back.rotation.angle_to(&tool.rotation) < 1e-9);
        let d = cell.file.checks.approach_distance;
        let pre = cell.base_pose * m.pre_grasp;
        let want = tool.translation.vector - tool.rotation * nalgebra::Vector3::z() * d;
        prop_assert!((pre.translation.vector - want).norm() < 1e-9);
        prop_assert_eq!(m.pre_grasp, m.retreat);
    }
}
