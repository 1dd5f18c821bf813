//! Each feasibility check on scenes built in code, against the example cell.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::*;

use binpick_grasp::{Planner, Rejection, non_maximum_suppression, target_mask};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};

fn best_of(c: &[binpick_grasp::Candidate], name: &str) -> binpick_grasp::Candidate {
    c.iter().find(|x| x.name == name).unwrap().clone()
}

#[test]
fn a_free_box_is_pinched_across_its_short_side() {
    let cell = cell();
    let pose = box_pose(&cell, 0.0, 0.0, 0.0);
    let t = target(&pose);
    let (pts, mask) = scene(&t, &floor(&cell, 0.005));
    let planner = Planner::new(&cell, &pts, &mask).unwrap();
    let c = planner.plan("box", &pose).unwrap();
    assert_eq!(c.len(), 3);
    assert!(c[0].feasible && c[1].feasible, "{:#?}", c);
    assert!(
        c[0].name.starts_with("pinch") && c[1].name.starts_with("pinch#") || c[1].name == "pinch"
    );
    let w = c[0].width.unwrap();
    assert!((w - 0.05).abs() < 0.002, "width {w}");
    // The long side does not fit the 8 cm opening, and says so.
    let long = best_of(&c, "pinch-long");
    assert!(!long.feasible);
    assert!(
        long.reasons
            .iter()
            .any(|r| matches!(r, Rejection::TooWide { width, .. } if format!("{:.1}", width * 1e3) == "80.0")),
        "{:?}",
        long.reasons
    );
    assert!(
        !c[2].feasible && c[2].name == "pinch-long",
        "infeasible ones rank last"
    );
    // The breakdown sums to the cost.
    for x in &c {
        assert!((x.terms.total() - x.cost).abs() < 1e-12);
    }
}

#[test]
fn fingers_crossing_a_bin_wall_are_rejected_with_that_wall() {
    let cell = cell();
    // Against the +x wall (inner face at x = 0.2): the box's short side faces the wall.
    let pose = box_pose(&cell, 0.2 - 0.026, 0.0, 90.0);
    let t = target(&pose);
    let (pts, mask) = scene(&t, &floor(&cell, 0.005));
    let c = Planner::new(&cell, &pts, &mask)
        .unwrap()
        .plan("box", &pose)
        .unwrap();
    let p = best_of(&c, "pinch");
    assert!(!p.feasible);
    assert!(
        p.reasons
            .iter()
            .any(|r| matches!(r, Rejection::Bin { parts } if parts.contains(&"wall +x"))),
        "{:?}",
        p.reasons
    );
    // In the middle of the bin the same grasp passes the bin check.
    let pose = box_pose(&cell, 0.0, 0.0, 90.0);
    let t = target(&pose);
    let (pts, mask) = scene(&t, &[]);
    let c = Planner::new(&cell, &pts, &mask)
        .unwrap()
        .plan("box", &pose)
        .unwrap();
    assert!(
        best_of(&c, "pinch")
            .reasons
            .iter()
            .all(|r| !matches!(r, Rejection::Bin { .. }))
    );
}

#[test]
fn an_approach_beyond_the_cone_is_rejected() {
    let cell = cell();
    // The box tipped 40 degrees about the bin's x: its top grasp approaches 40 degrees off vertical.
    let pose = box_pose(&cell, 0.0, 0.0, 0.0)
        * Isometry3::rotation(Vector3::new(40f64.to_radians(), 0.0, 0.0));
    let t = target(&pose);
    let (pts, mask) = scene(&t, &[]);
    let c = Planner::new(&cell, &pts, &mask)
        .unwrap()
        .plan("box", &pose)
        .unwrap();
    for x in &c {
        assert!(
            x.reasons
                .iter()
                .any(|r| matches!(r, Rejection::Approach { angle_deg, .. } if format!("{angle_deg:.1}") == "40.0")),
            "{:?}",
            x.reasons
        );
    }
    // 20 degrees is inside the 30-degree cone.
    let pose = box_pose(&cell, 0.0, 0.0, 0.0)
        * Isometry3::rotation(Vector3::new(20f64.to_radians(), 0.0, 0.0));
    let t = target(&pose);
    let (pts, mask) = scene(&t, &[]);
    let c = Planner::new(&cell, &pts, &mask)
        .unwrap()
        .plan("box", &pose)
        .unwrap();
    assert!(c.iter().all(|x| {
        x.reasons
            .iter()
            .all(|r| !matches!(r, Rejection::Approach { .. }))
    }));
}

