//! The cell file's tables as written: serde types, read and written with `toml`.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{GraspError, Result};

/// A pose as written in the cell file: a position and either a 3x3 rotation (row-major, must be
/// orthonormal with determinant +1) or roll/pitch/yaw in degrees (`R = Rz(yaw) Ry(pitch) Rx(roll)`);
/// neither means no rotation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct PoseSpec {
    /// Metres.
    pub position: [f64; 3],
    /// Row-major rotation matrix.
    pub rotation: Option<[[f64; 3]; 3]>,
    /// Roll, pitch, yaw, degrees.
    pub rpy_deg: Option<[f64; 3]>,
}

impl PoseSpec {
    /// The isometry, or an error naming `key`.
    pub fn to_isometry(&self, path: &str, key: &str) -> Result<Isometry3<f64>> {
        let bad = |msg: String| GraspError::Invalid {
            path: path.to_string(),
            key: key.to_string(),
            msg,
        };
        if !self.position.iter().all(|v| v.is_finite()) {
            return Err(bad("position must be three finite numbers (metres)".into()));
        }
        let rot = match (self.rotation, self.rpy_deg) {
            (Some(_), Some(_)) => {
                return Err(bad("give either `rotation` or `rpy_deg`, not both".into()));
            }
            (Some(r), None) => {
                let m = Matrix3::from_fn(|i, j| r[i][j]);
                if !m.iter().all(|v| v.is_finite()) {
                    return Err(bad("rotation has non-finite entries".into()));
                }
                let err = (m.transpose() * m - Matrix3::identity()).norm();
                if err > 1e-6 || m.determinant() <= 0.0 {
                    return Err(bad(format!(
                        "rotation is not orthonormal with determinant +1 (|RᵀR - I| = {err:.2e}, det = {:.4}); \
                         write 9 values of a rotation matrix, row by row, or use rpy_deg",
                        m.determinant()
                    )));
                }
                UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
            }
            (None, Some(a)) => {
                if !a.iter().all(|v| v.is_finite()) {
                    return Err(bad("rpy_deg must be three finite numbers".into()));
                }
                UnitQuaternion::from_euler_angles(
                    a[0].to_radians(),
                    a[1].to_radians(),
                    a[2].to_radians(),
                )
            }
            (None, None) => UnitQuaternion::identity(),
        };
        Ok(Isometry3::from_parts(
            Translation3::from(Vector3::from(self.position)),
            rot,
        ))
    }
}

/// The bin: an open box whose frame has its origin at the centre of the inner floor and z
/// pointing out of the opening.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bin {
    /// Inner length, width and height, metres.
    pub inner_size: [f64; 3],
    /// Wall (and floor) thickness, metres.
    pub wall_thickness: f64,
    /// The bin frame in the camera frame.
    pub pose: PoseSpec,
}

/// The robot's reference.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Robot {
    /// The base (or home) frame in the camera frame: the distance cost is measured from its
    /// origin, the workspace box and the preferred orientation are in it.
    pub base: PoseSpec,
    /// The up direction in the camera frame (unit length after normalisation). Approaches must
    /// point down, within the approach cone.
    pub up: [f64; 3],
    /// Reachable workspace box in the base frame: min corner, metres.
    pub workspace_min: [f64; 3],
    /// ... max corner.
    pub workspace_max: [f64; 3],
    /// Preferred tool orientation in the base frame (roll, pitch, yaw, degrees) for the
    /// orientation cost.
    #[serde(default)]
    pub preferred_rpy_deg: [f64; 3],
}

/// The gripper, in its tool frame (z = approach, x = closing direction).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(
    tag = "type",
    rename_all = "kebab-case",
    deny_unknown_fields,
    try_from = "GripperFile"
)]
pub enum Gripper {
    /// A suction cup: a cylinder along z from `z = -length` to the contact at `z = 0`.
    Suction {
        /// Cup radius, metres.
        radius: f64,
        /// Cup and shaft length, metres.
        length: f64,
        /// Largest angle between the approach and the surface's inward normal, degrees.
        max_tilt_deg: f64,
    },
    /// A parallel-jaw gripper: two finger boxes `finger = [x, y, z]` with their inner faces
    /// `opening` apart across x, spanning `z ∈ [-finger z, 0]`, and a palm box behind them.
    ParallelJaw {
        /// Finger size (x thickness, y width, z length), metres.
        finger: [f64; 3],
        /// Palm size, metres; centred on the axis behind the fingers.
        palm: [f64; 3],
        /// Widest opening between the fingers' inner faces, metres.
        max_opening: f64,
        /// Closing travel: the narrowest opening is `max_opening - stroke`.
        stroke: f64,
        /// How deep the object sits between the fingers (`z ∈ [-depth, 0]`), metres; at most the
        /// finger length.
        depth: f64,
    },
}

