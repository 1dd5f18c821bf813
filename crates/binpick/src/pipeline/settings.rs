//! The `[pipeline]` table of a cell, parsed into types: which segmenter, how instances are
//! ranked, and the registration and acceptance thresholds. Every key is optional.

use std::path::PathBuf;

use binpick_cloud::instance::{ClosestInstance, DepthRule};
use binpick_seg2d::segment::{DepthParams, SegmenterConfig, SegmenterKind};
use serde::{Deserialize, Serialize};

use super::{PipelineError, Result};

/// How instances are ranked by closeness to the sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RankBy {
    /// Paper 2: the mean depth of a window at the box centre (`window_radius`).
    Window,
    /// The mean depth of all the instance's pixels (a window at the centre of a fragment or a
    /// hollow part measures little of the object).
    Mean,
    /// The default: the 10th percentile of the instance's pixels' depths, its nearest surface
    /// (a part leaning on others ranks by its top, where the mean puts it behind the flat
    /// parts beside it).
    Near,
}

/// How a crop's initial poses are found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PoseMethod {
    /// Point-pair features with voting ([`binpick_pose::register::ppf`]): the hash table is
    /// built once per model, the crop sampled at its step; the best clusters are hypotheses.
    Ppf,
    /// FPFH correspondences and RANSAC (paper 2), coarse and fine voxels, several seeds.
    FpfhRansac,
}

impl std::str::FromStr for PoseMethod {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<PoseMethod, String> {
        match s {
            "ppf" => Ok(PoseMethod::Ppf),
            "fpfh-ransac" => Ok(PoseMethod::FpfhRansac),
            _ => Err(format!("pose method `{s}`: expected ppf or fpfh-ransac")),
        }
    }
}

/// The pipeline's settings (the cell's `[pipeline]` table), validated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "PipelineFile", into = "PipelineFile")]
pub struct PipelineSettings {
    /// The segmenter plugin. In a file: `segmenter = "depth"` (with an optional
    /// `[pipeline.depth]` table of its parameters), `"masks"` (each frame's `instances.png`) or
    /// `"mask-rcnn"` with `weights = FILE` (relative to the cell file; needs the `torch`
    /// feature).
    pub segmenter: SegmenterConfig,
    /// How initial poses are found (`method = "ppf" | "fpfh-ransac"`).
    pub method: PoseMethod,
    /// PPF's sampling and distance step, a fraction of each model's diameter (Drost: 0.05;
    /// smaller finds small or partly seen parts better and votes longer).
    pub ppf_step: f32,
    /// Registration voxel, metres; 0 picks the model's diameter / 40. ICP refines at it;
    /// FPFH-RANSAC retries at 0.6 x the voxel.
    pub voxel: f32,
    /// RANSAC seed.
    pub seed: u64,
    /// Poses whose visibility score ([`binpick_pose::verify::visibility_score`]: the crop
    /// explained, less the model in front of what the camera sees) is below this are rejected.
    pub min_pose_score: f64,
    /// The closest instances tried, nearest first (at least 1). The first whose pose scores
    /// `accept_pose_score` with a feasible grasp is picked at once; otherwise the best score
    /// among those that registered with a feasible grasp.
    pub max_attempts: usize,
    /// See `max_attempts`; a hypothesis scoring this ends the search for an instance's pose.
    pub accept_pose_score: f64,
    /// A pose with more of its model's camera-facing surface outside the image than this
    /// fraction is not verified, whatever it scores: the score judges only what is in view (a
    /// box posed 81 % outside the image, its visible end fitted, scored 0.93 and was 27 mm
    /// off). It still competes as the best unverified pose. 1 switches the check off.
    pub max_out_of_view: f64,
    /// When none of the closest `max_attempts` registers with a feasible grasp, up to this many
    /// more are tried, nearest first, and the first that does is picked: a frame ends
    /// "nothing to pick" only when nothing in it can be picked (0: never look further).
    pub fallback_attempts: usize,
    /// Split a crop two touching parts share: when an instance's best pose is not verified and
    /// leaves a fifth or more of its crop unexplained, the rest is registered on its own, and
    /// each pose is scored on the crop less what the other explains (the score's `set_aside`).
    pub split_shared: bool,
    /// Crops with fewer points are skipped.
    pub min_points: usize,
    /// Statistical outlier removal on the crop: neighbours (0 = off).
    pub sor_k: usize,
    /// ... and the standard-deviation multiplier.
    pub sor_std: f32,
    /// How instances are ranked by closeness.
    pub rank_by: RankBy,
    /// Half-size of the `window` ranking's window, pixels (paper 2: 8).
    pub window_radius: usize,
    /// Points sampled from each model's mesh.
    pub model_points: usize,
    /// Alternatives listed besides the chosen grasp.
    pub alternatives: usize,
    /// Instances scored below this are not picked from (the network segmenters score each
    /// detection; `depth` and `masks` give 1).
    pub min_score: f32,
}

