//! `binpick segment`: one frame folder (instances.png, overlay.png, predictions.json) or a whole
//! data set (COCO results) through a segmenter plugin.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use binpick::image::image;
use binpick::pipeline::{Frame, load_polar, segment_frame};
use binpick::seg2d::segment::{SegmenterConfig, SegmenterKind};
use binpick::seg2d::{coco, segment};
use binpick::synth::layout::{DatasetFiles, FrameFiles};
use clap::Args;
use serde_json::json;

use crate::commands::net;
use crate::common::ms_since;

/// `binpick segment`.
#[derive(Args)]
pub struct SegmentArgs {
    /// masks, depth or mask-rcnn (default with --weights).
    #[arg(long, required_unless_present = "weights")]
    segmenter: Option<String>,
    /// mask-rcnn: a weights file from `binpick train` (it records its architecture).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// With a polarized network and --frame: write its attention maps (attention_pN.png,
    /// red = intensity, green = DoLP, blue = AoLP weight) to this folder.
    #[arg(long, requires = "weights", conflicts_with = "dataset")]
    attention: Option<PathBuf>,
    /// The frame folder.
    #[arg(long, required_unless_present = "dataset", conflicts_with = "dataset")]
    frame: Option<PathBuf>,
    /// A data set (coco.json and frames/, as `binpick synth` writes): segment every image
    /// and write COCO results with the data set's image ids to --out (a .json file).
    #[arg(long)]
    dataset: Option<PathBuf>,
    /// With --dataset: the cell whose bin limits the segmented volume (default:
    /// DATASET/cell.toml when it exists; otherwise the whole cloud).
    #[arg(long)]
    cell: Option<PathBuf>,
    /// Output folder (created), or with --dataset the results file.
    #[arg(long)]
    out: PathBuf,
    /// masks: the id image (default: FRAME/ids.png).
    #[arg(long)]
    ids: Option<PathBuf>,
    /// COCO image id written in predictions.json.
    #[arg(long, default_value_t = 1)]
    image_id: u64,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

impl SegmentArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        match &self.dataset {
            Some(d) if self.frame.is_none() => self.run_dataset(d),
            _ => self.run_frame(),
        }
    }

    fn name(&self) -> String {
        self.segmenter.clone().unwrap_or_else(|| "mask-rcnn".into())
    }

    /// Every image of a data set to one COCO results file.
    fn run_dataset(&self, dataset: &Path) -> Result<()> {
        let segmenter = self.name();
        // One network for all images (the masks plugin reads each frame's own ids).
        let shared = if segmenter == "masks" {
            None
        } else {
            Some(plugin(&segmenter, None, self.weights.as_deref())?)
        };
        let set = DatasetFiles::new(dataset);
        let gt = coco::CocoDataset::load(set.coco())?;
        let cell_path = self
            .cell
            .clone()
            .or_else(|| Some(set.cell()).filter(|p| p.exists()));
        let cell = cell_path.map(binpick::grasp::Cell::load).transpose()?;
        let t = Instant::now();
        let mut preds = Vec::new();
        for img in &gt.images {
            let dir = dataset.join(
                Path::new(&img.file_name)
                    .parent()
                    .with_context(|| format!("image {}: file_name has no folder", img.id))?,
            );
            let f = Frame::load(&dir)?;
            let own;
            let seg: &dyn segment::Segmenter = match &shared {
                Some(s) => s.as_ref(),
                None => {
                    own = plugin(&segmenter, f.ids.clone(), None)?;
                    own.as_ref()
                }
            };
            let inst = match &cell {
                Some(c) => segment_frame(c, seg, &f)?,
                None => {
                    let xyz = xyz_of(&f);
                    seg.segment(&segment::Frame {
                        intensity: &f.intensity,
                        polar: f.polar.as_ref(),
                        cloud: Some(segment::Points {
                            width: f.cloud.width(),
                            height: f.cloud.height(),
                            xyz: &xyz,
                        }),
                    })?
                }
            };
            let (w, h) = (f.cloud.width(), f.cloud.height());
            preds.extend(inst.iter().map(|i| coco_result(img.id, i, w, h)));
        }
        let ms = ms_since(t);
        let out = &self.out;
        std::fs::write(out, serde_json::Value::Array(preds.clone()).to_string())
            .with_context(|| out.display().to_string())?;
        let v = json!({"segmenter": segmenter, "images": gt.images.len(), "predictions": preds.len(), "compute_ms": ms});
        if self.json {
            println!("{v}");
        } else {
            eprintln!(
                "segment: {} predictions on {} images -> {}",
                preds.len(),
                gt.images.len(),
                out.display()
            );
        }
        Ok(())
    }

    /// One frame folder to instances.png, overlay.png and predictions.json.
    fn run_frame(&self) -> Result<()> {
        let segmenter = self.name();
        let frame = self
            .frame
            .as_ref()
            .context("give --frame DIR or --dataset D")?;
        let files = FrameFiles::new(frame);
        // With a cloud (cloud.pcd, or a camera's depth.png with camera.json) the frame is read
        // whole, as `pick` reads it; without one, the image alone (for the masks and network
        // segmenters).
        let (intensity, polar, xyz) = if files.cloud().exists() || files.depth().exists() {
            let f = Frame::load(frame)?;
            let xyz = xyz_of(&f);
            (f.intensity, f.polar, Some(xyz))
        } else {
            (
                image::read_png(files.intensity())?.image,
                load_polar(frame)?,
                None,
            )
        };
        let (w, h) = (intensity.width, intensity.height);
        let sf = segment::Frame {
            intensity: &intensity,
            polar: polar.as_ref(),
            cloud: xyz.as_deref().map(|x| segment::Points {
                width: w,
                height: h,
                xyz: x,
            }),
        };
        let t = Instant::now();
        let inst = match (&self.attention, &self.weights) {
            (Some(dir), Some(wt)) => net::segment_with_attention(wt, &sf, dir)?,
            _ => {
                let ids = Some(self.ids.clone().unwrap_or_else(|| frame.join("ids.png")));
                plugin(&segmenter, ids, self.weights.as_deref())?.segment(&sf)?
            }
        };
        let ms = ms_since(t);
        let out = &self.out;
        std::fs::create_dir_all(out).with_context(|| format!("{}", out.display()))?;
        let mut idimg = image::Image::filled(w, h, 0.0);
        for (k, i) in inst.iter().enumerate() {
            for (v, &b) in idimg.data.iter_mut().zip(&i.mask.bits) {
                if b {
                    *v = (k + 1) as f32;
                }
            }
        }
        image::write_gray_png(out.join("instances.png"), &idimg, 16)?;
        write_tinted(&out.join("overlay.png"), &intensity, &idimg)?;
        let preds: Vec<serde_json::Value> = inst
            .iter()
            .map(|i| coco_result(self.image_id, i, w, h))
            .collect();
        std::fs::write(
            out.join("predictions.json"),
            serde_json::Value::Array(preds).to_string(),
        )
        .with_context(|| format!("{}", out.display()))?;
        let v = json!({"segmenter": segmenter, "instances": inst.len(), "width": w, "height": h, "compute_ms": ms});
        if self.json {
            println!("{v}");
        } else {
            eprintln!(
                "segment: {} instances in {ms:.1} ms -> {}",
                inst.len(),
                out.display()
            );
        }
        Ok(())
    }
}

