//! Point-pair features with voting (Drost et al. 2010), with the refinements of Hinterstoisser
//! et al. 2016 and Vidal et al. 2018 that matter on flat industrial parts.
//!
//! A pair of oriented points `(m1, n1), (m2, n2)` has the feature
//! `F = (‖d‖, ∠(n1, d), ∠(n2, d), ∠(n1, n2))`, `d = m2 - m1`, quantised by a distance step and
//! an angle step. The model's table ([`PpfModel`]) holds every pair of its points sampled at the
//! step, keyed by the quantised feature, with the pair's angle `α_m`: the rotation about the x
//! axis that brings `m2` into the half plane `y > 0, z = 0` once `m1` is moved to the origin
//! and `n1` onto x. A scene pair with the same feature votes, in the accumulator of model point
//! `m1`, for the rotation `α = α_m - α_s`; the peak of each scene reference point's accumulator
//! is a pose, `T_s⁻¹ · R_x(α) · T_m`.
//!
//! Refinements:
//! - **Spread in the hash** (Vidal): a scene feature also looks up, in every dimension, the
//!   neighbouring bin on the side its value is closer to (16 keys), so noise near a bin edge
//!   does not lose the match.
//! - **One vote per feature and angle** (Hinterstoisser): a scene reference point votes at most
//!   once for each (quantised feature, quantised `α_s`), so a flat region's many equal pairs do
//!   not outvote the few pairs that tell the part apart.
//! - **Pose clustering** (Drost): the poses of all reference points are grouped (translation
//!   within a tenth of the diameter, rotation within two angle steps, both up to the model's
//!   symmetries, so equivalent hypotheses merge instead of competing) and ranked by the sum of
//!   their votes.
//! - **Sampling at the model's step**: the scene is voxelised at the model's distance step, so
//!   a scene costs what its object's visible area costs, whatever the camera's resolution.
//!
//! The voting is parallel over reference points; each one's result is kept in order, so the
//! hypotheses are identical on any number of threads.

use binpick_cloud::{Point, PointCloud};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{PoseError, Result};
use crate::model::voxel_with_normals;

const TAU: f32 = std::f32::consts::TAU;
/// The most sampled points a model's table holds (its pairs grow as the square).
const MAX_MODEL_POINTS: usize = 8000;
const PI: f32 = std::f32::consts::PI;

/// How a [`PpfModel`] is built: the quantisation its table is keyed by.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PpfParams {
    /// The sampling and distance step, as a fraction of the model's diameter (Drost: 0.05).
    pub distance_step: f32,
    /// Angle bins over a full turn (Drost: 30, 12 degrees).
    pub angle_bins: u32,
    /// Of the pairs that lie in one plane (both normals within an angle step of each other and
    /// of perpendicular to the pair), keep one in this many (1 keeps all). Such pairs say only
    /// "a flat face", fill a few rows of the table and cost most of the voting time on flat
    /// parts (Vidal et al. thin them too).
    pub flat_keep: u32,
}

impl Default for PpfParams {
    fn default() -> Self {
        PpfParams {
            distance_step: 0.05,
            angle_bins: 30,
            flat_keep: 4,
        }
    }
}

impl PpfParams {
    fn check(&self) -> Result<()> {
        if !(self.distance_step.is_finite() && (0.005..=0.5).contains(&self.distance_step)) {
            return Err(PoseError::InvalidParameter {
                name: "distance_step",
                value: self.distance_step.to_string(),
                reason: "a fraction of the model's diameter in [0.005, 0.5] (Drost uses 0.05)"
                    .into(),
            });
        }
        if self.flat_keep == 0 {
            return Err(PoseError::InvalidParameter {
                name: "flat_keep",
                value: "0".into(),
                reason: "keep one in at least 1 flat pairs (1 keeps all)".into(),
            });
        }
        if !(8..=32).contains(&self.angle_bins) {
            return Err(PoseError::InvalidParameter {
                name: "angle_bins",
                value: self.angle_bins.to_string(),
                reason: "angle bins over a full turn, 8..=32 (Drost uses 30)".into(),
            });
        }
        Ok(())
    }
}

