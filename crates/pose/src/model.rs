//! A reference model built once and reused for every frame: the dense cloud ICP refines against,
//! the voxel-grid cloud with normals RANSAC works on, its keypoints and their FPFH features, and
//! the object's symmetries. [`Model::save`] / [`Model::load`] keep it on disk, so a picker does
//! not recompute the model's features per pick.
//!
//! Normals: a model sampled from a mesh carries outward face normals; the voxel cloud's PCA
//! normals are flipped to agree with them, so they face the same way as a scan's normals (which
//! face the sensor). A bare cloud without normals gets normals facing its origin, as a scan's.
//!
//! # File format (version 2, little endian; version 1 is read too)
//! `BPMODEL\0`, `u32` version, `u64` length + JSON of [`ModelParams`], then the dense points
//! with normals (`u64` n, 6n `f32`: x y z nx ny nz), the voxel points with normals (the same), the keypoints
//! (`u64` n, n `u32`) and their features (33n `f32`), the symmetries (`u64` n, 7n `f64`:
//! translation, then quaternion `i j k w`); version 2 then has a `u8` (1 when a point-pair
//! feature table follows) and the table: `u64` length + JSON of [`PpfParams`], `f32` diameter
//! and step, its points with normals (as above), its row offsets (`u64` n, n `u32`), and its
//! pairs (`u64` n, n `u32` first points, n `u16` angles). Last, a `u64` FNV-1a checksum of all
//! that precedes it.

use std::path::Path;

use binpick_cloud::filter::{VoxelGrid, voxel_grid};
use binpick_cloud::io::TriMesh;
use binpick_cloud::normals::{Neighbourhood, NormalEstimation, estimate_normals};
use binpick_cloud::sample::{MeshSampling, sample_mesh};
use binpick_cloud::{Point, PointCloud};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{PoseError, Result};
use crate::features::fpfh::BINS;
use crate::features::{Fpfh, FpfhParams, compute_fpfh_at};
use crate::keypoints::KeypointMethod;
use crate::register::ppf::{PpfModel, PpfParams};

const MAGIC: &[u8; 8] = b"BPMODEL\0";
const VERSION: u32 = 2;

/// How a [`Model`] is built.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ModelParams {
    /// Voxel size, metres: normals at radius 2v, FPFH at 5v (as [`crate::register::register`]).
    pub voxel: f32,
    /// Where features are computed.
    pub keypoints: KeypointMethod,
}

impl Default for ModelParams {
    fn default() -> Self {
        ModelParams {
            voxel: 0.005,
            keypoints: KeypointMethod::All,
        }
    }
}

/// A reference model; see the module doc.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// How it was built.
    pub params: ModelParams,
    /// Full-resolution points with normals (ICP's target: the scene is aligned to the model,
    /// so every scene point has its true counterpart on it).
    pub dense: PointCloud,
    /// Voxel-grid points with normals (RANSAC's source).
    pub sparse: PointCloud,
    /// Indices into `sparse` that have features.
    pub keypoints: Vec<usize>,
    /// FPFH at each keypoint.
    pub features: Vec<Fpfh>,
    /// The object's symmetries in the model frame (see [`crate::symmetry`]).
    pub symmetries: Vec<Isometry3<f64>>,
    /// The point-pair feature table ([`Model::with_ppf`]), when built.
    pub ppf: Option<PpfModel>,
}

fn bad_voxel(v: f32) -> PoseError {
    PoseError::InvalidParameter {
        name: "voxel",
        value: v.to_string(),
        reason: "must be a positive finite number of metres".into(),
    }
}

/// Voxel grid of `cloud` at `v` with PCA normals at radius 2v, oriented like the cloud's own
/// normals where it has them (else towards the origin). Shared by models and scenes.
pub(crate) fn voxel_with_normals(cloud: &PointCloud, v: f32) -> Result<PointCloud> {
    let bare = voxel_grid(
        cloud,
        &VoxelGrid {
            leaf: v,
            min_points: 1,
        },
    )?;
    let given = bare.normals.clone();
    let mut out = estimate_normals(
        &PointCloud::from_points(bare.points),
        &NormalEstimation {
            neighbourhood: Neighbourhood::Radius(2.0 * v),
            ..Default::default()
        },
    )?;
    if let (Some(g), Some(n)) = (given, out.normals.as_mut()) {
        for (n, g) in n.iter_mut().zip(&g) {
            if n.dot(g) < 0.0 {
                *n = -*n;
            }
        }
    }
    Ok(out)
}

