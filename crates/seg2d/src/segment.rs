//! The segmenter interface: a frame (intensity image, optionally the polarization channels and
//! the organized cloud) in, instances (mask, box, score, class) out. Plugins are chosen by name
//! ([`SegmenterConfig`]): `masks`, `depth`, and `mask-rcnn` (feature `torch`; `crate::net`, with a
//! weights file that names its architecture).
//!
//! Plugins here, neither needing training:
//! - `masks` ([`IdImage`]): instances read from an id image another tool wrote (16- or 8-bit
//!   PNG, 0 = background);
//! - `depth` ([`DepthSegmenter`]): region growing on the organized cloud. The dominant plane
//!   (the bin floor) is found by seeded RANSAC and removed, unless the caller removed the floor
//!   already ([`Points::floor_removed`]); neighbouring pixels join when their
//!   depths differ by less than `max_jump` of the depth and their normals by less than
//!   `max_normal_deg`; regions of at least `min_pixels` are instances, nearest first.

use std::path::Path;

use rayon::prelude::*;

use binpick_image::image::{Image, read_png};
use binpick_image::mask::Mask;
use binpick_image::polar::Channels;

use crate::error::{Result, Seg2dError};
use crate::rng::splitmix64;

/// An organized cloud as seg2d sees it (seg2d does not depend on binpick-cloud): `width x height`
/// camera-frame points in metres, NaN where the scanner saw nothing.
#[derive(Debug, Clone, Copy)]
pub struct Points<'a> {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Row-major `[x, y, z]`.
    pub xyz: &'a [[f32; 3]],
    /// The caller has set the floor (and whatever lies outside the bin) to NaN already, as the
    /// pipeline's bin pass-through does: the depth segmenter then looks for no floor plane of
    /// its own. The dominant plane left is a layer of parts (the tops of flat parts lying on
    /// the floor), and removing it cut their faces out of the instances.
    pub floor_removed: bool,
}

/// One frame.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    /// The intensity image (or I0..I135's mean).
    pub intensity: &'a Image,
    /// The polarization channels, when the camera has them.
    pub polar: Option<&'a Channels>,
    /// The colour image, when the camera has one (the `rgb` network needs it).
    pub rgb: Option<&'a binpick_image::image::Rgb>,
    /// The structured-light scanner's organized cloud, when there is one.
    pub cloud: Option<Points<'a>>,
}

/// One instance found.
#[derive(Debug, Clone, PartialEq)]
pub struct Instance {
    /// Its pixels (the frame's size).
    pub mask: Mask,
    /// COCO box `[x, y, w, h]`.
    pub bbox: [f64; 4],
    /// Confidence in `[0, 1]`.
    pub score: f32,
    /// Category id (COCO's `category_id`).
    pub class: u32,
}

/// A category a segmenter predicts: the id its [`Instance::class`] carries, and the name a data
/// set's categories are matched by ([`crate::coco::CategoryMatch`]).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Category {
    /// COCO `category_id` (the training data set's).
    pub id: u32,
    /// Its name (synth names a category by its mesh's file stem, as BOP's COCO files do).
    pub name: String,
}

/// A 2D instance segmenter.
pub trait Segmenter: Send + Sync + std::fmt::Debug {
    /// The name it is chosen by.
    fn name(&self) -> &str;
    /// The categories it was trained on, when it knows them by name (a network does): another
    /// data set's ids are matched to them by name. Empty (the default) when its classes are
    /// whatever the caller configured (`masks`, `depth`).
    fn categories(&self) -> &[Category] {
        &[]
    }
    /// Whether it reads [`Frame::rgb`] (the `rgb` network), so that callers decode a frame's
    /// colour image only then. `false` by default.
    fn needs_rgb(&self) -> bool {
        false
    }
    /// The instances in `frame`, best first.
    fn segment(&self, frame: &Frame<'_>) -> Result<Vec<Instance>>;
}

/// The `masks` plugin: instances from an id image (one id per instance, 0 = background), each
/// with score 1 and class `class`, in increasing id order.
#[derive(Debug, Clone)]
pub struct IdImage {
    ids: Image,
    class: u32,
}

impl IdImage {
    /// From an id image already in memory (integer values).
    pub fn new(ids: Image, class: u32) -> Result<IdImage> {
        if let Some(v) = ids
            .data
            .iter()
            .find(|v| !(v.is_finite() && **v >= 0.0 && v.fract() == 0.0))
        {
            return Err(Seg2dError::BadInput {
                op: "masks segmenter",
                msg: format!("id {v} is not a non-negative integer"),
            });
        }
        Ok(IdImage { ids, class })
    }

    /// From an 8- or 16-bit PNG id image.
    pub fn load(path: impl AsRef<Path>, class: u32) -> Result<IdImage> {
        IdImage::new(read_png(path)?.image, class)
    }
}

impl Segmenter for IdImage {
    fn name(&self) -> &str {
        "masks"
    }