/// How a scene is matched against a [`PpfModel`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PpfMatch {
    /// Every `reference_stride`-th scene point (after sampling) is a reference point.
    pub reference_stride: usize,
    /// Look up the neighbouring bins too (spread in the hash).
    pub spread: bool,
    /// Most hypotheses returned (clusters, best first).
    pub max_hypotheses: usize,
    /// Peaks kept per reference point: those with at least this fraction of its best peak's
    /// votes (at most 3).
    pub peak_ratio: f32,
}

impl Default for PpfMatch {
    fn default() -> Self {
        PpfMatch {
            reference_stride: 2,
            spread: true,
            max_hypotheses: 8,
            peak_ratio: 0.9,
        }
    }
}

/// A pose hypothesis: a cluster of voted poses.
#[derive(Debug, Clone, PartialEq)]
pub struct Hypothesis {
    /// Model to scene (the cluster's best member).
    pub pose: Isometry3<f64>,
    /// The votes of all its members.
    pub votes: u32,
    /// How many reference points' peaks it merged.
    pub members: usize,
}

/// The model side of PPF matching, built once: the sampled oriented points and the table of
/// every pair's quantised feature (compressed rows: `offsets[key]..offsets[key + 1]` index
/// `refs` and `alphas`).
#[derive(Debug, Clone, PartialEq)]
pub struct PpfModel {
    /// How it was built.
    pub params: PpfParams,
    /// The model's diameter (bounding-box diagonal of its points), metres.
    pub diameter: f32,
    /// The distance step, metres (`params.distance_step * diameter`).
    pub step: f32,
    /// The sampled points (model frame).
    pub points: Vec<Point>,
    /// Their outward normals.
    pub normals: Vec<Vector3<f32>>,
    /// Row starts of the table, one per key, and its end.
    pub offsets: Vec<u32>,
    /// For each pair, its first point.
    pub refs: Vec<u32>,
    /// For each pair, `α_m` in `[0, 2π)`, quantised to 16 bits.
    pub alphas: Vec<u16>,
    /// For each pair, where its first point's accumulator starts (`refs[i] * angle_bins`),
    /// derived from `refs` when the table is built or read back.
    pub(crate) slots: Vec<u32>,
    /// Each point's motion to its local frame (`to_local`), derived with `slots`.
    pub(crate) locals: Vec<Isometry3<f32>>,
}

/// The quantisation shared by the model and the scene.
#[derive(Debug, Clone, Copy)]
struct Quant {
    step: f32,
    dist_bins: u32,
    angle_step: f32,
    /// Bins for an angle in `[0, π]`.
    half_bins: u32,
}

impl Quant {
    fn new(params: &PpfParams, step: f32, diameter: f32) -> Quant {
        let angle_step = TAU / params.angle_bins as f32;
        Quant {
            step,
            dist_bins: (diameter / step).ceil() as u32 + 2,
            angle_step,
            half_bins: (PI / angle_step).ceil() as u32 + 1,
        }
    }

    fn keys(&self) -> usize {
        self.dist_bins as usize * (self.half_bins as usize).pow(3)
    }

    /// The continuous bin coordinates of a feature (distance, three angles).
    fn coords(&self, f: &[f32; 4]) -> [f32; 4] {
        [
            f[0] / self.step,
            f[1] / self.angle_step,
            f[2] / self.angle_step,
            f[3] / self.angle_step,
        ]
    }

    fn key_of(&self, b: [u32; 4]) -> Option<usize> {
        if b[0] >= self.dist_bins || b[1..].iter().any(|&a| a >= self.half_bins) {
            return None;
        }
        let h = self.half_bins as usize;
        Some(((b[0] as usize * h + b[1] as usize) * h + b[2] as usize) * h + b[3] as usize)
    }

    /// The key of a feature.
    fn key(&self, f: &[f32; 4]) -> Option<usize> {
        let c = self.coords(f);
        self.key_of(c.map(|x| x.max(0.0) as u32))
    }

    /// The key and, with `spread`, the neighbouring bins on the nearer side of each dimension.
    fn spread_keys(&self, f: &[f32; 4], spread: bool, out: &mut Vec<usize>) {
        out.clear();
        let c = self.coords(f);
        let base = c.map(|x| x.max(0.0) as u32);
        if !spread {
            out.extend(self.key_of(base));
            return;
        }
        let side: [i64; 4] = std::array::from_fn(|i| if c[i].fract() < 0.5 { -1 } else { 1 });
        for mask in 0..16u32 {
            let mut b = [0u32; 4];
            let mut ok = true;
            for i in 0..4 {
                let v = base[i] as i64 + if mask & (1 << i) != 0 { side[i] } else { 0 };
                if v < 0 {
                    ok = false;
                }
                b[i] = v.max(0) as u32;
            }
            if ok {
                out.extend(self.key_of(b));
            }
        }
    }
}

