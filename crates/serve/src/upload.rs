//! A frame from an upload's form parts: what `Frame::load` reads from a folder, read from
//! memory instead.
//!
//! | part | what | |
//! |---|---|---|
//! | `intensity` | grey PNG, 8 or 16 bits (as `intensity.png`) | one of the two |
//! | `rgb` | colour or grey PNG or JPEG, turned to grey (Rec. 601) | |
//! | `cloud` | organized PCD (as `cloud.pcd`) | one of the two |
//! | `depth` | 16-bit grey PNG, back-projected with the cell's `[camera]` | |
//! | `depth_scale` | metres per depth unit (text), with `depth` | |
//! | `instances` | PNG of instance ids, 0 background (the `masks` segmenter) | optional |

use std::path::Path;

use binpick::cloud::camera::{CameraIntrinsics, cloud_from_depth};
use binpick::cloud::io::LoadedCloud;
use binpick::cloud::io::pcd::parse_pcd;
use binpick::image::image::{decode_intensity, decode_png};
use binpick::pipeline::{Frame, PipelineError};

use crate::error::{Result, ServeError};
use crate::multipart::{Part, clip};

/// The part names a frame upload may carry.
pub const PART_NAMES: [&str; 6] = [
    "intensity",
    "rgb",
    "cloud",
    "depth",
    "depth_scale",
    "instances",
];

/// The frame of a form's parts. `camera` is the cell's `[camera]` (needed for `depth`).
pub fn frame_from_parts(parts: &[Part<'_>], camera: Option<&CameraIntrinsics>) -> Result<Frame> {
    let mut got: [Option<&[u8]>; 6] = [None; 6];
    for p in parts {
        let Some(k) = PART_NAMES.iter().position(|n| *n == p.name) else {
            return Err(ServeError::bad(
                clip(&p.name),
                format!("not a frame part; expected {}", PART_NAMES.join(", ")),
            ));
        };
        if got[k].replace(p.data).is_some() {
            return Err(ServeError::bad(clip(&p.name), "given twice"));
        }
    }
    let [intensity, rgb, cloud, depth, depth_scale, instances] = got;
    let image = match (intensity, rgb) {
        (Some(b), None) => {
            decode_png(b, "intensity")
                .map_err(|e| image_err("intensity", e))?
                .image
        }
        (None, Some(b)) => decode_intensity(b, "rgb").map_err(|e| image_err("rgb", e))?,
        (Some(_), Some(_)) => {
            return Err(ServeError::bad(
                "rgb",
                "given with intensity; send one of the two",
            ));
        }
        (None, None) => {
            return Err(ServeError::bad(
                "intensity",
                "missing: a frame needs `intensity` (grey PNG) or `rgb` (PNG or JPEG)",
            ));
        }
    };
    let organized = match (cloud, depth) {
        (Some(b), None) => {
            if depth_scale.is_some() {
                return Err(ServeError::bad(
                    "depth_scale",
                    "given with a cloud; it belongs to a depth upload",
                ));
            }
            let (pc, h) = parse_pcd(b, Path::new("cloud"))
                .map_err(|e| ServeError::bad("cloud", strip(&e.to_string(), "cloud")))?;
            if h.height <= 1 {
                return Err(ServeError::bad(
                    "cloud",
                    "not organized (HEIGHT 1); the pick needs the scanner's width x height grid",
                ));
            }
            LoadedCloud {
                cloud: pc,
                width: h.width,
                height: h.height,
                fields: h.fields,
            }
            .into_organized()
            .map_err(|e| ServeError::bad("cloud", e.to_string()))?
        }
        (None, Some(b)) => depth_cloud(b, depth_scale, camera)?,
        (Some(_), Some(_)) => {
            return Err(ServeError::bad(
                "depth",
                "given with cloud; send one of the two",
            ));
        }
        (None, None) => {
            return Err(ServeError::bad(
                "cloud",
                "missing: a frame needs `cloud` (organized PCD) or `depth` (16-bit PNG) with `depth_scale`",
            ));
        }
    };
    let frame = Frame::new(image, organized, None, None).map_err(frame_err)?;
    match instances {
        Some(b) => {
            let ids = decode_png(b, "instances")
                .map_err(|e| image_err("instances", e))?
                .image;
            frame.with_instances(ids).map_err(frame_err)
        }
        None => Ok(frame),
    }
}

/// The organized cloud of a depth upload.
fn depth_cloud(
    bytes: &[u8],
    scale: Option<&[u8]>,
    camera: Option<&CameraIntrinsics>,
) -> Result<binpick::cloud::OrganizedCloud> {
    let scale = scale.ok_or_else(|| {
        ServeError::bad(
            "depth_scale",
            "missing: a depth upload needs `depth_scale`, metres per depth unit (0.001 for millimetres)",
        )
    })?;
    let text = std::str::from_utf8(scale)
        .map_err(|_| ServeError::bad("depth_scale", "not text"))?
        .trim();
    let metres: f64 = text
        .parse()
        .ok()
        .filter(|v: &f64| v.is_finite() && *v > 0.0 && *v <= 1.0)
        .ok_or_else(|| {
            ServeError::bad(
                "depth_scale",
                format!(
                    "`{}` is not metres per unit in (0, 1] (0.001 for millimetres)",
                    clip(text)
                ),
            )
        })?;
    let cam = camera.ok_or_else(|| {
        ServeError::bad(
            "depth",
            "the cell has no [camera] table; back-projecting depth needs its intrinsics",
        )
    })?;
    let loaded = decode_png(bytes, "depth").map_err(|e| image_err("depth", e))?;
    if loaded.bit_depth != 16 {
        return Err(ServeError::bad(
            "depth",
            format!(
                "{}-bit; a depth image must be a 16-bit grey PNG",
                loaded.bit_depth
            ),
        ));
    }
    let img = loaded.image;
    if (img.width, img.height) != (cam.width, cam.height) {
        return Err(ServeError::bad(
            "depth",
            format!(
                "{}x{} but the cell's camera is {}x{}",
                img.width, img.height, cam.width, cam.height
            ),
        ));
    }
    let d: Vec<u16> = img.data.iter().map(|&v| v as u16).collect();
    cloud_from_depth(&d, metres, cam).map_err(|e| ServeError::bad("depth", e.to_string()))
}

/// An image error about `part`, without the part's name said twice.
fn image_err(part: &str, e: binpick::image::ImageError) -> ServeError {
    ServeError::bad(part, strip(&e.to_string(), part))
}

/// A frame that does not fit together is the upload's fault.
fn frame_err(e: PipelineError) -> ServeError {
    match e {
        PipelineError::BadFrame { msg } => ServeError::bad("frame", msg),
        other => ServeError::bad("frame", other.to_string()),
    }
}

/// `msg` without a leading `part: `.
fn strip(msg: &str, part: &str) -> String {
    msg.strip_prefix(part)
        .and_then(|m| m.strip_prefix(": "))
        .unwrap_or(msg)
        .to_string()
}
