//! Instance handling from paper 2 (Cordeiro et al. 2022, Algorithm 2): given an instance-id
//! image aligned with an organized cloud, pick the instance closest to the sensor and crop its
//! points.
//!
//! Closeness is the mean `z` of the valid points (finite, `z > 0`) in a `(2r+1)²` pixel window
//! centred on each instance's bounding-box centre (`r = 8` in the paper). Rules, each tested:
//! - the box centre is `((min + max) / 2)` in integer pixels, per axis, of the inclusive box;
//! - the window is clipped to the image;
//! - an instance whose window holds no valid point has no depth and is never chosen;
//! - the smallest mean `z` wins; equal means go to the smaller instance id;
//! - no instance with a depth gives `None` ("nothing to pick"), not an error.

use serde::{Deserialize, Serialize};

use rayon::prelude::*;

use crate::cloud::{OrganizedCloud, PointCloud, is_finite};
use crate::error::{CloudError, Result};

/// A per-pixel instance-id image: 0 is background, `1..` are instances. Row-major.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InstanceImage {
    width: usize,
    height: usize,
    ids: Vec<u32>,
}

impl InstanceImage {
    /// Wraps row-major ids; `ids.len()` must be `width * height`.
    pub fn new(width: usize, height: usize, ids: Vec<u32>) -> Result<Self> {
        if width.checked_mul(height) != Some(ids.len()) {
            return Err(CloudError::SizeMismatch {
                what: "instance image (width*height)",
                expected: ids.len(),
                got: width.saturating_mul(height),
            });
        }
        Ok(InstanceImage { width, height, ids })
    }

    /// Builds an id image from binary masks (row-major, `width * height` each): mask `i` gets id
    /// `i + 1`. Where masks overlap, the earlier mask wins (pass them best-scored first).
    pub fn from_masks(width: usize, height: usize, masks: &[&[bool]]) -> Result<Self> {
        let n = width.checked_mul(height).ok_or_else(|| {
            CloudError::param("width*height", format!("{width}x{height}"), "overflows")
        })?;
        for m in masks {
            if m.len() != n {
                return Err(CloudError::SizeMismatch {
                    what: "mask",
                    expected: n,
                    got: m.len(),
                });
            }
        }
        if u32::try_from(masks.len()).is_err() {
            return Err(CloudError::param("masks", masks.len(), "too many masks"));
        }
        // Pixel blocks in parallel, each through the masks in order (the first mask wins), the
        // update branch-free.
        const BLOCK: usize = 16384;
        let mut ids = vec![0u32; n];
        ids.par_chunks_mut(BLOCK).enumerate().for_each(|(b, out)| {
            let span = b * BLOCK..b * BLOCK + out.len();
            for (mi, m) in masks.iter().enumerate() {
                let id = mi as u32 + 1;
                for (d, &on) in out.iter_mut().zip(&m[span.clone()]) {
                    *d = if on && *d == 0 { id } else { *d };
                }
            }
        });
        Ok(InstanceImage { width, height, ids })
    }

    /// Columns.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Rows.
    pub fn height(&self) -> usize {
        self.height
    }
    /// Row-major ids.
    pub fn ids(&self) -> &[u32] {
        &self.ids
    }

    /// Bounding boxes of every instance present, ascending by id.
    pub fn boxes(&self) -> Vec<InstanceBox> {
        let mut map = PerId::new(&self.ids);
        for (r, row) in self.ids.chunks(self.width.max(1)).enumerate() {
            for (c, &id) in row.iter().enumerate() {
                if id == 0 {
                    continue;
                }
                let b = map.entry(id).get_or_insert(InstanceBox {
                    id,
                    min_col: c,
                    min_row: r,
                    max_col: c,
                    max_row: r,
                    pixels: 0,
                });
                b.min_col = b.min_col.min(c);
                b.max_col = b.max_col.max(c);
                b.min_row = b.min_row.min(r);
                b.max_row = b.max_row.max(r);
                b.pixels += 1;
            }
        }
        map.into_values()
    }
}

/// A value per instance id, in id order: a table indexed by id when the ids are few and small
/// (as the segmenters number them), else a tree (an id image may hold any 32-bit ids).
enum PerId<T> {
    Dense(Vec<Option<T>>),
    Sparse(std::collections::BTreeMap<u32, Option<T>>),
}

impl<T> PerId<T> {
    /// Ids up to this are kept in a table.
    const DENSE_MAX: u32 = 1 << 16;