#[test]
fn a_neighbours_points_in_the_gripper_reject_it_the_targets_own_do_not() {
    let cell = cell();
    let pose = box_pose(&cell, 0.0, 0.0, 0.0);
    let t = target(&pose);
    // A neighbour box right beside the +y face, where a finger goes down.
    let other = box_pose(&cell, 0.0, 0.045, 0.0);
    let o = box_points(&other, [0.04, 0.015, 0.015], 4000, 2);
    let (pts, mask) = scene(&t, &o);
    let c = Planner::new(&cell, &pts, &mask)
        .unwrap()
        .plan("box", &pose)
        .unwrap();
    for name in ["pinch", "pinch#1"] {
        let p = best_of(&c, name);
        assert!(
            p.reasons
                .iter()
                .any(|r| matches!(r, Rejection::Scene { .. })),
            "{name}: {:?}",
            p.reasons
        );
    }
    // The same points marked as the target's own do not collide.
    let all = vec![true; pts.len()];
    let c = Planner::new(&cell, &pts, &all)
        .unwrap()
        .plan("box", &pose)
        .unwrap();
    assert!(c.iter().all(|x| {
        x.reasons
            .iter()
            .all(|r| !matches!(r, Rejection::Scene { .. }))
    }));
    // target_mask finds the target's points from its own sampled surface.
    let m = target_mask(
        &pts,
        &box_points(&pose, [0.04, 0.025, 0.015], 20_000, 9),
        0.003,
    )
    .unwrap();
    let wrong = m.iter().zip(&mask).filter(|(a, b)| a != b).count();
    assert!(wrong < pts.len() / 100, "{wrong} points misassigned");
}

#[test]
fn a_neighbour_near_but_outside_the_gripper_costs_clearance_only() {
    let cell = cell();
    let pose = box_pose(&cell, 0.0, 0.0, 0.0);
    let t = target(&pose);
    let free = Planner::new(&cell, &t, &vec![true; t.len()])
        .unwrap()
        .plan("box", &pose)
        .unwrap();
    // A neighbour (half width 1.5 cm) whose face is 1 cm beyond the finger's outer face: the
    // fingers span |y| in [0.04, 0.05] (the jaws close along the box's y).
    let other = box_pose(&cell, 0.0, 0.075, 0.0);
    let o = box_points(&other, [0.04, 0.015, 0.015], 4000, 3);
    let (pts, mask) = scene(&t, &o);
    let near = Planner::new(&cell, &pts, &mask)
        .unwrap()
        .plan("box", &pose)
        .unwrap();
    let (a, b) = (best_of(&free, "pinch"), best_of(&near, "pinch"));
    assert!(a.feasible && b.feasible, "{:?}", b.reasons);
    assert!(b.raw.clearance < a.raw.clearance && b.terms.clearance > a.terms.clearance);
    assert!(
        (b.raw.clearance - 0.01).abs() < 0.001,
        "clearance {}",
        b.raw.clearance
    );
}

#[test]
fn suction_tilt_and_workspace_checks() {
    let cell = cell_with(
        "[gripper]\ntype = \"parallel-jaw\"\nfinger = [0.01, 0.02, 0.06]         # finger box: x thickness, y width, z length (z in [-0.06, 0])\npalm = [0.12, 0.04, 0.04]           # palm box behind the fingers\nmax_opening = 0.08                  # between the fingers' inner faces, fully open\nstroke = 0.07                       # closing travel: the jaws close down to 0.01\ndepth = 0.02                        # the object sits between the fingers for z in [-0.02, 0]",
        "[gripper]\ntype = \"suction\"\nradius = 0.01\nlength = 0.1\nmax_tilt_deg = 10",
    );
    let pose = box_pose(&cell, 0.0, 0.0, 0.0);
    let t = target(&pose);
    let planner = Planner::new(&cell, &t, &vec![true; t.len()]).unwrap();
    // A cup on the top face (z = 0.015), straight and tilted.
    let top = pose
        * Isometry3::from_parts(
            nalgebra::Translation3::new(0.0, 0.0, 0.015),
            UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
        );
    let ok = planner.evaluate("top", &top);
    assert!(ok.feasible, "{:?}", ok.reasons);
    let tilted = top * Isometry3::rotation(Vector3::new(0.0, 15f64.to_radians(), 0.0));
    let t15 = planner.evaluate("tilted", &tilted);
    assert!(
        t15.reasons.iter().any(
            |r| matches!(r, Rejection::Tilt { tilt_deg, .. } if format!("{tilt_deg:.1}") == "15.0")
        ),
        "{:?}",
        t15.reasons
    );
    // In the air: no surface under the cup.
    let air = Isometry3::translation(0.0, 0.0, -0.1) * top;
    assert!(
        planner
            .evaluate("air", &air)
            .reasons
            .contains(&Rejection::NoSurface)
    );
    // Far from the robot: outside the workspace box.
    let far = Isometry3::translation(-0.7, 0.0, 0.0) * top;
    assert!(
        planner
            .evaluate("far", &far)
            .reasons
            .iter()
            .any(|r| matches!(r, Rejection::Workspace { .. }))
    );
}

