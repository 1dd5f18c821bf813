//! The cell's models, ready to register: sampled from their meshes once, with features at the
//! registration voxel and at 0.6 of it.

use std::path::Path;

use binpick_cloud::Point;
use binpick_cloud::io::mesh::MeshOptions;
use binpick_cloud::sample::{MeshSampling, SampleMethod, sample_mesh};
use binpick_grasp::cell::ModelEntry;
use binpick_pose::model::{Model, ModelParams};

use super::{PipelineError, PipelineSettings, Result};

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
    /// The registration voxel used.
    pub voxel: f32,
    /// The same model at 0.6 x the voxel, tried when the first registration is poor (small or
    /// featureless crops).
    pub fine: Model,
}

impl PreparedModel {
    /// Reads `entry`'s mesh (relative to `dir`, the cell's folder), samples it and builds its
    /// features. `cell_path` names the cell in errors.
    pub fn prepare(
        name: &str,
        entry: &ModelEntry,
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
        let (model, fine) = (at(voxel)?, at(0.6 * voxel)?);
        Ok(PreparedModel {
            name: name.to_string(),
            model,
            points: samples.points,
            diameter,
            voxel,
            fine,
        })
    }
}