    fn segment(&self, frame: &Frame<'_>) -> Result<Vec<Instance>> {
        let (w, h) = (self.ids.width, self.ids.height);
        if (frame.intensity.width, frame.intensity.height) != (w, h) {
            return Err(Seg2dError::BadInput {
                op: "masks segmenter",
                msg: format!(
                    "the id image is {w} x {h} but the frame is {} x {}",
                    frame.intensity.width, frame.intensity.height
                ),
            });
        }
        let mut ids: Vec<u32> = self
            .ids
            .data
            .iter()
            .map(|&v| v as u32)
            .filter(|&v| v != 0)
            .collect();
        ids.sort_unstable();
        ids.dedup();
        Ok(ids
            .into_iter()
            .map(|id| {
                let mask = Mask {
                    width: w,
                    height: h,
                    bits: self.ids.data.iter().map(|&v| v as u32 == id).collect(),
                };
                Instance {
                    bbox: mask.bbox(),
                    mask,
                    score: 1.0,
                    class: self.class,
                }
            })
            .collect())
    }
}

/// Parameters of the `depth` plugin.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct DepthParams {
    /// Neighbours join when `|z1 - z2| <= max_jump x z` (relative depth step) ...
    pub max_jump: f32,
    /// ... and `<= max_jump_pitches` pixel pitches (`z / f`, with the focal length `f` read
    /// from the organized cloud itself; 0 turns this bound off). The two agree at `f` = 1000
    /// pixels (about 640 x 480); at higher resolutions this one is the tighter, so that a part
    /// lying on another, a sheet's thickness above it, is cut off as it is at VGA.
    pub max_jump_pitches: f32,
    /// ... and their normals are within this angle, degrees.
    pub max_normal_deg: f32,
    /// Points within this distance of the dominant plane are floor, metres (0 keeps the floor).
    pub floor_distance: f32,
    /// The dominant plane is floor only when it holds at least this fraction of the valid
    /// points (so that, with the floor already cut away, an object's large face is not
    /// mistaken for it).
    pub floor_min_fraction: f32,
    /// Smaller regions are dropped...
    pub min_pixels: usize,
    /// ... and regions under this fraction of the image (fragments: caps, rims, edges).
    pub min_fraction: f32,
    /// Half-width of the central differences that estimate normals, pixels.
    pub normal_step: usize,
    /// RANSAC seed for the floor plane.
    pub seed: u64,
    /// Also join across convex edges (an object's own corners) whatever the normals' angle;
    /// only concave creases (where two objects meet) and depth steps separate regions.
    pub join_convex: bool,
}

impl Default for DepthParams {
    fn default() -> Self {
        DepthParams {
            max_jump: 0.01,
            max_jump_pitches: 10.0,
            max_normal_deg: 35.0,
            floor_distance: 0.004,
            floor_min_fraction: 0.25,
            min_pixels: 50,
            min_fraction: 0.001,
            normal_step: 3,
            seed: 1,
            join_convex: true,
        }
    }
}

/// The `depth` plugin; see the module doc.
#[derive(Debug, Clone, Default)]
pub struct DepthSegmenter {
    /// Its parameters.
    pub params: DepthParams,
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn finite(p: &[f32; 3]) -> bool {
    p.iter().all(|v| v.is_finite())
}

/// The plane (unit normal n, offset d: n·p + d = 0) with the most points within `dist`, by 256
/// seeded RANSAC samples, or `None` with fewer than 3 valid points.
fn dominant_plane(
    pts: &[[f32; 3]],
    valid: &[usize],
    dist: f32,
    seed: u64,
) -> Option<([f32; 3], f32)> {
    if valid.len() < 3 {
        return None;
    }
    // Score on a fixed subsample for speed (its points side by side); the winner is then used
    // on every point. The 256 samples are scored in parallel and the first with the most
    // inliers wins, as in order.
    let step = (valid.len() / 4000).max(1);
    let sample: Vec<[f32; 3]> = valid.iter().step_by(step).map(|&i| pts[i]).collect();
    let scored: Vec<Option<(usize, [f32; 3], f32)>> = (0..256u64)
        .into_par_iter()
        .map(|it| {
            let mut s = splitmix64(seed ^ it.wrapping_mul(0xA24B_AED4_963E_E407));
            let mut pick = || {
                s = splitmix64(s);
                valid[(s % valid.len() as u64) as usize]
            };
            let (a, b, c) = (pts[pick()], pts[pick()], pts[pick()]);
            let n = cross(sub(b, a), sub(c, a));
            let len = dot(n, n).sqrt();
            if len.is_nan() || len <= 1e-9 {
                return None;
            }
            let n = [n[0] / len, n[1] / len, n[2] / len];
            let d = -dot(n, a);
            let k = sample
                .iter()
                .filter(|&&q| (dot(n, q) + d).abs() <= dist)
                .count();
            Some((k, n, d))
        })
        .collect();
    let mut best: Option<(usize, [f32; 3], f32)> = None;
    for c in scored.into_iter().flatten() {
        if best.as_ref().is_none_or(|b| c.0 > b.0) {
            best = Some(c);
        }
    }
    best.map(|(_, n, d)| (n, d))
}

impl Segmenter for DepthSegmenter {
    fn name(&self) -> &str {
        "depth"
    }

