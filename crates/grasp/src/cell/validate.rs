//! Validation of a parsed cell: every value checked, errors naming the file, the key and the
//! problem; taught grasps expanded by their symmetries.

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

use super::ObjectGrasp;
use super::file::{Checks, GraspSymmetry, Gripper, ModelEntry, Robot, Weights};
use crate::error::{GraspError, Result};

pub(super) fn positive(path: &str, key: &str, v: f64, zero_ok: bool) -> Result<()> {
    if v.is_finite() && (v > 0.0 || (zero_ok && v == 0.0)) {
        Ok(())
    } else {
        Err(GraspError::Invalid {
            path: path.into(),
            key: key.into(),
            msg: format!(
                "{v} is not a {} finite number",
                if zero_ok { "non-negative" } else { "positive" }
            ),
        })
    }
}

pub(super) fn unit(path: &str, key: &str, v: [f64; 3]) -> Result<Unit<Vector3<f64>>> {
    Unit::try_new(Vector3::from(v), 1e-9)
        .filter(|u| u.iter().all(|x| x.is_finite()))
        .ok_or_else(|| GraspError::Invalid {
            path: path.into(),
            key: key.into(),
            msg: format!("{v:?} is not a finite non-zero direction"),
        })
}

/// The rotations of a symmetry (identity first).
fn symmetry_rotations(path: &str, key: &str, s: &GraspSymmetry) -> Result<Vec<Isometry3<f64>>> {
    let axis = unit(path, &format!("{key}.axis"), s.axis)?;
    let n = match (s.order, s.continuous, s.step_deg) {
        (Some(o), false, None) if (1..=3600).contains(&o) => o,
        (None, true, Some(step)) if (0.1..=180.0).contains(&step) => {
            (360.0 / step).round().max(1.0) as usize
        }
        _ => {
            return Err(GraspError::Invalid {
                path: path.into(),
                key: key.into(),
                msg: "give `order = N` (1..=3600), or `continuous = true` with `step_deg` in \
                      [0.1, 180]"
                    .into(),
            });
        }
    };
    let p = Vector3::from(s.point);
    let to = Translation3::from(p);
    Ok((0..n)
        .map(|k| {
            let r =
                UnitQuaternion::from_axis_angle(&axis, k as f64 * std::f64::consts::TAU / n as f64);
            to * Isometry3::from_parts(Translation3::identity(), r) * to.inverse()
        })
        .collect())
}

/// The workspace box and the preferred orientation.
pub(super) fn check_robot(path: &str, r: &Robot) -> Result<()> {
    for i in 0..3 {
        let (lo, hi) = (r.workspace_min[i], r.workspace_max[i]);
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(GraspError::Invalid {
                path: path.into(),
                key: format!("robot.workspace_min[{i}]"),
                msg: format!("the workspace box needs min < max on every axis ({lo} .. {hi})"),
            });
        }
    }
    if !r.preferred_rpy_deg.iter().all(|v| v.is_finite()) {
        return Err(GraspError::Invalid {
            path: path.into(),
            key: "robot.preferred_rpy_deg".into(),
            msg: "must be three finite numbers".into(),
        });
    }
    Ok(())
}

/// The gripper's dimensions.
pub(super) fn check_gripper(path: &str, gripper: &Gripper) -> Result<()> {
    match *gripper {
        Gripper::Suction {
            radius,
            length,
            max_tilt_deg,
        } => {
            positive(path, "gripper.radius", radius, false)?;
            positive(path, "gripper.length", length, false)?;
            if !(max_tilt_deg.is_finite() && (0.0..=90.0).contains(&max_tilt_deg)) {
                return Err(GraspError::Invalid {
                    path: path.into(),
                    key: "gripper.max_tilt_deg".into(),
                    msg: format!("{max_tilt_deg} is not an angle in [0, 90] degrees"),
                });
            }
        }
        Gripper::ParallelJaw {
            finger,
            palm,
            max_opening,
            stroke,
            depth,
        } => {
            for i in 0..3 {
                positive(path, &format!("gripper.finger[{i}]"), finger[i], false)?;
                positive(path, &format!("gripper.palm[{i}]"), palm[i], false)?;
            }
            positive(path, "gripper.max_opening", max_opening, false)?;
            positive(path, "gripper.stroke", stroke, false)?;
            positive(path, "gripper.depth", depth, false)?;
            if stroke > max_opening {
                return Err(GraspError::Invalid {
                    path: path.into(),
                    key: "gripper.stroke".into(),
                    msg: format!("a stroke of {stroke} m exceeds the max opening {max_opening} m"),
                });
            }
            if depth > finger[2] {
                return Err(GraspError::Invalid {
                    path: path.into(),
                    key: "gripper.depth".into(),
                    msg: format!(
                        "depth {depth} m is longer than the fingers ({} m)",
                        finger[2]
                    ),
                });
            }
        }
    }
    Ok(())
}

