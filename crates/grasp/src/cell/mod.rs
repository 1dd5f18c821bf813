//! The cell description: the bin, the robot's reference, the gripper, the checks and cost
//! weights, and per object model its taught grasps. Read from TOML (`fixtures/cells/example.toml`
//! is a commented example); every value is validated on load and an error names the file, the
//! key and the problem.
//!
//! Frames: everything is in the camera frame (OpenCV: x right, y down, z forward, metres) unless
//! a key says otherwise. A grasp's pose is in its object's frame; its tool frame has z along the
//! approach (towards the object), x along the jaws' closing direction, origin at the grasp point
//! (the suction cup's contact, or the centre between the fingertips).

//!
//! The file's tables are [`file`](mod@file)'s serde types, read and written with `toml`; [`Cell::new`]
//! validates them (`validate.rs`) and resolves poses and grasps. `[pipeline]` is the `binpick`
//! crate's (its `cell` module).

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Isometry3, Point3, Translation3, Unit, Vector3};

use crate::error::{GraspError, Result};

pub mod file;
mod validate;

pub use file::{
    Bin, CameraIntrinsics, CellFile, Checks, GraspSymmetry, Gripper, ModelEntry, OtherTable,
    PoseSpec, Robot, TaughtGrasp, Weights,
};
pub use validate::MAX_SYMMETRIES;
use validate::{
    check_checks, check_gripper, check_robot, check_weights, expand_grasps, model_symmetries,
    positive, unit,
};

/// A grasp in its object's frame after symmetry expansion, ready to be moved by a pose.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectGrasp {
    /// `name` or `name#k`.
    pub name: String,
    /// The tool frame (z = approach) in the object frame.
    pub tool: Isometry3<f64>,
}

/// A validated cell: the file's values with poses resolved and grasps expanded.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// The parsed file.
    pub file: CellFile,
    /// Where it came from (`<cell>` when built in code); mesh paths are relative to it.
    pub path: String,
    /// The bin frame in the camera frame.
    pub bin_pose: Isometry3<f64>,
    /// The robot base in the camera frame.
    pub base_pose: Isometry3<f64>,
    /// Unit up, camera frame.
    pub up: Unit<Vector3<f64>>,
    /// Expanded grasps per model.
    pub grasps: BTreeMap<String, Vec<ObjectGrasp>>,
    /// Per model that states them ([`ModelEntry::symmetries`]), its symmetries closed into a
    /// group, the identity left out (object frame).
    pub symmetries: BTreeMap<String, Vec<Isometry3<f64>>>,
}

/// The poses a robot controller moves its tool through for one grasp, in the robot's base
/// frame ([`Cell::base_pose`]), so that it needs no transform of its own: in at `pre_grasp`,
/// down the approach to `grasp`, and out along the approach again to `retreat`.
///
/// `pre_grasp` and `retreat` are `grasp` moved back along its approach axis (the tool's z) by
/// the cell's `checks.approach_distance`: the path the swept-gripper collision check cleared.
/// They are the same pose (the gripper leaves the way it came) and are given apart so that a
/// controller can treat the two motions differently (speed, with or without the part).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// Above the part, on the approach axis.
    pub pre_grasp: Isometry3<f64>,
    /// The tool frame at the grasp.
    pub grasp: Isometry3<f64>,
    /// After closing, back out along the approach.
    pub retreat: Isometry3<f64>,
}

/// Row-major 4x4.
fn rows(t: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let m = t.to_homogeneous();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

impl serde::Serialize for Motion {
    /// Each pose a row-major 4x4 matrix (base frame, metres).
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut st = s.serialize_struct("Motion", 3)?;
        st.serialize_field("pre_grasp", &rows(&self.pre_grasp))?;
        st.serialize_field("grasp", &rows(&self.grasp))?;
        st.serialize_field("retreat", &rows(&self.retreat))?;
        st.end()
    }
}

impl Cell {
    /// The [`Motion`] of a grasp whose tool frame in the camera frame is `tool`.
    pub fn motion(&self, tool: &Isometry3<f64>) -> Motion {
        let grasp = self.base_pose.inverse() * tool;
        let back = Translation3::new(0.0, 0.0, -self.file.checks.approach_distance);
        let out = grasp * back;
        Motion {
            pre_grasp: out,
            grasp,
            retreat: out,
        }
    }

    /// Margin kept inside the bin's walls and above its floor by [`Cell::bin_passthrough`],
    /// metres.
    pub const BIN_MARGIN: f32 = 0.003;

    /// The organized cloud as `[x, y, z]` with every point outside the bin's inner volume (bin
    /// frame: inside the walls and above the floor, [`Cell::BIN_MARGIN`] from each) set to NaN:
    /// walls, rim, floor and table go, the pixel grid stays.
    pub fn bin_passthrough(&self, cloud: &binpick_cloud::OrganizedCloud) -> Vec<[f32; 3]> {
        use rayon::prelude::*;
        // The inverse pose as a matrix: 9 multiply-adds a point, not a quaternion's rotation.
        let inv = self.bin_pose.inverse().cast::<f32>();
        let (r, t) = (
            inv.rotation.to_rotation_matrix().into_inner(),
            inv.translation.vector,
        );
        let [lx, ly, _] = self.file.bin.inner_size.map(|v| v as f32);
        let margin = Self::BIN_MARGIN;
        cloud
            .cloud()
            .points
            .par_iter()
            .with_min_len(8192)
            .map(|p| {
                let b = r * p.coords + t;
                let inside =
                    b.x.abs() < lx / 2.0 - margin && b.y.abs() < ly / 2.0 - margin && b.z > margin;
                if inside {
                    [p.x, p.y, p.z]
                } else {
                    [f32::NAN; 3]
                }
            })
            .collect()
    }
}