    fn segment(&self, frame: &Frame<'_>) -> Result<Vec<Instance>> {
        let p = &self.params;
        let cloud = self.checked_cloud(frame)?;
        let (w, h) = (cloud.width, cloud.height);
        let pts = cloud.xyz;
        let keep = off_floor(pts, p, cloud.floor_removed);
        let joined = DepthParams {
            max_jump: jump(pts, w, h, p),
            ..*p
        };
        let roots = region_roots(pts, &keep, w, h, &joined);
        Ok(nearest_first(&roots, &keep, pts, w, h, p))
    }
}

impl DepthSegmenter {
    /// The frame's organized cloud, when it fits the image and the parameters are usable.
    fn checked_cloud<'a>(&self, frame: &Frame<'a>) -> Result<Points<'a>> {
        let p = &self.params;
        let Some(cloud) = frame.cloud else {
            return Err(Seg2dError::BadInput {
                op: "depth segmenter",
                msg: "the frame has no organized cloud; the depth segmenter needs one".into(),
            });
        };
        let (w, h) = (cloud.width, cloud.height);
        if w.checked_mul(h) != Some(cloud.xyz.len())
            || (frame.intensity.width, frame.intensity.height) != (w, h)
        {
            return Err(Seg2dError::BadInput {
                op: "depth segmenter",
                msg: format!(
                    "the cloud is {w} x {h} ({} points) and the image {} x {}: they must match",
                    cloud.xyz.len(),
                    frame.intensity.width,
                    frame.intensity.height
                ),
            });
        }
        if u32::try_from(w * h).is_err() {
            return Err(Seg2dError::BadInput {
                op: "depth segmenter",
                msg: format!("a {w} x {h} cloud has more pixels than the segmenter indexes (2^32)"),
            });
        }
        let ok = |v: f32| v.is_finite() && v >= 0.0;
        if !(ok(p.max_jump)
            && ok(p.max_jump_pitches)
            && ok(p.max_normal_deg)
            && ok(p.floor_distance))
        {
            return Err(Seg2dError::BadInput {
                op: "depth segmenter",
                msg: "max_jump, max_jump_pitches, max_normal_deg and floor_distance must be \
                      finite and >= 0"
                    .into(),
            });
        }
        Ok(cloud)
    }
}

/// The focal length, in pixels, of the pinhole camera that took the organized cloud: for
/// horizontal neighbours `x/z` grows by `1/fx` a pixel, so `fx` is one over the median of those
/// steps (over 64 rows or so). `None` with fewer than 16 steps or no positive focal length.
fn cloud_focal(pts: &[[f32; 3]], w: usize, h: usize) -> Option<f32> {
    let mut steps: Vec<f32> = (0..h)
        .step_by((h / 64).max(1))
        .flat_map(|y| pts[y * w..(y + 1) * w].windows(2))
        .filter(|q| finite(&q[0]) && finite(&q[1]) && q[0][2] > 0.0 && q[1][2] > 0.0)
        .map(|q| q[1][0] / q[1][2] - q[0][0] / q[0][2])
        .collect();
    if steps.len() < 16 {
        return None;
    }
    let mid = steps.len() / 2;
    let (_, m, _) = steps.select_nth_unstable_by(mid, f32::total_cmp);
    let f = 1.0 / m.abs();
    (f.is_finite() && f > 0.0).then_some(f)
}

/// The relative depth step neighbours may join across: `max_jump`, or `max_jump_pitches`
/// pixel pitches where that is less (`max_jump_pitches / f`).
fn jump(pts: &[[f32; 3]], w: usize, h: usize, p: &DepthParams) -> f32 {
    match cloud_focal(pts, w, h) {
        Some(f) if p.max_jump_pitches > 0.0 => p.max_jump.min(p.max_jump_pitches / f),
        _ => p.max_jump,
    }
}

