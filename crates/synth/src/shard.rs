//! Data sets rendered in pieces: a shard is frames `F..F+N` of a data set, written by
//! [`crate::dataset::write_frames`] exactly as a single run writes those frames, and [`merge`]
//! joins shards into the bytes of that single run.
//!
//! Frames are independent: frame `k` draws every random choice from a stream seeded by the data
//! set's seed and `k` ([`crate::generate::build_frame`]), its image id is `k + 1` and its
//! annotation ids `1000 (k + 1) + instance`. So a shard needs nothing from the frames before
//! it, and merging is concatenation in frame order, after checking that the shards are of one
//! data set (the same settings in `synth.json`, the same `cell.toml`, `models/` and categories)
//! and that their ranges tile `0..total` with no gap and no overlap.
//!
//! ```no_run
//! use binpick_synth::generate::{Preset, SynthConfig};
//! use binpick_synth::shard::{Transfer, merge};
//! # fn main() -> binpick_synth::Result<()> {
//! let cfg = SynthConfig::new(Preset::Procedural, vec![])?;
//! let shards: Vec<std::path::PathBuf> = (0..3).map(|k| format!("shard{k}").into()).collect();
//! for (k, dir) in shards.iter().enumerate() {
//!     // On three machines: frames 0..4, 4..8, 8..12.
//!     binpick_synth::dataset::write_frames(dir, &cfg, 4 * k, 4, &mut |_, _| {})?;
//! }
//! let sum = merge(&shards, std::path::Path::new("all"), Transfer::Copy)?;
//! assert_eq!(sum.frames, 12);
//! # Ok(()) }
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::dataset::write_coco;
use crate::error::{Result, SynthError};
use crate::generate::SynthConfig;
use crate::layout::DatasetFiles;

/// Frame folders have six digits: frames `0..MAX_FRAMES`.
pub const MAX_FRAMES: usize = 1_000_000;

/// `synth.json`: what made a data set's frames and which frames it holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// The first frame's index.
    pub first_frame: usize,
    /// Frames held: `first_frame..first_frame + count`.
    pub count: usize,
    /// Everything that decides a frame's bytes besides its index: the seed, preset, sizes,
    /// models, noise switches, the crate's version, and a hash of the renderer's and the
    /// physics' other parameters. Shards merge only when these are equal.
    pub settings: BTreeMap<String, Value>,
}

/// A short stable hash (FNV-1a, 64 bits) as hex.
fn fnv(text: &str) -> String {
    let h = text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    });
    format!("{h:016x}")
}

impl Manifest {
    /// The manifest of frames `first..first + count` of `cfg`'s data set.
    pub fn new(cfg: &SynthConfig, first: usize, count: usize) -> Manifest {
        let render = crate::render::RenderOptions {
            seed: 0,
            image_noise: false,
            scanner_noise: false,
            ..cfg.render
        };
        let settings = json!({
            "binpick_synth": env!("CARGO_PKG_VERSION"),
            "seed": cfg.seed,
            "preset": cfg.preset,
            "backdrop": cfg.backdrop,
            "width": cfg.width,
            "height": cfg.height,
            "objects": cfg.objects,
            "spoofs": cfg.spoofs,
            "models": cfg.models.iter().map(|m| m.name.clone()).collect::<Vec<_>>(),
            "image_noise": cfg.render.image_noise,
            "scanner_noise": cfg.render.scanner_noise,
            "bin_inner": cfg.bin.inner,
            "bin_wall": cfg.bin.wall,
            "camera_height": cfg.camera_height,
            "engine": fnv(&format!("{render:?} {:?}", cfg.pile)),
        });
        let mut settings: BTreeMap<String, Value> = match settings {
            Value::Object(m) => m.into_iter().collect(),
            _ => BTreeMap::new(),
        };
        // Only when on, so that the manifests of earlier data sets stay what they were.
        if cfg.depth_png {
            settings.insert("depth_png".into(), Value::Bool(true));
        }
        if let Some(c) = &cfg.cell {
            settings.insert(
                "cell".into(),
                json!({
                    "camera": c.camera,
                    "bin_pose": crate::generate::pose_rows(&c.bin_pose),
                }),
            );
        }
        if cfg.ablation != crate::generate::Ablation::default() {
            settings.insert("ablation".into(), json!(cfg.ablation));
        }
        if let Some(k) = cfg.intrinsics {
            settings.insert("intrinsics".into(), json!(k));
        }
        if let Some(u) = cfg.upright {
            settings.insert("upright".into(), json!(u));
        }
        Manifest {
            first_frame: first,
            count,
            settings,
        }
    }

