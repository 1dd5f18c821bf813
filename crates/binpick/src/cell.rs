//! The whole cell file, typed: the grasp crate's tables (bin, robot, gripper, checks, weights,
//! models, camera; [`binpick_grasp::Cell`]) and the `[pipeline]` table ([`PipelineSettings`]),
//! each read from the file's text with its line numbers in errors, and written back with `toml`.

use std::path::Path;

use binpick_grasp::cell::CellFile;
use serde::{Deserialize, Serialize};

use crate::pipeline::{PipelineError, PipelineSettings};

/// A cell: what the grasp planner needs, and how the pipeline runs.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// The grasp crate's tables, validated.
    pub grasp: binpick_grasp::Cell,
    /// The `[pipeline]` table (the defaults without one).
    pub pipeline: PipelineSettings,
}

/// Only `[pipeline]`: the other tables are the grasp crate's to check.
#[derive(Deserialize)]
struct PipelineTable {
    #[serde(default)]
    pipeline: PipelineSettings,
}

/// The file as written: the grasp crate's tables, then `[pipeline]`.
#[derive(Serialize)]
struct Whole<'a> {
    #[serde(flatten)]
    grasp: &'a CellFile,
    pipeline: &'a PipelineSettings,
}

/// toml's report spans lines (a snippet with a caret): one line, runs of spaces folded.
fn one_line(e: impl std::fmt::Display) -> String {
    e.to_string()
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
}

impl Cell {
    /// Reads and validates a cell file (mesh and weights paths in it are relative to it).
    pub fn load(path: impl AsRef<Path>) -> Result<Cell, PipelineError> {
        let p = path.as_ref();
        let text = std::fs::read_to_string(p).map_err(|source| binpick_grasp::GraspError::Io {
            path: p.display().to_string(),
            source,
        })?;
        Cell::from_toml(&text, &p.display().to_string())
    }

    /// Parses and validates cell TOML; `path` names it in errors and anchors relative paths.
    pub fn from_toml(text: &str, path: &str) -> Result<Cell, PipelineError> {
        let grasp = binpick_grasp::Cell::from_toml(text, path)?;
        let t: PipelineTable = toml::from_str(text).map_err(|e| PipelineError::Settings {
            path: path.to_string(),
            msg: one_line(e),
        })?;
        Ok(Cell {
            grasp,
            pipeline: t.pipeline,
        })
    }

    /// The cell as TOML, which [`Cell::from_toml`] reads back to the same values.
    pub fn to_toml(&self) -> Result<String, PipelineError> {
        toml::to_string(&Whole {
            grasp: &self.grasp.file,
            pipeline: &self.pipeline,
        })
        .map_err(|e| PipelineError::Settings {
            path: self.grasp.path.clone(),
            msg: one_line(e),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::RankBy;
    use binpick_seg2d::segment::SegmenterConfig;

    type R = std::result::Result<(), Box<dyn std::error::Error>>;

    fn fixture(rel: &str) -> String {
        format!("{}/../../fixtures/{rel}", env!("CARGO_MANIFEST_DIR"))
    }

    #[test]
    fn a_cell_with_its_pipeline_round_trips_through_toml() -> R {
        let mut cell = Cell::load(fixture("synth/fandisk/cell.toml"))?;
        cell.pipeline.rank_by = RankBy::Window;
        cell.pipeline.segmenter = SegmenterConfig::MaskRcnn {
            weights: "nets/parts.safetensors".into(),
        };
        cell.pipeline.max_attempts = 5;
        let text = cell.to_toml()?;
        let back = Cell::from_toml(&text, &cell.grasp.path)?;
        assert_eq!(back, cell, "{text}");
        assert_eq!(back.to_toml()?, text);
        Ok(())
    }

    #[test]
    fn pipeline_errors_name_the_file_and_the_line() -> R {
        let text = std::fs::read_to_string(fixture("synth/fandisk/cell.toml"))?;
        let bad = format!("{text}\n[pipeline]\nrank_by = \"median\"\n");
        let line = text.lines().count() + 3;
        let e = Cell::from_toml(&bad, "c.toml").unwrap_err().to_string();
        assert!(
            e.starts_with("c.toml: [pipeline]:")
                && e.contains("median")
                && e.contains(&format!("line {line}")),
            "{e}"
        );
        // No [pipeline]: the defaults.
        assert_eq!(
            Cell::from_toml(&text, "c.toml")?.pipeline,
            PipelineSettings::default()
        );
        Ok(())
    }
}