impl Gripper {
    /// How far the gripper's solids reach from its contact point (the tool origin), metres: a
    /// bound on the distance from the contact to any point of the gripper, before the approach
    /// sweep (add `checks.approach_distance` for the swept volume).
    pub fn reach(&self) -> f64 {
        match *self {
            Gripper::Suction { radius, length, .. } => length + radius,
            Gripper::ParallelJaw {
                finger,
                palm,
                max_opening,
                ..
            } => {
                finger[2]
                    + palm[2]
                    + (max_opening / 2.0 + finger[0]).max(palm[0] / 2.0)
                    + finger[1]
                    + palm[1]
            }
        }
    }
}

/// The `[gripper]` table as written: a flat table, so that a value of the wrong type is reported
/// at its own line (a tagged enum would report the table's).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
struct GripperFile {
    #[serde(rename = "type")]
    kind: GripperKind,
    radius: Option<f64>,
    length: Option<f64>,
    max_tilt_deg: Option<f64>,
    finger: Option<[f64; 3]>,
    palm: Option<[f64; 3]>,
    max_opening: Option<f64>,
    stroke: Option<f64>,
    depth: Option<f64>,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "kebab-case")]
enum GripperKind {
    Suction,
    ParallelJaw,
}

impl TryFrom<GripperFile> for Gripper {
    type Error = String;
    fn try_from(g: GripperFile) -> std::result::Result<Gripper, String> {
        fn need<T>(v: Option<T>, key: &str, kind: &str) -> std::result::Result<T, String> {
            v.ok_or_else(|| format!("`gripper.{key}` is required for type = \"{kind}\""))
        }
        let stray = |keys: &[(&str, bool)], kind: &str| -> std::result::Result<(), String> {
            match keys.iter().find(|(_, set)| *set) {
                Some((k, _)) => Err(format!("`gripper.{k}` does not apply to type = \"{kind}\"")),
                None => Ok(()),
            }
        };
        match g.kind {
            GripperKind::Suction => {
                stray(
                    &[
                        ("finger", g.finger.is_some()),
                        ("palm", g.palm.is_some()),
                        ("max_opening", g.max_opening.is_some()),
                        ("stroke", g.stroke.is_some()),
                        ("depth", g.depth.is_some()),
                    ],
                    "suction",
                )?;
                Ok(Gripper::Suction {
                    radius: need(g.radius, "radius", "suction")?,
                    length: need(g.length, "length", "suction")?,
                    max_tilt_deg: need(g.max_tilt_deg, "max_tilt_deg", "suction")?,
                })
            }
            GripperKind::ParallelJaw => {
                let k = "parallel-jaw";
                stray(
                    &[
                        ("radius", g.radius.is_some()),
                        ("length", g.length.is_some()),
                        ("max_tilt_deg", g.max_tilt_deg.is_some()),
                    ],
                    k,
                )?;
                Ok(Gripper::ParallelJaw {
                    finger: need(g.finger, "finger", k)?,
                    palm: need(g.palm, "palm", k)?,
                    max_opening: need(g.max_opening, "max_opening", k)?,
                    stroke: need(g.stroke, "stroke", k)?,
                    depth: need(g.depth, "depth", k)?,
                })
            }
        }
    }
}

/// Feasibility thresholds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Checks {
    /// Approach directions within this angle of straight down (`-up`) pass, degrees.
    pub approach_cone_deg: f64,
    /// The gripper is swept back this far along the approach (the last stretch of the motion),
    /// metres.
    pub approach_distance: f64,
    /// A grasp collides when more scene points than this, not the target's own, lie inside the
    /// swept gripper.
    pub max_scene_points: usize,
    /// Scene points within this distance of the posed model are the target's own, metres.
    pub target_distance: f64,
    /// The scene checks read the organized cloud every k-th row and column: the largest k
    /// whose pixel pitch at the target's depth stays within this spacing, metres (0 reads
    /// every pixel). It keeps `max_scene_points` the same at any resolution, and the checks'
    /// cost with it.
    pub scene_spacing: f64,
    /// The jaws must close at least this much beyond the object's width, metres.
    pub width_margin: f64,
    /// Clearance costs nothing beyond this distance, metres.
    pub clearance_target: f64,
    /// Non-maximum suppression: a candidate within this distance ...
    pub nms_translation: f64,
    /// ... and this rotation (degrees) of a cheaper kept one is suppressed from the top-k.
    pub nms_rotation_deg: f64,
}