/// One COCO result (RLE mask) of an instance.
fn coco_result(image_id: u64, i: &segment::Instance, w: usize, h: usize) -> serde_json::Value {
    json!({"image_id": image_id, "category_id": i.class, "score": i.score, "bbox": i.bbox,
           "segmentation": {"size": [h, w], "counts": i.mask.to_rle().to_string_form()}})
}

/// The intensity in grey, each instance tinted by a hue of its own.
fn write_tinted(path: &Path, intensity: &image::Image, ids: &image::Image) -> Result<()> {
    let (w, h) = (intensity.width, intensity.height);
    let max = intensity.data.iter().copied().fold(1.0f32, f32::max);
    let mut rgb = Vec::with_capacity(w * h * 3);
    for (k, &v) in intensity.data.iter().enumerate() {
        let g = v / max * 255.0;
        let id = ids.data[k] as usize;
        if id == 0 {
            rgb.extend([g as u8; 3]);
        } else {
            let c = binpick::image::colormap::cyclic(id as f32 * 0.618, 1.0);
            rgb.extend((0..3).map(|i| (0.5 * g + 0.5 * c[i] as f32) as u8));
        }
    }
    image::write_rgb_png(path, w, h, &rgb)?;
    Ok(())
}

/// A segmenter plugin by name; `mask-rcnn` loads `weights`.
fn plugin(
    name: &str,
    ids: Option<PathBuf>,
    weights: Option<&Path>,
) -> Result<Box<dyn segment::Segmenter>> {
    let config = match name.parse::<SegmenterKind>()? {
        SegmenterKind::MaskRcnn => {
            let w = weights.context(
                "the mask-rcnn segmenter needs --weights W (from `binpick train`, or fixtures/models/)",
            )?;
            return net::segmenter(w);
        }
        SegmenterKind::Masks => SegmenterConfig::Masks { ids, class: 1 },
        SegmenterKind::Depth => SegmenterConfig::Depth(Default::default()),
    };
    Ok(config.build()?)
}

/// A frame's organized cloud as the segmenters take it.
fn xyz_of(f: &Frame) -> Vec<[f32; 3]> {
    f.cloud
        .cloud()
        .points
        .iter()
        .map(|p| [p.x, p.y, p.z])
        .collect()
}
