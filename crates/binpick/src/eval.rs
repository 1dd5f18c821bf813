//! Evaluation over a data set with ground truth (the layout `binpick synth` writes): detection
//! (COCO AP and paper 1's mAP ranges, and paper 2's precision, recall, F1 and mask IoU at IoU
//! 0.5), pose success (ADD-S under 10 % of the diameter), pick success (the chosen grasp is
//! feasible against the true scene and the true pose), and per-stage timings.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use binpick_grasp::{Planner, target_mask};
use binpick_image::image::Image;
use binpick_image::mask::Mask;
use binpick_seg2d::coco::{CocoAnnotation, CocoCategory, CocoDataset, Counts, Segmentation};
use binpick_seg2d::metrics;
use binpick_synth::layout::{DatasetFiles, FrameFiles};
use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};

use crate::pipeline::{Frame, PickResult, Pipeline, PipelineError};

type Result<T> = std::result::Result<T, PipelineError>;

/// One frame's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameEval {
    /// The frame folder.
    pub frame: String,
    /// Its position in the data set's `coco.json` image list (for `binpick synth` data sets,
    /// the frame's index).
    pub index: usize,
    /// Its image id in `coco.json`.
    pub image_id: u64,
    /// Something was picked.
    pub picked: bool,
    /// The picked object's id in `instances.png` (by mask overlap).
    pub object: Option<u16>,
    /// The picked object's rank by closeness among the objects the camera sees (more than 50
    /// pixels with a reading; closeness is the 10th percentile of an object's depths): 0 is the
    /// closest.
    #[serde(default)]
    pub depth_rank: Option<usize>,
    /// The picked pose's visibility score.
    #[serde(default)]
    pub score: Option<f64>,
    /// ADD-S of the estimated pose, metres.
    pub add_s: Option<f64>,
    /// ADD-S under 10 % of the diameter.
    pub pose_ok: bool,
    /// Rotation error, degrees (not symmetry-aware; ADD-S is).
    pub rotation_deg: Option<f64>,
    /// Translation error, metres.
    pub translation: Option<f64>,
    /// The chosen grasp is feasible against the true scene and pose.
    pub pick_ok: bool,
    /// Detections matched at IoU 0.5, false detections, missed objects.
    pub tp: usize,
    /// False detections.
    pub fp: usize,
    /// Missed objects.
    #[serde(rename = "fn")]
    pub fn_: usize,
    /// The sum of the mask IoUs of the matched detections (`tp` of them).
    pub iou_sum: f64,
    /// The segmenter's detections as COCO results (category 1, RLE masks), so that reports
    /// of frame ranges can be merged into the AP of all their frames ([`merge_reports`]).
    pub detections: Vec<CocoAnnotation>,
    /// Per-stage milliseconds.
    pub stages_ms: BTreeMap<String, f64>,
    /// Total milliseconds.
    pub compute_ms: f64,
}

/// Timing of one stage over the frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageTiming {
    /// Mean, ms.
    pub mean: f64,
    /// Median, ms.
    pub median: f64,
    /// 95th percentile, ms.
    pub p95: f64,
}

/// The whole evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Frames evaluated.
    pub frames: usize,
    /// The first model's diameter, metres (ADD-S is judged against 10 % of it).
    pub diameter: f64,
    /// Mask AP over IoU .5:.95 (COCO).
    pub mask_ap: f64,
    /// Mask AP at IoU .5.
    pub mask_ap50: f64,
    /// Mask mAP over IoU .5:.7 (paper 1).
    pub mask_map_50_70: f64,
    /// Mask mAP over IoU .75:.9 (paper 1).
    pub mask_map_75_90: f64,
    /// Precision at IoU 0.5 (paper 2's AP column is this, per detection).
    pub precision: f64,
    /// Recall at IoU 0.5.
    pub recall: f64,
    /// F1 at IoU 0.5.
    pub f1: f64,
    /// Mean mask IoU of the matched detections.
    pub mask_iou: f64,
    /// Frames with a pick.
    pub picked: usize,
    /// Fraction of frames whose pick has a correct pose (ADD-S < 10 % of the diameter).
    pub pose_success: f64,
    /// Fraction of frames whose chosen grasp is feasible against the truth.
    pub pick_success: f64,
    /// Fraction of frames whose picked object is among the 3 closest the camera sees.
    #[serde(default)]
    pub closest3: f64,
    /// Per-stage timing.
    pub stages_ms: BTreeMap<String, StageTiming>,
    /// Per frame.
    pub per_frame: Vec<FrameEval>,
}