impl Cell {
    /// Reads and validates a cell file.
    pub fn load(path: impl AsRef<Path>) -> Result<Cell> {
        let p = path.as_ref();
        let text = std::fs::read_to_string(p).map_err(|source| GraspError::Io {
            path: p.display().to_string(),
            source,
        })?;
        Cell::from_toml(&text, &p.display().to_string())
    }

    /// Parses and validates cell TOML; `path` names it in errors.
    pub fn from_toml(text: &str, path: &str) -> Result<Cell> {
        let file: CellFile = toml::from_str(text).map_err(|e| GraspError::Toml {
            path: path.to_string(),
            // toml's report spans lines (a snippet with a caret): one line, runs of spaces folded.
            msg: e
                .to_string()
                .split_whitespace()
                .collect::<Vec<_>>()
                .join(" "),
        })?;
        Cell::new(file, path)
    }

    /// Validates a cell built in code (or parsed).
    pub fn new(file: CellFile, path: &str) -> Result<Cell> {
        let b = &file.bin;
        for (i, v) in b.inner_size.iter().enumerate() {
            positive(path, &format!("bin.inner_size[{i}]"), *v, false)?;
        }
        positive(path, "bin.wall_thickness", b.wall_thickness, false)?;
        let bin_pose = b.pose.to_isometry(path, "bin.pose")?;
        let base_pose = file.robot.base.to_isometry(path, "robot.base")?;
        let up = unit(path, "robot.up", file.robot.up)?;
        check_robot(path, &file.robot)?;
        check_gripper(path, &file.gripper)?;
        check_checks(path, &file.checks)?;
        check_weights(path, &file.weights)?;
        if file.models.is_empty() {
            return Err(GraspError::Invalid {
                path: path.into(),
                key: "models".into(),
                msg: "the cell defines no model; add a [models.NAME] table with grasps".into(),
            });
        }
        let mut grasps = BTreeMap::new();
        let mut symmetries = BTreeMap::new();
        for (name, m) in &file.models {
            grasps.insert(name.clone(), expand_grasps(path, name, m)?);
            if let Some(s) = model_symmetries(path, name, m)? {
                symmetries.insert(name.clone(), s);
            }
        }
        Ok(Cell {
            bin_pose,
            base_pose,
            up,
            grasps,
            symmetries,
            path: path.to_string(),
            file,
        })
    }

    /// The expanded grasps of `model`.
    pub fn model_grasps(&self, model: &str) -> Result<&[ObjectGrasp]> {
        self.grasps
            .get(model)
            .map(Vec::as_slice)
            .ok_or_else(|| GraspError::UnknownModel {
                name: model.to_string(),
                known: self.grasps.keys().cloned().collect::<Vec<_>>().join(", "),
            })
    }

    /// A ball (centre, radius; camera frame) holding every point the checks and the cost of
    /// `model`'s candidates at `pose` (object to camera) can look at: each candidate's gripper
    /// swept back by `approach_distance`, the region under its cup or between its jaws, and the
    /// `clearance_target` band around it. Scene points outside the ball change no candidate, so
    /// a caller may index only those inside. The centre is the mean of the contacts, the radius
    /// the farthest contact from it plus the gripper's reach and the larger of the sweep and the
    /// clearance band (an object's size does not enter: a taught contact may lie anywhere).
    /// A model without grasps has nothing to look at: its object's origin and radius 0.
    pub fn reach_ball(&self, model: &str, pose: &Isometry3<f64>) -> Result<(Point3<f64>, f64)> {
        let contacts: Vec<Point3<f64>> = self
            .model_grasps(model)?
            .iter()
            .map(|g| Point3::from((pose * g.tool).translation.vector))
            .collect();
        if contacts.is_empty() {
            return Ok((Point3::from(pose.translation.vector), 0.0));
        }
        let n = contacts.len() as f64;
        let centre = Point3::from(contacts.iter().fold(Vector3::zeros(), |a, c| a + c.coords) / n);
        let far = contacts
            .iter()
            .map(|c| (c - centre).norm())
            .fold(0.0, f64::max);
        let c = &self.file.checks;
        let radius = far + self.file.gripper.reach() + c.approach_distance.max(c.clearance_target);
        if !(centre.coords.iter().all(|v| v.is_finite()) && radius.is_finite()) {
            return Err(GraspError::BadInput {
                op: "reach ball",
                msg: "the object pose is not finite".into(),
            });
        }
        Ok((centre, radius))
    }

    /// The bin's rim height along `up` (camera frame, metres): the top of the walls.
    pub fn rim_height(&self) -> f64 {
        let top = self.bin_pose * Point3::new(0.0, 0.0, self.file.bin.inner_size[2]);
        top.coords.dot(&self.up)
    }
}
