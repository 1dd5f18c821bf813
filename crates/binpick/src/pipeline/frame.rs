//! One frame: the intensity image, the organized cloud, and what else the folder holds (the
//! polarizer channels, an id image), read from the folder layout `binpick synth` writes.

use std::borrow::Cow;
use std::path::{Path, PathBuf};

use binpick_cloud::camera::{BopCamera, CameraIntrinsics, cloud_from_depth};
use binpick_cloud::{OrganizedCloud, Point};
use binpick_grasp::Cell;
use binpick_image::image::{Image, Rgb, read_png, read_rgb};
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
    /// The id image itself when it came in memory (an upload to `binpick serve`,
    /// [`Frame::with_instances`]); the `masks` segmenter prefers it to `ids`.
    pub instances: Option<Image>,
    /// `i0.png`, `i45.png`, `i90.png`, `i135.png` when the folder has them (the polarized
    /// networks need them).
    pub polar: Option<Channels>,
    /// A colour image given with [`Frame::with_rgb`] (the `rgb` network needs one).
    pub rgb: Option<Rgb>,
    /// `rgb.png` when the folder has one: decoded only when a segmenter needs colour
    /// ([`Frame::colour`]), so that the depth and masks segmenters' picks do not pay for it.
    pub rgb_file: Option<PathBuf>,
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
            instances: None,
            polar,
            rgb: None,
            rgb_file: None,
        })
    }

    /// The frame with a colour image, checked to be the frame's size.
    pub fn with_rgb(mut self, rgb: Rgb) -> Result<Frame> {
        self.check_rgb(&rgb)?;
        self.rgb = Some(rgb);
        Ok(self)
    }

    /// The frame's colour image: the one given with [`Frame::with_rgb`], else its `rgb.png`
    /// read now (checked to be the frame's size), else `None`.
    pub fn colour(&self) -> Result<Option<Cow<'_, Rgb>>> {
        if let Some(c) = &self.rgb {
            return Ok(Some(Cow::Borrowed(c)));
        }
        let Some(p) = &self.rgb_file else {
            return Ok(None);
        };
        let rgb = read_rgb(p)?;
        self.check_rgb(&rgb).map_err(|e| match e {
            PipelineError::BadFrame { msg } => PipelineError::BadFrame {
                msg: format!("{}: {msg}", p.display()),
            },
            e => e,
        })?;
        Ok(Some(Cow::Owned(rgb)))
    }

    fn check_rgb(&self, rgb: &Rgb) -> Result<()> {
        let (w, h) = (self.intensity.width, self.intensity.height);
        if rgb
            .planes()
            .iter()
            .any(|p| (p.width, p.height) != (w, h) || p.data.len() != w * h)
        {
            return Err(PipelineError::BadFrame {
                msg: format!(
                    "the colour image is {}x{} but the intensity image is {w}x{h}",
                    rgb.width(),
                    rgb.height()
                ),
            });
        }
        Ok(())
    }

    /// The frame with an id image in memory for the `masks` segmenter (0 background, one
    /// integer id per instance), checked to be the frame's size.
    pub fn with_instances(mut self, ids: Image) -> Result<Frame> {
        let (w, h) = (self.intensity.width, self.intensity.height);
        if (ids.width, ids.height) != (w, h) || ids.data.len() != w * h {
            return Err(PipelineError::BadFrame {
                msg: format!(
                    "the instance image is {}x{} but the intensity image is {w}x{h}",
                    ids.width, ids.height
                ),
            });
        }
        self.instances = Some(ids);
        Ok(self)
    }

    /// A frame from a camera's image and 16-bit depth image: the depth back-projected to the
    /// organized cloud ([`cloud_from_depth`]: reading 0 is no point, `z = d *
    /// metres_per_unit` on the ray through each pixel's centre), then checked as [`Frame::new`]
    /// checks. `depth` is row-major at the camera's size.
    pub fn from_depth(
        intensity: Image,
        depth: &[u16],
        metres_per_unit: f64,
        camera: &CameraIntrinsics,
        ids: Option<PathBuf>,
        polar: Option<Channels>,
    ) -> Result<Frame> {
        let cloud = cloud_from_depth(depth, metres_per_unit, camera)?;
        Frame::new(intensity, cloud, ids, polar)
    }

    /// Reads a frame folder (the layout `binpick synth` writes, [`FrameFiles`]):
    /// `intensity.png`, and `cloud.pcd` or else a camera's `depth.png` (16-bit) with its
    /// `camera.json` (BOP's convention: `fx`, `fy`, `cx`, `cy` with pixel centres at integers,
    /// `depth_scale` in millimetres per unit); `instances.png` and `i0.png .. i135.png` and `rgb.png` when it
    /// has them.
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
        let cloud = if cp.exists() {
            let loaded = binpick_cloud::io::read_cloud(&cp)?;
            if !loaded.is_organized() {
                return Err(bad("cloud.pcd is not organized (width x height)".into()));
            }
            loaded.into_organized()?
        } else if files.depth().exists() {
            let (depth, w, h) = read_depth_png(&files.depth()).map_err(bad)?;
            let jp = files.camera();
            let text = std::fs::read_to_string(&jp).map_err(|e| {
                bad(format!(
                    "has depth.png but no readable camera.json beside it ({e}); it gives fx, \
                     fy, cx, cy and depth_scale (BOP's convention)"
                ))
            })?;
            let bop: BopCamera = serde_json::from_str(&text).map_err(|e| {
                bad(format!(
                    "camera.json: {e} (needs fx, fy, cx, cy, depth_scale)"
                ))
            })?;
            let (cam, scale) = bop
                .intrinsics(w, h)
                .map_err(|e| bad(format!("camera.json: {e}")))?;
            cloud_from_depth(&depth, scale, &cam).map_err(|e| bad(format!("depth.png: {e}")))?
        } else {
            return Err(bad(
                "has neither cloud.pcd nor depth.png (with camera.json)".into(),
            ));
        };
        let ids = files.instances();
        let polar = load_polar(dir)?;
        let mut frame = Frame::new(intensity, cloud, ids.exists().then_some(ids), polar).map_err(
            |e| match e {
                PipelineError::BadFrame { msg } => bad(msg),
                e => e,
            },
        )?;
        frame.rgb_file = Some(files.rgb()).filter(|p| p.exists());
        Ok(frame)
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

