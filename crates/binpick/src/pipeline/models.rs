//! The cell's models, ready to register: sampled from their meshes once, with features at the
//! registration voxel and at 0.6 of it, their rotational symmetries (the cell's, checked
//! against the mesh, or found from the points),
//! the point-pair feature table and the ICP target.

use std::path::Path;

use binpick_cloud::Point;
use binpick_cloud::io::mesh::MeshOptions;
use binpick_cloud::sample::{MeshSampling, SampleMethod, sample_mesh};
use binpick_grasp::cell::ModelEntry;
use std::sync::Arc;

use binpick_pose::model::{Model, ModelParams};
use binpick_pose::register::PrincipalBox;
use binpick_pose::register::pipeline::ModelTargets;
use binpick_pose::register::{Icp, IcpMethod, IcpTarget, PpfModel, PpfParams};
use binpick_pose::symmetry::{detect_rotational_symmetries, mean_displacement, symmetry_probe};

use binpick_cloud::KdTree;
use nalgebra::Isometry3;

use super::{PipelineError, PipelineSettings, PoseMethod, Result};

/// How far a stated symmetry may move the mesh's points off its surface: the mean distance
/// from each moved point to the nearest point, as a share of the diameter (on top of the
/// sampling's spacing). Loose enough for a part whose small features (a logo, a thread)
/// break its symmetry, tight enough to refuse a wrong axis or order.
pub const SYMMETRY_TOLERANCE: f64 = 0.03;

/// Checks that each of `symmetries` maps `points` onto themselves within
/// [`SYMMETRY_TOLERANCE`]; the error says which does not, and by how much.
fn check_symmetries(
    points: &[Point],
    symmetries: &[Isometry3<f64>],
    spacing: f32,
    diameter: f64,
) -> std::result::Result<(), String> {
    let tree = KdTree::build(points).map_err(|e| e.to_string())?;
    let probe = symmetry_probe(points);
    let tol = SYMMETRY_TOLERANCE * diameter + spacing as f64;
    for s in symmetries {
        let mean = mean_displacement(&tree, &probe, s) as f64;
        if mean > tol {
            let (axis, angle) = s
                .rotation
                .axis_angle()
                .map(|(a, t)| (a.into_inner(), t.to_degrees()))
                .unwrap_or((nalgebra::Vector3::z(), 0.0));
            return Err(format!(
                "the turn by {angle:.1} degrees about ({:.3}, {:.3}, {:.3}) moves the mesh's \
                 points {:.1} mm off its surface on average (more than {:.1} mm): it is no \
                 symmetry of this part, and would merge poses that differ",
                axis.x,
                axis.y,
                axis.z,
                mean * 1e3,
                tol * 1e3
            ));
        }
    }
    Ok(())
}

/// A model ready to register.
#[derive(Debug, Clone)]
pub struct PreparedModel {
    /// Its name in the cell.
    pub name: String,
    /// Features, precomputed.
    pub model: Model,
    /// Points sampled from the mesh (model frame), to tell the target's scene points.
    pub points: Vec<Point>,
    /// Bounding-box diagonal, metres.
    pub diameter: f64,
    /// The mean distance between neighbouring sampled points, metres (`sqrt(area / points)`):
    /// how wide each point is splatted when the posed model is rendered.
    pub spacing: f32,
    /// The registration voxel used.
    pub voxel: f32,
    /// The same model at 0.6 x the voxel, tried when the first registration is poor (small or
    /// featureless crops).
    pub fine: Model,
    /// The point-pair feature table (`method = "ppf"` only).
    pub ppf: Option<Arc<PpfModel>>,
    /// `model`'s ICP targets, prepared once: `dense` (the dense points with normals) is every
    /// refinement's.
    pub targets: ModelTargets,
    /// `fine`'s (its dense target shared with `targets.dense` when its dense points are the
    /// same: the mesh's samples with their normals).
    pub fine_targets: ModelTargets,
    /// The box of the model's principal axes, laid on a crop's when point pairs do not tell
    /// the pose (a face seen alone).
    pub principal: Option<PrincipalBox>,
}