    fn new(ids: &[u32]) -> PerId<T> {
        let max = ids.iter().copied().max().unwrap_or(0);
        if max <= Self::DENSE_MAX {
            PerId::Dense(
                std::iter::repeat_with(|| None)
                    .take(max as usize + 1)
                    .collect(),
            )
        } else {
            PerId::Sparse(Default::default())
        }
    }

    fn entry(&mut self, id: u32) -> &mut Option<T> {
        match self {
            PerId::Dense(v) => &mut v[id as usize],
            PerId::Sparse(m) => m.entry(id).or_insert(None),
        }
    }

    /// The ids set with their values, ascending by id.
    fn into_pairs(self) -> Vec<(u32, T)> {
        match self {
            PerId::Dense(v) => (0u32..)
                .zip(v)
                .filter_map(|(id, x)| x.map(|x| (id, x)))
                .collect(),
            PerId::Sparse(m) => m
                .into_iter()
                .filter_map(|(id, x)| x.map(|x| (id, x)))
                .collect(),
        }
    }

    /// The values set, ascending by id.
    fn into_values(self) -> Vec<T> {
        match self {
            PerId::Dense(v) => v.into_iter().flatten().collect(),
            PerId::Sparse(m) => m.into_values().flatten().collect(),
        }
    }
}

/// An instance's inclusive pixel bounding box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct InstanceBox {
    /// Instance id.
    pub id: u32,
    /// Leftmost column.
    pub min_col: usize,
    /// Top row.
    pub min_row: usize,
    /// Rightmost column (inclusive).
    pub max_col: usize,
    /// Bottom row (inclusive).
    pub max_row: usize,
    /// Pixels of the instance.
    pub pixels: usize,
}

impl InstanceBox {
    /// The box centre `(col, row)`, rounded down.
    pub fn centre(&self) -> (usize, usize) {
        (
            (self.min_col + self.max_col) / 2,
            (self.min_row + self.max_row) / 2,
        )
    }
}

/// Parameters of the closest-instance choice.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ClosestInstance {
    /// Window half-size `r`: the window is `(2r+1)²` pixels. The paper uses 8.
    pub window_radius: usize,
    /// Count only window pixels that belong to the instance itself. The paper counts every
    /// pixel of the window (`false`), which can measure the background when the box centre
    /// falls off a concave object.
    pub same_instance_only: bool,
}

impl Default for ClosestInstance {
    fn default() -> Self {
        ClosestInstance {
            window_radius: 8,
            same_instance_only: false,
        }
    }
}

/// An instance's depth as Algorithm 2 measures it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct InstanceDepth {
    /// Instance id.
    pub id: u32,
    /// Box centre `(col, row)`.
    pub centre: (usize, usize),
    /// Mean `z` of the valid window points, metres; `None` when the window had none.
    pub mean_z: Option<f32>,
    /// Valid points in the window.
    pub valid: usize,
}

fn check_shapes(cloud: &OrganizedCloud, ids: &InstanceImage) -> Result<()> {
    if cloud.width() != ids.width || cloud.height() != ids.height {
        return Err(CloudError::param(
            "instance image",
            format!("{}x{}", ids.width, ids.height),
            format!(
                "must match the organized cloud's {}x{}",
                cloud.width(),
                cloud.height()
            ),
        ));
    }
    Ok(())
}

/// The window depth of every instance, ascending by id.
pub fn instance_depths(
    cloud: &OrganizedCloud,
    ids: &InstanceImage,
    params: &ClosestInstance,
) -> Result<Vec<InstanceDepth>> {
    check_shapes(cloud, ids)?;
    let (w, h) = (ids.width, ids.height);
    let r = params.window_radius;
    Ok(ids
        .boxes()
        .iter()
        .map(|b| {
            let (cc, cr) = b.centre();
            let (mut sum, mut n) = (0.0f64, 0usize);
            for row in cr.saturating_sub(r)..(cr + r + 1).min(h) {
                for col in cc.saturating_sub(r)..(cc + r + 1).min(w) {
                    let i = row * w + col;
                    if params.same_instance_only && ids.ids[i] != b.id {
                        continue;
                    }
                    let p = cloud.cloud().points[i];
                    if is_finite(&p) && p.z > 0.0 {
                        sum += p.z as f64;
                        n += 1;
                    }
                }
            }
            InstanceDepth {
                id: b.id,
                centre: (cc, cr),
                mean_z: (n > 0).then(|| (sum / n as f64) as f32),
                valid: n,
            }
        })
        .collect())
}