impl Default for Checks {
    fn default() -> Self {
        Checks {
            approach_cone_deg: 30.0,
            approach_distance: 0.05,
            max_scene_points: 5,
            target_distance: 0.003,
            scene_spacing: 0.001,
            width_margin: 0.002,
            clearance_target: 0.02,
            nms_translation: 0.01,
            nms_rotation_deg: 15.0,
        }
    }
}

/// Cost weights (MoveIt Grasps style): each term is multiplied by its weight and summed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Weights {
    /// Euclidean distance from the robot's base origin, per metre.
    pub distance: f64,
    /// Depth below the bin's rim along `-up`, per metre (prefer the top).
    pub depth: f64,
    /// Roll difference to the preferred orientation, per radian.
    pub roll: f64,
    /// Pitch difference, per radian.
    pub pitch: f64,
    /// Yaw difference, per radian.
    pub yaw: f64,
    /// `clearance_target - clearance` (when positive), per metre.
    pub clearance: f64,
}

impl Default for Weights {
    fn default() -> Self {
        Weights {
            distance: 1.0,
            depth: 2.0,
            roll: 0.05,
            pitch: 0.05,
            yaw: 0.05,
            clearance: 5.0,
        }
    }
}

/// A rotational symmetry about an axis through a point of the object frame: `order` rotations
/// by `360° / order`, or with `continuous`, one every `step_deg` degrees. It expands one taught
/// grasp into equivalent ones ([`TaughtGrasp::symmetry`]), or states the part's own symmetries
/// ([`ModelEntry::symmetries`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraspSymmetry {
    /// Axis in the object frame.
    pub axis: [f64; 3],
    /// A point on the axis, object frame, metres.
    #[serde(default)]
    pub point: [f64; 3],
    /// Discrete order (2 for a half-turn symmetry).
    pub order: Option<usize>,
    /// Continuous symmetry, sampled every `step_deg`.
    #[serde(default)]
    pub continuous: bool,
    /// Sampling step of a continuous symmetry, degrees.
    pub step_deg: Option<f64>,
}

/// One taught grasp.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaughtGrasp {
    /// Its name (expanded ones get `#k`).
    pub name: String,
    /// The grasp (tool) frame in the object frame.
    #[serde(flatten)]
    pub pose: PoseSpec,
    /// Approach direction in the grasp frame (default `+z`); the tool frame is the grasp frame
    /// turned so that its z is this.
    pub approach: Option<[f64; 3]>,
    /// Optional symmetry expansion.
    pub symmetry: Option<GraspSymmetry>,
}

/// An object model's entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelEntry {
    /// The model's mesh (relative to the cell file), used to tell the target's scene points from
    /// others; without it the caller passes the target's points.
    pub mesh: Option<String>,
    /// Scale applied to the mesh (0.001 for millimetres).
    #[serde(default = "one")]
    pub mesh_scale: f32,
    /// The part's rotational symmetries (object frame, metres; a box: a half turn about each
    /// of two axes), under which poses look the same and merge instead of competing. The
    /// poses they generate are closed into a group. Unset, the pipeline finds them from the
    /// mesh; an empty list says the part has none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub symmetries: Option<Vec<GraspSymmetry>>,
    /// Taught grasps.
    pub grasps: Vec<TaughtGrasp>,
}

fn one() -> f32 {
    1.0
}

/// The cell as written in the file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellFile {
    /// The bin.
    pub bin: Bin,
    /// The robot.
    pub robot: Robot,
    /// The gripper.
    pub gripper: Gripper,
    /// Thresholds.
    #[serde(default)]
    pub checks: Checks,
    /// Cost weights.
    #[serde(default)]
    pub weights: Weights,
    /// Models by name.
    pub models: BTreeMap<String, ModelEntry>,
    /// The camera's intrinsics (`binpick synth` writes them; the pipeline checks frames
    /// against them).
    #[serde(default)]
    pub camera: Option<CameraIntrinsics>,
    /// The `[pipeline]` table: accepted here, read by the `binpick` crate's `cell` module
    /// (which types it and reports its unknown keys).
    #[serde(default, skip_serializing)]
    pub pipeline: OtherTable,
}

pub use binpick_cloud::camera::CameraIntrinsics;

/// A table of the cell file that another crate reads (`[pipeline]`: `binpick::cell`): this crate
/// accepts it, whatever it holds, and leaves it out when writing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct OtherTable;

impl<'de> Deserialize<'de> for OtherTable {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        serde::de::IgnoredAny::deserialize(d)?;
        Ok(OtherTable)
    }
}

impl CellFile {
    /// The file as TOML, which [`Cell::from_toml`](super::Cell::from_toml) reads back to the
    /// same values (without `[pipeline]`: `binpick::cell` writes that).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| GraspError::Toml {
            path: "<cell>".into(),
            msg: e.to_string(),
        })
    }
}