impl Model {
    /// Builds a model from a cloud (a scan or a sampled mesh).
    pub fn from_cloud(cloud: &PointCloud, params: &ModelParams) -> Result<Model> {
        let v = params.voxel;
        if !(v.is_finite() && v > 0.0) {
            return Err(bad_voxel(v));
        }
        let (dense, _) = cloud.without_non_finite();
        if dense.len() < 3 {
            return Err(PoseError::BadInput {
                op: "model",
                msg: format!("needs at least 3 finite points, got {}", dense.len()),
            });
        }
        let sparse = voxel_with_normals(&dense, v)?;
        // ICP's target: the dense points with normals (the cloud's own, else PCA at 2v).
        let dense = match &dense.normals {
            Some(n) if n.iter().all(|n| n.iter().all(|x| x.is_finite())) => {
                let mut d = PointCloud::from_points(dense.points.clone());
                d.normals = Some(n.clone());
                d
            }
            _ => {
                let mut d = estimate_normals(
                    &PointCloud::from_points(dense.points.clone()),
                    &NormalEstimation {
                        neighbourhood: Neighbourhood::Radius(2.0 * v),
                        ..Default::default()
                    },
                )?;
                d.curvature = None;
                d
            }
        };
        let keypoints = params.keypoints.select(&sparse)?;
        let features = compute_fpfh_at(&sparse, &keypoints, &FpfhParams { radius: 5.0 * v })?;
        Ok(Model {
            params: *params,
            dense,
            sparse,
            keypoints,
            features,
            symmetries: Vec::new(),
            ppf: None,
        })
    }

    /// Builds a model from a mesh, sampling `sampling.points` points with face normals first.
    pub fn from_mesh(
        mesh: &TriMesh,
        sampling: &MeshSampling,
        params: &ModelParams,
    ) -> Result<Model> {
        Model::from_cloud(&sample_mesh(mesh, sampling)?, params)
    }

    /// The same model with these symmetries (model frame).
    pub fn with_symmetries(mut self, symmetries: Vec<Isometry3<f64>>) -> Model {
        self.symmetries = symmetries;
        self
    }

    /// The same model with its point-pair feature table, built from the dense points.
    pub fn with_ppf(mut self, params: &PpfParams) -> Result<Model> {
        self.ppf = Some(PpfModel::build(&self.dense, params)?);
        Ok(self)
    }

    /// The keypoints as a cloud (points and normals), in feature order.
    pub fn keypoint_cloud(&self) -> PointCloud {
        self.sparse.select(&self.keypoints)
    }