/// The feasibility thresholds.
pub(super) fn check_checks(path: &str, c: &Checks) -> Result<()> {
    if !(c.approach_cone_deg.is_finite() && (0.0..=180.0).contains(&c.approach_cone_deg)) {
        return Err(GraspError::Invalid {
            path: path.into(),
            key: "checks.approach_cone_deg".into(),
            msg: format!(
                "{} is not an angle in [0, 180] degrees",
                c.approach_cone_deg
            ),
        });
    }
    positive(path, "checks.approach_distance", c.approach_distance, true)?;
    positive(path, "checks.target_distance", c.target_distance, false)?;
    positive(path, "checks.scene_spacing", c.scene_spacing, true)?;
    if c.scene_spacing > c.target_distance {
        return Err(GraspError::Invalid {
            path: path.into(),
            key: "checks.scene_spacing".into(),
            msg: format!(
                "{} m is coarser than checks.target_distance ({} m): the target's own points \
                 would fall between the samples",
                c.scene_spacing, c.target_distance
            ),
        });
    }
    positive(path, "checks.width_margin", c.width_margin, true)?;
    positive(path, "checks.clearance_target", c.clearance_target, false)?;
    positive(path, "checks.nms_translation", c.nms_translation, true)?;
    positive(path, "checks.nms_rotation_deg", c.nms_rotation_deg, true)?;
    Ok(())
}

/// The cost weights: finite and non-negative.
pub(super) fn check_weights(path: &str, w: &Weights) -> Result<()> {
    for (k, v) in [
        ("distance", w.distance),
        ("depth", w.depth),
        ("roll", w.roll),
        ("pitch", w.pitch),
        ("yaw", w.yaw),
        ("clearance", w.clearance),
    ] {
        positive(path, &format!("weights.{k}"), v, true)?;
    }
    Ok(())
}

/// The most distinct poses a model's stated symmetries may generate.
pub const MAX_SYMMETRIES: usize = 720;

/// Model `name`'s stated symmetries ([`ModelEntry::symmetries`]) closed into their group: every
/// product of their rotations, the identity left out; `None` when the model states none.
pub(super) fn model_symmetries(
    path: &str,
    name: &str,
    m: &ModelEntry,
) -> Result<Option<Vec<Isometry3<f64>>>> {
    let Some(given) = &m.symmetries else {
        return Ok(None);
    };
    let key = format!("models.{name}.symmetries");
    let mut generators = Vec::new();
    for (k, s) in given.iter().enumerate() {
        let rots = symmetry_rotations(path, &format!("{key}[{k}]"), s)?;
        if !s.point.iter().all(|v| v.is_finite()) {
            return Err(GraspError::Invalid {
                path: path.into(),
                key: format!("{key}[{k}].point"),
                msg: format!("{:?} is not a finite point", s.point),
            });
        }
        generators.extend(rots.into_iter().skip(1));
    }
    let same = |a: &Isometry3<f64>, b: &Isometry3<f64>| {
        a.rotation.angle_to(&b.rotation) < 1e-6
            && (a.translation.vector - b.translation.vector).norm() < 1e-7
    };
    let mut group = vec![Isometry3::identity()];
    let mut next = 0;
    while next < group.len() {
        let g = group[next];
        next += 1;
        for s in &generators {
            let h = g * s;
            if !group.iter().any(|e| same(e, &h)) {
                if group.len() == MAX_SYMMETRIES {
                    return Err(GraspError::Invalid {
                        path: path.into(),
                        key,
                        msg: format!(
                            "these rotations generate more than {MAX_SYMMETRIES} distinct poses \
                             (axes at an angle that is no symmetry of a solid, or steps too \
                             fine); state the part's symmetries about perpendicular axes"
                        ),
                    });
                }
                group.push(h);
            }
        }
    }
    Ok(Some(group.into_iter().skip(1).collect()))
}

/// Model `name`'s taught grasps as tool frames (z along the approach), each symmetric copy
/// named `name#k`.
pub(super) fn expand_grasps(path: &str, name: &str, m: &ModelEntry) -> Result<Vec<ObjectGrasp>> {
    let key = format!("models.{name}");
    if m.grasps.is_empty() {
        return Err(GraspError::Invalid {
            path: path.into(),
            key: format!("{key}.grasps"),
            msg: "the grasp list is empty; teach at least one [[models.NAME.grasps]]".into(),
        });
    }
    if !(m.mesh_scale.is_finite() && m.mesh_scale > 0.0) {
        return Err(GraspError::Invalid {
            path: path.into(),
            key: format!("{key}.mesh_scale"),
            msg: format!("{} is not a positive finite scale", m.mesh_scale),
        });
    }
    let mut out = Vec::new();
    for (i, g) in m.grasps.iter().enumerate() {
        let gk = format!("{key}.grasps[{i}]");
        let pose = g.pose.to_isometry(path, &gk)?;
        let approach = unit(
            path,
            &format!("{gk}.approach"),
            g.approach.unwrap_or([0.0, 0.0, 1.0]),
        )?;
        // Turn the grasp frame so its z is the approach.
        let align =
            UnitQuaternion::rotation_between(&Vector3::z(), &approach).unwrap_or_else(|| {
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
            });
        let tool = pose * Isometry3::from_parts(Translation3::identity(), align);
        match &g.symmetry {
            None => out.push(ObjectGrasp {
                name: g.name.clone(),
                tool,
            }),
            Some(s) => {
                for (k, r) in symmetry_rotations(path, &format!("{gk}.symmetry"), s)?
                    .iter()
                    .enumerate()
                {
                    out.push(ObjectGrasp {
                        name: if k == 0 {
                            g.name.clone()
                        } else {
                            format!("{}#{k}", g.name)
                        },
                        tool: r * tool,
                    });
                }
            }
        }
    }
    Ok(out)
}
