//! `binpick segment`: one frame folder or photo (instances.png, overlay.png with masks, boxes and
//! labels, predictions.json) or a whole data set (COCO results) through a segmenter plugin.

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
    /// The frame folder, or a photo (PNG or JPEG; for the image segmenters).
    #[arg(long, required_unless_present = "dataset", conflicts_with = "dataset")]
    frame: Option<PathBuf>,
    /// A data set folder holding coco.json: frames as `binpick synth` writes them, or plain
    /// photos (PNG or JPEG, file_name relative to the folder; a network only). Segments every
    /// image and writes COCO results with the data set's image and category ids (a network's
    /// categories matched by name) to --out (a .json file).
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
    /// mask-rcnn: most detections per image (default: the weights file's; COCO's
    /// evaluation counts up to 100).
    #[arg(long, requires = "weights")]
    max_detections: Option<usize>,
    /// mask-rcnn: detections below this score are dropped (default: the weights file's).
    #[arg(long, requires = "weights")]
    score_thresh: Option<f32>,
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

    fn inference(&self) -> net::Inference {
        net::Inference {
            score_thresh: self.score_thresh,
            max_detections: self.max_detections,
        }
    }

    fn name(&self) -> String {
        self.segmenter.clone().unwrap_or_else(|| "mask-rcnn".into())
    }

    /// Every image of a data set to one COCO results file. An image whose folder holds a
    /// cloud (`cloud.pcd` or `depth.png`) is read as a frame, as `binpick synth` writes them;
    /// any other is a plain photo (PNG or JPEG, `file_name` relative to the data set), which
    /// only an image segmenter (a network) can take. A network's categories are matched to the
    /// data set's by name, and its predictions carry the data set's ids.
    fn run_dataset(&self, dataset: &Path) -> Result<()> {
        let segmenter = self.name();
        // One network for all images (the masks plugin reads each frame's own ids).
        let shared = if segmenter == "masks" {
            None
        } else {
            Some(plugin(
                &segmenter,
                None,
                self.weights.as_deref(),
                self.inference(),
            )?)
        };
        let set = DatasetFiles::new(dataset);
        let coco_path = set.coco();
        let gt = coco::CocoDataset::load(&coco_path)?;
        let matched = match &shared {
            Some(s) if !s.categories().is_empty() => Some(coco::CategoryMatch::by_name(
                s.categories(),
                &gt.categories,
                &coco_path.display().to_string(),
            )?),
            _ => None,
        };
        if let Some(m) = matched
            .as_ref()
            .filter(|m| !m.missing_in_dataset.is_empty())
        {
            eprintln!(
                "segment: warning: the data set has no category named {}; those detections are dropped",
                m.missing_in_dataset.join(", ")
            );
        }
        let cell_path = self
            .cell
            .clone()
            .or_else(|| Some(set.cell()).filter(|p| p.exists()));
        let cell = cell_path.map(binpick::grasp::Cell::load).transpose()?;
        let t = Instant::now();
        let mut preds = Vec::new();
        let mut photos = 0usize;
        for img in &gt.images {
            let dir = dataset.join(
                Path::new(&img.file_name)
                    .parent()
                    .with_context(|| format!("image {}: file_name has no folder", img.id))?,
            );
            let files = FrameFiles::new(&dir);
            let (inst, w, h) = if files.cloud().exists() || files.depth().exists() {
                self.segment_frame_of(&dir, &segmenter, shared.as_deref(), cell.as_ref())?
            } else {
                let seg = shared.as_deref().with_context(|| {
                    format!(
                        "image {} ({}) is a plain photo, and the masks segmenter reads a frame folder's ids.png: give --weights W",
                        img.id, img.file_name
                    )
                })?;
                let (photo, rgb) = coco::read_photo(dataset, img)?;
                let inst = seg
                    .segment(&segment::Frame {
                        intensity: &photo,
                        polar: None,
                        rgb: Some(&rgb),
                        cloud: None,
                    })
                    .with_context(|| format!("image {} ({})", img.id, img.file_name))?;
                photos += 1;
                (inst, photo.width, photo.height)
            };
            let inst = match &matched {
                Some(m) => m.apply(inst),
                None => inst,
            };
            preds.extend(inst.iter().map(|i| coco_result(img.id, i, w, h)));
        }
        let ms = ms_since(t);
        let out = &self.out;
        std::fs::write(out, serde_json::Value::Array(preds.clone()).to_string())
            .with_context(|| out.display().to_string())?;
        let mut v = json!({"segmenter": segmenter, "images": gt.images.len(), "photos": photos,
                           "predictions": preds.len(), "compute_ms": ms});
        if let Some(m) = &matched {
            v["categories"] = json!({"matched": m.pairs.len(),
                "missing_in_dataset": m.missing_in_dataset,
                "unknown_to_segmenter": m.unknown_to_segmenter});
        }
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

    /// One frame folder of a data set (with its cloud): instances and the image's size.
    fn segment_frame_of(
        &self,
        dir: &Path,
        segmenter: &str,
        shared: Option<&dyn segment::Segmenter>,
        cell: Option<&binpick::grasp::Cell>,
    ) -> Result<(Vec<segment::Instance>, usize, usize)> {
        let f = Frame::load(dir)?;
        let own;
        let seg: &dyn segment::Segmenter = match shared {
            Some(s) => s,
            None => {
                own = plugin(segmenter, f.ids.clone(), None, self.inference())?;
                own.as_ref()
            }
        };
        let inst = match cell {
            Some(c) => segment_frame(c, seg, &f)?,
            None => {
                let xyz = xyz_of(&f);
                let rgb = if seg.needs_rgb() { f.colour()? } else { None };
                seg.segment(&segment::Frame {
                    intensity: &f.intensity,
                    polar: f.polar.as_ref(),
                    rgb: rgb.as_deref(),
                    cloud: Some(segment::Points {
                        width: f.cloud.width(),
                        height: f.cloud.height(),
                        xyz: &xyz,
                        floor_removed: false,
                    }),
                })?
            }
        };
        Ok((inst, f.cloud.width(), f.cloud.height()))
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
        let (intensity, polar, rgb, xyz) = if frame.is_file() {
            // A photo (PNG or JPEG, grey or colour): the image segmenters only.
            let c = image::read_rgb(frame)?;
            (c.to_grey(), None, Some(c), None)
        } else if files.cloud().exists() || files.depth().exists() {
            let f = Frame::load(frame)?;
            let xyz = xyz_of(&f);
            // The colour image for the overlay too, not only for a colour network.
            let rgb = f.colour()?.map(std::borrow::Cow::into_owned);
            (f.intensity, f.polar, rgb, Some(xyz))
        } else {
            let rgb = files
                .rgb()
                .exists()
                .then(|| image::read_rgb(files.rgb()))
                .transpose()?;
            (
                image::read_png(files.intensity())?.image,
                load_polar(frame)?,
                rgb,
                None,
            )
        };
        let (w, h) = (intensity.width, intensity.height);
        let sf = segment::Frame {
            intensity: &intensity,
            polar: polar.as_ref(),
            rgb: rgb.as_ref(),
            cloud: xyz.as_deref().map(|x| segment::Points {
                width: w,
                height: h,
                xyz: x,
                floor_removed: false,
            }),
        };
        let t = Instant::now();
        let (inst, names) = match (&self.attention, &self.weights) {
            (Some(dir), Some(wt)) => (net::segment_with_attention(wt, &sf, dir)?, Vec::new()),
            _ => {
                let ids = Some(self.ids.clone().unwrap_or_else(|| frame.join("ids.png")));
                let seg = plugin(&segmenter, ids, self.weights.as_deref(), self.inference())?;
                (seg.segment(&sf)?, seg.categories().to_vec())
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
        write_overlay(
            &out.join("overlay.png"),
            &intensity,
            rgb.as_ref(),
            &idimg,
            &inst,
            &names,
        )?;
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

/// The colour image (or the intensity in grey), each instance's mask tinted by a hue of its own,
/// its box outlined in that hue, and labelled with its category's name (or id) and score.
fn write_overlay(
    path: &Path,
    intensity: &image::Image,
    colour: Option<&image::Rgb>,
    ids: &image::Image,
    inst: &[segment::Instance],
    names: &[segment::Category],
) -> Result<()> {
    let (w, h) = (intensity.width, intensity.height);
    let max = intensity.data.iter().copied().fold(1.0f32, f32::max);
    let hue = |id: usize| binpick::image::colormap::cyclic(id as f32 * 0.618, 1.0);
    let mut rgb = Vec::with_capacity(w * h * 3);
    for (k, &v) in intensity.data.iter().enumerate() {
        let base: [f32; 3] = match colour {
            Some(c) => [c.r.data[k], c.g.data[k], c.b.data[k]].map(|v| v.clamp(0.0, 255.0)),
            None => [v / max * 255.0; 3],
        };
        let id = ids.data[k] as usize;
        if id == 0 {
            rgb.extend(base.map(|v| v as u8));
        } else {
            let c = hue(id);
            rgb.extend((0..3).map(|i| (0.5 * base[i] + 0.5 * c[i] as f32) as u8));
        }
    }
    let mut canvas = binpick::image::draw::Canvas {
        width: w,
        height: h,
        rgb: &mut rgb,
    };
    let scale = 1 + (w / 800) as i64;
    for (k, i) in inst.iter().enumerate() {
        let c = hue(k + 1);
        canvas.outline(i.bbox, scale, c);
        let name = names
            .iter()
            .find(|n| n.id == i.class)
            .map_or_else(|| i.class.to_string(), |n| n.name.clone());
        let text = format!("{name} {:.2}", i.score);
        let y = i.bbox[1] as i64 - 9 * scale;
        canvas.label(i.bbox[0] as i64, y.max(0), &text, scale, [0, 0, 0], c);
    }
    image::write_rgb_png(path, w, h, &rgb)?;
    Ok(())
}

/// A segmenter plugin by name; `mask-rcnn` loads `weights`.
fn plugin(
    name: &str,
    ids: Option<PathBuf>,
    weights: Option<&Path>,
    inference: net::Inference,
) -> Result<Box<dyn segment::Segmenter>> {
    let config = match name.parse::<SegmenterKind>()? {
        SegmenterKind::MaskRcnn => {
            let w = weights.context(
                "the mask-rcnn segmenter needs --weights W (from `binpick train`, or fixtures/models/)",
            )?;
            return net::segmenter(w, inference);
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