/// A scene sampled at the model's step, as every reference point votes in it.
struct Scene<'a> {
    points: &'a [Point],
    normals: &'a [Vector3<f32>],
    quant: Quant,
    params: &'a PpfMatch,
}

/// One thread's voting buffers, kept between reference points and calls (a fresh 360 kB
/// `seen` per rayon job cost page faults on every one).
#[derive(Default)]
struct Scratch {
    /// The accumulator: model point x angle bin.
    acc: Vec<u16>,
    /// A feature's keys (spread).
    keys: Vec<usize>,
    /// Per key, the α_s bins already voted for (one bit each).
    seen: Vec<u32>,
    /// The keys whose `seen` is not zero.
    touched: Vec<usize>,
    /// A row's accumulator slots ([`vote_row`]).
    slots: Vec<u32>,
}

impl Scratch {
    /// Zeroes the accumulator (`acc_len` slots) and `seen` (`keys` keys).
    fn reset(&mut self, acc_len: usize, keys: usize) {
        self.acc.clear();
        self.acc.resize(acc_len, 0);
        // `seen` is all zero once its touched keys are; then it may change length.
        for &k in &self.touched {
            self.seen[k] = 0;
        }
        self.touched.clear();
        self.seen.resize(keys, 0);
    }
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

/// The feature of the pair `(p1, n1), (p2, n2)`; `None` for coincident points.
fn feature(p1: &Point, n1: &Vector3<f32>, p2: &Point, n2: &Vector3<f32>) -> Option<[f32; 4]> {
    let d = p2 - p1;
    let len = d.norm();
    if len <= 1e-9 {
        return None;
    }
    let du = d / len;
    let ang = |a: &Vector3<f32>, b: &Vector3<f32>| a.dot(b).clamp(-1.0, 1.0).acos();
    Some([len, ang(n1, &du), ang(n2, &du), ang(n1, n2)])
}

/// The motion taking `p` to the origin and `n` onto the x axis.
fn to_local(p: &Point, n: &Vector3<f32>) -> Isometry3<f32> {
    let r = UnitQuaternion::rotation_between(n, &Vector3::x()).unwrap_or_else(|| {
        // n is -x: half a turn about y.
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), PI)
    });
    Isometry3::from_parts(Translation3::from(-(r * p.coords)), r)
}

/// The angle about x that brings `q` (local frame of the pair's first point) into the half
/// plane `y > 0, z = 0`, in `[0, 2π)`.
fn alpha(q: &Point) -> f32 {
    let a = (-q.z).atan2(q.y);
    if a < 0.0 { a + TAU } else { a }
}

fn finite_normals(c: &PointCloud) -> Result<&[Vector3<f32>]> {
    match &c.normals {
        Some(n) if n.len() == c.len() => Ok(n),
        _ => Err(PoseError::BadInput {
            op: "ppf",
            msg: "the cloud needs normals".into(),
        }),
    }
}

