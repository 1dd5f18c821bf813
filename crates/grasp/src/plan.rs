//! Planning: each taught grasp (after symmetry expansion) moved by the object's pose, checked
//! (approach cone, workspace, bin walls, scene points in the swept gripper, jaw width or suction
//! tilt), costed, and ranked: feasible before infeasible, then by cost, then by name, then by
//! taught order.

use binpick_cloud::{KdTree, Point};
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use rayon::prelude::*;
use serde::Serialize;

use crate::cell::{Cell, Gripper, Motion};
use crate::collision::BinWalls;
use crate::error::{GraspError, Result};
use crate::geometry::Solid;
use crate::occupancy::SceneIndex;

/// Clearance (a cost term) is computed exact to within this many metres: the scene index skips
/// parts of the scene that could only improve it by less.
pub const CLEARANCE_TOLERANCE: f64 = 0.001;

/// The cost's terms, each already multiplied by its weight (they sum to the cost).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Terms {
    /// Distance from the robot's base origin.
    pub distance: f64,
    /// Depth below the bin's rim.
    pub depth: f64,
    /// Roll difference to the preferred orientation.
    pub roll: f64,
    /// Pitch difference.
    pub pitch: f64,
    /// Yaw difference.
    pub yaw: f64,
    /// Shortfall of clearance below the target.
    pub clearance: f64,
}

impl Terms {
    /// Their sum.
    pub fn total(&self) -> f64 {
        self.distance + self.depth + self.roll + self.pitch + self.yaw + self.clearance
    }
}

/// One evaluated grasp.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Candidate {
    /// The taught grasp's name (`name#k` for a symmetric copy).
    pub name: String,
    /// The tool frame in the camera frame (z = approach).
    #[serde(skip)]
    pub pose: Isometry3<f64>,
    /// The same grasp for the robot: pre-grasp, grasp and retreat in its base frame.
    #[serde(rename = "in_base")]
    pub motion: Motion,
    /// The weighted cost.
    pub cost: f64,
    /// Its breakdown.
    pub terms: Terms,
    /// The unweighted values: metres, metres, radians x 3, metres of clearance (capped at the
    /// target).
    pub raw: Terms,
    /// Passed every check.
    pub feasible: bool,
    /// Why not, one per failed check (each displays as a line starting with the check's name).
    pub reasons: Vec<Rejection>,
    /// Object width between the jaws, metres (parallel-jaw grippers).
    pub width: Option<f64>,
}

/// Why a grasp is infeasible: one variant per failed check. It displays (and serialises) as one
/// line that starts with the check's name (`approach:`, `workspace:`, `bin:`, `scene:`,
/// `width:`, `tilt:`).
#[derive(Debug, Clone, PartialEq)]
pub enum Rejection {
    /// The approach is more than the cone's angle from straight down.
    Approach {
        /// The approach's angle from straight down, degrees.
        angle_deg: f64,
        /// The cone's half-angle, degrees.
        cone_deg: f64,
    },
    /// The contact lies outside the robot's workspace box.
    Workspace {
        /// The contact in the base frame, metres.
        in_base: [f64; 3],
    },
    /// The swept gripper hits the bin.
    Bin {
        /// The parts hit (`floor`, `wall +x`, ...).
        parts: Vec<&'static str>,
    },
    /// Too many scene points (not the target's) inside the swept gripper.
    Scene {
        /// The most allowed.
        max_points: usize,
    },
    /// No target points between the fingers.
    NothingBetweenJaws,
    /// The object is wider than the opening less the margin.
    TooWide {
        /// The object's width between the jaws, metres.
        width: f64,
        /// The widest opening, metres.
        max_opening: f64,
        /// The margin kept, metres.
        margin: f64,
    },
    /// The object is narrower than the jaws close.
    TooNarrow {
        /// The object's width between the jaws, metres.
        width: f64,
        /// The narrowest opening, metres.
        closed: f64,
    },
    /// No target surface under the suction cup.
    NoSurface,
    /// The cup meets the surface at too steep an angle.
    Tilt {
        /// The angle, degrees.
        tilt_deg: f64,
        /// The most allowed, degrees.
        max_deg: f64,
    },
}

