//! Weights files: readers for `torch.save` checkpoints and safetensors (reference layout or
//! the engine's own file), the engine's writer, and the built-in default.
//!
//! Readers ([`pth`], [`safetensors`]) only turn bytes into named tensors; checking them
//! against the network's contract is [`crate::model::params::Params::from_tensors`].
//!
//! Every weights file is untrusted input. What the readers promise (see [`pickle`] and
//! [`pth`] for the threat model): a file is read only if it is a regular file of at most
//! [`crate::io::WEIGHTS`] bytes; a `.pth` is unpickled like `torch.load(weights_only=True)`
//! (an allow-list of globals, nothing executed) with bounded depth, memory and inflation;
//! safetensors headers are checked by the `safetensors` crate; every tensor's size is
//! checked before it is allocated; and each problem is an error naming the file and the
//! tensor, never a panic.

pub mod keys;
pub mod pickle;
pub mod pth;
pub mod safetensors;

use crate::error::{Error, Result};
use crate::model::{config::DEFAULT_INPUT, HeadSpec, Params};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The `format` metadata value of the engine's files.
pub const FORMAT: &str = "rsnet";
/// The current format version.
pub const FORMAT_VERSION: u32 = 1;
/// The bundled default, relative to the repository (or install) root.
pub const DEFAULT_FILE: &str = "weights/rsnet-default.safetensors";
/// Seed of the built-in untrained initialisation used while no trained default is bundled.
pub const DEFAULT_SEED: u32 = 0;

/// What a weights file says about itself.
#[derive(Clone, Debug, serde::Serialize)]
pub struct WeightsMeta {
    /// Terrain class names, one per output of the terrain head.
    pub labels: Option<Vec<String>>,
    /// Whether these are trained weights (false for seeded initialisations).
    pub trained: bool,
    /// Where they came from (a checkpoint path, "seeded-v1 seed N", a training run).
    pub source: String,
    /// Input side the network runs at.
    pub input_size: usize,
    /// Extra metadata keys the file carries (kept when converting).
    #[serde(skip)]
    pub extra: HashMap<String, String>,
}

/// Parameters plus what they are.
#[derive(Clone, Debug)]
pub struct Weights {
    /// The parameters.
    pub params: Params,
    /// The metadata.
    pub meta: WeightsMeta,
    /// Where they were loaded from (a path, or "built-in").
    pub origin: String,
}

/// Which container a file is.
enum Container {
    TorchZip,
    LegacyTorch,
    Safetensors,
}

fn sniff(bytes: &[u8]) -> Container {
    if bytes.starts_with(b"PK\x03\x04") {
        Container::TorchZip
    } else if bytes.starts_with(&[0x80, 0x02, 0x8a, 0x0a]) {
        Container::LegacyTorch
    } else {
        Container::Safetensors
    }
}

/// Loads weights from a `.pth`/`.pt` (torch.save zip), a reference-layout safetensors, or
/// an engine file. `labels` overrides the labels stored with the weights. Every problem is
/// an [`Error::Weights`] naming the file (and the tensor, where there is one).
pub fn load(path: &Path, labels: Option<Vec<String>>) -> Result<Weights> {
    let bytes = crate::io::read_limited(path, &crate::io::WEIGHTS)?;
    if bytes.is_empty() {
        return Err(Error::weights(path, "file is empty"));
    }
    let (map, mut meta_kv, file_labels) = match sniff(&bytes) {
        Container::TorchZip => {
            let (map, extras) = pth::read(&bytes).map_err(|m| Error::weights(path, m))?;
            (map, HashMap::new(), extras.labels)
        }
        Container::LegacyTorch => {
            return Err(Error::weights(
                path,
                "legacy torch.save format (PyTorch < 1.6 or _use_new_zipfile_serialization=False) is not supported; \
                 re-save it with a current PyTorch",
            ))
        }
        Container::Safetensors => {
            let (map, kv) = safetensors::read(&bytes).map_err(|m| {
                Error::weights(path, format!("neither a torch.save zip archive nor a safetensors file: {m}"))
            })?;
            let labels = match kv.get("labels") {
                Some(s) if !s.is_empty() => Some(
                    serde_json::from_str::<Vec<String>>(s)
                        .map_err(|e| Error::weights(path, format!("metadata labels is not a JSON list of strings: {e}")))?,
                ),
                _ => None,
            };
            (map, kv, labels)
        }
    };
    if let Some(v) = meta_kv.get("format_version") {
        if meta_kv.get("format").map(String::as_str) == Some(FORMAT)
            && v.parse::<u32>().ok() != Some(FORMAT_VERSION)
        {
            return Err(Error::weights(
                path,
                format!(
                    "format_version {} is not supported (this build reads {FORMAT_VERSION})",
                    crate::error::quote(v)
                ),
            ));
        }
    }
    let params = Params::from_tensors(&map, path)?;
    let labels = resolve_labels(path, params.heads(), labels.or(file_labels))?;
    let trained = meta_kv.get("trained").map(|t| t == "true").unwrap_or(true);
    let source = meta_kv
        .remove("source")
        .unwrap_or_else(|| path.display().to_string());
    for k in [
        "format",
        "format_version",
        "labels",
        "trained",
        "input_size",
        "heads",
    ] {
        meta_kv.remove(k);
    }
    Ok(Weights {
        meta: WeightsMeta {
            labels,
            trained,
            source,
            input_size: params.input_size,
            extra: meta_kv,
        },
        params,
        origin: path.display().to_string(),
    })
}

