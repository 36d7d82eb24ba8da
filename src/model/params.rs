//! RS-Net's parameters, typed, in PyTorch's layouts (OIHW convolutions, [out, in] linears),
//! with the reference state-dict names of SPEC §1. Readers produce a [`TensorMap`]; this
//! module checks it against the expected names and shapes and builds [`Params`].

use super::config::*;
use crate::error::{Error, Result};
use crate::rng::{fnv1a32, hash4, unit_f32};
use std::collections::BTreeMap;
use std::path::Path;

/// Element type of a tensor as stored in a file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DType {
    /// 32-bit float.
    F32,
    /// IEEE half.
    F16,
    /// bfloat16.
    BF16,
    /// 64-bit float.
    F64,
    /// Anything else (integers, bools): named as the file names it.
    Other(String),
}

impl DType {
    /// Whether values of this type can be used as weights.
    pub fn is_float(&self) -> bool {
        !matches!(self, DType::Other(_))
    }
}

/// A tensor read from a file: its stored type and shape, and its values as f32
/// (empty for non-float types, which are never used as weights).
#[derive(Clone, Debug)]
pub struct RawTensor {
    /// Stored element type.
    pub dtype: DType,
    /// Shape (row-major).
    pub shape: Vec<usize>,
    /// Values converted to f32 (only for float types).
    pub data: Vec<f32>,
}

/// Tensors by (normalised) reference name.
pub type TensorMap = BTreeMap<String, RawTensor>;

/// BatchNorm parameters and running statistics (inference).
#[derive(Clone, Debug)]
pub struct BatchNorm {
    /// γ.
    pub weight: Vec<f32>,
    /// β.
    pub bias: Vec<f32>,
    /// Running mean.
    pub mean: Vec<f32>,
    /// Running variance.
    pub var: Vec<f32>,
}

/// A convolution's weight (OIHW) and optional bias.
#[derive(Clone, Debug)]
pub struct Conv {
    /// Weight values, OIHW row-major.
    pub weight: Vec<f32>,
    /// [out, in, kh, kw].
    pub shape: [usize; 4],
    /// Bias (reduce1/reduce2 only).
    pub bias: Option<Vec<f32>>,
}

/// A fully connected layer, weight [out, in].
#[derive(Clone, Debug)]
pub struct Linear {
    /// Weight values, [out, in] row-major.
    pub weight: Vec<f32>,
    /// Output width.
    pub out: usize,
    /// Input width.
    pub inp: usize,
    /// Bias, length `out`.
    pub bias: Vec<f32>,
}

/// One dense layer: norm1 → ReLU → conv1 (1×1) → norm2 → ReLU → conv2 (3×3).
#[derive(Clone, Debug)]
pub struct DenseLayer {
    /// BN over the layer's input channels.
    pub norm1: BatchNorm,
    /// 1×1 conv, in → 128.
    pub conv1: Conv,
    /// BN over the bottleneck.
    pub norm2: BatchNorm,
    /// 3×3 conv, 128 → 32.
    pub conv2: Conv,
}

/// A task head: Linear 1550→512, GELU, Linear 512→128, GELU, Linear 128→K.
#[derive(Clone, Debug)]
pub struct Head {
    /// The three linears in order.
    pub layers: [Linear; 3],
}

impl Head {
    /// Output width K.
    pub fn outputs(&self) -> usize {
        self.layers[2].out
    }
}

/// All parameters the engine uses, in PyTorch layout.
#[derive(Clone, Debug)]
pub struct Params {
    /// Input side the parameters were built for (from fc1's width).
    pub input_size: usize,
    /// conv0 (7×7 s2, no bias).
    pub conv0: Conv,
    /// norm0.
    pub norm0: BatchNorm,
    /// denseblock1.denselayer1..6.
    pub block1: Vec<DenseLayer>,
    /// transition1.norm.
    pub trans_norm: BatchNorm,
    /// transition1.conv (1×1, 256 → 128).
    pub trans_conv: Conv,
    /// denseblock2.denselayer1..12.
    pub block2: Vec<DenseLayer>,
    /// reduce1 (3×3, 160 → 64, bias).
    pub reduce1: Conv,
    /// reduce2 (3×3, 64 → 9, bias).
    pub reduce2: Conv,
    /// fc1 (flatten → 1550).
    pub fc1: Linear,
    /// fc2 (1550 → 1550).
    pub fc2: Linear,
    /// Terrain head (softmax over K labels), if present.
    pub terrain: Option<Head>,
    /// Friction head (K = 1), if present.
    pub friction: Option<Head>,
}

