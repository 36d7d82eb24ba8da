//! Reader for `torch.save` checkpoints (the zip format PyTorch has written since 1.6):
//! `*/data.pkl` holds the pickled object, `*/data/<key>` the raw storages.
//!
//! The pickle is read by [`super::pickle`] (see its threat model: allow-listed globals,
//! bounded depth, memo, stack and decoded bytes). This module adds the archive's half:
//!
//! - **Zip bombs**: every entry is inflated with its declared size as a hard cap (an entry
//!   that inflates to more, or less, is an error as soon as it does), the pickle entry may
//!   declare at most [`MAX_PICKLE_BYTES`], and all entries together at most
//!   [`inflate_budget`] (proportional to the archive's size, at most [`MAX_INFLATED_BYTES`]).
//! - **Shapes, strides and offsets**: every product and sum that locates a tensor's last
//!   element is checked arithmetic; the storage entry's declared size is checked against it
//!   *before* the storage is inflated; and the decoded tensors together may hold at most
//!   [`decoded_budget`] bytes, so a shape of 2⁴⁰ with stride 0 over a 4-byte storage is
//!   refused, not allocated.

use super::pickle::{self, TensorRef, Value};
use crate::model::params::{DType, RawTensor, TensorMap};
use std::io::Read;

/// What a checkpoint holds besides tensors that the engine can use.
#[derive(Debug, Default)]
pub struct PthExtras {
    /// Terrain labels, if the checkpoint dict carries a `labels` or `classes` list of strings.
    pub labels: Option<Vec<String>>,
}

/// Most bytes the pickle entry (`data.pkl`) may declare.
pub const MAX_PICKLE_BYTES: u64 = 64 << 20;
/// Most bytes all entries of one archive may inflate to.
pub const MAX_INFLATED_BYTES: u64 = crate::io::WEIGHTS.max_bytes;

/// How much an archive of `len` bytes may inflate to: 32× its size plus 64 MiB (torch.save
/// stores entries uncompressed; a re-zipped checkpoint of floats shrinks far less than 32×),
/// at most [`MAX_INFLATED_BYTES`].
pub fn inflate_budget(len: usize) -> u64 {
    (len as u64)
        .saturating_mul(32)
        .saturating_add(64 << 20)
        .min(MAX_INFLATED_BYTES)
}