impl PreparedModel {
    /// Reads `entry`'s mesh (relative to `dir`, the cell's folder), samples it and builds its
    /// features. `given` are the symmetries the cell states ([`binpick_grasp::cell::Cell::
    /// symmetries`]; found from the mesh when `None`). `cell_path` names the cell in errors.
    pub fn prepare(
        name: &str,
        entry: &ModelEntry,
        given: Option<&[Isometry3<f64>]>,
        dir: &Path,
        settings: &PipelineSettings,
        cell_path: &str,
    ) -> Result<PreparedModel> {
        let bad = |msg: String| PipelineError::Settings {
            path: cell_path.to_string(),
            msg,
        };
        let Some(mesh) = &entry.mesh else {
            return Err(bad(format!(
                "model `{name}` names no mesh; the pipeline needs one"
            )));
        };
        let m = binpick_cloud::io::read_mesh(
            dir.join(mesh),
            &MeshOptions {
                scale: entry.mesh_scale,
            },
        )?;
        let (lo, hi) = m
            .bounds()
            .ok_or_else(|| bad(format!("model `{name}`: the mesh has no vertices")))?;
        let diameter = (hi - lo).norm() as f64;
        let area: f64 = m
            .faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| m.vertices[i as usize].coords.cast::<f64>());
                0.5 * (b - a).cross(&(c - a)).norm()
            })
            .sum();
        let voxel = if settings.voxel > 0.0 {
            settings.voxel
        } else {
            (diameter / 40.0) as f32
        };
        let samples = sample_mesh(
            &m,
            &MeshSampling {
                points: settings.model_points,
                method: SampleMethod::Uniform,
                seed: settings.seed,
                ..Default::default()
            },
        )?;
        let at = |voxel: f32| {
            Model::from_cloud(
                &samples,
                &ModelParams {
                    voxel,
                    ..Default::default()
                },
            )
        };
        let spacing = (area / samples.len().max(1) as f64).sqrt() as f32;
        // The part's rotational symmetries, so that equivalent pose hypotheses merge instead
        // of competing: the cell's, checked against the mesh, or found from its points.
        let symmetries = match given {
            Some(given) => {
                check_symmetries(&samples.points, given, spacing, diameter)
                    .map_err(|msg| bad(format!("`models.{name}.symmetries`: {msg}")))?;
                given.to_vec()
            }
            None => {
                detect_rotational_symmetries(&samples.points, spacing.max(0.005 * diameter as f32))
            }
        };
        let (model, fine) = (
            at(voxel)?.with_symmetries(symmetries.clone()),
            at(0.6 * voxel)?.with_symmetries(symmetries),
        );
        let ppf = match settings.method {
            PoseMethod::Ppf => Some(Arc::new(PpfModel::build(
                &samples,
                &PpfParams {
                    distance_step: settings.ppf_step,
                    ..Default::default()
                },
            )?)),
            PoseMethod::FpfhRansac => None,
        };
        let icp = Icp {
            method: IcpMethod::PointToPlane,
            ..Default::default()
        };
        let target = Arc::new(IcpTarget::new(&model.dense, &icp)?);
        let fine_dense = if fine.dense == model.dense {
            Arc::clone(&target)
        } else {
            Arc::new(IcpTarget::new(&fine.dense, &icp)?)
        };
        let targets = ModelTargets {
            dense: Arc::clone(&target),
            sparse: Arc::new(IcpTarget::new(&model.sparse, &icp)?),
        };
        let fine_targets = ModelTargets {
            dense: fine_dense,
            sparse: Arc::new(IcpTarget::new(&fine.sparse, &icp)?),
        };
        let principal = PrincipalBox::of(&samples.points);
        Ok(PreparedModel {
            principal,
            spacing,
            ppf,
            targets,
            fine_targets,
            name: name.to_string(),
            model,
            points: samples.points,
            diameter,
            voxel,
            fine,
        })
    }
}