/// Checks labels against the terrain head: one per class, none without a head.
/// Without labels a terrain head's classes are named `class_0`, `class_1`, … .
fn resolve_labels(
    path: &Path,
    heads: HeadSpec,
    labels: Option<Vec<String>>,
) -> Result<Option<Vec<String>>> {
    match (heads.terrain, labels) {
        (None, None) => Ok(None),
        (None, Some(l)) => Err(Error::weights(
            path,
            format!(
                "{} labels given but the weights have no terrain head",
                l.len()
            ),
        )),
        (Some(k), None) => Ok(Some((0..k).map(|i| format!("class_{i}")).collect())),
        (Some(k), Some(l)) if l.len() != k => Err(Error::weights(
            path,
            format!(
                "{} labels ({}) but the terrain head (head_terrain.6.weight) has {k} outputs",
                l.len(),
                crate::error::quote_list(&l)
            ),
        )),
        (Some(_), Some(l)) => {
            if l.iter().any(|s| s.trim().is_empty()) {
                return Err(Error::weights(path, "a label is empty"));
            }
            Ok(Some(l))
        }
    }
}

/// Writes the engine's file (atomically): reference-layout tensors, f32 or f16, with
/// format, version, input size, labels, source and the trained flag as metadata.
pub fn save(path: &Path, w: &Weights, f16: bool) -> Result<()> {
    let mut meta = w.meta.extra.clone();
    meta.insert("format".into(), FORMAT.into());
    meta.insert("format_version".into(), FORMAT_VERSION.to_string());
    meta.insert("input_size".into(), w.params.input_size.to_string());
    meta.insert("trained".into(), w.meta.trained.to_string());
    meta.insert("source".into(), w.meta.source.clone());
    let h = w.params.heads();
    let heads: Vec<&str> = [
        h.terrain.map(|_| "terrain"),
        h.friction.then_some("friction"),
    ]
    .into_iter()
    .flatten()
    .collect();
    meta.insert("heads".into(), heads.join(","));
    if let Some(l) = &w.meta.labels {
        meta.insert(
            "labels".into(),
            serde_json::to_string(l).expect("strings serialise"),
        );
    }
    let bytes =
        safetensors::write(&w.params.to_named(), meta, f16).map_err(|m| Error::weights(path, m))?;
    crate::io::write_atomic(path, &bytes)
}

/// The seeded, untrained initialisation (no heads) marked as such.
pub fn seeded(seed: u32, input_size: usize) -> Result<Weights> {
    let params = Params::seeded(seed, input_size, HeadSpec::default())?;
    Ok(Weights {
        meta: WeightsMeta {
            labels: None,
            trained: false,
            source: format!("seeded-v1 seed {seed} (untrained)"),
            input_size,
            extra: HashMap::new(),
        },
        params,
        origin: "built-in".into(),
    })
}

/// Where the bundled default file is looked for: only `$RSNET_WEIGHTS_DIR` when that is
/// set; otherwise the current directory, next to the executable (and two levels up, for
/// `target/release/rsnet`), and the source tree this binary was built from.
pub fn default_candidates() -> Vec<PathBuf> {
    let mut v = Vec::new();
    if let Some(d) = std::env::var_os("RSNET_WEIGHTS_DIR") {
        v.push(PathBuf::from(d).join("rsnet-default.safetensors"));
        return v;
    }
    v.push(PathBuf::from(DEFAULT_FILE));
    if let Ok(exe) = std::env::current_exe() {
        if let Some(dir) = exe.parent() {
            v.push(dir.join(DEFAULT_FILE));
            v.push(dir.join("../..").join(DEFAULT_FILE));
        }
    }
    v.push(Path::new(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_FILE));
    v
}

/// The bundled default: the trained file when one is found, else the seeded untrained
/// initialisation (the caller says so: its `trained` is false).
pub fn load_default() -> Result<Weights> {
    match default_candidates().into_iter().find(|p| p.is_file()) {
        Some(p) => load(&p, None),
        None => seeded(DEFAULT_SEED, DEFAULT_INPUT),
    }
}