/// The valid points that are not on the floor: the dominant plane (seeded RANSAC) within
/// `floor_distance`, when it holds at least `floor_min_fraction` of the valid points; all valid
/// points when the caller removed the floor (`floor_removed`).
fn off_floor(pts: &[[f32; 3]], p: &DepthParams, floor_removed: bool) -> Vec<bool> {
    let n_px = pts.len();
    let mut keep: Vec<bool> = pts.par_iter().with_min_len(4096).map(finite).collect();
    if p.floor_distance > 0.0 && !floor_removed {
        let valid: Vec<usize> = (0..n_px).filter(|&i| keep[i]).collect();
        if let Some((n, d)) = dominant_plane(pts, &valid, p.floor_distance, p.seed) {
            let on = |q: &[f32; 3]| (dot(n, *q) + d).abs() <= p.floor_distance;
            let n_on = pts
                .par_iter()
                .zip(&keep)
                .with_min_len(4096)
                .filter(|(q, k)| **k && on(q))
                .count();
            if n_on as f32 >= p.floor_min_fraction * valid.len() as f32 {
                keep.par_iter_mut()
                    .zip(pts)
                    .with_min_len(4096)
                    .for_each(|(k, q)| *k = *k && !on(q));
            }
        }
    }
    keep
}

/// The unit normal at pixel `(x, y)` by central differences `step` pixels wide (range noise
/// swamps 1-pixel differences at high resolution), falling back to 1 pixel where the wider
/// stencil leaves the surface, one-sided at the image's edges; `None` where both leave it.
fn pixel_normal(
    pts: &[[f32; 3]],
    w: usize,
    h: usize,
    step: usize,
    x: usize,
    y: usize,
) -> Option<[f32; 3]> {
    let at = |x: usize, y: usize| pts[y * w + x];
    for s in [step.max(1), 1] {
        let (l, r) = (at(x.saturating_sub(s), y), at((x + s).min(w - 1), y));
        let (u, d) = (at(x, y.saturating_sub(s)), at(x, (y + s).min(h - 1)));
        if !(finite(&l) && finite(&r) && finite(&u) && finite(&d)) {
            continue;
        }
        let n = cross(sub(r, l), sub(d, u));
        let len = dot(n, n).sqrt();
        if len > 0.0 {
            return Some([n[0] / len, n[1] / len, n[2] / len]);
        }
    }
    None
}

/// Whether neighbours `a` and `b` (both kept) join: a small relative depth step, and similar
/// normals or (with `join_convex`) a convex edge; pixels without a normal join on depth alone.
fn joins(
    pts: &[[f32; 3]],
    a: usize,
    b: usize,
    na: Option<[f32; 3]>,
    nb: Option<[f32; 3]>,
    cos_max: f32,
    p: &DepthParams,
) -> bool {
    let (za, zb) = (pts[a][2], pts[b][2]);
    if (za - zb).abs() > p.max_jump * za.abs().max(zb.abs()) {
        return false;
    }
    match (na, nb) {
        (Some(na), Some(nb)) => {
            if dot(na, nb) >= cos_max {
                return true;
            }
            // The normals point away from the camera; the edge is convex when the outward
            // normals (their negatives) diverge along the step from a to b.
            p.join_convex && dot(sub(pts[b], pts[a]), sub(na, nb)) > 0.0
        }
        _ => true,
    }
}

/// Rows a strip of [`region_roots`] covers: one parallel job, its normals in a buffer of its
/// own (no image-sized normal array), its unions local to it.
const STRIP_ROWS: usize = 32;

/// The union-find root of `i` (path halving). A root is its set's smallest index: unions
/// hang the larger root under the smaller, so `parent[i] <= i` always.
fn find(parent: &mut [u32], base: usize, mut i: usize) -> usize {
    while parent[i - base] as usize != i {
        let g = parent[parent[i - base] as usize - base];
        parent[i - base] = g;
        i = g as usize;
    }
    i
}

fn union(parent: &mut [u32], base: usize, i: usize, j: usize) {
    let (a, b) = (find(parent, base, i), find(parent, base, j));
    if a != b {
        parent[a.max(b) - base] = a.min(b) as u32;
    }
}