/// A row-major 4 x 4 rigid transform as an isometry, or `None` when it is not one
/// ([`binpick_pose::se3::from_rows`]'s checks). The chosen grasp's tool pose is orthonormal only
/// to f32's precision (about 3e-7); nalgebra's exact `try_convert` refused nearly every one, so
/// `pick_success` read 0-15 % where the grasps were feasible.
fn iso(m: &[[f64; 4]; 4]) -> Option<Isometry3<f64>> {
    binpick_pose::se3::from_rows(m).ok()
}

/// ADD-S: the mean distance from each model point at `est` to the nearest model point at `gt`.
pub fn add_s(points: &[Point3<f32>], est: &Isometry3<f64>, gt: &Isometry3<f64>) -> f64 {
    let step = (points.len() / 1000).max(1);
    let s: Vec<Point3<f64>> = points.iter().step_by(step).map(|p| p.cast()).collect();
    let b: Vec<Point3<f64>> = s.iter().map(|p| gt * p).collect();
    let sum: f64 = s
        .iter()
        .map(|p| {
            let q = est * p;
            b.iter()
                .map(|r| (q - r).norm_squared())
                .fold(f64::INFINITY, f64::min)
                .sqrt()
        })
        .sum();
    sum / s.len().max(1) as f64
}

fn pct(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// Runs the pipeline on the frames of `dataset` (a folder with `coco.json` and `frames/`) and
/// scores it: all of them, or with `frames` those at these positions of `coco.json`'s image
/// list (for a `binpick synth` data set, these frame indices). `progress(done, total)` after
/// each frame. Reports of ranges that tile a data set merge ([`merge_reports`]) into the
/// report of one run over all of them.
pub fn evaluate(
    pipe: &Pipeline,
    dataset: &Path,
    frames: Option<std::ops::Range<usize>>,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Report> {
    let bad = |msg: String| PipelineError::Frame {
        dir: dataset.to_path_buf(),
        msg,
    };
    let (first, coco) = ground_truth(dataset, frames)?;
    let mut per_frame = Vec::new();
    for (n, img) in coco.images.iter().enumerate() {
        let dir: PathBuf = dataset.join(
            Path::new(&img.file_name)
                .parent()
                .ok_or_else(|| bad(format!("image {}: no frame folder", img.id)))?,
        );
        let frame = Frame::load(&dir)?;
        let truth = read_truth(&dir)?;
        let r = pipe.pick(&frame)?;
        let frame_results = detections(&r, img.id, frame.cloud.width(), frame.cloud.height());
        let one = CocoDataset {
            images: vec![img.clone()],
            annotations: coco
                .annotations
                .iter()
                .filter(|a| a.image_id == img.id)
                .cloned()
                .collect(),
            categories: coco.categories.clone(),
        };
        let m = metrics::match_at(&one, &frame_results, 0.5, 0.0)?;
        let iou_sum = m.mean_iou * m.tp as f64;
        let mut fe = FrameEval {
            frame: dir.display().to_string(),
            index: first + n,
            image_id: img.id,
            picked: r.picked.is_some(),
            object: None,
            depth_rank: None,
            score: r.picked.as_ref().map(|p| p.score.score),
            add_s: None,
            pose_ok: false,
            rotation_deg: None,
            translation: None,
            pick_ok: false,
            tp: m.tp,
            fp: m.fp,
            fn_: m.fn_,
            iou_sum,
            detections: frame_results,
            stages_ms: r
                .stages_ms
                .iter()
                .map(|(k, v)| (k.to_string(), v))
                .collect(),
            compute_ms: r.compute_ms,
        };
        score_pick(pipe, &frame, &truth, &r, &mut fe)?;
        per_frame.push(fe);
        progress(n + 1, coco.images.len());
    }
    let diameter = pipe.models.first().map_or(0.1, |m| m.diameter);
    summarize(&coco, per_frame, diameter)
}

/// The data set's ground truth, the images at positions `frames` (all without), and the first
/// one's position. The depth segmenter is class-agnostic: every object becomes category 1.
fn ground_truth(
    dataset: &Path,
    frames: Option<std::ops::Range<usize>>,
) -> Result<(usize, CocoDataset)> {
    let bad = |msg: String| PipelineError::Frame {
        dir: dataset.to_path_buf(),
        msg,
    };
    let mut coco = CocoDataset::load(DatasetFiles::new(dataset).coco())?;
    for a in &mut coco.annotations {
        a.category_id = 1;
    }
    coco.categories = vec![CocoCategory {
        id: 1,
        name: "object".into(),
    }];
    let n = coco.images.len();
    let r = frames.unwrap_or(0..n);
    if r.start >= r.end || r.end > n {
        return Err(bad(if n == 0 {
            "coco.json lists no images".into()
        } else {
            format!(
                "frames {}-{} asked for, but coco.json lists {n} (frames 0-{})",
                r.start,
                r.end.saturating_sub(1),
                n - 1
            )
        }));
    }
    coco.images = coco.images[r.clone()].to_vec();
    let ids: std::collections::HashSet<u64> = coco.images.iter().map(|i| i.id).collect();
    coco.annotations.retain(|a| ids.contains(&a.image_id));
    Ok((r.start, coco))
}

/// Joins the reports of frame ranges of one data set (`binpick eval --frames A..B` on each
/// shard) into the report one run over all their frames gives: the same counts, rates and APs
/// (recomputed from every frame's detections against `dataset`'s ground truth), and timings
/// over all the frames. `parts` are `(name, report)` pairs in any order; the ranges must
/// neither overlap nor leave a gap, and each frame must be the image `dataset` lists at its
/// position: an error names the report.
pub fn merge_reports(dataset: &Path, parts: &[(String, Report)]) -> Result<Report> {
    let bad = |name: &str, msg: String| PipelineError::Report {
        name: name.to_string(),
        msg,
    };
    let Some((_, first)) = parts.first() else {
        return Err(bad("(none)", "no reports to merge".into()));
    };
    for (k, (name, _)) in parts.iter().enumerate() {
        if parts[..k].iter().any(|(n, _)| n == name) {
            return Err(bad(name, "is named twice".into()));
        }
    }
    let (_, all) = ground_truth(dataset, None)?;
    let mut spans: Vec<(usize, usize, &str, &Report)> = Vec::new();
    for (name, r) in parts {
        let Some(f) = r.per_frame.first() else {
            return Err(bad(
                name,
                "has no per-frame rows (was it printed with --json?)".into(),
            ));
        };
        for (k, fe) in r.per_frame.iter().enumerate() {
            if fe.index != f.index + k {
                return Err(bad(
                    name,
                    format!(
                        "its frames are not one range (row {k} is frame {})",
                        fe.index
                    ),
                ));
            }
            match all.images.get(fe.index) {
                Some(img) if img.id == fe.image_id => {}
                other => {
                    return Err(bad(
                        name,
                        format!(
                            "frame {} is image {} there, but {} in {}'s coco.json: evaluated on \
                             another data set?",
                            fe.index,
                            fe.image_id,
                            other
                                .map_or("no such frame".to_string(), |i| format!("image {}", i.id)),
                            dataset.display()
                        ),
                    ));
                }
            }
        }
        if r.diameter != first.diameter {
            return Err(bad(
                name,
                format!(
                    "was evaluated with a model of diameter {} m, the first report with {} m: \
                     another cell?",
                    r.diameter, first.diameter
                ),
            ));
        }
        spans.push((f.index, f.index + r.per_frame.len(), name, r));
    }
    spans.sort_by_key(|s| s.0);
    for w in spans.windows(2) {
        let ((_, end, prev, _), (start, _, name, _)) = (w[0], w[1]);
        if start < end {
            return Err(bad(
                name,
                format!(
                    "starts at frame {start}, inside report {prev}'s frames (up to {})",
                    end - 1
                ),
            ));
        }
        if start > end {
            return Err(bad(
                name,
                format!(
                    "starts at frame {start}, but no report holds frames {end}-{} (report {prev} \
                     ends at frame {})",
                    start - 1,
                    end - 1
                ),
            ));
        }
    }
    let (lo, hi) = (spans[0].0, spans[spans.len() - 1].1);
    let (_, coco) = ground_truth(dataset, Some(lo..hi))?;
    let per_frame: Vec<FrameEval> = spans
        .iter()
        .flat_map(|s| s.3.per_frame.iter().cloned())
        .collect();
    summarize(&coco, per_frame, first.diameter)
}

/// A pick's detections as COCO results (category 1, RLE masks, the segmenter's scores).
fn detections(r: &PickResult, image_id: u64, w: usize, h: usize) -> Vec<CocoAnnotation> {
    r.detections
        .iter()
        .map(|det| {
            let d = Mask {
                width: w,
                height: h,
                bits: det.mask.clone(),
            };
            CocoAnnotation {
                id: 0,
                image_id,
                category_id: 1,
                segmentation: Some(Segmentation::Rle {
                    size: [h, w],
                    counts: Counts::Compressed(d.to_rle().to_string_form()),
                }),
                bbox: Some(d.bbox()),
                area: 0.0,
                iscrowd: 0,
                score: Some(det.score as f64),
            }
        })
        .collect()
}

/// One-to-one matches at IoU 0.5, summed over the frames.
#[derive(Debug, Default)]
struct Matched {
    tp: usize,
    fp: usize,
    fn_: usize,
    iou_sum: f64,
}

impl Matched {
    fn add(&mut self, tp: usize, fp: usize, fn_: usize, iou_sum: f64) {
        self.tp += tp;
        self.fp += fp;
        self.fn_ += fn_;
        self.iou_sum += iou_sum;
    }
}

/// A frame's `gt.json` and true id image.
fn read_truth(dir: &Path) -> Result<(serde_json::Value, Image)> {
    let bad = |msg: String| PipelineError::Frame {
        dir: dir.to_path_buf(),
        msg,
    };
    let files = FrameFiles::new(dir);
    let gt_text = std::fs::read_to_string(files.truth())
        .map_err(|e| bad(format!("{}: {e}", files.truth().display())))?;
    let gt: serde_json::Value = serde_json::from_str(&gt_text)
        .map_err(|e| bad(format!("{}: {e}", files.truth().display())))?;
    let truth_ids = binpick_image::image::read_png(files.instances())?.image;
    Ok((gt, truth_ids))
}

/// The picked object (of the true objects under the chosen mask, the one the pose is nearest
/// by ADD-S), its pose error, and whether
/// the chosen grasp is feasible against the true scene and pose, into `fe`.
fn score_pick(
    pipe: &Pipeline,
    frame: &Frame,
    (gt, truth_ids): &(serde_json::Value, Image),
    r: &PickResult,
    fe: &mut FrameEval,
) -> Result<()> {
    let Some(picked) = &r.picked else {
        return Ok(());
    };
    let (pose, model) = (picked.pose, &picked.model);
    let mask = &r.detections[picked.instance_id as usize - 1].mask;
    let mut votes: BTreeMap<u16, usize> = BTreeMap::new();
    for (i, &b) in mask.iter().enumerate() {
        let t = truth_ids.data[i] as u16;
        if b && t > 0 {
            *votes.entry(t).or_insert(0) += 1;
        }
    }
    let pm = pipe.models.iter().find(|m| &m.name == model);
    let Some(pm) = pm else {
        return Ok(());
    };
    // Of the true objects of the picked model under the mask (50 pixels or more, or the one
    // under most of it), the one the pose is of: the least ADD-S. A mask two touching parts
    // share is judged by the part the pick posed (the pipeline splits such a crop).
    let most = votes.iter().max_by_key(|(_, v)| **v).map(|(k, _)| *k);
    let mut best: Option<(f64, u16, Isometry3<f64>)> = None;
    for (&o, &n) in &votes {
        if n < 50 && Some(o) != most {
            continue;
        }
        let Some(t) = gt["instances"]
            .as_array()
            .and_then(|a| a.iter().find(|x| x["id"].as_u64() == Some(o as u64)))
        else {
            continue;
        };
        let rows: Option<[[f64; 4]; 4]> = serde_json::from_value(t["pose"].clone()).ok();
        let same_model = t["model"].as_str() == Some(model.as_str());
        let (Some(gp), true) = (rows.as_ref().and_then(iso), same_model) else {
            continue;
        };
        let e = add_s(&pm.points, &pose, &gp);
        if best.as_ref().is_none_or(|b| e < b.0) {
            best = Some((e, o, gp));
        }
    }
    let Some((e, o, gp)) = best else {
        return Ok(());
    };
    fe.object = Some(o);
    fe.depth_rank = depth_rank(frame, truth_ids, o);
    fe.add_s = Some(e);
    fe.pose_ok = e < 0.1 * pm.diameter;
    fe.rotation_deg = Some((pose.rotation.inverse() * gp.rotation).angle().to_degrees());
    fe.translation = Some((pose.translation.vector - gp.translation.vector).norm());
    // The chosen grasp against the true scene, with the true target.
    let g = &picked.grasp;
    let scene = frame.finite_points();
    let g32 = gp.cast::<f32>();
    let posed: Vec<_> = pm.points.iter().map(|p| g32 * p).collect();
    let tm = target_mask(&scene, &posed, pipe.cell.file.checks.target_distance)?;
    let planner = Planner::new(&pipe.cell, &scene, &tm)?;
    let tool: Option<Isometry3<f64>> = iso(&g.pose);
    fe.pick_ok = tool.is_some_and(|t| planner.evaluate(&g.name, &t).feasible);
    Ok(())
}

/// The rank of object `id` by closeness among the objects with more than 50 pixels with a
/// reading (closeness: the 10th percentile of its depths).
fn depth_rank(frame: &Frame, truth_ids: &Image, id: u16) -> Option<usize> {
    let pts = &frame.cloud.cloud().points;
    let mut zs: BTreeMap<u16, Vec<f32>> = BTreeMap::new();
    for (i, p) in pts.iter().enumerate() {
        let t = truth_ids.data.get(i).map_or(0, |&v| v as u16);
        if t > 0 && p.z.is_finite() {
            zs.entry(t).or_default().push(p.z);
        }
    }
    let mut tops: Vec<(f32, u16)> = zs
        .into_iter()
        .filter(|(_, z)| z.len() > 50)
        .map(|(t, mut z)| {
            z.sort_by(f32::total_cmp);
            (z[z.len() / 10], t)
        })
        .collect();
    tops.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    tops.iter().position(|t| t.1 == id)
}

/// The report of the frames' rows (in frame order): COCO mask AP over all their detections,
/// paper 2's match figures summed over them, pose and pick rates, and each stage's mean,
/// median and 95th percentile. One run and a merge of ranges both end here.
fn summarize(coco: &CocoDataset, per_frame: Vec<FrameEval>, diameter: f64) -> Result<Report> {
    let mut m = Matched::default();
    let mut results = Vec::new();
    for fe in &per_frame {
        m.add(fe.tp, fe.fp, fe.fn_, fe.iou_sum);
        results.extend(fe.detections.iter().cloned());
    }
    let segm = |p: &metrics::Params| metrics::evaluate(coco, &results, metrics::IouType::Segm, p);
    let all = segm(&metrics::Params::default())?;
    let lo = segm(&metrics::Params::with_thresholds(&metrics::linspace(
        0.5, 0.7, 5,
    )))?;
    let hi = segm(&metrics::Params::with_thresholds(&metrics::linspace(
        0.75, 0.9, 4,
    )))?;
    let precision = m.tp as f64 / (m.tp + m.fp).max(1) as f64;
    let recall = m.tp as f64 / (m.tp + m.fn_).max(1) as f64;
    let f1 = if precision + recall > 0.0 {
        2.0 * precision * recall / (precision + recall)
    } else {
        0.0
    };
    let n = per_frame.len();
    let mut stages: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for f in &per_frame {
        for (k, v) in &f.stages_ms {
            stages.entry(k.clone()).or_default().push(*v);
        }
        stages.entry("total".into()).or_default().push(f.compute_ms);
    }
    let stages_ms = stages
        .into_iter()
        .map(|(k, mut v)| {
            let mean = v.iter().sum::<f64>() / v.len().max(1) as f64;
            let median = pct(&mut v, 0.5);
            let p95 = pct(&mut v, 0.95);
            (k, StageTiming { mean, median, p95 })
        })
        .collect();
    let rate = |f: fn(&FrameEval) -> bool| per_frame.iter().filter(|x| f(x)).count();
    Ok(Report {
        frames: n,
        diameter,
        mask_ap: all.ap[0],
        mask_ap50: all.ap[1],
        mask_map_50_70: lo.ap[0],
        mask_map_75_90: hi.ap[0],
        precision,
        recall,
        f1,
        mask_iou: if m.tp > 0 {
            m.iou_sum / m.tp as f64
        } else {
            0.0
        },
        picked: rate(|f| f.picked),
        pose_success: rate(|f| f.pose_ok) as f64 / n.max(1) as f64,
        pick_success: rate(|f| f.pick_ok) as f64 / n.max(1) as f64,
        closest3: rate(|f| f.depth_rank.is_some_and(|r| r < 3)) as f64 / n.max(1) as f64,
        stages_ms,
        per_frame,
    })
}

/// Writes `report.md`, `report.json`, and `add_s.png` (ADD-S per frame as bars, the 10 %
/// threshold as a line).
pub fn write_report(dir: &Path, r: &Report, diameter: f64) -> Result<()> {
    let io = |e: std::io::Error| PipelineError::Frame {
        dir: dir.to_path_buf(),
        msg: e.to_string(),
    };
    std::fs::create_dir_all(dir).map_err(io)?;
    let mut md = String::new();
    md.push_str(&format!("# binpick eval: {} frames\n\n", r.frames));
    md.push_str("## Detection (class-agnostic masks)\n\n| metric | value |\n|---|---|\n");
    for (k, v) in [
        ("precision @ IoU 0.5", r.precision),
        ("recall @ IoU 0.5", r.recall),
        ("F1 @ IoU 0.5", r.f1),
        ("mean mask IoU (matched)", r.mask_iou),
        ("mask AP (COCO .5:.95)", r.mask_ap),
        ("mask AP50", r.mask_ap50),
        ("mask mAP .5:.7", r.mask_map_50_70),
        ("mask mAP .75:.9", r.mask_map_75_90),
    ] {
        md.push_str(&format!("| {k} | {v:.3} |\n"));
    }
    md.push_str(&format!(
        "\n## Pose and pick\n\n| metric | value |\n|---|---|\n| frames with a pick | {} / {} |\n| pose success (ADD-S < 10 % of the diameter) | {:.0} % |\n| pick success (grasp feasible against the truth) | {:.0} % |\n| picked among the 3 closest | {:.0} % |\n",
        r.picked,
        r.frames,
        100.0 * r.pose_success,
        100.0 * r.pick_success,
        100.0 * r.closest3
    ));
    md.push_str(
        "\n## Timing per stage (ms)\n\n| stage | mean | median | p95 |\n|---|---|---|---|\n",
    );
    for (k, t) in &r.stages_ms {
        md.push_str(&format!(
            "| {k} | {:.1} | {:.1} | {:.1} |\n",
            t.mean, t.median, t.p95
        ));
    }
    md.push_str("\n![ADD-S per frame](add_s.png)\n");
    std::fs::write(dir.join("report.md"), md).map_err(io)?;
    let js = serde_json::to_string_pretty(r).map_err(|e| io(std::io::Error::other(e)))?;
    std::fs::write(dir.join("report.json"), js).map_err(io)?;
    // Bars: ADD-S per frame (red when over the threshold, grey when nothing was picked).
    let (bw, h) = (24usize, 200usize);
    let w = (bw * r.per_frame.len()).max(bw) + 20;
    let mut rgb = vec![255u8; w * h * 3];
    let limit = 0.1 * diameter;
    let top = r
        .per_frame
        .iter()
        .filter_map(|f| f.add_s)
        .fold(2.0 * limit, f64::max);
    let y_of = |v: f64| h - 1 - ((v / top).min(1.0) * (h - 10) as f64) as usize;
    for (k, f) in r.per_frame.iter().enumerate() {
        let (v, col) = match f.add_s {
            Some(v) if v < limit => (v, [60u8, 160, 60]),
            Some(v) => (v, [200, 50, 50]),
            None => (top * 0.05, [170, 170, 170]),
        };
        for y in y_of(v)..h {
            for x in 10 + k * bw + 3..10 + (k + 1) * bw - 3 {
                rgb[3 * (y * w + x)..3 * (y * w + x) + 3].copy_from_slice(&col);
            }
        }
    }
    let yl = y_of(limit);
    for x in 0..w {
        rgb[3 * (yl * w + x)..3 * (yl * w + x) + 3].copy_from_slice(&[30, 30, 200]);
    }
    binpick_image::image::write_rgb_png(dir.join("add_s.png"), w, h, &rgb)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    use binpick_pose::se3::to_rows as rows;
    use nalgebra::Matrix4;

    /// Regression: a chosen grasp's tool pose (a mustard bottle's pick) is orthonormal only to
    /// f32's precision (3e-7: the planner's poses pass through f32); `try_convert` asks for
    /// exactness and refused it, so the pick was judged infeasible.
    #[test]
    fn a_pose_rounded_in_its_last_bits_is_read() {
        let m = [
            [
                0.674750650569022,
                -0.15444445908445031,
                0.72170547055559,
                0.15726972390722926,
            ],
            [
                -0.03505782949458159,
                0.9700490182755048,
                0.2403667371932539,
                -0.08380444353877614,
            ],
            [
                -0.7372128768292662,
                -0.1874890098536805,
                0.649126615566082,
                0.8303870239893177,
            ],
            [0.0, 0.0, 0.0, 1.0],
        ];
        assert!(
            nalgebra::try_convert::<_, Isometry3<f64>>(Matrix4::from_fn(|i, j| m[i][j])).is_none(),
            "nalgebra refuses it (else this test shows nothing)"
        );
        let Some(back) = iso(&m) else {
            panic!("iso refused a rigid transform off by 3e-7")
        };
        assert!((back.to_homogeneous() - Matrix4::from_fn(|i, j| m[i][j])).amax() < 1e-6);
    }

    #[test]
    fn a_matrix_that_is_not_a_rigid_transform_is_refused() {
        let p = Isometry3::translation(0.0, 0.0, 1.0);
        let mut scaled = rows(&p);
        scaled[0][0] = 1.01;
        assert!(iso(&scaled).is_none());
        let mut mirrored = rows(&p);
        mirrored[2][2] = -1.0;
        assert!(iso(&mirrored).is_none(), "determinant -1");
        let mut projective = rows(&p);
        projective[3][0] = 0.5;
        assert!(iso(&projective).is_none());
        let mut nan = rows(&p);
        nan[1][3] = f64::NAN;
        assert!(iso(&nan).is_none());
        assert!(iso(&rows(&p)).is_some());
    }
}