    /// Serialises to the version-1 format (module doc).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut w = Vec::new();
        w.extend_from_slice(MAGIC);
        w.extend_from_slice(&VERSION.to_le_bytes());
        let json = serde_json_string(&self.params);
        put_u64(&mut w, json.len());
        w.extend_from_slice(json.as_bytes());
        let nan = Vector3::repeat(f32::NAN);
        for c in [&self.dense, &self.sparse] {
            put_u64(&mut w, c.len());
            for (k, p) in c.points.iter().enumerate() {
                let n = c.normals.as_ref().and_then(|n| n.get(k)).unwrap_or(&nan);
                put_f32s(&mut w, p.coords.iter().chain(n.iter()).copied());
            }
        }
        put_u64(&mut w, self.keypoints.len());
        for &k in &self.keypoints {
            w.extend_from_slice(&(k as u32).to_le_bytes());
        }
        for f in &self.features {
            put_f32s(&mut w, f.iter().copied());
        }
        put_u64(&mut w, self.symmetries.len());
        for s in &self.symmetries {
            let (t, q) = (s.translation.vector, s.rotation.quaternion().coords);
            for v in t.iter().chain(q.iter()) {
                w.extend_from_slice(&v.to_le_bytes());
            }
        }
        match &self.ppf {
            None => w.push(0),
            Some(p) => {
                w.push(1);
                let json = serde_json::to_string(&p.params).unwrap_or_default();
                put_u64(&mut w, json.len());
                w.extend_from_slice(json.as_bytes());
                put_f32s(&mut w, [p.diameter, p.step].into_iter());
                put_u64(&mut w, p.points.len());
                for (q, n) in p.points.iter().zip(&p.normals) {
                    put_f32s(&mut w, q.coords.iter().chain(n.iter()).copied());
                }
                put_u64(&mut w, p.offsets.len());
                for o in &p.offsets {
                    w.extend_from_slice(&o.to_le_bytes());
                }
                put_u64(&mut w, p.refs.len());
                for r in &p.refs {
                    w.extend_from_slice(&r.to_le_bytes());
                }
                for a in &p.alphas {
                    w.extend_from_slice(&a.to_le_bytes());
                }
            }
        }
        let sum = fnv1a(&w);
        w.extend_from_slice(&sum.to_le_bytes());
        w
    }

    /// Parses the version-2 or version-1 format; `path` names the source in errors.
    pub fn from_bytes(bytes: &[u8], path: &str) -> Result<Model> {
        let err = |msg: String| PoseError::ModelFormat {
            path: path.to_string(),
            msg,
        };
        if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
            return Err(err(
                "it does not start with BPMODEL (build one with `binpick model`)".into(),
            ));
        }
        if bytes.len() < MAGIC.len() + 4 + 8 {
            return Err(err(format!("truncated: {} bytes", bytes.len())));
        }
        let (body, tail) = bytes.split_at(bytes.len() - 8);
        let mut r = Reader {
            b: body,
            at: MAGIC.len(),
            err: &err,
        };
        let version = u32::from_le_bytes(r.array::<4>("version")?);
        if version != VERSION && version != 1 {
            return Err(err(format!(
                "format version {version}, this build reads version {VERSION}: rebuild the model"
            )));
        }
        let stored = u64::from_le_bytes(tail.try_into().map_err(|_| err("no checksum".into()))?);
        // Fuzzing builds (`--cfg fuzzing`, cargo-fuzz) skip the checksum so that mutations reach
        // the parser behind it; every other build checks it.
        if !cfg!(fuzzing) && stored != fnv1a(body) {
            return Err(err(
                "checksum mismatch: the file is truncated or corrupt".into()
            ));
        }
        let n = r.count(1, "parameters")?;
        let json = std::str::from_utf8(r.take(n, "parameters")?)
            .map_err(|_| err("parameters are not UTF-8".into()))?;
        let params: ModelParams =
            serde_json::from_str(json).map_err(|e| err(format!("parameters: {e}")))?;
        let dense = r.with_normals("dense points")?;
        let sparse = r.with_normals("voxel points")?;
        let n = r.count(4 + 4 * 3 * BINS, "keypoints")?;
        let keypoints: Vec<usize> = r
            .u32s(n, "keypoints")?
            .into_iter()
            .map(|k| k as usize)
            .collect();
        if let Some(k) = keypoints.iter().find(|&&k| k >= sparse.len()) {
            return Err(err(format!(
                "keypoint {k} is past the {} voxel points",
                sparse.len()
            )));
        }
        let features: Vec<Fpfh> = r
            .f32s(3 * BINS * n, "features")?
            .chunks_exact(3 * BINS)
            .map(|c| {
                let mut f = [0.0f32; 3 * BINS];
                f.copy_from_slice(c);
                f
            })
            .collect();
        let n = r.count(56, "symmetries")?;
        let mut symmetries = Vec::with_capacity(n);
        for _ in 0..n {
            let mut v = [0.0f64; 7];
            for x in &mut v {
                *x = f64::from_le_bytes(r.array::<8>("symmetries")?);
            }
            let q = UnitQuaternion::from_quaternion(Quaternion::new(v[6], v[3], v[4], v[5]));
            symmetries.push(Isometry3::from_parts(
                Translation3::new(v[0], v[1], v[2]),
                q,
            ));
        }
        let ppf = if version >= 2 && r.array::<1>("PPF flag")?[0] == 1 {
            let n = r.count(1, "PPF parameters")?;
            let json = std::str::from_utf8(r.take(n, "PPF parameters")?)
                .map_err(|_| err("PPF parameters are not UTF-8".into()))?;
            let params: PpfParams =
                serde_json::from_str(json).map_err(|e| err(format!("PPF parameters: {e}")))?;
            let ds = r.f32s(2, "PPF diameter")?;
            let pts = r.with_normals("PPF points")?;
            let n = r.count(4, "PPF rows")?;
            let offsets = r.u32s(n, "PPF rows")?;
            let n = r.count(6, "PPF pairs")?;
            let refs = r.u32s(n, "PPF pairs")?;
            let alphas: Vec<u16> = r
                .take(2 * n, "PPF angles")?
                .chunks_exact(2)
                .map(|c| u16::from_le_bytes([c[0], c[1]]))
                .collect();
            let table = PpfModel {
                params,
                diameter: ds[0],
                step: ds[1],
                normals: pts.normals.clone().unwrap_or_default(),
                points: pts.points,
                offsets,
                refs,
                alphas,
                slots: Vec::new(),
                locals: Vec::new(),
            }
            .validated()
            .map_err(err)?;
            Some(table)
        } else {
            None
        };
        if r.at != body.len() {
            return Err(err(format!(
                "{} unexpected bytes after the symmetries",
                body.len() - r.at
            )));
        }
        Ok(Model {
            params,
            dense,
            sparse,
            keypoints,
            features,
            symmetries,
            ppf,
        })
    }

    /// Writes the model to `path` (any extension; `.bpm` by convention).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let p = path.as_ref();
        std::fs::write(p, self.to_bytes()).map_err(|source| PoseError::Io {
            path: p.display().to_string(),
            source,
        })
    }

    /// Reads a model written by [`Model::save`].
    pub fn load(path: impl AsRef<Path>) -> Result<Model> {
        let p = path.as_ref();
        let bytes = std::fs::read(p).map_err(|source| PoseError::Io {
            path: p.display().to_string(),
            source,
        })?;
        Model::from_bytes(&bytes, &p.display().to_string())
    }
}