impl std::fmt::Display for Rejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Rejection::Approach {
                angle_deg,
                cone_deg,
            } => write!(
                f,
                "approach: {angle_deg:.1}° from straight down, beyond the {cone_deg:.1}° cone"
            ),
            Rejection::Workspace { in_base: b } => write!(
                f,
                "workspace: ({:.3}, {:.3}, {:.3}) m in the base frame is outside the reachable box",
                b[0], b[1], b[2]
            ),
            Rejection::Bin { parts } => write!(
                f,
                "bin: the gripper collides with the bin's {}",
                parts.join(", ")
            ),
            Rejection::Scene { max_points } => write!(
                f,
                "scene: more than {max_points} scene points (not the target's) inside the swept gripper"
            ),
            Rejection::NothingBetweenJaws => {
                f.write_str("width: no target points between the fingers")
            }
            Rejection::TooWide {
                width,
                max_opening,
                margin,
            } => write!(
                f,
                "width: the object is {:.1} mm wide between the jaws, more than the {:.1} mm opening less the {:.1} mm margin",
                width * 1e3,
                max_opening * 1e3,
                margin * 1e3
            ),
            Rejection::TooNarrow { width, closed } => write!(
                f,
                "width: the object is {:.1} mm wide, narrower than the jaws close ({:.1} mm)",
                width * 1e3,
                closed * 1e3
            ),
            Rejection::NoSurface => f.write_str("tilt: no target surface under the cup"),
            Rejection::Tilt { tilt_deg, max_deg } => write!(
                f,
                "tilt: the cup meets the surface at {tilt_deg:.1}°, beyond {max_deg:.1}°"
            ),
        }
    }
}

impl Serialize for Rejection {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// Which scene points belong to the target: those within `distance` of any of `target` (for
/// example the model's points moved by the pose, or the segmented crop).
pub fn target_mask(scene: &[Point], target: &[Point], distance: f64) -> Result<Vec<bool>> {
    let finite: Vec<Point> = target
        .iter()
        .copied()
        .filter(binpick_cloud::is_finite)
        .collect();
    if finite.is_empty() {
        return Err(GraspError::BadInput {
            op: "target mask",
            msg: "the target has no finite points".into(),
        });
    }
    let tree = KdTree::build(&finite)?;
    let d2 = (distance * distance) as f32;
    // Points outside the target's box grown by `distance` cannot be near it; testing the box
    // first spares the tree the far queries, which are its slowest.
    let d = distance as f32;
    let (mut lo, mut hi) = (finite[0].coords, finite[0].coords);
    for p in &finite {
        lo = lo.inf(&p.coords);
        hi = hi.sup(&p.coords);
    }
    let (lo, hi) = (lo.add_scalar(-d), hi.add_scalar(d));
    let near = NearCells::new(&finite, lo, hi, d);
    Ok(scene
        .par_iter()
        .map(|p| {
            binpick_cloud::is_finite(p)
                && (0..3).all(|a| p[a] >= lo[a] && p[a] <= hi[a])
                && near.as_ref().is_none_or(|g| g.may_be_near(p))
                && tree.nearest_one(p).dist2 <= d2
        })
        .collect())
}

/// Cells a little wider than `distance` over the target's grown box, each flagged when a target
/// point lies in it or in one of the 26 around it: a point within `distance` of the target lies
/// in a flagged cell, so an unflagged one is rejected without the tree (a neighbour's points
/// inside a flat part's box are the slowest nearest-point queries, since none is near).
struct NearCells {
    lo: nalgebra::Vector3<f32>,
    side: f32,
    dims: [usize; 3],
    flag: Vec<bool>,
}

impl NearCells {
    /// At most this many cells; a finer grid is not built (the tree answers alone).
    const MAX_CELLS: usize = 1 << 24;