/// For every pixel, the first pixel (row-major) of its region: 4-connected kept pixels joined
/// by [`joins`]; a pixel that is not kept is its own region. Strips of rows are united in
/// parallel, then joined across their seams; the partition and its roots (each set's smallest
/// index) do not depend on the order of the unions, so the result is the same on any number
/// of threads.
fn region_roots(pts: &[[f32; 3]], keep: &[bool], w: usize, h: usize, p: &DepthParams) -> Vec<u32> {
    let cos_max = p.max_normal_deg.to_radians().cos();
    let step = p.normal_step;
    let normal = |i: usize| {
        if keep[i] {
            pixel_normal(pts, w, h, step, i % w, i / w)
        } else {
            None
        }
    };
    let mut parent = vec![0u32; w * h];
    let strip = STRIP_ROWS * w.max(1);
    // Per strip: whether each pixel of its last row joins the one below (the next strip's).
    let mut seams = vec![false; (w * h).div_ceil(strip) * w];
    parent
        .par_chunks_mut(strip)
        .zip(seams.par_chunks_mut(w.max(1)))
        .enumerate()
        .for_each_init(Vec::new, |normals, (k, (par, seam))| {
            let (base, y0) = (k * strip, k * STRIP_ROWS);
            let rows = par.len() / w;
            // This strip's rows and the row below it.
            let below = usize::from(y0 + rows < h);
            normals.clear();
            normals.extend((base..base + (rows + below) * w).map(normal));
            for (o, v) in par.iter_mut().enumerate() {
                *v = (base + o) as u32;
            }
            for o in 0..rows * w {
                let i = base + o;
                if !keep[i] {
                    continue;
                }
                let x = o % w;
                if x + 1 < w
                    && keep[i + 1]
                    && joins(pts, i, i + 1, normals[o], normals[o + 1], cos_max, p)
                {
                    union(par, base, i, i + 1);
                }
                let down = o + w < (rows + below) * w;
                if down
                    && keep[i + w]
                    && joins(pts, i, i + w, normals[o], normals[o + w], cos_max, p)
                {
                    if o + w < rows * w {
                        union(par, base, i, i + w);
                    } else {
                        seam[x] = true;
                    }
                }
            }
        });
    // The seams, in order; then every pixel straight to its root (`parent[i] <= i`, so one
    // pass in index order sees each parent's root first).
    for (k, seam) in seams.chunks(w.max(1)).enumerate() {
        let last = ((k + 1) * STRIP_ROWS).min(h).saturating_sub(1) * w;
        for (x, _) in seam.iter().enumerate().filter(|(_, j)| **j) {
            union(&mut parent, 0, last + x, last + x + w);
        }
    }
    for i in 0..parent.len() {
        parent[i] = parent[parent[i] as usize];
    }
    parent
}

/// The regions large enough to keep, as instances sorted nearest first (by mean depth; ties by
/// box position, then by first pixel).
fn nearest_first(
    roots: &[u32],
    keep: &[bool],
    pts: &[[f32; 3]],
    w: usize,
    h: usize,
    p: &DepthParams,
) -> Vec<Instance> {
    // Pixels per region (at its root), then the large regions numbered by first pixel.
    let mut slot = vec![0u32; w * h];
    let mut firsts = Vec::new();
    for (i, _) in keep.iter().enumerate().filter(|(_, k)| **k) {
        let r = roots[i] as usize;
        firsts.extend((r == i).then_some(i));
        slot[r] += 1;
    }
    let big =
        |n: u32| n as usize >= p.min_pixels.max(1) && n as f32 >= p.min_fraction * (w * h) as f32;
    let mut regions: Vec<(u32, f32, [usize; 4], Mask)> = Vec::new();
    for r in firsts {
        let n = slot[r];
        slot[r] = if big(n) {
            regions.push((n, 0.0, [usize::MAX, usize::MAX, 0, 0], Mask::empty(w, h)));
            regions.len() as u32 // 1-based: 0 is no region
        } else {
            0
        };
    }
    for (i, _) in keep.iter().enumerate().filter(|(_, k)| **k) {
        let s = slot[roots[i] as usize];
        if s == 0 {
            continue;
        }
        let (_, z, b, mask) = &mut regions[s as usize - 1];
        *z += pts[i][2];
        let (x, y) = (i % w, i / w);
        *b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
        mask.bits[i] = true;
    }
    let mut out: Vec<(f32, Instance)> = regions
        .into_iter()
        .map(|(n, z, b, mask)| {
            (
                z / n as f32,
                Instance {
                    bbox: [
                        b[0] as f64,
                        b[1] as f64,
                        (b[2] - b[0] + 1) as f64,
                        (b[3] - b[1] + 1) as f64,
                    ],
                    mask,
                    score: 1.0,
                    class: 1,
                },
            )
        })
        .collect();
    // Nearest first (the pick candidates), ties by box position.
    out.sort_by(|a, b| {
        a.0.total_cmp(&b.0)
            .then(a.1.bbox[1].total_cmp(&b.1.bbox[1]))
            .then(a.1.bbox[0].total_cmp(&b.1.bbox[0]))
    });
    out.into_iter().map(|(_, i)| i).collect()
}

/// The segmenter plugins by name, as a cell's `segmenter = "..."` and `--segmenter` spell them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SegmenterKind {
    /// Instance ids read from a PNG ([`IdImage`]).
    Masks,
    /// Depth-based region growing, no network ([`DepthSegmenter`]).
    Depth,
    /// A trained Mask R-CNN (feature `torch`).
    MaskRcnn,
}

impl SegmenterKind {
    /// The name as files and flags spell it.
    pub fn name(self) -> &'static str {
        match self {
            SegmenterKind::Masks => "masks",
            SegmenterKind::Depth => "depth",
            SegmenterKind::MaskRcnn => "mask-rcnn",
        }
    }
}