fn serde_json_string(p: &ModelParams) -> String {
    // ModelParams holds only numbers and tags, which always serialise.
    serde_json::to_string(p).unwrap_or_default()
}

fn put_u64(w: &mut Vec<u8>, n: usize) {
    w.extend_from_slice(&(n as u64).to_le_bytes());
}

fn put_f32s(w: &mut Vec<u8>, v: impl Iterator<Item = f32>) {
    for x in v {
        w.extend_from_slice(&x.to_le_bytes());
    }
}

fn fnv1a(b: &[u8]) -> u64 {
    b.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &x| {
        (h ^ x as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

struct Reader<'a, E: Fn(String) -> PoseError> {
    b: &'a [u8],
    at: usize,
    err: &'a E,
}

impl<E: Fn(String) -> PoseError> Reader<'_, E> {
    fn take(&mut self, n: usize, what: &str) -> Result<&[u8]> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.b.len());
        let Some(end) = end else {
            return Err((self.err)(format!(
                "truncated in the {what}: {n} bytes needed at byte {}, {} left",
                self.at,
                self.b.len() - self.at
            )));
        };
        let s = &self.b[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N]> {
        let s = self.take(N, what)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }
    /// A count whose items take at least `item` bytes each, checked against what is left.
    fn count(&mut self, item: usize, what: &str) -> Result<usize> {
        let n = u64::from_le_bytes(self.array::<8>(what)?);
        let left = (self.b.len() - self.at) as u64;
        if n.checked_mul(item as u64).is_none_or(|b| b > left) {
            return Err((self.err)(format!(
                "the {what} claim {n} items but only {left} bytes are left"
            )));
        }
        Ok(n as usize)
    }
    fn u32s(&mut self, n: usize, what: &str) -> Result<Vec<u32>> {
        Ok(self
            .take(4 * n, what)?
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    }
    /// Points with normals: `u64` n, then 6n `f32`.
    fn with_normals(&mut self, what: &str) -> Result<PointCloud> {
        let n = self.count(24, what)?;
        let raw = self.f32s(6 * n, what)?;
        let mut c = PointCloud::from_points(
            raw.chunks_exact(6)
                .map(|c| Point::new(c[0], c[1], c[2]))
                .collect(),
        );
        c.normals = Some(
            raw.chunks_exact(6)
                .map(|c| Vector3::new(c[3], c[4], c[5]))
                .collect(),
        );
        Ok(c)
    }
    fn f32s(&mut self, n: usize, what: &str) -> Result<Vec<f32>> {
        Ok(self
            .take(4 * n, what)?
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    }
}