    /// Reads `D/synth.json`.
    pub fn read(root: &Path) -> Result<Manifest> {
        let p = DatasetFiles::new(root).manifest();
        let text = std::fs::read_to_string(&p).map_err(|e| {
            if e.kind() == std::io::ErrorKind::NotFound && root.is_dir() {
                shard_err(
                    root,
                    "has no synth.json: not written by `binpick synth` (0.1 or later), so its \
                     frame range and settings are unknown",
                )
            } else {
                SynthError::io(&p, e)
            }
        })?;
        serde_json::from_str(&text)
            .map_err(|e| shard_err(root, format!("synth.json is not a manifest: {e}")))
    }

    /// Writes `D/synth.json` (pretty, keys sorted, one newline at the end).
    pub fn write(&self, root: &Path) -> Result<()> {
        let p = DatasetFiles::new(root).manifest();
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| SynthError::param("synth.json", e.to_string()))?;
        std::fs::write(&p, text + "\n").map_err(|e| SynthError::io(&p, e))
    }

    /// The frames held, as a range.
    pub fn frames(&self) -> std::ops::Range<usize> {
        self.first_frame..self.first_frame + self.count
    }
}

/// Frames `r` for a person: `frame 4` or `frames 4-7` (inclusive).
fn span(r: std::ops::Range<usize>) -> String {
    if r.end == r.start + 1 {
        format!("frame {}", r.start)
    } else {
        format!("frames {}-{}", r.start, r.end.saturating_sub(1))
    }
}

fn shard_err(shard: &Path, msg: impl Into<String>) -> SynthError {
    SynthError::Shard {
        shard: shard.to_path_buf(),
        msg: msg.into(),
    }
}

/// How [`merge`] brings the frames into the merged folder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transfer {
    /// Copy every file; the shards stay as they were.
    Copy,
    /// Rename the frame folders (copying where the shards are on another file system); the
    /// shards are left without frames.
    Move,
}

/// What [`merge`] joined.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct MergeSummary {
    /// Shards joined.
    pub shards: usize,
    /// Frames in the merged data set.
    pub frames: usize,
    /// Annotations in its `coco.json`.
    pub annotations: usize,
}

/// One shard, read and checked on its own.
struct Shard {
    dir: PathBuf,
    manifest: Manifest,
    coco: serde_json::Map<String, Value>,
    cell: Vec<u8>,
    models: BTreeMap<String, Vec<u8>>,
}

fn read_bytes(p: &Path) -> Result<Vec<u8>> {
    std::fs::read(p).map_err(|e| SynthError::io(p, e))
}

impl Shard {
    fn read(dir: &Path) -> Result<Shard> {
        let files = DatasetFiles::new(dir);
        let manifest = Manifest::read(dir)?;
        let text =
            std::fs::read_to_string(files.coco()).map_err(|e| SynthError::io(files.coco(), e))?;
        let coco = match serde_json::from_str::<Value>(&text) {
            Ok(Value::Object(m)) => m,
            Ok(_) => return Err(shard_err(dir, "coco.json is not a JSON object")),
            Err(e) => return Err(shard_err(dir, format!("coco.json: {e}"))),
        };
        let cell = read_bytes(&files.cell())?;
        let mut models = BTreeMap::new();
        let mdir = files.models();
        for e in std::fs::read_dir(&mdir).map_err(|e| SynthError::io(&mdir, e))? {
            let e = e.map_err(|e| SynthError::io(&mdir, e))?;
            models.insert(
                e.file_name().to_string_lossy().into_owned(),
                read_bytes(&e.path())?,
            );
        }
        let s = Shard {
            dir: dir.to_path_buf(),
            manifest,
            coco,
            cell,
            models,
        };
        s.check_frames()?;
        Ok(s)
    }

    fn array(&self, key: &str) -> Result<&Vec<Value>> {
        self.coco
            .get(key)
            .and_then(Value::as_array)
            .ok_or_else(|| shard_err(&self.dir, format!("coco.json has no `{key}` array")))
    }

