//! One frame: the intensity image, the organized cloud, and what else the folder holds (the
//! polarizer channels, an id image), read from the folder layout `binpick synth` writes.

use std::path::{Path, PathBuf};

use binpick_cloud::{OrganizedCloud, Point};
use binpick_grasp::Cell;
use binpick_image::image::{Image, read_png};
use binpick_image::polar::Channels;
use binpick_seg2d::segment::{self, Segmenter};
use binpick_synth::layout::FrameFiles;

use super::{PipelineError, Result};

/// One frame: the intensity image and the organized cloud, of the same size.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Intensity (or the mean of I0..I135).
    pub intensity: Image,
    /// The scanner's organized cloud, camera frame.
    pub cloud: OrganizedCloud,
    /// `instances.png` when the folder has one (the `masks` segmenter reads it).
    pub ids: Option<PathBuf>,
    /// `i0.png`, `i45.png`, `i90.png`, `i135.png` when the folder has them (the polarized
    /// networks need them).
    pub polar: Option<Channels>,
}

/// The polarizer channels of a frame folder (`i0.png .. i135.png`), when it has all four.
pub fn load_polar(dir: &Path) -> Result<Option<Channels>> {
    let files = FrameFiles::new(dir);
    if !files.has_polar() {
        return Ok(None);
    }
    let r = |a: u32| -> Result<Image> { Ok(read_png(files.polar(a))?.image) };
    Ok(Some(Channels {
        i0: r(0)?,
        i45: r(45)?,
        i90: r(90)?,
        i135: r(135)?,
    }))
}

impl Frame {
    /// A frame from its parts, checked: the image, the cloud and the polarizer channels must
    /// all have the same width and height. `ids` is an `instances.png` for the `masks`
    /// segmenter.
    pub fn new(
        intensity: Image,
        cloud: OrganizedCloud,
        ids: Option<PathBuf>,
        polar: Option<Channels>,
    ) -> Result<Frame> {
        let bad = |msg: String| PipelineError::BadFrame { msg };
        let (w, h) = (intensity.width, intensity.height);
        if intensity.data.len() != w * h {
            return Err(bad(format!(
                "the intensity image says {w}x{h} but holds {} values",
                intensity.data.len()
            )));
        }
        if (cloud.width(), cloud.height()) != (w, h) {
            return Err(bad(format!(
                "the intensity image is {w}x{h} but the cloud is {}x{}",
                cloud.width(),
                cloud.height()
            )));
        }
        if let Some(p) = &polar {
            for (name, c) in [
                ("i0", &p.i0),
                ("i45", &p.i45),
                ("i90", &p.i90),
                ("i135", &p.i135),
            ] {
                if (c.width, c.height) != (w, h) || c.data.len() != w * h {
                    return Err(bad(format!(
                        "the {name} channel is {}x{} but the intensity image is {w}x{h}",
                        c.width, c.height
                    )));
                }
            }
        }
        Ok(Frame {
            intensity,
            cloud,
            ids,
            polar,
        })
    }

    /// Reads `intensity.png` and `cloud.pcd` from a frame folder (the layout `binpick synth`
    /// writes, [`FrameFiles`]), and `instances.png` and `i0.png .. i135.png` when it has them.
    pub fn load(dir: impl AsRef<Path>) -> Result<Frame> {
        let dir = dir.as_ref();
        let bad = |msg: String| PipelineError::Frame {
            dir: dir.to_path_buf(),
            msg,
        };
        let files = FrameFiles::new(dir);
        let ip = files.intensity();
        if !ip.exists() {
            return Err(bad("has no intensity.png".into()));
        }
        let intensity = read_png(&ip)?.image;
        let cp = files.cloud();
        if !cp.exists() {
            return Err(bad("has no cloud.pcd".into()));
        }
        let loaded = binpick_cloud::io::read_cloud(&cp)?;
        if !loaded.is_organized() {
            return Err(bad("cloud.pcd is not organized (width x height)".into()));
        }
        let cloud = loaded.into_organized()?;
        let ids = files.instances();
        let polar = load_polar(dir)?;
        Frame::new(intensity, cloud, ids.exists().then_some(ids), polar).map_err(|e| match e {
            PipelineError::BadFrame { msg } => bad(msg),
            e => e,
        })
    }

    /// The cloud's finite points (the scanner's readings, NaNs dropped).
    pub fn finite_points(&self) -> Vec<Point> {
        self.cloud
            .cloud()
            .points
            .iter()
            .copied()
            .filter(binpick_cloud::is_finite)
            .collect()
    }
}

/// Segments a frame after the cell's bin pass-through ([`Cell::bin_passthrough`]): the walls,
/// rim, floor and table are not there for the segmenter to find.
pub fn segment_frame(
    cell: &Cell,
    seg: &dyn Segmenter,
    frame: &Frame,
) -> Result<Vec<segment::Instance>> {
    let xyz = cell.bin_passthrough(&frame.cloud);
    Ok(seg.segment(&segment::Frame {
        intensity: &frame.intensity,
        polar: frame.polar.as_ref(),
        cloud: Some(segment::Points {
            width: frame.cloud.width(),
            height: frame.cloud.height(),
            xyz: &xyz,
        }),
    })?)
}