#[test]
fn non_maximum_suppression_keeps_the_top_k_diverse() {
    let cell = cell_with("order = 2 }", "order = 36 }");
    let pose = box_pose(&cell, 0.0, 0.0, 0.0);
    let t = target(&pose);
    let c = Planner::new(&cell, &t, &vec![true; t.len()])
        .unwrap()
        .plan("box", &pose)
        .unwrap();
    assert_eq!(c.len(), 37);
    let feasible: Vec<_> = c.iter().filter(|x| x.feasible).collect();
    assert!(feasible.len() >= 4, "{}", feasible.len());
    let top = non_maximum_suppression(&c, 0.01, 15.0, 5);
    assert!(top.len() <= 5 && top[0] == c[0]);
    for (i, a) in top.iter().enumerate() {
        for b in &top[i + 1..] {
            if a.feasible && b.feasible {
                let ang = (a.pose.rotation.inverse() * b.pose.rotation)
                    .angle()
                    .to_degrees();
                assert!(ang > 15.0, "{} and {} are {ang:.1}° apart", a.name, b.name);
            }
        }
    }
    // Without suppression the top 5 are 10-degree neighbours.
    let plain = non_maximum_suppression(&c, 0.0, 0.0, 5);
    assert_eq!(plain, c[..5].to_vec());
}

#[test]
fn plans_are_identical_on_1_and_3_threads() {
    let cell = cell_with("order = 2 }", "order = 24 }");
    let pose = box_pose(&cell, 0.03, -0.02, 17.0);
    let t = target(&pose);
    let o = box_points(
        &box_pose(&cell, 0.03, 0.04, 0.0),
        [0.04, 0.015, 0.015],
        4000,
        2,
    );
    let (pts, mask) = scene(&t, &o);
    let run = |n| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
            .install(|| {
                Planner::new(&cell, &pts, &mask)
                    .unwrap()
                    .plan("box", &pose)
                    .unwrap()
            })
    };
    assert_eq!(run(1), run(3));
}

/// The robot-frame answer: `grasp` is the camera-frame tool frame taken into the base frame,
/// and pre-grasp and retreat sit `approach_distance` back along the approach, same rotation.
#[test]
fn candidates_carry_their_motion_in_the_robot_base_frame() {
    let cell = cell();
    let pose = box_pose(&cell, 0.0, 0.0, 0.0);
    let t = target(&pose);
    let (pts, mask) = scene(&t, &floor(&cell, 0.005));
    let planner = Planner::new(&cell, &pts, &mask).unwrap();
    let d = cell.file.checks.approach_distance;
    for c in planner.plan("box", &pose).unwrap() {
        let m = c.motion;
        // Back in the camera frame, the base-frame grasp is the tool frame.
        let back = cell.base_pose * m.grasp;
        assert!((back.translation.vector - c.pose.translation.vector).norm() < 1e-12);
        assert!(back.rotation.angle_to(&c.pose.rotation) < 1e-12);
        for p in [m.pre_grasp, m.retreat] {
            assert!(p.rotation.angle_to(&m.grasp.rotation) < 1e-12);
            let approach = m.grasp.rotation * Vector3::z();
            let off = p.translation.vector - m.grasp.translation.vector;
            assert!((off + approach * d).norm() < 1e-12, "{}: {off:?}", c.name);
        }
        // The approach points down into the bin: in the camera frame the pre-grasp is further
        // along `up` than the grasp by the approach distance times the cone's cosine at least.
        if c.feasible {
            let up = cell.up.into_inner();
            let rise =
                (cell.base_pose * m.pre_grasp).translation.vector - c.pose.translation.vector;
            let cone = cell.file.checks.approach_cone_deg.to_radians().cos();
            assert!(
                rise.dot(&up) >= d * cone - 1e-9,
                "{}: rises {}",
                c.name,
                rise.dot(&up)
            );
        }
    }
}