/// How an instance's distance from the sensor is measured, for ranking.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum DepthRule {
    /// Paper 2: the mean `z` of a window at the box centre ([`instance_depths`]).
    Window(ClosestInstance),
    /// The mean `z` of all the instance's own valid pixels (finite, `z > 0`): unlike a centre
    /// window, it measures a fragment or a hollow part (a ring, a cup seen from above) by the
    /// object itself. The reported `centre` is still the box centre.
    Mean,
    /// The 10th percentile of the instance's own valid depths: its nearest surface, robust
    /// to a few stray readings. A part leaning on others ranks by its top, where the mean puts
    /// it behind flat neighbours it stands above. Reported as `mean_z`, with the box centre.
    Near,
}

/// Every instance's depth by `rule`, in id order.
pub fn instance_depths_by(
    cloud: &OrganizedCloud,
    ids: &InstanceImage,
    rule: &DepthRule,
) -> Result<Vec<InstanceDepth>> {
    let mean_of_pixels = match rule {
        DepthRule::Window(params) => return instance_depths(cloud, ids, params),
        DepthRule::Near => {
            check_shapes(cloud, ids)?;
            let mut zs: PerId<Vec<f32>> = PerId::new(&ids.ids);
            for (&id, p) in ids.ids.iter().zip(&cloud.cloud().points) {
                if id > 0 && is_finite(p) && p.z > 0.0 {
                    zs.entry(id).get_or_insert_with(Vec::new).push(p.z);
                }
            }
            zs.into_pairs()
                .into_iter()
                .map(|(id, mut z)| {
                    // Stored as (sum, count) like the mean's: the count stays `valid`.
                    let (k, n) = (z.len() / 10, z.len());
                    let (_, near, _) = z.select_nth_unstable_by(k, f32::total_cmp);
                    (id, (f64::from(*near) * n as f64, n))
                })
                .collect()
        }
        DepthRule::Mean => {
            check_shapes(cloud, ids)?;
            let mut acc: PerId<(f64, usize)> = PerId::new(&ids.ids);
            for (&id, p) in ids.ids.iter().zip(&cloud.cloud().points) {
                if id > 0 && is_finite(p) && p.z > 0.0 {
                    let e = acc.entry(id).get_or_insert((0.0, 0));
                    e.0 += p.z as f64;
                    e.1 += 1;
                }
            }
            acc.into_pairs()
                .into_iter()
                .collect::<std::collections::BTreeMap<u32, (f64, usize)>>()
        }
    };
    Ok(ids
        .boxes()
        .iter()
        .map(|b| {
            let (sum, n) = mean_of_pixels.get(&b.id).copied().unwrap_or((0.0, 0));
            InstanceDepth {
                id: b.id,
                centre: b.centre(),
                mean_z: (n > 0).then(|| (sum / n as f64) as f32),
                valid: n,
            }
        })
        .collect())
}

/// The instance closest to the sensor (see the module doc for the rules), or `None`.
pub fn closest_instance(
    cloud: &OrganizedCloud,
    ids: &InstanceImage,
    params: &ClosestInstance,
) -> Result<Option<InstanceDepth>> {
    Ok(rank_by_depth(instance_depths(cloud, ids, params)?)
        .into_iter()
        .next())
}

/// Instances with a depth, closest first (ties by id): the order in which a picker tries them.
pub fn rank_by_depth(mut d: Vec<InstanceDepth>) -> Vec<InstanceDepth> {
    d.retain(|x| x.mean_z.is_some());
    d.sort_by(|a, b| {
        a.mean_z
            .unwrap_or(f32::INFINITY)
            .total_cmp(&b.mean_z.unwrap_or(f32::INFINITY))
            .then(a.id.cmp(&b.id))
    });
    d
}

/// The valid (finite) points of instance `id`, in row-major pixel order, with their pixel
/// indices. An id absent from the image gives an empty cloud.
pub fn crop_instance(
    cloud: &OrganizedCloud,
    ids: &InstanceImage,
    id: u32,
) -> Result<(PointCloud, Vec<usize>)> {
    check_shapes(cloud, ids)?;
    let pix: Vec<usize> = ids
        .ids
        .iter()
        .enumerate()
        .filter(|&(i, &v)| v == id && is_finite(&cloud.cloud().points[i]))
        .map(|(i, _)| i)
        .collect();
    Ok((cloud.cloud().select(&pix), pix))
}