/// Which heads a parameter set carries, and the terrain head's width.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct HeadSpec {
    /// Terrain classes (None: no terrain head).
    pub terrain: Option<usize>,
    /// Whether a friction head is present.
    pub friction: bool,
}

/// The seeded initialisation "seeded-v1" of one named tensor (identical to
/// `python/seeded.py`): element i of `key` is a function of (seed, fnv1a32(key), i), mapped
/// by what the tensor is (BN statistics and affine, conv/linear weight, bias).
pub fn seeded_tensor(seed: u32, key: &str, shape: &[usize]) -> Vec<f32> {
    let mut parts = key.rsplit('.');
    let leaf = parts.next().unwrap_or("");
    let is_norm = parts.next().unwrap_or("").starts_with("norm");
    let fan_in: usize = shape.get(1..).map(|s| s.iter().product()).unwrap_or(1);
    let bound = (6.0f32 / fan_in as f32).sqrt();
    let map: fn(f32, f32) -> f32 = match leaf {
        "running_var" => |u, _| 0.5 + u,
        "running_mean" => |u, _| 0.2f32 * u - 0.1f32,
        "weight" if is_norm => |u, _| 0.5 + u,
        "bias" if is_norm => |u, _| 0.2f32 * u - 0.1f32,
        "weight" => |u, bound| (2.0f32 * u - 1.0f32) * bound,
        _ => |u, _| 0.1f32 * u - 0.05f32,
    };
    let id = fnv1a32(key);
    let n: usize = shape.iter().product();
    (0..n)
        .map(|i| map(unit_f32(hash4(seed, id, i as u32, 0)), bound))
        .collect()
}

/// Every tensor the engine needs, with its shape, for an input size and head set:
/// the contract of SPEC §1's reference layout.
pub fn expected_tensors(input_size: usize, heads: HeadSpec) -> Result<Vec<(String, Vec<usize>)>> {
    let shapes = Shapes::for_input(input_size)?;
    let mut v: Vec<(String, Vec<usize>)> = Vec::new();
    let bn = |v: &mut Vec<(String, Vec<usize>)>, p: &str, c: usize| {
        for leaf in ["weight", "bias", "running_mean", "running_var"] {
            v.push((format!("{p}.{leaf}"), vec![c]));
        }
    };
    v.push(("backbone.conv0.weight".into(), vec![STEM_CH, 3, 7, 7]));
    bn(&mut v, "backbone.norm0", STEM_CH);
    let dense = |v: &mut Vec<(String, Vec<usize>)>, block: usize, layers: usize, c0: usize| {
        for l in 0..layers {
            let p = format!("backbone.denseblock{block}.denselayer{}", l + 1);
            let cin = dense_in_ch(c0, l);
            bn(v, &format!("{p}.norm1"), cin);
            v.push((format!("{p}.conv1.weight"), vec![BOTTLENECK, cin, 1, 1]));
            bn(v, &format!("{p}.norm2"), BOTTLENECK);
            v.push((format!("{p}.conv2.weight"), vec![GROWTH, BOTTLENECK, 3, 3]));
        }
    };
    dense(&mut v, 1, BLOCK1_LAYERS, STEM_CH);
    bn(&mut v, "backbone.transition1.norm", BLOCK1_CH);
    v.push((
        "backbone.transition1.conv.weight".into(),
        vec![TRANS1_CH, BLOCK1_CH, 1, 1],
    ));
    dense(&mut v, 2, BLOCK2_LAYERS, TRANS1_CH);
    v.push(("reduce1.weight".into(), vec![REDUCE1_CH, FUSE_CH, 3, 3]));
    v.push(("reduce1.bias".into(), vec![REDUCE1_CH]));
    v.push(("reduce2.weight".into(), vec![REDUCE2_CH, REDUCE1_CH, 3, 3]));
    v.push(("reduce2.bias".into(), vec![REDUCE2_CH]));
    v.push(("fc1.weight".into(), vec![BANDS, shapes.flatten()]));
    v.push(("fc1.bias".into(), vec![BANDS]));
    v.push(("fc2.weight".into(), vec![BANDS, BANDS]));
    v.push(("fc2.bias".into(), vec![BANDS]));
    let head = |v: &mut Vec<(String, Vec<usize>)>, name: &str, k: usize| {
        let dims = [BANDS, HEAD_HIDDEN[0], HEAD_HIDDEN[1], k];
        for (i, idx) in [0, 3, 6].iter().enumerate() {
            v.push((format!("{name}.{idx}.weight"), vec![dims[i + 1], dims[i]]));
            v.push((format!("{name}.{idx}.bias"), vec![dims[i + 1]]));
        }
    };
    if let Some(k) = heads.terrain {
        head(&mut v, "head_terrain", k);
    }
    if heads.friction {
        head(&mut v, "head_friction", 1);
    }
    Ok(v)
}