/// How many bytes of f32 the tensors of an archive of `len` bytes may decode to: 4× its
/// size (f16 storages double when widened to f32) plus 64 MiB.
pub fn decoded_budget(len: usize) -> u64 {
    (len as u64).saturating_mul(4).saturating_add(64 << 20)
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

/// Reads entry `name` of at most `cap` declared bytes, inflating no more than it declares and
/// charging it to `budget`.
fn read_entry(
    zip: &mut zip::ZipArchive<std::io::Cursor<&[u8]>>,
    name: &str,
    cap: u64,
    budget: &mut u64,
) -> Result<Vec<u8>, String> {
    let f = zip
        .by_name(name)
        .map_err(|e| format!("entry {}: {e}", crate::error::quote(name)))?;
    let declared = f.size();
    if declared > cap {
        return Err(format!(
            "entry {} declares {}, over the limit of {}",
            crate::error::quote(name),
            crate::io::fmt_bytes(declared),
            crate::io::fmt_bytes(cap)
        ));
    }
    if declared > *budget {
        return Err(format!(
            "entries inflate to more than {} in all (zip bomb?): refused at {}",
            crate::io::fmt_bytes(MAX_INFLATED_BYTES.min(*budget + declared)),
            crate::error::quote(name)
        ));
    }
    *budget -= declared;
    let mut buf = Vec::with_capacity(declared as usize);
    f.take(declared + 1)
        .read_to_end(&mut buf)
        .map_err(|e| format!("entry {}: {e}", crate::error::quote(name)))?;
    if buf.len() as u64 != declared {
        let got = if buf.len() as u64 > declared {
            format!("more than the {declared} bytes it declares (zip bomb?)")
        } else {
            format!("{} bytes, not the {declared} it declares", buf.len())
        };
        return Err(format!(
            "entry {} inflates to {got}: refused",
            crate::error::quote(name)
        ));
    }
    Ok(buf)
}

/// Reads a torch.save zip archive into normalised tensors. Errors are messages; the caller
/// adds the file name.
pub fn read(bytes: &[u8]) -> Result<(TensorMap, PthExtras), String> {
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes))
        .map_err(|e| format!("not a readable torch.save zip archive: {e}"))?;
    let mut inflate_left = inflate_budget(bytes.len());
    let mut decode_left = decoded_budget(bytes.len());
    let pkl_name = (0..zip.len())
        .filter_map(|i| zip.name_for_index(i).map(str::to_string))
        .find(|n| n == "data.pkl" || n.ends_with("/data.pkl"))
        .ok_or("zip archive has no data.pkl: not a torch.save file")?;
    let prefix = pkl_name.trim_end_matches("data.pkl").to_string();
    let byteorder = format!("{prefix}byteorder");
    if zip.index_for_name(&byteorder).is_some() {
        let b = read_entry(&mut zip, &byteorder, 64, &mut inflate_left)?;
        let s = String::from_utf8_lossy(&b);
        if s.trim() != "little" {
            return Err(format!(
                "checkpoint byte order is {}; only little-endian is supported",
                crate::error::quote(&s)
            ));
        }
    }
    let pkl = read_entry(&mut zip, &pkl_name, MAX_PICKLE_BYTES, &mut inflate_left)?;
    let root =
        pickle::parse(&pkl).map_err(|e| format!("{}: {e}", crate::error::quote(&pkl_name)))?;
    let mut extras = PthExtras::default();
    let dict = find_state_dict(&root, &mut extras)
        .ok_or("no state dict of tensors found in the checkpoint")?;
    let mut storages: std::collections::HashMap<String, Vec<u8>> = Default::default();
    let mut map = TensorMap::new();
    for (k, v) in dict {
        let (Value::Str(name), Value::Tensor(t)) = (k, v) else {
            continue;
        };
        let qname = crate::error::quote(name);
        let (dtype, esize) = dtype_of(&t.dtype);
        let data = if dtype.is_float() {
            let entry = format!("{prefix}data/{}", t.storage);
            let n = elements(t).map_err(|e| format!("tensor {qname}: {e}"))?;
            let out_bytes = (n as u64).saturating_mul(4);
            if out_bytes > decode_left {
                return Err(format!(
                    "tensor {qname}: {n} elements would take the decoded tensors past {} (shape {:?} over a smaller storage?): refused",
                    crate::io::fmt_bytes(decoded_budget(bytes.len())),
                    t.shape
                ));
            }
            decode_left -= out_bytes;
            if !storages.contains_key(&t.storage) {
                // The bounds are checked against the declared size before inflating.
                let declared = zip.by_name(&entry).map(|f| f.size()).map_err(|e| {
                    format!(
                        "tensor {qname}: storage {}: {e}",
                        crate::error::quote(&entry)
                    )
                })?;
                bounds(t, esize, declared).map_err(|e| format!("tensor {qname}: {e}"))?;
                let buf = read_entry(&mut zip, &entry, MAX_INFLATED_BYTES, &mut inflate_left)
                    .map_err(|e| format!("tensor {qname}: {e}"))?;
                storages.insert(t.storage.clone(), buf);
            }
            gather(&storages[&t.storage], t, &dtype, esize)
                .map_err(|e| format!("tensor {qname}: {e}"))?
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
/// under `state_dict`, `model`, `model_state_dict`, `net` or `state` (recursion bounded by
/// the pickle's nesting cap).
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

/// The number of elements of `t` (checked product of its shape).
fn elements(t: &TensorRef) -> Result<usize, String> {
    t.shape
        .iter()
        .try_fold(1usize, |a, &s| a.checked_mul(s))
        .ok_or_else(|| format!("shape {:?} has more elements than fit in memory", t.shape))
}

/// The storage index one past the last element `t` reads (0 for an empty tensor), in checked
/// arithmetic.
fn end_index(t: &TensorRef) -> Result<usize, String> {
    if elements(t)? == 0 {
        return Ok(0);
    }
    let overflow = || {
        format!(
            "offset {} with shape {:?} and stride {:?} overflows",
            t.offset, t.shape, t.stride
        )
    };
    let mut last = t.offset;
    for (s, st) in t.shape.iter().zip(&t.stride) {
        let span = (s - 1).checked_mul(*st).ok_or_else(overflow)?;
        last = last.checked_add(span).ok_or_else(overflow)?;
    }
    last.checked_add(1).ok_or_else(overflow)
}

/// Checks that every element of `t` lies in a storage of `storage_bytes`.
fn bounds(t: &TensorRef, esize: usize, storage_bytes: u64) -> Result<(), String> {
    let end = end_index(t)?;
    let need = (end as u64)
        .checked_mul(esize as u64)
        .ok_or_else(|| format!("offset and strides of shape {:?} overflow", t.shape))?;
    if need > storage_bytes {
        return Err(format!(
            "storage holds {storage_bytes} bytes, the tensor (offset {}, shape {:?}, stride {:?}) needs {need}: file truncated or forged?",
            t.offset, t.shape, t.stride
        ));
    }
    Ok(())
}

/// Reads a (possibly strided) tensor out of its storage bytes as f32.
fn gather(storage: &[u8], t: &TensorRef, dtype: &DType, esize: usize) -> Result<Vec<f32>, String> {
    let n = elements(t)?;
    if n == 0 {
        return Ok(Vec::new());
    }
    bounds(t, esize, storage.len() as u64)?;
    // In bounds from here: every offset below is at most end_index − 1.
    let read = |i: usize| -> f32 {
        let b = &storage[i * esize..(i + 1) * esize];
        match dtype {
            DType::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            DType::F16 => half::f16::from_le_bytes([b[0], b[1]]).to_f32(),
            DType::BF16 => half::bf16::from_le_bytes([b[0], b[1]]).to_f32(),
            DType::F64 => {
                let mut a = [0u8; 8];
                a.copy_from_slice(b);
                f64::from_le_bytes(a) as f32
            }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn t(offset: usize, shape: &[usize], stride: &[usize]) -> TensorRef {
        TensorRef {
            storage: "0".into(),
            dtype: "FloatStorage".into(),
            offset,
            shape: shape.to_vec(),
            stride: stride.to_vec(),
        }
    }

    #[test]
    fn bounds_use_checked_arithmetic() {
        assert_eq!(end_index(&t(0, &[2, 3], &[3, 1])).unwrap(), 6);
        assert_eq!(end_index(&t(1, &[0, 3], &[3, 1])).unwrap(), 0);
        assert!(bounds(&t(0, &[2, 3], &[3, 1]), 4, 24).is_ok());
        assert!(bounds(&t(0, &[2, 3], &[3, 1]), 4, 23).is_err());
        let e = bounds(&t(0, &[3], &[1 << 61]), 4, 1 << 20).unwrap_err();
        assert!(e.contains("overflow"), "{e}");
        let e = bounds(&t((1 << 62) - 1, &[1], &[1]), 4, 1 << 20).unwrap_err();
        assert!(e.contains("overflow"), "{e}");
        assert!(elements(&t(0, &[1 << 40, 1 << 40], &[0, 0])).is_err());
        // Stride 0 over one element is in bounds; the decoded-bytes budget refuses its size.
        assert!(bounds(&t(0, &[1 << 40], &[0]), 4, 4).is_ok());
    }
}