impl PpfModel {
    /// Builds the table from a model cloud with outward normals (a sampled mesh), sampled at
    /// `params.distance_step` of its diameter.
    pub fn build(cloud: &PointCloud, params: &PpfParams) -> Result<PpfModel> {
        params.check()?;
        let (cloud, _) = cloud.without_non_finite();
        let diameter = diameter_of(&cloud.points);
        if cloud.len() < 3 || diameter.is_nan() || diameter <= 0.0 {
            return Err(PoseError::BadInput {
                op: "ppf model",
                msg: format!(
                    "needs at least 3 distinct finite points, got {} spanning {diameter} m",
                    cloud.len()
                ),
            });
        }
        let step = params.distance_step * diameter;
        let sampled = voxel_with_normals(&cloud, step)?;
        let normals = finite_normals(&sampled)?.to_vec();
        let points = sampled.points;
        let n = points.len();
        if !(3..=MAX_MODEL_POINTS).contains(&n) {
            return Err(PoseError::BadInput {
                op: "ppf model",
                msg: format!(
                    "{n} points at a step of {step} m: a model needs 3 to 8000 (choose a \
                     distance_step that gives a few hundred)"
                ),
            });
        }
        let q = Quant::new(params, step, diameter);
        let locals: Vec<Isometry3<f32>> = points
            .iter()
            .zip(&normals)
            .map(|(p, n)| to_local(p, n))
            .collect();
        // Every ordered pair: (key, ref, alpha), rows in reference order.
        let rows: Vec<Vec<(u32, u32, u16)>> = (0..n)
            .into_par_iter()
            .map(|i| {
                let mut row = Vec::with_capacity(n);
                for j in 0..n {
                    if i == j {
                        continue;
                    }
                    let Some(f) = feature(&points[i], &normals[i], &points[j], &normals[j]) else {
                        continue;
                    };
                    let flat = (f[1] - PI / 2.0).abs() < q.angle_step
                        && (f[2] - PI / 2.0).abs() < q.angle_step
                        && f[3] < q.angle_step;
                    if flat && (i * 7919 + j) % params.flat_keep as usize != 0 {
                        continue;
                    }
                    let Some(key) = q.key(&f) else { continue };
                    let a = alpha(&(locals[i] * points[j]));
                    row.push((key as u32, i as u32, quantise_alpha(a)));
                }
                row
            })
            .collect();
        let mut all: Vec<(u32, u32, u16)> = rows.into_iter().flatten().collect();
        all.sort_unstable();
        let mut offsets = vec![0u32; q.keys() + 1];
        for &(k, _, _) in &all {
            offsets[k as usize + 1] += 1;
        }
        for k in 0..q.keys() {
            offsets[k + 1] += offsets[k];
        }
        Ok(PpfModel {
            params: *params,
            diameter,
            step,
            points,
            normals,
            offsets,
            refs: all.iter().map(|e| e.1).collect(),
            alphas: all.iter().map(|e| e.2).collect(),
            slots: Vec::new(),
            locals: Vec::new(),
        }
        .with_slots())
    }

    /// A table read back (from a `.bpm` file, `slots` left empty): checked for consistency
    /// ([`PpfModel::validate`]), then what the votes need derived from it.
    pub(crate) fn validated(self) -> std::result::Result<PpfModel, String> {
        self.validate()?;
        Ok(self.with_slots())
    }

    fn with_slots(mut self) -> PpfModel {
        // At most MAX_MODEL_POINTS (8000, checked) times at most 32 bins: no overflow.
        let bins = self.params.angle_bins;
        self.slots = self.refs.iter().map(|&r| r * bins).collect();
        self.locals = self
            .points
            .iter()
            .zip(&self.normals)
            .map(|(p, n)| to_local(p, n))
            .collect();
        self
    }

    fn quant(&self) -> Quant {
        Quant::new(&self.params, self.step, self.diameter)
    }

    /// Checks the table's internal consistency (for a table read from a file).
    pub fn validate(&self) -> std::result::Result<(), String> {
        // The step is the diameter's `distance_step` fraction, as `build` makes it; anything
        // else (a zero, a NaN, a step far below the diameter) would quantise into a table of
        // billions of keys, so it is refused before the quantisation is worked out.
        // The bins are `diameter / step`: checked as the ratio too, since a subnormal diameter
        // makes a zero step that matches its zero product.
        let built_step = self.params.distance_step * self.diameter;
        let bins = self.diameter / self.step;
        if self.params.check().is_err()
            || !(self.diameter.is_finite() && self.diameter > 0.0)
            || !(self.step.is_finite() && (self.step - built_step).abs() <= 1e-3 * built_step)
            || !(bins.is_finite() && bins * self.params.distance_step <= 1.01)
        {
            return Err(format!(
                "the PPF parameters are out of range (diameter {}, step {}, distance_step {})",
                self.diameter, self.step, self.params.distance_step
            ));
        }
        let q = self.quant();
        if self.offsets.len() != q.keys() + 1 {
            return Err(format!(
                "the PPF table has {} rows, its parameters give {}",
                self.offsets.len().saturating_sub(1),
                q.keys()
            ));
        }
        if self.offsets.first() != Some(&0)
            || self.offsets.windows(2).any(|w| w[0] > w[1])
            || self.offsets.last().map(|&l| l as usize) != Some(self.refs.len())
            || self.refs.len() != self.alphas.len()
        {
            return Err("the PPF table's rows are not consistent".into());
        }
        if self.points.len() > MAX_MODEL_POINTS {
            return Err(format!(
                "the PPF table has {} points; a table holds at most {MAX_MODEL_POINTS}",
                self.points.len()
            ));
        }
        if self.points.len() != self.normals.len()
            || self.refs.iter().any(|&r| r as usize >= self.points.len())
        {
            return Err("the PPF table refers to points it does not have".into());
        }
        Ok(())
    }