impl Default for PipelineSettings {
    fn default() -> Self {
        PipelineSettings {
            segmenter: SegmenterConfig::Depth(DepthParams::default()),
            method: PoseMethod::Ppf,
            ppf_step: 0.05,
            voxel: 0.0,
            seed: 1,
            min_pose_score: 0.4,
            max_attempts: 3,
            accept_pose_score: 0.8,
            max_out_of_view: 0.5,
            fallback_attempts: 8,
            split_shared: true,
            min_points: 60,
            sor_k: 20,
            sor_std: 2.0,
            rank_by: RankBy::Near,
            window_radius: 8,
            model_points: 20_000,
            alternatives: 4,
            min_score: 0.5,
        }
    }
}

impl PipelineSettings {
    /// The segmenter `kind`, with `weights` for a network (else the current settings' own
    /// weights, when they name a network) and the current depth parameters for `depth`: what
    /// `--segmenter` and `--weights` ask for.
    pub fn with_segmenter(
        mut self,
        kind: SegmenterKind,
        weights: Option<PathBuf>,
    ) -> Result<PipelineSettings> {
        let depth = match &self.segmenter {
            SegmenterConfig::Depth(p) => *p,
            _ => DepthParams::default(),
        };
        let own_weights = match &self.segmenter {
            SegmenterConfig::MaskRcnn { weights } => Some(weights.clone()),
            _ => None,
        };
        self.segmenter = segmenter(kind, weights.or(own_weights), depth).map_err(|msg| {
            PipelineError::Settings {
                path: "--segmenter".into(),
                msg,
            }
        })?;
        Ok(self)
    }

    /// The closeness rule of `rank_by` and `window_radius`.
    pub fn depth_rule(&self) -> DepthRule {
        match self.rank_by {
            RankBy::Window => DepthRule::Window(ClosestInstance {
                window_radius: self.window_radius,
                same_instance_only: true,
            }),
            RankBy::Mean => DepthRule::Mean,
            RankBy::Near => DepthRule::Near,
        }
    }
}

/// The plugin of a name, its weights and depth parameters.
fn segmenter(
    kind: SegmenterKind,
    weights: Option<PathBuf>,
    depth: DepthParams,
) -> std::result::Result<SegmenterConfig, String> {
    Ok(match kind {
        SegmenterKind::Masks => SegmenterConfig::Masks {
            ids: None,
            class: 1,
        },
        SegmenterKind::Depth => SegmenterConfig::Depth(depth),
        SegmenterKind::MaskRcnn => SegmenterConfig::MaskRcnn {
            weights: weights.ok_or(
                "the `mask-rcnn` segmenter needs a weights file (`weights = FILE`; `binpick train` writes one; fixtures/models has trained ones)",
            )?,
        },
    })
}