impl Params {
    /// Parameters with the seeded initialisation (untrained), for tests, benchmarks and the
    /// built-in default when no trained weights are bundled.
    pub fn seeded(seed: u32, input_size: usize, heads: HeadSpec) -> Result<Params> {
        let mut map = TensorMap::new();
        for (k, shape) in expected_tensors(input_size, heads)? {
            let data = seeded_tensor(seed, &k, &shape);
            map.insert(
                k,
                RawTensor {
                    dtype: DType::F32,
                    shape,
                    data,
                },
            );
        }
        Params::from_tensors(&map, Path::new("<seeded>"))
    }

    /// Heads present in `map`, and the input size its fc1 fits. Errors name `path`.
    pub fn detect(map: &TensorMap, path: &Path) -> Result<(usize, HeadSpec)> {
        let fc1 = map.get("fc1.weight").ok_or_else(|| {
            Error::weights(
                path,
                "missing tensor fc1.weight (is this an RS-Net checkpoint?)",
            )
        })?;
        if fc1.shape.len() != 2 || fc1.shape[0] != BANDS {
            return Err(Error::weights(
                path,
                format!(
                    "tensor fc1.weight has shape {:?}, expected [{BANDS}, 9·s²]",
                    fc1.shape
                ),
            ));
        }
        let input = Shapes::input_for_flatten(fc1.shape[1])
            .map_err(|e| Error::weights(path, format!("tensor fc1.weight: {e}")))?;
        let terrain = match map.get("head_terrain.6.weight") {
            Some(t) if t.shape.len() == 2 => Some(t.shape[0]),
            Some(t) => {
                return Err(Error::weights(
                    path,
                    format!("tensor head_terrain.6.weight has shape {:?}", t.shape),
                ))
            }
            None => None,
        };
        let friction = map.contains_key("head_friction.6.weight");
        if map.keys().any(|k| k.starts_with("head_terrain.")) && terrain.is_none() {
            return Err(Error::weights(
                path,
                "head_terrain is incomplete: missing tensor head_terrain.6.weight",
            ));
        }
        if map.keys().any(|k| k.starts_with("head_friction.")) && !friction {
            return Err(Error::weights(
                path,
                "head_friction is incomplete: missing tensor head_friction.6.weight",
            ));
        }
        Ok((input, HeadSpec { terrain, friction }))
    }