    /// The peaks (at most 3, votes and model-to-scene pose) of scene reference point `r`'s
    /// accumulator.
    fn vote(&self, scene: &Scene, r: usize, scratch: &mut Scratch) -> Vec<(u32, Isometry3<f64>)> {
        let (sp, sn, q, params) = (scene.points, scene.normals, &scene.quant, scene.params);
        let bins = self.params.angle_bins as usize;
        let d2 = self.diameter * self.diameter;
        scratch.reset(self.points.len() * bins, q.keys());
        let Scratch {
            acc,
            keys,
            seen,
            touched,
            slots,
        } = scratch;
        let ts = to_local(&sp[r], &sn[r]);
        for (i, (pi, ni)) in sp.iter().zip(sn).enumerate() {
            if i == r || (pi - sp[r]).norm_squared() > d2 {
                continue;
            }
            let Some(f) = feature(&sp[r], &sn[r], pi, ni) else {
                continue;
            };
            let a_s = alpha(&(ts * pi));
            q.spread_keys(&f, params.spread, keys);
            let a_bin = ((a_s / TAU) * bins as f32) as usize % bins;
            // α = α_m - α_s in the table's u16 turns: the wrap is the modulo 2π.
            let a_s16 = quantise_alpha(a_s);
            for &k in keys.iter() {
                // One vote per (feature bin, α_s bin) and reference point.
                let bit = 1u32 << a_bin;
                if seen[k] & bit != 0 {
                    continue;
                }
                if seen[k] == 0 {
                    touched.push(k);
                }
                seen[k] |= bit;
                let (lo, hi) = (self.offsets[k] as usize, self.offsets[k + 1] as usize);
                vote_row(
                    acc,
                    &self.slots[lo..hi],
                    &self.alphas[lo..hi],
                    a_s16,
                    self.params.angle_bins as u16,
                    slots,
                );
            }
        }
        // This reference point's peaks.
        let best = acc.iter().copied().max().unwrap_or(0);
        if best == 0 {
            return vec![];
        }
        let floor = ((params.peak_ratio.clamp(0.0, 1.0) * best as f32).ceil() as u16).max(1);
        let mut top: Vec<(u16, usize)> = acc
            .iter()
            .enumerate()
            .filter(|(_, v)| **v >= floor)
            .map(|(i, v)| (*v, i))
            .collect();
        top.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
        top.truncate(3);
        let ts_inv = ts.inverse().cast::<f64>();
        top.into_iter()
            .map(|(v, slot)| {
                let (m, b) = (slot / bins, slot % bins);
                let a = (b as f64 + 0.5) * std::f64::consts::TAU / bins as f64;
                let rx = Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), a),
                );
                (v as u32, ts_inv * rx * self.locals[m].cast::<f64>())
            })
            .collect()
    }

    /// Pose hypotheses of the model in `scene` (points; normals are estimated at the model's
    /// step, facing the origin: the camera), best first. `symmetries` (model frame) merge
    /// equivalent poses.
    pub fn match_scene(
        &self,
        scene: &PointCloud,
        params: &PpfMatch,
        symmetries: &[Isometry3<f64>],
    ) -> Result<Vec<Hypothesis>> {
        if params.reference_stride == 0 || params.max_hypotheses == 0 {
            return Err(PoseError::InvalidParameter {
                name: "reference_stride",
                value: format!(
                    "{} (max_hypotheses {})",
                    params.reference_stride, params.max_hypotheses
                ),
                reason: "both must be at least 1".into(),
            });
        }
        let (scene, _) = scene.without_non_finite();
        let bare = PointCloud::from_points(scene.points);
        if bare.len() < 3 {
            return Err(PoseError::BadInput {
                op: "ppf",
                msg: format!(
                    "the scene has {} finite points; at least 3 are needed",
                    bare.len()
                ),
            });
        }
        let s = voxel_with_normals(&bare, self.step)?;
        let sn = finite_normals(&s)?;
        let sp = &s.points;
        let q = self.quant();
        let scene = Scene {
            points: sp,
            normals: sn,
            quant: q,
            params,
        };
        let refs: Vec<usize> = (0..sp.len()).step_by(params.reference_stride).collect();
        let peaks: Vec<Vec<(u32, Isometry3<f64>)>> = refs
            .par_iter()
            .map(|&r| SCRATCH.with_borrow_mut(|scratch| self.vote(&scene, r, scratch)))
            .collect();
        let mut all: Vec<(u32, Isometry3<f64>)> = peaks.into_iter().flatten().collect();
        // Stable: equal votes keep reference order.
        all.sort_by_key(|a| std::cmp::Reverse(a.0));
        Ok(cluster(
            &all,
            0.1 * self.diameter as f64,
            2.0 * q.angle_step as f64,
            symmetries,
            params.max_hypotheses,
        ))
    }
}