impl std::fmt::Display for SegmenterKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for SegmenterKind {
    type Err = Seg2dError;
    fn from_str(s: &str) -> Result<SegmenterKind> {
        match s {
            "masks" => Ok(SegmenterKind::Masks),
            "depth" => Ok(SegmenterKind::Depth),
            "mask-rcnn" => Ok(SegmenterKind::MaskRcnn),
            other => Err(Seg2dError::BadInput {
                op: "segmenter",
                msg: format!("no segmenter `{other}`; available: masks, depth, mask-rcnn"),
            }),
        }
    }
}

/// A segmenter plugin with what it needs, ready to [`build`](SegmenterConfig::build).
#[derive(Debug, Clone, PartialEq)]
pub enum SegmenterConfig {
    /// Instance ids from a PNG.
    Masks {
        /// The id image file; `None` until a frame supplies it (a cell's `masks` segmenter
        /// reads each frame's own `instances.png`).
        ids: Option<std::path::PathBuf>,
        /// The category id given to every instance.
        class: u32,
    },
    /// Depth-based, with its parameters.
    Depth(DepthParams),
    /// A network.
    MaskRcnn {
        /// The weights file (`binpick train` writes it; it names its architecture).
        weights: std::path::PathBuf,
    },
}

impl SegmenterConfig {
    /// Which plugin this is.
    pub fn kind(&self) -> SegmenterKind {
        match self {
            SegmenterConfig::Masks { .. } => SegmenterKind::Masks,
            SegmenterConfig::Depth(_) => SegmenterKind::Depth,
            SegmenterConfig::MaskRcnn { .. } => SegmenterKind::MaskRcnn,
        }
    }

    /// Builds the plugin: reads the id image or loads the network.
    pub fn build(&self) -> Result<Box<dyn Segmenter>> {
        match self {
            SegmenterConfig::Masks { ids: None, .. } => Err(Seg2dError::BadInput {
                op: "segmenter",
                msg: "the `masks` segmenter needs an id image (a PNG of instance ids, 0 = background)".into(),
            }),
            SegmenterConfig::Masks {
                ids: Some(p),
                class,
            } => Ok(Box::new(IdImage::load(p, *class)?)),
            SegmenterConfig::Depth(params) => Ok(Box::new(DepthSegmenter { params: *params })),
            SegmenterConfig::MaskRcnn { weights } => mask_rcnn(weights),
        }
    }
}

#[cfg(feature = "torch")]
fn mask_rcnn(weights: &Path) -> Result<Box<dyn Segmenter>> {
    Ok(Box::new(crate::net::NetSegmenter::load(weights)?))
}

#[cfg(not(feature = "torch"))]
fn mask_rcnn(weights: &Path) -> Result<Box<dyn Segmenter>> {
    Err(Seg2dError::BadInput {
        op: "segmenter",
        msg: format!(
            "{}: the `mask-rcnn` segmenter needs binpick built with `--features torch` (libtorch: `bash scripts/setup-libtorch.sh`)",
            weights.display()
        ),
    })
}

#[cfg(test)]
mod tests {
    //! The strip-parallel region growing against the image-wide, sequential version it
    //! replaced (kept here as the reference): the same instances, in the same order, on any
    //! number of threads.
    use super::*;
    use binpick_image::mask::pixels_bbox;
    use proptest::prelude::*;

    // ---- the reference: normals for every pixel, every edge, one union-find in order ----
    /// Each pixel's unit normal by central differences (one-sided at the edges), `None` where the
    /// stencil leaves the surface.
    fn ref_pixel_normals(
        pts: &[[f32; 3]],
        w: usize,
        h: usize,
        step: usize,
    ) -> Vec<Option<[f32; 3]>> {
        // Normals by central differences (one-sided at the edges), unit length or NaN.
        let at = |x: usize, y: usize| pts[y * w + x];
        // The stencil reaches `normal_step` pixels (range noise swamps 1-pixel differences at
        // high resolution), falling back to 1 pixel where the wider one leaves the surface.
        let st = step.max(1);
        let normal = |x: usize, y: usize| -> Option<[f32; 3]> {
            for s in [st, 1] {
                let (l, r) = (at(x.saturating_sub(s), y), at((x + s).min(w - 1), y));
                let (u, d) = (at(x, y.saturating_sub(s)), at(x, (y + s).min(h - 1)));
                if !(finite(&l) && finite(&r) && finite(&u) && finite(&d)) {
                    continue;
                }
                let n = cross(sub(r, l), sub(d, u));
                let len = dot(n, n).sqrt();
                if len > 0.0 {
                    return Some([n[0] / len, n[1] / len, n[2] / len]);
                }
            }
            None
        };
        // Row by row in parallel (no division per pixel).
        let mut out = vec![None; w * h];
        out.par_chunks_mut(w.max(1))
            .enumerate()
            .for_each(|(y, row)| {
                row.iter_mut()
                    .enumerate()
                    .for_each(|(x, n)| *n = normal(x, y))
            });
        out
    }

