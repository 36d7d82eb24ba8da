//! BatchNorm folding, done once at load. Both backends pack their kernels' layouts from
//! this form, so the arithmetic they implement is the same:
//! - BN *after* a conv (norm0 after conv0, norm2 after conv1) folds into that conv's
//!   weights and bias;
//! - BN *before* a conv behind a ReLU (norm1, transition norm) cannot fold through the ReLU
//!   and stays a per-channel scale/shift applied (with the ReLU) as the conv's input is read.

use super::config::{Shapes, BN_EPS};
use super::params::{BatchNorm, Conv, Head, Params};

/// A per-channel affine map `y = x·scale + shift` (an inference-mode BatchNorm).
#[derive(Clone, Debug)]
pub struct Affine {
    /// Per-channel scale γ/√(σ²+ε).
    pub scale: Vec<f32>,
    /// Per-channel shift β − μ·scale.
    pub shift: Vec<f32>,
}

impl Affine {
    /// The affine map of an inference-mode BatchNorm.
    pub fn from_bn(bn: &BatchNorm) -> Affine {
        let scale: Vec<f32> = bn
            .weight
            .iter()
            .zip(&bn.var)
            .map(|(w, v)| w / (v + BN_EPS).sqrt())
            .collect();
        let shift = bn
            .bias
            .iter()
            .zip(&bn.mean)
            .zip(&scale)
            .map(|((b, m), s)| b - m * s)
            .collect();
        Affine { scale, shift }
    }
}

/// A convolution with its bias (zeros when the layer has none), weights OIHW.
#[derive(Clone, Debug)]
pub struct FoldedConv {
    /// OIHW weights.
    pub weight: Vec<f32>,
    /// [out, in, kh, kw].
    pub shape: [usize; 4],
    /// Bias per output channel.
    pub bias: Vec<f32>,
}

impl FoldedConv {
    /// A conv as it is (bias or zeros).
    pub fn plain(c: &Conv) -> FoldedConv {
        FoldedConv {
            weight: c.weight.clone(),
            shape: c.shape,
            bias: c.bias.clone().unwrap_or_else(|| vec![0.0; c.shape[0]]),
        }
    }

    /// conv followed by BN: `w'[o] = w[o]·scale[o]`, `b'[o] = b[o]·scale[o] + shift[o]`.
    pub fn with_bn_after(c: &Conv, bn: &BatchNorm) -> FoldedConv {
        let a = Affine::from_bn(bn);
        let per_out = c.shape[1] * c.shape[2] * c.shape[3];
        let mut f = FoldedConv::plain(c);
        for o in 0..c.shape[0] {
            f.weight[o * per_out..(o + 1) * per_out]
                .iter_mut()
                .for_each(|w| *w *= a.scale[o]);
            f.bias[o] = f.bias[o] * a.scale[o] + a.shift[o];
        }
        f
    }

    /// Value at (o, i, y, x).
    #[inline]
    pub fn at(&self, o: usize, i: usize, y: usize, x: usize) -> f32 {
        let [_, ci, kh, kw] = self.shape;
        self.weight[((o * ci + i) * kh + y) * kw + x]
    }
}

/// One dense layer, folded: `conv2(relu(conv1'(relu(pre(x)))))`.
#[derive(Clone, Debug)]
pub struct FoldedDense {
    /// norm1 as scale/shift on the layer's input channels (ReLU follows).
    pub pre: Affine,
    /// conv1 with norm2 folded in (ReLU follows).
    pub conv1: FoldedConv,
    /// conv2 (3×3, pad 1, no bias).
    pub conv2: FoldedConv,
}

/// The whole network with BN folded, in PyTorch layouts.
#[derive(Clone, Debug)]
pub struct Folded {
    /// Stage sizes.
    pub shapes: Shapes,
    /// conv0 with norm0 folded (ReLU, then 3×3 s2 max pool follow).
    pub stem: FoldedConv,
    /// Block 1.
    pub block1: Vec<FoldedDense>,
    /// transition1.norm as scale/shift (ReLU, then 2×2 average pool, then the conv).
    pub trans_pre: Affine,
    /// transition1.conv (1×1, no bias). The pool is applied before it: for a 1×1 conv
    /// the two commute, which saves three quarters of its work.
    pub trans_conv: FoldedConv,
    /// Block 2 (12 layers).
    pub block2: Vec<FoldedDense>,
    /// reduce1 (+bias, ReLU).
    pub reduce1: FoldedConv,
    /// reduce2 (+bias, ReLU).
    pub reduce2: FoldedConv,
    /// fc1 (+bias, ReLU), input in PyTorch's C,H,W flatten order.
    pub fc1: super::params::Linear,
    /// fc2 (+bias, ReLU).
    pub fc2: super::params::Linear,
    /// Terrain head.
    pub terrain: Option<Head>,
    /// Friction head.
    pub friction: Option<Head>,
}

impl Folded {
    /// Folds every BatchNorm of `p` that can be folded.
    pub fn new(p: &Params) -> Folded {
        let dense = |layers: &[super::params::DenseLayer]| {
            layers
                .iter()
                .map(|d| FoldedDense {
                    pre: Affine::from_bn(&d.norm1),
                    conv1: FoldedConv::with_bn_after(&d.conv1, &d.norm2),
                    conv2: FoldedConv::plain(&d.conv2),
                })
                .collect()
        };
        Folded {
            shapes: p.shapes(),
            stem: FoldedConv::with_bn_after(&p.conv0, &p.norm0),
            block1: dense(&p.block1),
            trans_pre: Affine::from_bn(&p.trans_norm),
            trans_conv: FoldedConv::plain(&p.trans_conv),
            block2: dense(&p.block2),
            reduce1: FoldedConv::plain(&p.reduce1),
            reduce2: FoldedConv::plain(&p.reduce2),
            fc1: p.fc1.clone(),
            fc2: p.fc2.clone(),
            terrain: p.terrain.clone(),
            friction: p.friction.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn folding_bn_after_a_conv_matches_applying_it() {
        let bn = BatchNorm {
            weight: vec![1.5, 0.5],
            bias: vec![0.1, -0.2],
            mean: vec![0.3, -0.1],
            var: vec![2.0, 0.25],
        };
        let c = Conv {
            weight: vec![1.0, -2.0, 0.5, 4.0],
            shape: [2, 2, 1, 1],
            bias: None,
        };
        let f = FoldedConv::with_bn_after(&c, &bn);
        let x = [0.7f32, -1.3];
        for o in 0..2 {
            let y = c.weight[o * 2] * x[0] + c.weight[o * 2 + 1] * x[1];
            let want = (y - bn.mean[o]) / (bn.var[o] + BN_EPS).sqrt() * bn.weight[o] + bn.bias[o];
            let got = f.weight[o * 2] * x[0] + f.weight[o * 2 + 1] * x[1] + f.bias[o];
            assert!((want - got).abs() < 1e-6, "{want} {got}");
        }
    }
}
