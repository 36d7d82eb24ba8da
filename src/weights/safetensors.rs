//! The engine's weights file: safetensors in the reference layout (raw, unfolded tensors,
//! f32 or f16) with string metadata saying what the weights are.

use crate::model::params::{DType, RawTensor, TensorMap};
use safetensors::{Dtype, SafeTensors};
use std::collections::HashMap;

/// Reads every tensor and the metadata. Errors are messages; the caller names the file.
pub fn read(bytes: &[u8]) -> Result<(TensorMap, HashMap<String, String>), String> {
    let (_, meta) = SafeTensors::read_metadata(bytes)
        .map_err(|e| format!("not a valid safetensors file ({e})"))?;
    let st = SafeTensors::deserialize(bytes)
        .map_err(|e| format!("not a valid safetensors file ({e})"))?;
    let mut map = TensorMap::new();
    for (name, view) in st.tensors() {
        let d = view.data();
        let (dtype, data): (DType, Vec<f32>) = match view.dtype() {
            Dtype::F32 => (
                DType::F32,
                d.chunks_exact(4)
                    .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
                    .collect(),
            ),
            Dtype::F16 => (
                DType::F16,
                d.chunks_exact(2)
                    .map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32())
                    .collect(),
            ),
            Dtype::BF16 => (
                DType::BF16,
                d.chunks_exact(2)
                    .map(|b| half::bf16::from_le_bytes([b[0], b[1]]).to_f32())
                    .collect(),
            ),
            Dtype::F64 => (
                DType::F64,
                d.chunks_exact(8)
                    .map(|b| f64::from_le_bytes(b.try_into().unwrap()) as f32)
                    .collect(),
            ),
            other => (DType::Other(format!("{other:?}")), Vec::new()),
        };
        map.insert(
            super::keys::normalise(&name),
            RawTensor {
                dtype,
                shape: view.shape().to_vec(),
                data,
            },
        );
    }
    Ok((map, meta.metadata().clone().unwrap_or_default()))
}

/// Serialises named tensors (f32, or f16 when `f16`) with metadata.
pub fn write(
    tensors: &[(String, Vec<usize>, &[f32])],
    meta: HashMap<String, String>,
    f16: bool,
) -> Result<Vec<u8>, String> {
    let bufs: Vec<Vec<u8>> = tensors
        .iter()
        .map(|(_, _, v)| {
            if f16 {
                v.iter()
                    .flat_map(|x| half::f16::from_f32(*x).to_le_bytes())
                    .collect()
            } else {
                v.iter().flat_map(|x| x.to_le_bytes()).collect()
            }
        })
        .collect();
    let dtype = if f16 { Dtype::F16 } else { Dtype::F32 };
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = tensors
        .iter()
        .zip(&bufs)
        .map(|((name, shape, _), b)| {
            safetensors::tensor::TensorView::new(dtype, shape.clone(), b)
                .map(|v| (name.clone(), v))
                .map_err(|e| e.to_string())
        })
        .collect::<Result<_, _>>()?;
    safetensors::serialize(views, &Some(meta)).map_err(|e| e.to_string())
}