/// A 16-bit grey PNG's readings, width and height; an 8-bit or colour file is refused (a depth
/// image quantised to 256 levels is almost certainly a visualisation, not the sensor's data).
pub fn read_depth_png(path: &Path) -> std::result::Result<(Vec<u16>, usize, usize), String> {
    let loaded = read_png(path).map_err(|e| format!("depth.png: {e}"))?;
    if loaded.bit_depth != 16 {
        return Err(format!(
            "depth.png is {}-bit; a depth image must be a 16-bit grey PNG",
            loaded.bit_depth
        ));
    }
    let img = loaded.image;
    let d = img.data.iter().map(|&v| v as u16).collect();
    Ok((d, img.width, img.height))
}

/// Segments a frame after the cell's bin pass-through ([`Cell::bin_passthrough`]): the walls,
/// rim, floor and table are not there for the segmenter to find.
pub fn segment_frame(
    cell: &Cell,
    seg: &dyn Segmenter,
    frame: &Frame,
) -> Result<Vec<segment::Instance>> {
    let xyz = cell.bin_passthrough(&frame.cloud);
    let rgb = if seg.needs_rgb() {
        frame.colour()?
    } else {
        None
    };
    Ok(seg.segment(&segment::Frame {
        intensity: &frame.intensity,
        polar: frame.polar.as_ref(),
        rgb: rgb.as_deref(),
        cloud: Some(segment::Points {
            width: frame.cloud.width(),
            height: frame.cloud.height(),
            xyz: &xyz,
            floor_removed: true,
        }),
    })?)
}