/// Points of a solid as far from anywhere as any of it: a box's corners, a cylinder's rims.
fn extreme_points(s: &binpick_grasp::geometry::Solid) -> Vec<nalgebra::Point3<f64>> {
    use binpick_grasp::geometry::Solid;
    use nalgebra::Point3;
    match *s {
        Solid::Box { pose, half } => (0..8)
            .map(|k| {
                let sg = |b: usize| if k >> b & 1 == 1 { 1.0 } else { -1.0 };
                pose * Point3::new(sg(0) * half.x, sg(1) * half.y, sg(2) * half.z)
            })
            .collect(),
        Solid::Cylinder {
            pose,
            radius,
            half_height,
        } => (0..72)
            .map(|k| {
                let a = (k / 2) as f64 * 10f64.to_radians();
                let z = if k % 2 == 0 {
                    half_height
                } else {
                    -half_height
                };
                pose * Point3::new(radius * a.cos(), radius * a.sin(), z)
            })
            .collect(),
    }
}

/// Regression (stop 42): the pipeline indexed the scene within half the object's diagonal of
/// its centroid plus the gripper's reach, but a taught contact may lie farther out (an L
/// bracket's flange ends: 5.2 cm from the contacts' mean against a 4.6 cm half diagonal), so a
/// point inside the far end of a swept gripper could go unseen. `reach_ball` bounds every
/// candidate's swept gripper, and its clearance band, whatever the contacts (parallel jaws and
/// a suction cup, turned and tilted poses, contacts moved far off the object).
#[test]
fn every_candidates_gripper_and_clearance_band_lie_in_the_reach_ball() {
    let jaws = cell();
    let text = std::fs::read_to_string(fixture("cells/example.toml")).unwrap();
    let (a, b) = (
        text.find("\n[gripper]").unwrap(),
        text.find("\n[checks]").unwrap(),
    );
    // A suction cup, and a contact taught 9 cm off the box's centre (outside it), approached
    // sideways, so that its gripper reaches out from there.
    let text = format!(
        "{}\n[gripper]\ntype = \"suction\"\nradius = 0.015\nlength = 0.12\nmax_tilt_deg = 20\n{}\n\
         [[models.box.grasps]]\nname = \"far\"\nposition = [0.09, 0.0, 0.015]\nrpy_deg = [0.0, -90.0, 0.0]\n",
        &text[..a],
        &text[b..]
    );
    let cup = binpick_grasp::Cell::from_toml(&text, "cup.toml").unwrap();
    let mut missed_by_old = false;
    for cell in [&jaws, &cup] {
        let chk = &cell.file.checks;
        for (k, (x, y, yaw)) in [(0.0, 0.0, 0.0), (0.05, -0.03, 37.0), (-0.1, 0.08, 200.0)]
            .into_iter()
            .enumerate()
        {
            let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.4 * k as f64);
            let pose = box_pose(cell, x, y, yaw) * Isometry3::from_parts(Default::default(), tilt);
            let t = target(&pose);
            let (pts, mask) = scene(&t, &floor(cell, 0.01));
            let planner = Planner::new(cell, &pts, &mask).unwrap();
            let (centre, radius) = cell.reach_ball("box", &pose).unwrap();
            let cands = planner.plan("box", &pose).unwrap();
            assert!(!cands.is_empty());
            // The old ball: the target's centroid, half the box's diagonal plus reach and sweep.
            let mid = t
                .iter()
                .fold(Vector3::zeros(), |a, p| a + p.coords.cast::<f64>())
                / t.len() as f64;
            let old = (0.08f64.powi(2) + 0.05f64.powi(2) + 0.03f64.powi(2)).sqrt() / 2.0
                + cell.file.gripper.reach()
                + chk.approach_distance;
            for c in &cands {
                for (sweep, band) in [(chk.approach_distance, 0.0), (0.0, chk.clearance_target)] {
                    for s in planner.gripper_solids(&c.pose, sweep) {
                        for p in extreme_points(&s) {
                            let d = (p - centre).norm() + band;
                            assert!(d <= radius + 1e-12, "{}: {d} > {radius}", c.name);
                            missed_by_old |= band == 0.0 && (p.coords - mid).norm() > old;
                        }
                    }
                }
            }
        }
    }
    assert!(
        missed_by_old,
        "the far contact's gripper reaches past the old ball"
    );
    assert!(cup.reach_ball("nothing", &Isometry3::identity()).is_err());
}