    /// Builds the parameters from named tensors, checking that every expected tensor is
    /// present, floating point, of the right shape and finite. Extra tensors are ignored.
    pub fn from_tensors(map: &TensorMap, path: &Path) -> Result<Params> {
        let (input_size, heads) = Params::detect(map, path)?;
        if heads.terrain == Some(0) {
            return Err(Error::weights(
                path,
                "tensor head_terrain.6.weight has 0 classes",
            ));
        }
        for (k, shape) in expected_tensors(input_size, heads)? {
            let t = map
                .get(&k)
                .ok_or_else(|| Error::weights(path, format!("missing tensor {k}")))?;
            if !t.dtype.is_float() {
                return Err(Error::weights(
                    path,
                    format!("tensor {k} has non-float dtype {:?}; weights must be f32, f16, bf16 or f64", t.dtype),
                ));
            }
            if t.shape != shape {
                return Err(Error::weights(
                    path,
                    format!("tensor {k} has shape {:?}, expected {shape:?}", t.shape),
                ));
            }
            if let Some(i) = t.data.iter().position(|x| !x.is_finite()) {
                return Err(Error::weights(
                    path,
                    format!(
                        "tensor {k} has a non-finite value ({}) at index {i}",
                        t.data[i]
                    ),
                ));
            }
        }
        let get = |k: &str| map[k].data.clone();
        let bn = |p: &str| BatchNorm {
            weight: get(&format!("{p}.weight")),
            bias: get(&format!("{p}.bias")),
            mean: get(&format!("{p}.running_mean")),
            var: get(&format!("{p}.running_var")),
        };
        let conv = |p: &str, bias: bool| {
            let t = &map[&format!("{p}.weight")];
            Conv {
                weight: t.data.clone(),
                shape: [t.shape[0], t.shape[1], t.shape[2], t.shape[3]],
                bias: bias.then(|| get(&format!("{p}.bias"))),
            }
        };
        let linear = |p: &str| {
            let t = &map[&format!("{p}.weight")];
            Linear {
                weight: t.data.clone(),
                out: t.shape[0],
                inp: t.shape[1],
                bias: get(&format!("{p}.bias")),
            }
        };
        let dense = |block: usize, n: usize| {
            (0..n)
                .map(|l| {
                    let p = format!("backbone.denseblock{block}.denselayer{}", l + 1);
                    DenseLayer {
                        norm1: bn(&format!("{p}.norm1")),
                        conv1: conv(&format!("{p}.conv1"), false),
                        norm2: bn(&format!("{p}.norm2")),
                        conv2: conv(&format!("{p}.conv2"), false),
                    }
                })
                .collect()
        };
        let head = |name: &str| Head {
            layers: [0, 3, 6].map(|i| linear(&format!("{name}.{i}"))),
        };
        Ok(Params {
            input_size,
            conv0: conv("backbone.conv0", false),
            norm0: bn("backbone.norm0"),
            block1: dense(1, BLOCK1_LAYERS),
            trans_norm: bn("backbone.transition1.norm"),
            trans_conv: conv("backbone.transition1.conv", false),
            block2: dense(2, BLOCK2_LAYERS),
            reduce1: conv("reduce1", true),
            reduce2: conv("reduce2", true),
            fc1: linear("fc1"),
            fc2: linear("fc2"),
            terrain: heads.terrain.map(|_| head("head_terrain")),
            friction: heads.friction.then(|| head("head_friction")),
        })
    }

    /// The heads this parameter set carries.
    pub fn heads(&self) -> HeadSpec {
        HeadSpec {
            terrain: self.terrain.as_ref().map(|h| h.outputs()),
            friction: self.friction.is_some(),
        }
    }

    /// The network's shapes at its input size.
    pub fn shapes(&self) -> Shapes {
        Shapes::for_input(self.input_size).expect("validated at construction")
    }

    /// All tensors under their reference names (for writing a weights file).
    pub fn to_named(&self) -> Vec<Named<'_>> {
        let mut out: Vec<Named<'_>> = Vec::new();
        let s = self;
        push_conv(&mut out, "backbone.conv0".into(), &s.conv0);
        push_bn(&mut out, "backbone.norm0".into(), &s.norm0);
        for (b, layers) in [(1, &s.block1), (2, &s.block2)] {
            for (l, d) in layers.iter().enumerate() {
                let p = format!("backbone.denseblock{b}.denselayer{}", l + 1);
                push_bn(&mut out, format!("{p}.norm1"), &d.norm1);
                push_conv(&mut out, format!("{p}.conv1"), &d.conv1);
                push_bn(&mut out, format!("{p}.norm2"), &d.norm2);
                push_conv(&mut out, format!("{p}.conv2"), &d.conv2);
            }
            if b == 1 {
                push_bn(&mut out, "backbone.transition1.norm".into(), &s.trans_norm);
                push_conv(&mut out, "backbone.transition1.conv".into(), &s.trans_conv);
            }
        }
        push_conv(&mut out, "reduce1".into(), &s.reduce1);
        push_conv(&mut out, "reduce2".into(), &s.reduce2);
        push_linear(&mut out, "fc1".into(), &s.fc1);
        push_linear(&mut out, "fc2".into(), &s.fc2);
        for (name, h) in [("head_terrain", &s.terrain), ("head_friction", &s.friction)] {
            if let Some(h) = h {
                for (i, l) in [0, 3, 6].iter().zip(&h.layers) {
                    push_linear(&mut out, format!("{name}.{i}"), l);
                }
            }
        }
        out
    }
}