    /// `coco.json` lists exactly the manifest's frames, in order, each with its folder, and
    /// annotates only those.
    fn check_frames(&self) -> Result<()> {
        let r = self.manifest.frames();
        if self.manifest.count == 0 || r.end > MAX_FRAMES {
            return Err(shard_err(
                &self.dir,
                format!("synth.json names {} frames from {}", r.len(), r.start),
            ));
        }
        let images = self.array("images")?;
        if images.len() != self.manifest.count {
            return Err(shard_err(
                &self.dir,
                format!(
                    "coco.json lists {} images, synth.json {} frames ({}): an unfinished shard?",
                    images.len(),
                    self.manifest.count,
                    span(r.clone())
                ),
            ));
        }
        let files = DatasetFiles::new(&self.dir);
        for (img, k) in images.iter().zip(r.clone()) {
            let name = DatasetFiles::frame_file_name(k);
            if img["id"].as_u64() != Some(k as u64 + 1) || img["file_name"].as_str() != Some(&name)
            {
                return Err(shard_err(
                    &self.dir,
                    format!("coco.json's images are not {} in order", span(r.clone())),
                ));
            }
            let truth = files.frame(k).truth();
            if !truth.is_file() {
                return Err(shard_err(
                    &self.dir,
                    format!("frame {k} is missing ({} does not exist)", truth.display()),
                ));
            }
        }
        let ids = (r.start as u64 + 1)..(r.end as u64 + 1);
        if let Some(a) = self
            .array("annotations")?
            .iter()
            .find(|a| !a["image_id"].as_u64().is_some_and(|i| ids.contains(&i)))
        {
            return Err(shard_err(
                &self.dir,
                format!(
                    "annotation {} is of image {}, outside {}",
                    a["id"],
                    a["image_id"],
                    span(r)
                ),
            ));
        }
        Ok(())
    }

    /// The same data set as `first`: settings, cell, models, categories and info.
    fn check_same_as(&self, first: &Shard) -> Result<()> {
        let (a, b) = (&self.manifest.settings, &first.manifest.settings);
        let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
        for k in keys {
            let (x, y) = (a.get(k), b.get(k));
            if x != y {
                let show = |v: Option<&Value>| v.map_or("absent".to_string(), |v| v.to_string());
                return Err(shard_err(
                    &self.dir,
                    format!(
                        "was rendered with {k} = {}, shard {} with {k} = {}: shards of one data \
                         set need the same settings",
                        show(x),
                        first.dir.display(),
                        show(y)
                    ),
                ));
            }
        }
        let differs = |what: &str| {
            shard_err(
                &self.dir,
                format!(
                    "its {what} differs from shard {}'s: shards of one data set need the same \
                     meshes and cell",
                    first.dir.display()
                ),
            )
        };
        if self.models.keys().ne(first.models.keys()) {
            return Err(differs("list of models/"));
        }
        for (name, bytes) in &self.models {
            if first.models.get(name) != Some(bytes) {
                return Err(differs(&format!("models/{name}")));
            }
        }
        if self.cell != first.cell {
            return Err(differs("cell.toml"));
        }
        for key in ["categories", "info"] {
            if self.coco.get(key) != first.coco.get(key) {
                return Err(differs(&format!("coco.json `{key}`")));
            }
        }
        Ok(())
    }
}

/// The shards in frame order, checked to tile `0..total` with no gap and no overlap.
fn order(mut shards: Vec<Shard>) -> Result<Vec<Shard>> {
    shards.sort_by_key(|s| s.manifest.first_frame);
    let mut next = 0usize;
    let mut prev: Option<&Shard> = None;
    for s in &shards {
        let r = s.manifest.frames();
        if r.start > next {
            let before = prev.map_or(String::new(), |p| {
                format!(" ({} ends at frame {})", p.dir.display(), next - 1)
            });
            return Err(shard_err(
                &s.dir,
                format!(
                    "starts at frame {}, but no shard holds {}{before}",
                    r.start,
                    span(next..r.start)
                ),
            ));
        }
        if r.start < next {
            let p = prev.map_or_else(String::new, |p| p.dir.display().to_string());
            return Err(shard_err(
                &s.dir,
                format!(
                    "holds {}, which shard {p} holds too: shard ranges must not overlap",
                    span(r.start..r.end.min(next)),
                ),
            ));
        }
        next = r.end;
        prev = Some(s);
    }
    Ok(shards)
}

