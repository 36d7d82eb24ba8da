//! Weight layouts of the GPU kernels, packed once from [`crate::model::fold::Folded`] (the
//! form both backends share).
//!
//! Every GEMM operand B is `[k_pad][n_pad]`, k-major with the output columns contiguous,
//! zero-padded to `k_pad = round_up(k, TK)` rows and `n_pad = round_up(n, N_ALIGN)` columns,
//! so the kernels' B loads need no bounds checks and any tile width works.

use super::tiling::{round_up, N_ALIGN, TK};
use crate::model::fold::{Affine, FoldedConv};
use crate::model::params::Linear;

/// A packed GEMM operand with its bias.
#[derive(Clone, Debug)]
pub struct PackedGemm {
    /// `[k_pad][n_pad]` values.
    pub w: Vec<f32>,
    /// Bias, `n_pad` long (zeros past `n`).
    pub bias: Vec<f32>,
    /// Real reduction length (taps × padded input channels for a conv).
    pub k: usize,
    /// Padded reduction length.
    pub k_pad: usize,
    /// Real output columns.
    pub n: usize,
    /// Padded output columns.
    pub n_pad: usize,
}

impl PackedGemm {
    /// Packs `B[k][n] = f(k, n)` for `k < k`, `n < n`.
    pub fn new(k: usize, n: usize, bias: &[f32], f: impl Fn(usize, usize) -> f32) -> PackedGemm {
        assert_eq!(bias.len(), n);
        let (k_pad, n_pad) = (round_up(k.max(1), TK), round_up(n, N_ALIGN));
        let mut w = vec![0.0f32; k_pad * n_pad];
        for kk in 0..k {
            for o in 0..n {
                w[kk * n_pad + o] = f(kk, o);
            }
        }
        let mut b = vec![0.0; n_pad];
        b[..n].copy_from_slice(bias);
        PackedGemm {
            w,
            bias: b,
            k,
            k_pad,
            n,
            n_pad,
        }
    }
}

/// Input channels a conv reads per tap on the GPU: padded to a multiple of 4 (vec4 loads).
pub fn padded_channels(cin: usize) -> usize {
    round_up(cin, 4)
}

/// A conv (OIHW) as an implicit-GEMM operand: `k = (ky·kw + kx)·cin_pad + c`, matching the
/// conv kernel's gather (tap-major, channel-minor; padded channels have zero weights).
pub fn pack_conv(c: &FoldedConv) -> PackedGemm {
    let [o, cin, kh, kw] = c.shape;
    let cp = padded_channels(cin);
    PackedGemm::new(kh * kw * cp, o, &c.bias, |k, n| {
        let (tap, ci) = (k / cp, k % cp);
        if ci < cin {
            c.at(n, ci, tap / kw, tap % kw)
        } else {
            0.0
        }
    })
}

/// A linear layer (`weight[out][in]`) as a GEMM operand, with its inputs reordered:
/// GEMM row `k` takes PyTorch input `map(k)` (fc1 reads reduce2's output channels-last,
/// PyTorch flattens C,H,W).
pub fn pack_linear_mapped(l: &Linear, map: impl Fn(usize) -> usize) -> PackedGemm {
    PackedGemm::new(l.inp, l.out, &l.bias, |k, n| l.weight[n * l.inp + map(k)])
}

/// A linear layer as a GEMM operand, inputs in order.
pub fn pack_linear(l: &Linear) -> PackedGemm {
    pack_linear_mapped(l, |k| k)
}

/// fc1's row order: GEMM row `k = pix·9 + c` (channels-last features) is PyTorch input
/// `c·side² + pix`.
pub fn fc1_map(side: usize, channels: usize) -> impl Fn(usize) -> usize {
    move |k| (k % channels) * side * side + k / channels
}

/// A BN-before-conv affine as the conv kernel's `pre` buffer: scales then shifts, each
/// padded to a multiple of 4 channels (padding: scale 0, shift 0, so padded inputs stay 0).
pub fn pack_affine(a: &Affine) -> Vec<f32> {
    let cp = padded_channels(a.scale.len());
    let mut v = vec![0.0; 2 * cp];
    v[..a.scale.len()].copy_from_slice(&a.scale);
    v[cp..cp + a.shift.len()].copy_from_slice(&a.shift);
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conv_packing_is_tap_major_channel_minor() {
        // 2 outputs, 3 inputs (padded to 4), 2×2 kernel.
        let weight: Vec<f32> = (0..2 * 3 * 4).map(|i| i as f32).collect();
        let c = FoldedConv {
            weight,
            shape: [2, 3, 2, 2],
            bias: vec![0.5, -0.5],
        };
        let p = pack_conv(&c);
        assert_eq!((p.k, p.k_pad, p.n, p.n_pad), (16, 16, 2, 128));
        // k = (ky·2 + kx)·4 + ci.
        for o in 0..2 {
            for ci in 0..3 {
                for ky in 0..2 {
                    for kx in 0..2 {
                        let k = (ky * 2 + kx) * 4 + ci;
                        assert_eq!(p.w[k * p.n_pad + o], c.at(o, ci, ky, kx));
                    }
                }
            }
            // Padded channel 3 is zero in every tap.
            for tap in 0..4 {
                assert_eq!(p.w[(tap * 4 + 3) * p.n_pad + o], 0.0);
            }
        }
        assert_eq!(&p.bias[..3], &[0.5, -0.5, 0.0]);
    }

    #[test]
    fn fc1_rows_follow_channels_last_features() {
        let map = fc1_map(4, 9);
        // pixel 1, channel 2 → PyTorch index 2·16 + 1.
        assert_eq!(map(9 + 2), 33);
        assert_eq!(map(0), 0);
        let l = Linear {
            weight: (0..2 * 6).map(|i| i as f32).collect(),
            out: 2,
            inp: 6,
            bias: vec![0.0; 2],
        };
        let p = pack_linear(&l);
        assert_eq!(p.w[5 * p.n_pad + 1], 11.0);
        assert_eq!(p.k_pad, 16);
    }

    #[test]
    fn affine_padding_keeps_padded_channels_zero() {
        let a = Affine {
            scale: vec![2.0; 6],
            shift: vec![1.0; 6],
        };
        let v = pack_affine(&a);
        assert_eq!(v.len(), 16);
        assert_eq!((v[5], v[6], v[8 + 5], v[8 + 6]), (2.0, 0.0, 1.0, 0.0));
    }
}