/// Greedy clustering of poses sorted by votes: a pose joins the first cluster whose first
/// member is within `max_t` metres and `max_r` radians of it, up to a symmetry.
fn cluster(
    poses: &[(u32, Isometry3<f64>)],
    max_t: f64,
    max_r: f64,
    symmetries: &[Isometry3<f64>],
    keep: usize,
) -> Vec<Hypothesis> {
    let mut out: Vec<Hypothesis> = Vec::new();
    let close = |a: &Isometry3<f64>, b: &Isometry3<f64>| {
        std::iter::once(*b)
            .chain(symmetries.iter().map(|s| b * s))
            .any(|b| {
                (a.translation.vector - b.translation.vector).norm() <= max_t
                    && a.rotation.angle_to(&b.rotation) <= max_r
            })
    };
    for (v, p) in poses {
        match out.iter_mut().find(|h| close(&h.pose, p)) {
            Some(h) => {
                h.votes += v;
                h.members += 1;
            }
            None => out.push(Hypothesis {
                pose: *p,
                votes: *v,
                members: 1,
            }),
        }
    }
    out.sort_by_key(|h| std::cmp::Reverse(h.votes));
    out.truncate(keep);
    out
}

/// One vote for each pair of a table row: in the accumulator of its first point, at the bin
/// of `α = α_m - α_s` (u16 turns, so the wrap is the modulo 2π). Two passes, so the first (the
/// bins: a u16 subtraction and the high half of a u16 product) vectorises and the second is a
/// bare scatter; `scratch` holds the slots between them. Saturating: a slot never wraps.
fn vote_row(
    acc: &mut [u16],
    first: &[u32],
    alphas: &[u16],
    a_s16: u16,
    bins: u16,
    scratch: &mut Vec<u32>,
) {
    scratch.clear();
    scratch.extend(first.iter().zip(alphas).map(|(&m, &a_m)| {
        // ⌊(α_m - α_s) · bins / 2¹⁶⌋ < bins: the same bin as the product in usize.
        let b = (u32::from(a_m.wrapping_sub(a_s16)) * u32::from(bins)) >> 16;
        m + b
    }));
    for &i in scratch.iter() {
        if let Some(v) = acc.get_mut(i as usize) {
            *v = v.saturating_add(1);
        }
    }
}

fn quantise_alpha(a: f32) -> u16 {
    ((a / TAU) * 65536.0).clamp(0.0, 65535.0) as u16
}