    fn new(
        target: &[Point],
        lo: nalgebra::Vector3<f32>,
        hi: nalgebra::Vector3<f32>,
        distance: f32,
    ) -> Option<NearCells> {
        // Wider than `distance` by a margin, so that rounding cannot put a point within it
        // two cells away.
        let side = distance * 1.001 + 1e-7;
        if !(side.is_finite() && side > 0.0) {
            return None;
        }
        let n = |a: usize| ((hi[a] - lo[a]) / side).floor() as usize + 1;
        let dims = [n(0), n(1), n(2)];
        let total = dims[0]
            .checked_mul(dims[1])
            .and_then(|v| v.checked_mul(dims[2]))
            .filter(|&t| t <= Self::MAX_CELLS)?;
        let mut g = NearCells {
            lo,
            side,
            dims,
            flag: vec![false; total],
        };
        let mut occupied = vec![false; total];
        for p in target {
            occupied[g.index(g.cell(p))] = true;
        }
        for z in 0..dims[2] {
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    if !occupied[g.index([x, y, z])] {
                        continue;
                    }
                    for cz in z.saturating_sub(1)..(z + 2).min(dims[2]) {
                        for cy in y.saturating_sub(1)..(y + 2).min(dims[1]) {
                            for cx in x.saturating_sub(1)..(x + 2).min(dims[0]) {
                                let i = g.index([cx, cy, cz]);
                                g.flag[i] = true;
                            }
                        }
                    }
                }
            }
        }
        Some(g)
    }

    /// The cell of a point in the grown box (clamped to the grid).
    fn cell(&self, p: &Point) -> [usize; 3] {
        std::array::from_fn(|a| {
            (((p[a] - self.lo[a]) / self.side).floor().max(0.0) as usize).min(self.dims[a] - 1)
        })
    }

    fn index(&self, c: [usize; 3]) -> usize {
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    /// Whether a target point may lie within the distance of `p` (a point in the grown box).
    fn may_be_near(&self, p: &Point) -> bool {
        self.flag[self.index(self.cell(p))]
    }
}

/// The planner for one scene: the cell, the scene's index and the bin's walls.
pub struct Planner<'a> {
    cell: &'a Cell,
    index: SceneIndex,
    walls: BinWalls,
}

/// A box in the tool frame spanning `x`, `y`, `z` ranges.
fn tool_box(tool: &Isometry3<f64>, x: [f64; 2], y: [f64; 2], z: [f64; 2]) -> Solid {
    let c = Vector3::new(
        (x[0] + x[1]) / 2.0,
        (y[0] + y[1]) / 2.0,
        (z[0] + z[1]) / 2.0,
    );
    Solid::Box {
        pose: tool * Isometry3::from_parts(Translation3::from(c), UnitQuaternion::identity()),
        half: Vector3::new(
            (x[1] - x[0]) / 2.0,
            (y[1] - y[0]) / 2.0,
            (z[1] - z[0]) / 2.0,
        ),
    }
}

/// A cylinder along the tool's z over `z`, radius `r`.
fn tool_cylinder(tool: &Isometry3<f64>, r: f64, z: [f64; 2]) -> Solid {
    Solid::Cylinder {
        pose: tool * Isometry3::translation(0.0, 0.0, (z[0] + z[1]) / 2.0),
        radius: r,
        half_height: (z[1] - z[0]) / 2.0,
    }
}

