//! Weights as safetensors, with the network's [`NetConfig`] (and, for checkpoints, the training
//! state) in the header's `__metadata__`, so that a file alone says which network it is.
//!
//! Layout (the safetensors format; read through the `safetensors` crate that tch brings in,
//! which checks the header and every tensor's offsets; written here, so that the same weights
//! give the same bytes): 8 bytes little-endian header length, the JSON header (`{"__metadata__": {...},
//! name: {"dtype": "F32", "shape": [...], "data_offsets": [a, b]}}`), then the tensors' bytes.
//! `dtype` is `F32`, or `F16` for files written with [`Precision::F16`] (half the size; read
//! back as F32).

use std::collections::BTreeMap;
use std::path::Path;

use safetensors::tensor::{Dtype, SafeTensorError, SafeTensors};
use serde_json::{Value, json};
use tch::Tensor;

use super::{MaskRcnn, NetConfig, ops::to_vec};
use crate::error::{Result, Seg2dError};

/// `__metadata__.format` of a binpick network.
pub const FORMAT: &str = "binpick-maskrcnn";
/// The layout version written.
pub const VERSION: &str = "1";

fn fmt_err(path: &Path, msg: impl Into<String>) -> Seg2dError {
    Seg2dError::Format {
        path: path.display().to_string(),
        msg: msg.into(),
    }
}

/// How a weights file stores its tensors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Precision {
    /// 4 bytes a weight, exact (what training and checkpoints write).
    F32,
    /// 2 bytes a weight: half the file, each weight rounded to 11 significant bits. Read back
    /// as F32.
    F16,
}

impl Precision {
    /// The safetensors dtype name.
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "F32",
            Precision::F16 => "F16",
        }
    }
}

/// Writes the network in F32, with `train` (any JSON, e.g. the step reached) as training state.
pub fn save(net: &MaskRcnn, path: impl AsRef<Path>, train: Option<&Value>) -> Result<()> {
    save_as(net, path, train, Precision::F32)
}

/// [`save`] in the given precision. F16 refuses weights beyond its range (65504).
pub fn save_as(
    net: &MaskRcnn,
    path: impl AsRef<Path>,
    train: Option<&Value>,
    precision: Precision,
) -> Result<()> {
    let path = path.as_ref();
    let vars: BTreeMap<String, Tensor> = net.var_store().variables().into_iter().collect();
    // Written here rather than by `safetensors::serialize`, whose `__metadata__` is a HashMap
    // serialised in a different order each run: the same weights must give the same bytes.
    let mut header = serde_json::Map::new();
    let mut meta = serde_json::Map::new();
    meta.insert("format".into(), json!(FORMAT));
    meta.insert("version".into(), json!(VERSION));
    meta.insert(
        "config".into(),
        json!(serde_json::to_string(net.config()).map_err(|e| fmt_err(path, e.to_string()))?),
    );
    if let Some(t) = train {
        meta.insert("train".into(), json!(t.to_string()));
    }
    header.insert("__metadata__".into(), Value::Object(meta));
    let mut data: Vec<u8> = Vec::new();
    for (name, t) in &vars {
        let v = to_vec(t)?;
        let start = data.len();
        match precision {
            Precision::F32 => {
                for x in &v {
                    data.extend_from_slice(&x.to_le_bytes());
                }
            }
            Precision::F16 => {
                for x in &v {
                    let h = half::f16::from_f32(*x);
                    if !h.is_finite() {
                        return Err(fmt_err(
                            path,
                            format!(
                                "tensor `{name}` holds {x}, beyond F16's range: save it as F32"
                            ),
                        ));
                    }
                    data.extend_from_slice(&h.to_le_bytes());
                }
            }
        }
        header.insert(
            name.clone(),
            json!({"dtype": precision.name(), "shape": t.size(), "data_offsets": [start, data.len()]}),
        );
    }
    let mut h = Value::Object(header).to_string().into_bytes();
    while !h.len().is_multiple_of(8) {
        h.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + h.len() + data.len());
    out.extend_from_slice(&(h.len() as u64).to_le_bytes());
    out.extend_from_slice(&h);
    out.extend_from_slice(&data);
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| Seg2dError::Io {
            path: dir.display().to_string(),
            source,
        })?;
    }
    // Write then rename, so an interrupted save never leaves half a checkpoint.
    let tmp = path.with_extension("partial");
    std::fs::write(&tmp, &out).map_err(|source| Seg2dError::Io {
        path: tmp.display().to_string(),
        source,
    })?;
    std::fs::rename(&tmp, path).map_err(|source| Seg2dError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// The header of a weights file: its config and training state.
pub fn read_header(path: impl AsRef<Path>) -> Result<(NetConfig, Option<Value>)> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| Seg2dError::Io {
        path: path.display().to_string(),
        source,
    })?;
    let (cfg, train, _) = parse(path, &bytes)?;
    Ok((cfg, train))
}

/// [`read_header`] on bytes in memory; `name` names them in errors.
pub fn parse_header(bytes: &[u8], name: &str) -> Result<(NetConfig, Option<Value>)> {
    let (cfg, train, _) = parse(Path::new(name), bytes)?;
    Ok((cfg, train))
}

/// What the safetensors crate's refusal means for a person.
fn describe(e: &SafeTensorError) -> String {
    match e {
        SafeTensorError::HeaderTooSmall => "too short for a safetensors file (truncated?)".into(),
        SafeTensorError::HeaderTooLarge | SafeTensorError::InvalidHeaderLength => {
            "the header length runs past the file (truncated, or not safetensors)".into()
        }
        SafeTensorError::InvalidHeader
        | SafeTensorError::InvalidHeaderStart
        | SafeTensorError::InvalidHeaderDeserialization => {
            "the header is not safetensors JSON: not a safetensors file".into()
        }
        SafeTensorError::MetadataIncompleteBuffer
        | SafeTensorError::InvalidOffset(_)
        | SafeTensorError::TensorInvalidInfo
        | SafeTensorError::ValidationOverflow => {
            format!("the tensors' data does not fit the header ({e:?}; truncated?)")
        }
        other => format!("not a readable safetensors file ({other:?})"),
    }
}