fn copy_dir(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).map_err(|e| SynthError::io(to, e))?;
    for e in std::fs::read_dir(from).map_err(|e| SynthError::io(from, e))? {
        let e = e.map_err(|e| SynthError::io(from, e))?;
        let (src, dst) = (e.path(), to.join(e.file_name()));
        if e.file_type().map_err(|e| SynthError::io(&src, e))?.is_dir() {
            copy_dir(&src, &dst)?;
        } else {
            std::fs::copy(&src, &dst).map_err(|e| SynthError::io(&src, e))?;
        }
    }
    Ok(())
}

fn same_dir(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}

/// Joins shards (folders written by [`crate::dataset::write_frames`], in any order) into `out`,
/// byte for byte the data set a single run over all their frames writes: the frames, one
/// `coco.json` (images and annotations in frame order, with the single run's ids), `synth.json`,
/// and `cell.toml` and `models/` (equal in every shard).
///
/// Everything is checked before anything is written: every shard's manifest and `coco.json`,
/// that all were made with the same settings, meshes and cell, that their frame ranges start at
/// 0 and neither overlap nor leave a gap. An error names the shard (and the other shard
/// involved). `out` must not exist yet or be empty, and be no shard's folder.
pub fn merge(shards: &[PathBuf], out: &Path, transfer: Transfer) -> Result<MergeSummary> {
    if shards.is_empty() {
        return Err(SynthError::param("shards", "none given; name one or more"));
    }
    for (k, s) in shards.iter().enumerate() {
        if shards[..k].iter().any(|t| same_dir(s, t) || s == t) {
            return Err(shard_err(s, "is named twice"));
        }
    }
    if let Some(s) = shards.iter().find(|s| same_dir(s, out)) {
        return Err(shard_err(
            s,
            "is also the output folder; merge into a new one",
        ));
    }
    if out.exists() {
        let empty = std::fs::read_dir(out)
            .map_err(|e| SynthError::io(out, e))?
            .next()
            .is_none();
        if !empty {
            return Err(SynthError::param(
                "out",
                format!("{} exists and is not empty", out.display()),
            ));
        }
    }
    let read = shards
        .iter()
        .map(|s| Shard::read(s))
        .collect::<Result<Vec<_>>>()?;
    for s in &read[1..] {
        s.check_same_as(&read[0])?;
    }
    let shards = order(read)?;
    let total = shards.last().map_or(0, |s| s.manifest.frames().end);
    let mut images = Vec::new();
    let mut annotations = Vec::new();
    for s in &shards {
        images.extend(s.array("images")?.iter().cloned());
        annotations.extend(s.array("annotations")?.iter().cloned());
    }
    // Write.
    let files = DatasetFiles::new(out);
    std::fs::create_dir_all(files.frames()).map_err(|e| SynthError::io(files.frames(), e))?;
    for s in &shards {
        let from = DatasetFiles::new(&s.dir);
        for k in s.manifest.frames() {
            let (src, dst) = (from.frame(k).dir, files.frame(k).dir);
            let moved = transfer == Transfer::Move && std::fs::rename(&src, &dst).is_ok();
            if !moved {
                copy_dir(&src, &dst)?;
                if transfer == Transfer::Move {
                    std::fs::remove_dir_all(&src).map_err(|e| SynthError::io(&src, e))?;
                }
            }
        }
    }
    let first = &shards[0];
    copy_dir(&DatasetFiles::new(&first.dir).models(), &files.models())?;
    std::fs::write(files.cell(), &first.cell).map_err(|e| SynthError::io(files.cell(), e))?;
    let mut coco = first.coco.clone();
    let n_ann = annotations.len();
    coco.insert("images".into(), Value::Array(images));
    coco.insert("annotations".into(), Value::Array(annotations));
    write_coco(out, &Value::Object(coco))?;
    Manifest {
        first_frame: 0,
        count: total,
        settings: first.manifest.settings.clone(),
    }
    .write(out)?;
    Ok(MergeSummary {
        shards: shards.len(),
        frames: total,
        annotations: n_ann,
    })
}