    /// Regions of 4-connected kept pixels (union-find), neighbours joining across small relative
    /// depth steps and similar normals (or convex edges with `join_convex`); each region's pixels
    /// in row-major order, regions by their first pixel.
    fn ref_grow_regions(
        pts: &[[f32; 3]],
        keep: &[bool],
        normals: &[Option<[f32; 3]>],
        w: usize,
        h: usize,
        p: &DepthParams,
    ) -> Vec<Vec<usize>> {
        let cos_max = p.max_normal_deg.to_radians().cos();
        let joins = |a: usize, b: usize| -> bool {
            if !(keep[a] && keep[b]) {
                return false;
            }
            let (za, zb) = (pts[a][2], pts[b][2]);
            if (za - zb).abs() > p.max_jump * za.abs().max(zb.abs()) {
                return false;
            }
            match (normals[a], normals[b]) {
                (Some(na), Some(nb)) => {
                    if dot(na, nb) >= cos_max {
                        return true;
                    }
                    // The normals point away from the camera; the edge is convex when the
                    // outward normals (their negatives) diverge along the step from a to b.
                    p.join_convex && dot(sub(pts[b], pts[a]), sub(na, nb)) > 0.0
                }
                _ => true,
            }
        };
        // Which pixels join their right and lower neighbours (in parallel), then union-find over
        // those 4-neighbour edges in order.
        let mut edges = vec![(false, false); w * h];
        edges
            .par_chunks_mut(w.max(1))
            .enumerate()
            .for_each(|(y, row)| {
                for (x, e) in row.iter_mut().enumerate() {
                    let i = y * w + x;
                    *e = (x + 1 < w && joins(i, i + 1), y + 1 < h && joins(i, i + w));
                }
            });
        let mut parent: Vec<usize> = (0..w * h).collect();
        fn find(parent: &mut [usize], mut i: usize) -> usize {
            while parent[i] != i {
                parent[i] = parent[parent[i]];
                i = parent[i];
            }
            i
        }
        for (i, &(right, down)) in edges.iter().enumerate() {
            for j in [right.then(|| i + 1), down.then(|| i + w)]
                .into_iter()
                .flatten()
            {
                let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                if a != b {
                    parent[a.max(b)] = a.min(b);
                }
            }
        }
        // A root is its region's first pixel (unions keep the smaller index), so numbering regions
        // as their roots are met in row-major order lists them by first pixel.
        let mut region_of = vec![u32::MAX; w * h];
        let mut regions: Vec<Vec<usize>> = Vec::new();
        for (i, _) in keep.iter().enumerate().filter(|(_, k)| **k) {
            let r = find(&mut parent, i);
            if region_of[r] == u32::MAX {
                region_of[r] = regions.len() as u32;
                regions.push(Vec::new());
            }
            regions[region_of[r] as usize].push(i);
        }
        regions
    }

    /// The regions large enough to keep, as instances sorted nearest first (by mean depth; ties by
    /// box position).
    fn ref_nearest_first(
        regions: Vec<Vec<usize>>,
        pts: &[[f32; 3]],
        w: usize,
        h: usize,
        p: &DepthParams,
    ) -> Vec<Instance> {
        let mut out: Vec<(f32, Instance)> = regions
            .into_iter()
            .filter(|px| {
                px.len() >= p.min_pixels.max(1)
                    && px.len() as f32 >= p.min_fraction * (w * h) as f32
            })
            .map(|px| {
                let z = px.iter().map(|&i| pts[i][2]).sum::<f32>() / px.len() as f32;
                let mut mask = Mask::empty(w, h);
                for &i in &px {
                    mask.bits[i] = true;
                }
                (
                    z,
                    Instance {
                        bbox: pixels_bbox(px.iter().copied(), w),
                        mask,
                        score: 1.0,
                        class: 1,
                    },
                )
            })
            .collect();
        // Nearest first (the pick candidates), ties by box position.
        out.sort_by(|a, b| {
            a.0.total_cmp(&b.0)
                .then(a.1.bbox[1].total_cmp(&b.1.bbox[1]))
                .then(a.1.bbox[0].total_cmp(&b.1.bbox[0]))
        });
        out.into_iter().map(|(_, i)| i).collect()
    }

    fn reference(
        pts: &[[f32; 3]],
        keep: &[bool],
        w: usize,
        h: usize,
        p: &DepthParams,
    ) -> Vec<Instance> {
        let normals = ref_pixel_normals(pts, w, h, p.normal_step);
        ref_nearest_first(ref_grow_regions(pts, keep, &normals, w, h, p), pts, w, h, p)
    }

    fn fast(pts: &[[f32; 3]], keep: &[bool], w: usize, h: usize, p: &DepthParams) -> Vec<Instance> {
        nearest_first(&region_roots(pts, keep, w, h, p), keep, pts, w, h, p)
    }