/// Bounding-box diagonal.
fn diameter_of(points: &[Point]) -> f32 {
    let mut lo = Vector3::repeat(f32::INFINITY);
    let mut hi = Vector3::repeat(f32::NEG_INFINITY);
    for p in points {
        lo = lo.inf(&p.coords);
        hi = hi.sup(&p.coords);
    }
    if points.is_empty() {
        0.0
    } else {
        (hi - lo).norm()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    type R<T = ()> = std::result::Result<T, Box<dyn std::error::Error>>;
    use crate::symmetry::pose_error;
    use binpick_cloud::io::TriMesh;
    use binpick_cloud::sample::{MeshSampling, sample_mesh};
    use nalgebra::Point3;

    /// An L-shaped bracket, 8 x 4 x 2.5 cm: two plates, 4 mm thick, as one closed mesh of
    /// boxes (the shared face's interior points do not matter to the test).
    fn bracket() -> R<PointCloud> {
        let mut mesh = TriMesh {
            vertices: vec![],
            faces: vec![],
        };
        for (h, c) in [
            ([0.04, 0.02, 0.002], [0.04, 0.02, 0.002]),
            ([0.002, 0.02, 0.0105], [0.002, 0.02, 0.0145]),
        ] {
            let b = TriMesh::cuboid(h[0], h[1], h[2]);
            let off = mesh.vertices.len() as u32;
            mesh.vertices.extend(
                b.vertices
                    .iter()
                    .map(|p| Point3::new(p.x + c[0], p.y + c[1], p.z + c[2])),
            );
            mesh.faces
                .extend(b.faces.iter().map(|f| f.map(|i| i + off)));
        }
        Ok(sample_mesh(
            &mesh,
            &MeshSampling {
                points: 20_000,
                ..Default::default()
            },
        )?)
    }

    /// What a camera at the origin sees of `model` posed by `pose`: the points whose normals
    /// face it, so a partial view.
    fn view(model: &PointCloud, pose: &Isometry3<f64>) -> R<PointCloud> {
        let p = pose.cast::<f32>();
        let n = model
            .normals
            .as_ref()
            .ok_or("the sampled model has no normals")?;
        let pts = model
            .points
            .iter()
            .zip(n)
            .map(|(x, n)| (p * x, p.rotation * n))
            .filter(|(x, n)| n.dot(&x.coords) < -0.2 * x.coords.norm())
            .map(|(x, _)| x)
            .collect();
        Ok(PointCloud::from_points(pts))
    }

    #[test]
    fn a_partial_view_of_a_flat_bracket_is_found_among_the_first_hypotheses() -> R {
        let model = bracket()?;
        let ppf = PpfModel::build(&model, &PpfParams::default())?;
        assert!(ppf.validate().is_ok());
        assert!(
            (100..3000).contains(&ppf.points.len()),
            "{}",
            ppf.points.len()
        );
        for (k, truth) in [
            Isometry3::new(Vector3::new(0.02, -0.01, 0.6), Vector3::new(0.4, -2.0, 0.3)),
            Isometry3::new(Vector3::new(-0.05, 0.03, 0.8), Vector3::new(2.5, 0.2, -0.7)),
        ]
        .iter()
        .enumerate()
        {
            let scene = view(&model, truth)?;
            let hyps = ppf.match_scene(&scene, &PpfMatch::default(), &[])?;
            assert!(!hyps.is_empty());
            let best = hyps
                .iter()
                .map(|h| pose_error(&h.pose, truth, &[]))
                .position(|e| e.rotation_deg < 15.0 && e.translation_m < 0.01);
            assert!(
                best.is_some_and(|i| i < 3),
                "pose {k}: the truth is hypothesis {best:?}"
            );
        }
        Ok(())
    }

    #[test]
    fn hypotheses_are_identical_on_one_and_two_threads() -> R {
        let model = bracket()?;
        let ppf = PpfModel::build(&model, &PpfParams::default())?;
        let truth = Isometry3::new(Vector3::new(0.0, 0.0, 0.7), Vector3::new(1.0, 1.0, 0.0));
        let scene = view(&model, &truth)?;
        let run = |t| -> R<Vec<Hypothesis>> {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(t).build()?;
            Ok(pool.install(|| ppf.match_scene(&scene, &PpfMatch::default(), &[]))?)
        };
        assert_eq!(run(1)?, run(2)?);
        Ok(())
    }

    proptest::proptest! {
        /// The two-pass vote against the formula it replaced, one pair at a time: slot
        /// `m * bins + ⌊(α_m - α_s mod 2¹⁶) · bins / 2¹⁶⌋`, saturating at u16::MAX.
        #[test]
        fn a_row_votes_where_the_one_pair_formula_says(
            pairs in proptest::collection::vec((0u32..40, proptest::num::u16::ANY), 0..300),
            a_s in proptest::num::u16::ANY,
            bins in 8u16..=32,
            full in proptest::bool::ANY,
        ) {
            let bins_u = bins as usize;
            let mut acc = vec![0u16; 40 * bins_u];
            // A slot one vote short of full: the row must saturate it, not wrap it.
            if full && !pairs.is_empty() {
                let (m, a_m) = pairs[0];
                let b = (a_m.wrapping_sub(a_s) as usize * bins_u) >> 16;
                acc[m as usize * bins_u + b] = u16::MAX - 1;
            }
            let mut want = acc.clone();
            for &(m, a_m) in &pairs {
                let b = (a_m.wrapping_sub(a_s) as usize * bins_u) >> 16;
                let slot = &mut want[m as usize * bins_u + b];
                *slot = slot.saturating_add(1);
            }
            let first: Vec<u32> = pairs.iter().map(|&(m, _)| m * u32::from(bins)).collect();
            let alphas: Vec<u16> = pairs.iter().map(|&(_, a)| a).collect();
            vote_row(&mut acc, &first, &alphas, a_s, bins, &mut Vec::new());
            proptest::prop_assert_eq!(acc, want);
        }
    }

    /// Each thread keeps its voting buffers between calls: a model of another size (another
    /// accumulator, another number of keys) in between leaves no trace in the next match.
    #[test]
    fn buffers_kept_between_matches_of_different_models_change_nothing() -> R {
        let model = bracket()?;
        let a = PpfModel::build(&model, &PpfParams::default())?;
        let b = PpfModel::build(
            &model,
            &PpfParams {
                distance_step: 0.08,
                angle_bins: 20,
                ..Default::default()
            },
        )?;
        let truth = Isometry3::new(Vector3::new(0.01, 0.0, 0.6), Vector3::new(0.3, 1.2, -0.4));
        let scene = view(&model, &truth)?;
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
        let m = PpfMatch::default();
        let (first, other, again) = pool.install(|| -> Result<_> {
            Ok((
                a.match_scene(&scene, &m, &[])?,
                b.match_scene(&scene, &m, &[])?,
                a.match_scene(&scene, &m, &[])?,
            ))
        })?;
        assert!(!first.is_empty() && !other.is_empty());
        assert_ne!(first, other);
        assert_eq!(first, again);
        Ok(())
    }

    #[test]
    fn symmetric_hypotheses_merge_into_one() {
        let a = Isometry3::new(Vector3::new(0.0, 0.0, 0.5), Vector3::zeros());
        let turn = Isometry3::rotation(Vector3::new(0.0, 0.0, std::f64::consts::PI));
        let b = a * turn;
        let apart = cluster(&[(5, a), (4, b)], 0.01, 0.2, &[], 8);
        assert_eq!(apart.len(), 2);
        let merged = cluster(&[(5, a), (4, b)], 0.01, 0.2, &[turn], 8);
        assert_eq!(merged.len(), 1);
        assert_eq!((merged[0].votes, merged[0].members), (9, 2));
    }

    #[test]
    fn bad_input_is_a_clear_error() -> R {
        let model = bracket()?;
        let e = PpfModel::build(
            &model,
            &PpfParams {
                distance_step: 0.0,
                ..Default::default()
            },
        );
        assert!(e.is_err_and(|e| e.to_string().contains("distance_step")));
        let e = PpfModel::build(
            &model,
            &PpfParams {
                angle_bins: 64,
                ..Default::default()
            },
        );
        assert!(e.is_err_and(|e| e.to_string().contains("angle_bins")));
        let one = PointCloud::from_points(vec![Point::new(0.0, 0.0, 0.0); 5]);
        assert!(PpfModel::build(&one, &PpfParams::default()).is_err());
        let ppf = PpfModel::build(&model, &PpfParams::default())?;
        // A table read back with more points than any built one holds (its slots would not
        // fit the accumulator's index).
        let mut big = ppf.clone();
        big.points = vec![Point::origin(); MAX_MODEL_POINTS + 1];
        big.normals = vec![Vector3::x(); MAX_MODEL_POINTS + 1];
        assert!(
            big.validate().is_err_and(|e| e.contains("at most 8000")),
            "{:?}",
            big.validate()
        );
        let nan = PointCloud::from_points(vec![Point::new(f32::NAN, 0.0, 0.0); 50]);
        let e = ppf.match_scene(&nan, &PpfMatch::default(), &[]);
        assert!(
            e.as_ref()
                .is_err_and(|e| e.to_string().contains("finite points")),
            "{e:?}"
        );
        let e = ppf.match_scene(
            &model,
            &PpfMatch {
                reference_stride: 0,
                ..Default::default()
            },
            &[],
        );
        assert!(e.is_err());
        Ok(())
    }
}
