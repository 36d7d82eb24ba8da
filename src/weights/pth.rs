//! Reader for `torch.save` checkpoints (the zip format PyTorch has written since 1.6):
//! `*/data.pkl` holds the pickled object, `*/data/<key>` the raw storages.

use super::pickle::{self, TensorRef, Value};
use crate::model::params::{DType, RawTensor, TensorMap};
use std::io::Read;

/// What a checkpoint holds besides tensors that the engine can use.
#[derive(Debug, Default)]
pub struct PthExtras {
    /// Terrain labels, if the checkpoint dict carries a `labels` or `classes` list of strings.
    pub labels: Option<Vec<String>>,
}

fn dtype_of(storage_class: &str) -> (DType, usize) {
    match storage_class {
        "FloatStorage" | "float32" | "float" => (DType::F32, 4),
        "HalfStorage" | "float16" | "half" => (DType::F16, 2),
        "BFloat16Storage" | "bfloat16" => (DType::BF16, 2),
        "DoubleStorage" | "float64" | "double" => (DType::F64, 8),
        "LongStorage" => (DType::Other("int64".into()), 8),
        "IntStorage" => (DType::Other("int32".into()), 4),
        "ShortStorage" => (DType::Other("int16".into()), 2),
        "CharStorage" => (DType::Other("int8".into()), 1),
        "ByteStorage" => (DType::Other("uint8".into()), 1),
        "BoolStorage" => (DType::Other("bool".into()), 1),
        other => (DType::Other(other.to_string()), 1),
    }
}

/// Reads a torch.save zip archive into normalised tensors. Errors are messages; the caller
/// adds the file name.
pub fn read(bytes: &[u8]) -> Result<(TensorMap, PthExtras), String> {
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes))
        .map_err(|e| format!("not a readable torch.save zip archive: {e}"))?;
    let pkl_name = (0..zip.len())
        .filter_map(|i| zip.name_for_index(i).map(str::to_string))
        .find(|n| n == "data.pkl" || n.ends_with("/data.pkl"))
        .ok_or("zip archive has no data.pkl: not a torch.save file")?;
    let prefix = pkl_name.trim_end_matches("data.pkl").to_string();
    if let Ok(mut f) = zip.by_name(&format!("{prefix}byteorder")) {
        let mut s = String::new();
        f.read_to_string(&mut s)
            .map_err(|e| format!("reading byteorder: {e}"))?;
        if s.trim() != "little" {
            return Err(format!(
                "checkpoint byte order is {s:?}; only little-endian is supported"
            ));
        }
    }
    let mut pkl = Vec::new();
    zip.by_name(&pkl_name)
        .and_then(|mut f| f.read_to_end(&mut pkl).map_err(Into::into))
        .map_err(|e| format!("reading {pkl_name}: {e}"))?;
    let root = pickle::parse(&pkl).map_err(|e| format!("{pkl_name}: {e}"))?;
    let mut extras = PthExtras::default();
    let dict = find_state_dict(&root, &mut extras)
        .ok_or("no state dict of tensors found in the checkpoint")?;
    let mut storages: std::collections::HashMap<String, Vec<u8>> = Default::default();
    let mut map = TensorMap::new();
    for (k, v) in dict {
        let (Value::Str(name), Value::Tensor(t)) = (k, v) else {
            continue;
        };
        let (dtype, esize) = dtype_of(&t.dtype);
        if !storages.contains_key(&t.storage) {
            let entry = format!("{prefix}data/{}", t.storage);
            let mut buf = Vec::new();
            zip.by_name(&entry)
                .and_then(|mut f| f.read_to_end(&mut buf).map_err(Into::into))
                .map_err(|e| format!("tensor {name}: storage {entry}: {e}"))?;
            storages.insert(t.storage.clone(), buf);
        }
        let data = if dtype.is_float() {
            gather(&storages[&t.storage], t, &dtype, esize)
                .map_err(|e| format!("tensor {name}: {e}"))?
        } else {
            Vec::new()
        };
        map.insert(
            super::keys::normalise(name),
            RawTensor {
                dtype,
                shape: t.shape.clone(),
                data,
            },
        );
    }
    Ok((map, extras))
}

/// Finds the state dict: the root itself when it maps names to tensors, else the value
/// under `state_dict`, `model`, `model_state_dict`, `net` or `state`.
fn find_state_dict<'a>(v: &'a Value, extras: &mut PthExtras) -> Option<&'a [(Value, Value)]> {
    let Value::Dict(d) = v else { return None };
    for (k, val) in d {
        if let (Value::Str(k), Value::List(items)) = (k, val) {
            if k == "labels" || k == "classes" {
                let l: Option<Vec<String>> = items
                    .iter()
                    .map(|x| {
                        if let Value::Str(s) = x {
                            Some(s.clone())
                        } else {
                            None
                        }
                    })
                    .collect();
                extras.labels = l;
            }
        }
    }
    if d.iter().any(|(_, v)| matches!(v, Value::Tensor(_))) {
        return Some(d);
    }
    for want in ["state_dict", "model", "model_state_dict", "net", "state"] {
        for (k, val) in d {
            if *k == Value::Str(want.into()) {
                if let Some(s) = find_state_dict(val, extras) {
                    return Some(s);
                }
            }
        }
    }
    None
}

/// Reads a (possibly strided) tensor out of its storage bytes as f32.
fn gather(storage: &[u8], t: &TensorRef, dtype: &DType, esize: usize) -> Result<Vec<f32>, String> {
    let n: usize = t.shape.iter().product();
    if n == 0 {
        return Ok(Vec::new());
    }
    let last = t.offset
        + t.shape
            .iter()
            .zip(&t.stride)
            .map(|(s, st)| (s - 1) * st)
            .sum::<usize>();
    if (last + 1) * esize > storage.len() {
        return Err(format!(
            "storage holds {} bytes, the tensor needs {}: file truncated?",
            storage.len(),
            (last + 1) * esize
        ));
    }
    let read = |i: usize| -> f32 {
        let b = &storage[i * esize..(i + 1) * esize];
        match dtype {
            DType::F32 => f32::from_le_bytes(b.try_into().unwrap()),
            DType::F16 => half::f16::from_le_bytes(b.try_into().unwrap()).to_f32(),
            DType::BF16 => half::bf16::from_le_bytes(b.try_into().unwrap()).to_f32(),
            DType::F64 => f64::from_le_bytes(b.try_into().unwrap()) as f32,
            DType::Other(_) => f32::NAN,
        }
    };
    let mut out = Vec::with_capacity(n);
    let mut idx = vec![0usize; t.shape.len()];
    for _ in 0..n {
        let off = t.offset + idx.iter().zip(&t.stride).map(|(i, s)| i * s).sum::<usize>();
        out.push(read(off));
        for d in (0..idx.len()).rev() {
            idx[d] += 1;
            if idx[d] < t.shape[d] {
                break;
            }
            idx[d] = 0;
        }
    }
    Ok(out)
}