    /// A seeded pile: a tilted floor, raised boxes and tilted slabs that touch and overlap,
    /// range noise and holes (NaN).
    fn pile(w: usize, h: usize, seed: u64) -> Vec<[f32; 3]> {
        let mut s = seed;
        let mut next = || {
            s = splitmix64(s);
            (s >> 11) as f32 / (1u64 << 53) as f32
        };
        let boxes: Vec<[f32; 6]> = (0..1 + (next() * 8.0) as usize)
            .map(|_| {
                let (x0, y0) = (next() * w as f32, next() * h as f32);
                let (bw, bh) = (2.0 + next() * w as f32 / 2.0, 2.0 + next() * h as f32 / 2.0);
                [
                    x0,
                    y0,
                    x0 + bw,
                    y0 + bh,
                    0.02 + next() * 0.1,
                    (next() - 0.5) * 0.004,
                ]
            })
            .collect();
        let mut pts = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                let (fx, fy) = (x as f32, y as f32);
                let mut z = 0.9 - 0.0005 * fx;
                for b in &boxes {
                    if fx >= b[0] && fx < b[2] && fy >= b[1] && fy < b[3] {
                        z = z.min(0.9 - b[4] + b[5] * (fx - b[0]));
                    }
                }
                z += (next() - 0.5) * 0.0004;
                let k = 0.001 * z;
                pts.push(if next() < 0.03 {
                    [f32::NAN; 3]
                } else {
                    [(fx - w as f32 / 2.0) * k, (fy - h as f32 / 2.0) * k, z]
                });
            }
        }
        pts
    }

    fn same(a: &[Instance], b: &[Instance]) -> std::result::Result<(), String> {
        if a.len() != b.len() {
            return Err(format!(
                "{} instances against the reference's {}",
                a.len(),
                b.len()
            ));
        }
        for (k, (x, y)) in a.iter().zip(b).enumerate() {
            if x.bbox != y.bbox || x.mask.bits != y.mask.bits {
                return Err(format!(
                    "instance {k}: box {:?} against {:?}",
                    x.bbox, y.bbox
                ));
            }
        }
        Ok(())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        #[test]
        fn strips_find_the_reference_regions(
            w in 1usize..90,
            h in 1usize..110,
            seed in any::<u64>(),
            join_convex in any::<bool>(),
            floor in any::<bool>(),
        ) {
            let pts = pile(w, h, seed);
            let p = DepthParams {
                join_convex,
                min_pixels: 4,
                min_fraction: 0.0,
                floor_distance: if floor { 0.004 } else { 0.0 },
                ..DepthParams::default()
            };
            let keep = off_floor(&pts, &p, false);
            let want = reference(&pts, &keep, w, h, &p);
            prop_assert!(same(&fast(&pts, &keep, w, h, &p), &want).is_ok(),
                "{:?}", same(&fast(&pts, &keep, w, h, &p), &want));
        }
    }

    #[test]
    fn the_focal_length_is_read_from_the_cloud() {
        for (f, w, h) in [
            (952.2f32, 640usize, 480usize),
            (2142.4, 1920, 1080),
            (380.9, 320, 240),
        ] {
            let (cx, cy) = (w as f32 / 2.0 - 0.5, h as f32 / 2.0 + 3.0);
            // A tilted plane, so that depth varies along every row.
            let pts: Vec<[f32; 3]> = (0..w * h)
                .map(|i| {
                    let (u, v) = ((i % w) as f32, (i / w) as f32);
                    let z = 0.8 + 0.0002 * u + 0.0001 * v;
                    [(u - cx) * z / f, (v - cy) * z / f, z]
                })
                .collect();
            let got = cloud_focal(&pts, w, h).unwrap_or(0.0);
            assert!((got - f).abs() < 1e-3 * f, "{got} for {f}");
        }
        let holes = vec![[f32::NAN; 3]; 64 * 48];
        assert_eq!(cloud_focal(&holes, 64, 48), None);
        assert_eq!(
            cloud_focal(&[[0.0, 0.0, 1.0]; 4], 4, 1),
            None,
            "too few steps"
        );
    }

    #[test]
    fn one_thread_finds_what_many_do() -> std::result::Result<(), String> {
        let (w, h) = (160, 150); // five strips, the last one short
        let pts = pile(w, h, 7);
        let p = DepthParams {
            min_pixels: 4,
            ..DepthParams::default()
        };
        let keep = off_floor(&pts, &p, false);
        let many = fast(&pts, &keep, w, h, &p);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .map_err(|e| e.to_string())?;
        let one = pool.install(|| fast(&pts, &keep, w, h, &p));
        same(&one, &many)?;
        same(&many, &reference(&pts, &keep, w, h, &p))?;
        if many.len() < 3 {
            return Err(format!(
                "the pile should hold several regions, found {}",
                many.len()
            ));
        }
        Ok(())
    }
}