/// The file's safetensors view, and the network configuration and training state of its
/// `__metadata__` (every value a string, as safetensors requires).
fn parse<'a>(path: &Path, bytes: &'a [u8]) -> Result<(NetConfig, Option<Value>, SafeTensors<'a>)> {
    let st = SafeTensors::deserialize(bytes).map_err(|e| fmt_err(path, describe(&e)))?;
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| fmt_err(path, describe(&e)))?;
    let meta = header.metadata().clone().unwrap_or_default();
    if meta.get("format").map(String::as_str) != Some(FORMAT) {
        return Err(fmt_err(
            path,
            "a safetensors file without binpick's network metadata (not written by `binpick train`); its architecture is unknown",
        ));
    }
    let version = meta.get("version").map_or("?", String::as_str);
    if version != VERSION {
        return Err(fmt_err(
            path,
            format!("layout version {version}; this binpick reads version {VERSION}"),
        ));
    }
    let cfg: NetConfig = meta
        .get("config")
        .ok_or_else(|| fmt_err(path, "metadata has no `config`"))
        .and_then(|s| {
            serde_json::from_str(s).map_err(|e| fmt_err(path, format!("metadata `config`: {e}")))
        })?;
    cfg.validate()
        .map_err(|e| fmt_err(path, format!("metadata `config`: {e}")))?;
    let train = meta
        .get("train")
        .map(|s| {
            serde_json::from_str(s).map_err(|e| fmt_err(path, format!("metadata `train`: {e}")))
        })
        .transpose()?;
    Ok((cfg, train, st))
}

/// Loads a weights file: builds the network its metadata describes and fills it. Every tensor
/// must be present, F32 or F16 and of the expected shape, and no other tensor may be in the
/// file.
pub fn load(path: impl AsRef<Path>) -> Result<(MaskRcnn, Option<Value>)> {
    load_with_precision(path).map(|(net, train, _)| (net, train))
}

/// [`load`], and how the file stores its tensors (F16 when any tensor is F16).
pub fn load_with_precision(path: impl AsRef<Path>) -> Result<(MaskRcnn, Option<Value>, Precision)> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| Seg2dError::Io {
        path: path.display().to_string(),
        source,
    })?;
    let (cfg, train, st) = parse(path, &bytes)?;
    let net = MaskRcnn::new(cfg)?;
    let arch = net.config().arch.name();
    let vars = net.var_store().variables();
    let mut names: Vec<&String> = vars.keys().collect();
    names.sort();
    let mut stored = Precision::F32;
    tch::no_grad(|| -> Result<()> {
        for name in names {
            let view = st.tensor(name).map_err(|_| {
                fmt_err(path, format!("tensor `{name}` of the {arch} network is missing: the file does not fit its own architecture"))
            })?;
            let mut t = vars[name].shallow_clone();
            let want = t.size();
            let shape: Vec<i64> = view.shape().iter().map(|&d| d as i64).collect();
            if shape != want {
                return Err(fmt_err(
                    path,
                    format!("tensor `{name}` is {shape:?}; the {arch} network needs {want:?}"),
                ));
            }
            let precision = match view.dtype() {
                Dtype::F32 => Precision::F32,
                Dtype::F16 => Precision::F16,
                other => {
                    return Err(fmt_err(
                        path,
                        format!("tensor `{name}` is {other:?}; binpick reads F32 or F16"),
                    ));
                }
            };
            if precision == Precision::F16 {
                stored = Precision::F16;
            }
            let raw = view.data();
            let v: Vec<f32> = match precision {
                Precision::F32 => raw
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect(),
                Precision::F16 => raw
                    .chunks_exact(2)
                    .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
                    .collect(),
            };
            let v: Vec<f32> = v
                .into_iter()
                // Subnormal weights (below 1.2e-38) change no output, but x86 CPUs compute
                // with them many times slower: read them as zero (see `flush_subnormal`).
                .map(|x| if x.is_subnormal() { 0.0 } else { x })
                .collect();
            if v.iter().any(|x| !x.is_finite()) {
                return Err(fmt_err(
                    path,
                    format!("tensor `{name}` holds NaN or infinite values"),
                ));
            }
            t.f_copy_(&Tensor::from_slice(&v).view(want.as_slice()))
                .map_err(|e| super::tch_err("load", e))?;
        }
        Ok(())
    })?;
    let mut extra: Vec<&String> = st
        .names()
        .into_iter()
        .filter(|n| !vars.contains_key(*n))
        .collect();
    extra.sort();
    if let Some(extra) = extra.first() {
        return Err(fmt_err(
            path,
            format!(
                "tensor `{extra}` belongs to no part of the {arch} network: the file does not fit its own architecture"
            ),
        ));
    }
    Ok((net, train, stored))
}

/// [`load`], refusing a file of another architecture.
pub fn load_expecting(
    path: impl AsRef<Path>,
    arch: super::Arch,
) -> Result<(MaskRcnn, Option<Value>)> {
    let path = path.as_ref();
    let (cfg, _) = read_header(path)?;
    if cfg.arch != arch {
        return Err(fmt_err(
            path,
            format!(
                "weights of the {} network, not the {} one asked for",
                cfg.arch.name(),
                arch.name()
            ),
        ));
    }
    load(path)
}