/// A named tensor borrowed from [`Params`]: reference name, shape, values.
pub type Named<'a> = (String, Vec<usize>, &'a [f32]);

fn push_bn<'a>(out: &mut Vec<Named<'a>>, p: String, b: &'a BatchNorm) {
    let c = b.weight.len();
    out.push((format!("{p}.weight"), vec![c], &b.weight[..]));
    out.push((format!("{p}.bias"), vec![c], &b.bias[..]));
    out.push((format!("{p}.running_mean"), vec![c], &b.mean[..]));
    out.push((format!("{p}.running_var"), vec![c], &b.var[..]));
}

fn push_conv<'a>(out: &mut Vec<Named<'a>>, p: String, c: &'a Conv) {
    out.push((format!("{p}.weight"), c.shape.to_vec(), &c.weight[..]));
    if let Some(b) = &c.bias {
        out.push((format!("{p}.bias"), vec![b.len()], &b[..]));
    }
}

fn push_linear<'a>(out: &mut Vec<Named<'a>>, p: String, l: &'a Linear) {
    out.push((format!("{p}.weight"), vec![l.out, l.inp], &l.weight[..]));
    out.push((format!("{p}.bias"), vec![l.out], &l.bias[..]));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeded_values_match_python_probe() {
        // tests/data/seeded_probe.json (python/seeded.py), seed 1234.
        let w = seeded_tensor(1234, "backbone.conv0.weight", &[64, 3, 7, 7]);
        let bits: Vec<u32> = w[..5].iter().map(|x| x.to_bits()).collect();
        assert_eq!(
            bits,
            [0xbe104b28, 0xbd8136a5, 0x3cffd04a, 0xbd12706e, 0xbe013196]
        );
        let v = seeded_tensor(1234, "backbone.norm0.running_var", &[64]);
        assert_eq!(v[0].to_bits(), 0x3f4f9fcc);
        let b = seeded_tensor(1234, "fc2.bias", &[1550]);
        assert_eq!(b[0].to_bits(), 0xbd039548);
        let h = seeded_tensor(1234, "head_terrain.6.weight", &[4, 128]);
        assert_eq!(h[0].to_bits(), 0xbe466623);
    }

    #[test]
    fn expected_tensors_cover_the_reference_layout() {
        let v = expected_tensors(
            224,
            HeadSpec {
                terrain: Some(6),
                friction: true,
            },
        )
        .unwrap();
        let names: Vec<&str> = v.iter().map(|(k, _)| k.as_str()).collect();
        assert!(names.contains(&"backbone.denseblock2.denselayer12.conv2.weight"));
        assert!(names.contains(&"head_friction.6.bias"));
        let fc1 = v.iter().find(|(k, _)| k == "fc1.weight").unwrap();
        assert_eq!(fc1.1, vec![1550, 5184]);
    }

    #[test]
    fn round_trip_through_named_tensors() {
        let p = Params::seeded(
            5,
            64,
            HeadSpec {
                terrain: Some(3),
                friction: true,
            },
        )
        .unwrap();
        let named = p.to_named();
        let expected = expected_tensors(64, p.heads()).unwrap();
        assert_eq!(named.len(), expected.len());
        for ((k, s, _), (ek, es)) in named.iter().zip(&expected) {
            assert_eq!((k, s), (ek, es));
        }
    }
}