impl<'a> Planner<'a> {
    /// Indexes `scene` (camera frame); `target[i]` marks the target's own points.
    pub fn new(cell: &'a Cell, scene: &[Point], target: &[bool]) -> Result<Planner<'a>> {
        Ok(Planner {
            cell,
            index: SceneIndex::new(scene, target)?,
            walls: BinWalls::new(cell),
        })
    }

    /// The gripper's solids at `tool`, each swept back along the approach by `sweep` metres.
    pub fn gripper_solids(&self, tool: &Isometry3<f64>, sweep: f64) -> Vec<Solid> {
        match self.cell.file.gripper {
            Gripper::Suction { radius, length, .. } => {
                vec![tool_cylinder(tool, radius, [-length - sweep, 0.0])]
            }
            Gripper::ParallelJaw {
                finger,
                palm,
                max_opening,
                ..
            } => {
                let (fx, fy, fz) = (finger[0], finger[1], finger[2]);
                let o = max_opening / 2.0;
                let z = [-fz - sweep, 0.0];
                vec![
                    tool_box(tool, [-o - fx, -o], [-fy / 2.0, fy / 2.0], z),
                    tool_box(tool, [o, o + fx], [-fy / 2.0, fy / 2.0], z),
                    tool_box(
                        tool,
                        [-palm[0] / 2.0, palm[0] / 2.0],
                        [-palm[1] / 2.0, palm[1] / 2.0],
                        [-fz - palm[2] - sweep, -fz],
                    ),
                ]
            }
        }
    }

    /// Evaluates one grasp whose tool frame (camera frame) is `tool`: every check (each failure a
    /// [`Rejection`]), then the cost.
    pub fn evaluate(&self, name: &str, tool: &Isometry3<f64>) -> Candidate {
        let cell = self.cell;
        let checks = &cell.file.checks;
        let mut reasons = Vec::new();
        let approach = tool.rotation * Vector3::z();
        let down = -cell.up.into_inner();
        let angle = approach.dot(&down).clamp(-1.0, 1.0).acos().to_degrees();
        if angle > checks.approach_cone_deg {
            reasons.push(Rejection::Approach {
                angle_deg: angle,
                cone_deg: checks.approach_cone_deg,
            });
        }
        let p = Point3::from(tool.translation.vector);
        let in_base = cell.base_pose.inverse_transform_point(&p);
        let (lo, hi) = (cell.file.robot.workspace_min, cell.file.robot.workspace_max);
        if (0..3).any(|i| in_base[i] < lo[i] || in_base[i] > hi[i]) {
            reasons.push(Rejection::Workspace {
                in_base: [in_base.x, in_base.y, in_base.z],
            });
        }
        let swept = self.gripper_solids(tool, checks.approach_distance);
        let hits = self.walls.hits(&swept);
        if !hits.is_empty() {
            reasons.push(Rejection::Bin { parts: hits });
        }
        let n = self
            .index
            .count_others_inside(&swept, checks.max_scene_points);
        if n > checks.max_scene_points {
            reasons.push(Rejection::Scene {
                max_points: checks.max_scene_points,
            });
        }
        let width = match cell.file.gripper {
            Gripper::ParallelJaw {
                max_opening,
                stroke,
                depth,
                finger,
                ..
            } => self.check_jaws(
                tool,
                &p,
                [finger[1], max_opening, stroke, depth],
                &mut reasons,
            ),
            Gripper::Suction {
                radius,
                max_tilt_deg,
                ..
            } => {
                self.check_cup(tool, &approach, radius, max_tilt_deg, &mut reasons);
                None
            }
        };
        let (raw, terms) = self.cost(tool, &p, &in_base);
        Candidate {
            name: name.to_string(),
            pose: *tool,
            motion: cell.motion(tool),
            cost: terms.total(),
            terms,
            raw,
            feasible: reasons.is_empty(),
            reasons,
            width,
        }
    }

    /// The parallel jaw's width check: the target's extent between the fingers along the
    /// closing axis (returned), within the opening less the margin and at least the closed jaws'.
    /// `jaw` is `[finger width, max_opening, stroke, depth]`.
    fn check_jaws(
        &self,
        tool: &Isometry3<f64>,
        p: &Point3<f64>,
        [finger_width, max_opening, stroke, depth]: [f64; 4],
        reasons: &mut Vec<Rejection>,
    ) -> Option<f64> {
        let checks = &self.cell.file.checks;
        let o = max_opening / 2.0;
        let region = tool_box(
            tool,
            [-o, o],
            [-finger_width / 2.0, finger_width / 2.0],
            [-depth, 0.0],
        );
        let x = tool.rotation * Vector3::x();
        let Some((a, b)) = self.index.target_extent_inside(&region, p, &x) else {
            reasons.push(Rejection::NothingBetweenJaws);
            return None;
        };
        let wdt = b - a;
        if wdt > max_opening - checks.width_margin {
            reasons.push(Rejection::TooWide {
                width: wdt,
                max_opening,
                margin: checks.width_margin,
            });
        } else if wdt < max_opening - stroke {
            reasons.push(Rejection::TooNarrow {
                width: wdt,
                closed: max_opening - stroke,
            });
        }
        Some(wdt)
    }

    /// The suction cup's tilt check: the surface under the cup (a plane fit of the target's
    /// points) within `max_tilt_deg` of the approach.
    fn check_cup(
        &self,
        tool: &Isometry3<f64>,
        approach: &Vector3<f64>,
        radius: f64,
        max_tilt_deg: f64,
        reasons: &mut Vec<Rejection>,
    ) {
        let under = tool_cylinder(tool, radius, [-radius, radius]);
        let pts = self.index.target_points_inside(&under);
        let Some(nrm) = surface_normal(&pts) else {
            reasons.push(Rejection::NoSurface);
            return;
        };
        // The surface faces the gripper: its outward normal points against the approach.
        let out = if nrm.dot(approach) > 0.0 { -nrm } else { nrm };
        let tilt = (-out).dot(approach).clamp(-1.0, 1.0).acos().to_degrees();
        if tilt > max_tilt_deg {
            reasons.push(Rejection::Tilt {
                tilt_deg: tilt,
                max_deg: max_tilt_deg,
            });
        }
    }

    /// The cost terms, unweighted and weighted, of the tool at `p` (`in_base`: the same point in
    /// the base frame).
    fn cost(
        &self,
        tool: &Isometry3<f64>,
        p: &Point3<f64>,
        in_base: &Point3<f64>,
    ) -> (Terms, Terms) {
        let cell = self.cell;
        let (checks, w) = (&cell.file.checks, &cell.file.weights);
        // Cost. Clearance is exact to CLEARANCE_TOLERANCE (a cost term, not a check).
        let grasp = self.gripper_solids(tool, 0.0);
        let ct = checks.clearance_target;
        let clearance = self
            .index
            .nearest_other_within(&grasp, ct, CLEARANCE_TOLERANCE)
            .unwrap_or(ct)
            .min(self.walls.distance_within(&grasp, ct).unwrap_or(ct))
            .min(ct);
        let rel = cell.base_pose.rotation.inverse() * tool.rotation;
        let pref = cell.file.robot.preferred_rpy_deg;
        let pref = UnitQuaternion::from_euler_angles(
            pref[0].to_radians(),
            pref[1].to_radians(),
            pref[2].to_radians(),
        );
        let (r, pt, y) = (pref.inverse() * rel).euler_angles();
        let raw = Terms {
            distance: in_base.coords.norm(),
            depth: cell.rim_height() - p.coords.dot(&cell.up),
            roll: r.abs(),
            pitch: pt.abs(),
            yaw: y.abs(),
            clearance,
        };
        let terms = Terms {
            distance: w.distance * raw.distance,
            depth: w.depth * raw.depth,
            roll: w.roll * raw.roll,
            pitch: w.pitch * raw.pitch,
            yaw: w.yaw * raw.yaw,
            clearance: w.clearance * (ct - clearance).max(0.0),
        };
        (raw, terms)
    }

    /// Every grasp of `model` moved by `pose` (model to camera), evaluated and ranked.
    pub fn plan(&self, model: &str, pose: &Isometry3<f64>) -> Result<Vec<Candidate>> {
        if !pose.to_homogeneous().iter().all(|v| v.is_finite()) {
            return Err(GraspError::BadInput {
                op: "grasp planning",
                msg: "the object pose is not finite".into(),
            });
        }
        let grasps = self.cell.model_grasps(model)?;
        let mut out: Vec<(usize, Candidate)> = grasps
            .par_iter()
            .enumerate()
            .map(|(i, g)| (i, self.evaluate(&g.name, &(pose * g.tool))))
            .collect();
        out.sort_by(|(ia, a), (ib, b)| {
            b.feasible
                .cmp(&a.feasible)
                .then(a.cost.total_cmp(&b.cost))
                .then(a.name.cmp(&b.name))
                .then(ia.cmp(ib))
        });
        Ok(out.into_iter().map(|(_, c)| c).collect())
    }
}

/// The ranked list with feasible candidates suppressed when a cheaper kept one lies within
/// `translation` metres and `rotation_deg` degrees (infeasible ones are kept, after them), cut
/// to `k`.
pub fn non_maximum_suppression(
    ranked: &[Candidate],
    translation: f64,
    rotation_deg: f64,
    k: usize,
) -> Vec<Candidate> {
    let mut kept: Vec<Candidate> = Vec::new();
    for c in ranked {
        if kept.len() >= k {
            break;
        }
        let near = c.feasible
            && kept.iter().any(|o| {
                o.feasible
                    && (o.pose.translation.vector - c.pose.translation.vector).norm() <= translation
                    && (o.pose.rotation.inverse() * c.pose.rotation)
                        .angle()
                        .to_degrees()
                        <= rotation_deg
            });
        if !near {
            kept.push(c.clone());
        }
    }
    kept
}

/// The unit normal of the best-fit plane through `pts` (at least 3, not collinear).
fn surface_normal(pts: &[Point3<f64>]) -> Option<Vector3<f64>> {
    if pts.len() < 3 {
        return None;
    }
    let c = pts.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / pts.len() as f64;
    let cov = pts.iter().fold(Matrix3::zeros(), |s, p| {
        let d = p.coords - c;
        s + d * d.transpose()
    });
    let e = cov.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| e.eigenvalues[a].total_cmp(&e.eigenvalues[b]));
    if e.eigenvalues[order[1]] <= 1e-12 {
        return None;
    }
    Some(e.eigenvectors.column(order[0]).into_owned())
}