/// The `[pipeline]` table as written.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct PipelineFile {
    segmenter: SegmenterKind,
    #[serde(skip_serializing_if = "Option::is_none")]
    weights: Option<PathBuf>,
    #[serde(skip_serializing_if = "Option::is_none")]
    depth: Option<DepthParams>,
    method: PoseMethod,
    ppf_step: f32,
    voxel: f32,
    seed: u64,
    min_pose_score: f64,
    max_attempts: usize,
    accept_pose_score: f64,
    max_out_of_view: f64,
    fallback_attempts: usize,
    split_shared: bool,
    /// Replaced by `min_pose_score` (refused with a message that says so).
    #[serde(skip_serializing)]
    min_fitness: Option<f64>,
    /// Replaced by `accept_pose_score`.
    #[serde(skip_serializing)]
    accept_fitness: Option<f64>,
    /// Replaced by the visibility score's `in_front` part.
    #[serde(skip_serializing)]
    max_violation: Option<f64>,
    min_points: usize,
    sor_k: usize,
    sor_std: f32,
    rank_by: RankBy,
    window_radius: usize,
    model_points: usize,
    alternatives: usize,
    min_score: f32,
}

impl Default for PipelineFile {
    fn default() -> Self {
        PipelineSettings::default().into()
    }
}

impl TryFrom<PipelineFile> for PipelineSettings {
    type Error = String;

    fn try_from(f: PipelineFile) -> std::result::Result<Self, String> {
        for (old, v, new) in [
            ("min_fitness", f.min_fitness, "min_pose_score"),
            ("accept_fitness", f.accept_fitness, "accept_pose_score"),
            ("max_violation", f.max_violation, "min_pose_score"),
        ] {
            if v.is_some() {
                return Err(format!(
                    "`{old}` is gone: every pose is now judged by one visibility score \
                     (the crop explained, less the model in front of what the camera sees); \
                     set `{new}` instead (docs/pipeline.md)"
                ));
            }
        }
        let unit = |x: f64| (0.0..=1.0).contains(&x);
        if f.max_attempts == 0 || !unit(f.min_pose_score) || !unit(f.accept_pose_score) {
            return Err(format!(
                "max_attempts {} must be at least 1, min_pose_score {} and accept_pose_score {} in [0, 1]",
                f.max_attempts, f.min_pose_score, f.accept_pose_score
            ));
        }
        if !unit(f.max_out_of_view) {
            return Err(format!(
                "max_out_of_view {} must be a fraction of the model in [0, 1] (1: off)",
                f.max_out_of_view
            ));
        }
        if !(f.ppf_step.is_finite() && (0.01..=0.2).contains(&f.ppf_step)) {
            return Err(format!(
                "ppf_step {} must be a fraction of the diameter in [0.01, 0.2]",
                f.ppf_step
            ));
        }
        if !(f.voxel.is_finite() && f.voxel >= 0.0) {
            return Err(format!("voxel {} must be 0 (auto) or positive", f.voxel));
        }
        Ok(PipelineSettings {
            segmenter: segmenter(f.segmenter, f.weights, f.depth.unwrap_or_default())?,
            method: f.method,
            ppf_step: f.ppf_step,
            voxel: f.voxel,
            seed: f.seed,
            min_pose_score: f.min_pose_score,
            max_attempts: f.max_attempts,
            accept_pose_score: f.accept_pose_score,
            max_out_of_view: f.max_out_of_view,
            fallback_attempts: f.fallback_attempts,
            split_shared: f.split_shared,
            min_points: f.min_points,
            sor_k: f.sor_k,
            sor_std: f.sor_std,
            rank_by: f.rank_by,
            window_radius: f.window_radius,
            model_points: f.model_points,
            alternatives: f.alternatives,
            min_score: f.min_score,
        })
    }
}

impl From<PipelineSettings> for PipelineFile {
    fn from(s: PipelineSettings) -> PipelineFile {
        let (weights, depth) = match &s.segmenter {
            SegmenterConfig::MaskRcnn { weights } => (Some(weights.clone()), None),
            SegmenterConfig::Depth(p) if *p != DepthParams::default() => (None, Some(*p)),
            _ => (None, None),
        };
        PipelineFile {
            segmenter: s.segmenter.kind(),
            weights,
            depth,
            method: s.method,
            ppf_step: s.ppf_step,
            voxel: s.voxel,
            seed: s.seed,
            min_pose_score: s.min_pose_score,
            max_attempts: s.max_attempts,
            accept_pose_score: s.accept_pose_score,
            max_out_of_view: s.max_out_of_view,
            fallback_attempts: s.fallback_attempts,
            split_shared: s.split_shared,
            min_fitness: None,
            accept_fitness: None,
            max_violation: None,
            min_points: s.min_points,
            sor_k: s.sor_k,
            sor_std: s.sor_std,
            rank_by: s.rank_by,
            window_radius: s.window_radius,
            model_points: s.model_points,
            alternatives: s.alternatives,
            min_score: s.min_score,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    type R = std::result::Result<(), Box<dyn std::error::Error>>;

    fn parse(text: &str) -> std::result::Result<PipelineSettings, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }

    #[test]
    fn settings_round_trip_through_toml() -> R {
        let mut s = PipelineSettings {
            segmenter: SegmenterConfig::MaskRcnn {
                weights: "models/net.safetensors".into(),
            },
            rank_by: RankBy::Window,
            method: PoseMethod::FpfhRansac,
            max_attempts: 5,
            ..Default::default()
        };
        let text = toml::to_string(&s)?;
        assert!(
            text.contains("segmenter = \"mask-rcnn\"")
                && text.contains("rank_by = \"window\"")
                && text.contains("method = \"fpfh-ransac\""),
            "{text}"
        );
        assert_eq!(parse(&text)?, s);
        s.segmenter = SegmenterConfig::Depth(DepthParams {
            min_pixels: 77,
            ..Default::default()
        });
        let text = toml::to_string(&s)?;
        assert!(
            text.contains("[depth]") && text.contains("min_pixels = 77"),
            "{text}"
        );
        assert_eq!(parse(&text)?, s);
        assert_eq!(parse("")?, PipelineSettings::default());
        Ok(())
    }

    #[test]
    fn bad_settings_say_what_is_wrong() -> R {
        for (text, want) in [
            ("segmenter = \"maskrcnn\"", "maskrcnn"),
            ("segmenter = \"mask-rcnn\"", "needs a weights file"),
            ("rank_by = \"median\"", "median"),
            ("max_attempts = 0", "max_attempts 0"),
            ("min_pose_score = 1.5", "min_pose_score 1.5"),
            ("ppf_step = 0.0", "ppf_step 0"),
            ("method = \"icp\"", "icp"),
            ("min_fitness = 0.3", "set `min_pose_score` instead"),
            ("max_violation = 0.1", "`max_violation` is gone"),
            ("voxel = -1.0", "voxel -1"),
            ("max_out_of_view = 1.5", "max_out_of_view 1.5"),
            ("max_out_of_view = nan", "max_out_of_view NaN"),
            ("vox = 0.1", "vox"),
        ] {
            let e = parse(text).unwrap_err();
            assert!(e.contains(want), "{text}: {e}");
        }
        Ok(())
    }

    #[test]
    fn the_segmenter_flag_keeps_the_cells_weights_and_depth_parameters() -> R {
        let s = parse("segmenter = \"mask-rcnn\"\nweights = \"w.safetensors\"")?;
        let d = s.clone().with_segmenter(SegmenterKind::Depth, None)?;
        assert_eq!(d.segmenter, SegmenterConfig::Depth(DepthParams::default()));
        let back = d.with_segmenter(SegmenterKind::MaskRcnn, None);
        assert!(back.is_err(), "depth has no weights to return to");
        let m = s.with_segmenter(SegmenterKind::MaskRcnn, None)?;
        assert_eq!(
            m.segmenter,
            SegmenterConfig::MaskRcnn {
                weights: "w.safetensors".into()
            }
        );
        Ok(())
    }
}
