//! Each GPU kernel against a plain CPU reference on random shapes, including odd sizes,
//! channel counts that need padding, and sizes that do not divide the tiles (TM 32/64/128,
//! TN 32/64/128, TK 16, GEMV column groups).
//!
//! Tolerance: |gpu − cpu| ≤ 1e-5 × max|ref| + 1e-6 per element (docs/gpu.md, "Tolerances
//! and fast math"). The inputs are finite and the longest reduction is 1550 terms: a
//! fast-math driver's approximate exp (GELU, softmax) and division are a few ulp, and a
//! reassociated sum moves by ~√k·ε ≈ 2.4e-6 of its terms' size for k = 1550 (the
//! worst-case k·ε bound is not what rounding does on random data), inside 1e-5.

mod common;

use rsnet::cpu::net::{gelu, softmax};
use rsnet::gpu::kernels::{Act, FcPath};
use rsnet::gpu::ops::{self, ConvCase};
use rsnet::model::fold::{Affine, FoldedConv};
use rsnet::model::params::Linear;

struct Rng(u64);
impl Rng {
    fn f(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
    fn vec(&mut self, n: usize) -> Vec<f32> {
        (0..n).map(|_| self.f()).collect()
    }
}

fn act(x: f32, a: Act) -> f32 {
    match a {
        Act::None => x,
        Act::Relu => x.max(0.0),
        Act::Gelu => {
            let mut v = [x];
            gelu(&mut v);
            v[0]
        }
    }
}

fn assert_close(what: &str, got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let m = want.iter().fold(1e-6f32, |m, x| m.max(x.abs()));
    for (i, (a, b)) in got.iter().zip(want).enumerate() {
        assert!(
            (a - b).abs() <= 1e-5 * m + 1e-6 || (a.is_nan() && b.is_nan()),
            "{what}: element {i}: gpu {a} cpu {b} (max|ref| {m})"
        );
    }
}

/// Plain conv over channels-last input with the same options as the kernel.
fn conv_ref(c: &ConvCase<'_>, x: &[f32], y0: &[f32]) -> Vec<f32> {
    let [co, ci, kh, kw] = c.conv.shape;
    let (s, so) = (c.side, c.out_side());
    let mut y = y0.to_vec();
    let chan = |i: usize| {
        if i < c.segs.0 {
            c.segs.1 + i
        } else {
            c.segs.2 + i - c.segs.0
        }
    };
    let read = |n: usize, iy: usize, ix: usize, i: usize| {
        let v = x[((n * s + iy) * s + ix) * c.ldi + chan(i)];
        match c.pre {
            Some(a) => (v * a.scale[i] + a.shift[i]).max(0.0),
            None => v,
        }
    };
    for n in 0..c.batch {
        for oy in 0..so {
            for ox in 0..so {
                for o in 0..co {
                    let mut acc = c.conv.bias[o];
                    if c.pool2 {
                        for i in 0..ci {
                            let mut p = 0.0;
                            for (dy, dx) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                                p += read(n, 2 * oy + dy, 2 * ox + dx, i);
                            }
                            acc += 0.25 * p * c.conv.at(o, i, 0, 0);
                        }
                    } else {
                        for ky in 0..kh {
                            for kx in 0..kw {
                                let iy = (oy * c.stride + ky) as isize - c.pad as isize;
                                let ix = (ox * c.stride + kx) as isize - c.pad as isize;
                                if iy < 0 || ix < 0 || iy >= s as isize || ix >= s as isize {
                                    continue;
                                }
                                for i in 0..ci {
                                    acc += read(n, iy as usize, ix as usize, i)
                                        * c.conv.at(o, i, ky, kx);
                                }
                            }
                        }
                    }
                    y[((n * so + oy) * so + ox) * c.ldo + c.co0 + o] = act(acc, c.act);
                }
            }
        }
    }
    y
}

fn random_conv(r: &mut Rng, co: usize, ci: usize, k: usize) -> FoldedConv {
    FoldedConv {
        weight: r.vec(co * ci * k * k),
        shape: [co, ci, k, k],
        bias: r.vec(co),
    }
}

fn check_conv(name: &str, c: &ConvCase<'_>, r: &mut Rng) {
    let Some(ctx) = common::gpu() else { return };
    let so = c.out_side();
    let x = r.vec(c.batch * c.side * c.side * c.ldi);
    // Sentinel output: channels outside the conv's slice must stay untouched.
    let y0 = vec![-7.5f32; c.batch * so * so * c.ldo];
    let got = ops::conv(&ctx, c, &x, &y0).unwrap();
    assert_close(name, &got, &conv_ref(c, &x, &y0));
}

fn case<'a>(conv: &'a FoldedConv, batch: usize, side: usize) -> ConvCase<'a> {
    let ci = conv.shape[1];
    ConvCase {
        batch,
        side,
        ldi: ci.div_ceil(4) * 4,
        segs: (ci, 0, 0),
        conv,
        stride: 1,
        pad: 0,
        pre: None,
        pool2: false,
        act: Act::None,
        ldo: conv.shape[0],
        co0: 0,
    }
}

#[test]
fn conv_stem_like_7x7_s2_p3_padded_channels_odd_side() {
    let mut r = Rng(1);
    // 3 input channels (padded to 4 on the device), 13² → 7², 20 outputs (TN 32 overhang).
    let w = random_conv(&mut r, 20, 3, 7);
    let c = ConvCase {
        ldi: 4,
        stride: 2,
        pad: 3,
        act: Act::Relu,
        ..case(&w, 2, 13)
    };
    check_conv("7x7 s2 p3", &c, &mut r);
}

#[test]
fn conv_1x1_with_bn_relu_loads_into_a_channel_slice() {
    let mut r = Rng(2);
    // 36 inputs of a 48-channel buffer, 70 outputs (TN 64 + overhang), 3 × 5² = 75 pixels.
    let w = random_conv(&mut r, 70, 36, 1);
    let pre = Affine {
        scale: r.vec(36),
        shift: r.vec(36),
    };
    let c = ConvCase {
        ldi: 48,
        pre: Some(&pre),
        act: Act::Relu,
        ldo: 80,
        co0: 8,
        ..case(&w, 3, 5)
    };
    check_conv("1x1 pre", &c, &mut r);
}

#[test]
fn conv_3x3_p1_appends_growth_channels() {
    let mut r = Rng(3);
    // Dense conv2 shape in miniature: 8 → 5 channels written at channel 12 of a 20-wide
    // buffer, odd side 9, batch 3 (243 pixels: not a multiple of TM 128).
    let w = random_conv(&mut r, 5, 8, 3);
    let c = ConvCase {
        pad: 1,
        ldo: 20,
        co0: 12,
        ..case(&w, 3, 9)
    };
    check_conv("3x3 p1", &c, &mut r);
}

#[test]
fn conv_3x3_p0_reads_two_channel_segments() {
    let mut r = Rng(4);
    // reduce1 in miniature: input channels 0..8 and 20..24 of a 24-wide buffer.
    let w = random_conv(&mut r, 9, 12, 3);
    let c = ConvCase {
        ldi: 24,
        segs: (8, 0, 20),
        act: Act::Relu,
        ..case(&w, 2, 7)
    };
    check_conv("3x3 p0 segments", &c, &mut r);
}

#[test]
fn conv_1x1_with_fused_bn_relu_and_2x2_average_pool() {
    let mut r = Rng(5);
    // Transition in miniature, odd side 7 → 3 (the last row/column dropped as PyTorch does).
    let w = random_conv(&mut r, 130, 16, 1);
    let pre = Affine {
        scale: r.vec(16),
        shift: r.vec(16),
    };
    let c = ConvCase {
        pre: Some(&pre),
        pool2: true,
        ldo: 136,
        ..case(&w, 2, 7)
    };
    check_conv("transition", &c, &mut r);
}

#[test]
fn conv_random_shapes() {
    let mut r = Rng(6);
    for t in 0..6u64 {
        let mut pick = |lo: usize, hi: usize| {
            lo + ((r.f().abs() * (hi - lo) as f32) as usize).min(hi - lo - 1)
        };
        let k = [1, 3, 5][pick(0, 3)];
        let ci = pick(1, 40);
        let co = pick(1, 150);
        let side = pick(k.max(2), 12);
        let batch = pick(1, 4);
        let pad = pick(0, k / 2 + 1);
        let stride = pick(1, 3);
        let w = random_conv(&mut r, co, ci, k);
        let c = ConvCase {
            stride,
            pad,
            act: [Act::None, Act::Relu][t as usize % 2],
            ..case(&w, batch, side)
        };
        eprintln!("random conv {t}: {co}×{ci}×{k}² s{stride} p{pad} on {batch}×{side}²");
        check_conv(&format!("random {t}"), &c, &mut r);
    }
}

fn linear_ref(l: &Linear, x: &[f32], rows: usize, a: Act) -> Vec<f32> {
    let mut y = vec![0.0; rows * l.out];
    for r in 0..rows {
        for o in 0..l.out {
            let mut acc = l.bias[o];
            for k in 0..l.inp {
                acc += x[r * l.inp + k] * l.weight[o * l.inp + k];
            }
            y[r * l.out + o] = act(acc, a);
        }
    }
    y
}

#[test]
fn fully_connected_gemv_and_gemm_paths() {
    let Some(ctx) = common::gpu() else { return };
    let mut r = Rng(7);
    for (rows, inp, out, a, path) in [
        (1, 37, 70, Act::Relu, FcPath::Gemv),
        (3, 1550, 130, Act::Gelu, FcPath::Gemv),
        (4, 9, 1, Act::None, FcPath::Gemv),
        (5, 37, 70, Act::Relu, FcPath::Gemm),
        (17, 130, 129, Act::Gelu, FcPath::Gemm),
        (70, 21, 33, Act::None, FcPath::Gemm),
        (2, 64, 4, Act::None, FcPath::Gemm),
    ] {
        let l = Linear {
            weight: r.vec(out * inp),
            out,
            inp,
            bias: r.vec(out),
        };
        let x = r.vec(rows * inp);
        let got = ops::linear(&ctx, &l, &x, rows, a, path).unwrap();
        assert_close(
            &format!("fc {rows}×{inp}→{out} {a:?} {path:?}"),
            &got,
            &linear_ref(&l, &x, rows, a),
        );
    }
}

#[test]
fn max_pool_odd_and_even_sides_into_a_slice() {
    let Some(ctx) = common::gpu() else { return };
    let mut r = Rng(8);
    for (batch, side, c) in [(2, 9, 8), (1, 8, 4), (3, 5, 12)] {
        let x: Vec<f32> = r
            .vec(batch * side * side * c)
            .iter()
            .map(|v| v.max(0.0))
            .collect();
        let so = (side - 1) / 2 + 1;
        let (ldo, co0) = (c + 8, 4);
        let y0 = vec![-1.0; batch * so * so * ldo];
        let got = ops::max_pool(&ctx, &x, batch, side, c, ldo, co0, &y0).unwrap();
        let mut want = y0.clone();
        for n in 0..batch {
            for oy in 0..so {
                for ox in 0..so {
                    for ch in 0..c {
                        let mut m = f32::NEG_INFINITY;
                        for iy in (2 * oy).saturating_sub(1)..(2 * oy + 2).min(side) {
                            for ix in (2 * ox).saturating_sub(1)..(2 * ox + 2).min(side) {
                                m = m.max(x[((n * side + iy) * side + ix) * c + ch]);
                            }
                        }
                        want[((n * so + oy) * so + ox) * ldo + co0 + ch] = m;
                    }
                }
            }
        }
        assert_close(&format!("max pool {batch}×{side}²×{c}"), &got, &want);
    }
}

#[test]
fn softmax_rows() {
    let Some(ctx) = common::gpu() else { return };
    let mut r = Rng(9);
    for (rows, k) in [(1, 4), (67, 11), (3, 1)] {
        let v: Vec<f32> = r.vec(rows * k).iter().map(|x| x * 30.0).collect();
        let got = ops::softmax(&ctx, &v, rows, k).unwrap();
        let mut want = v.clone();
        want.chunks_mut(k).for_each(softmax);
        assert_close(&format!("softmax {rows}×{k}"), &got, &want);
    }
}

#[test]
fn small_tiles_and_split_k_per_kernel() {
    // The conv and FC kernels with the 128-invocation tiles and with k split (a 264-workgroup
    // target: these small GEMMs have one or two tiles, so every one with ≥ 8 k steps splits),
    // against the same CPU references and tolerance as the standard kernels.
    use rsnet::gpu::kernels::{conv_maths, GemmDims};
    use rsnet::gpu::tiling::{TileSet, Tiling};
    let Some(ctx) = common::gpu() else { return };
    let mut r = Rng(18);
    let tilings = [
        (TileSet::Small, 1),
        (TileSet::Standard, 264),
        (TileSet::Small, 264),
    ]
    .map(|(set, target_workgroups)| Tiling {
        set,
        target_workgroups,
    });
    // A dense layer's 3×3 conv (128 → 32, k = 1152 = 72 steps) into a channel slice, with
    // BN + ReLU on the loads; a 7×7 s2 stem-like conv (k = 196 → 13 steps); a 1×1 with the
    // 2×2 pool.
    let w3 = random_conv(&mut r, 32, 128, 3);
    let pre = Affine {
        scale: r.vec(128),
        shift: r.vec(128),
    };
    let w7 = random_conv(&mut r, 20, 3, 7);
    let w1 = random_conv(&mut r, 70, 64, 1);
    let cases = [
        ConvCase {
            pad: 1,
            pre: Some(&pre),
            ldo: 96,
            co0: 64,
            act: Act::Relu,
            ..case(&w3, 2, 9)
        },
        ConvCase {
            ldi: 4,
            stride: 2,
            pad: 3,
            act: Act::Relu,
            ..case(&w7, 1, 13)
        },
        ConvCase {
            pool2: true,
            act: Act::Gelu,
            ..case(&w1, 3, 8)
        },
    ];
    for c in &cases {
        let so = c.out_side();
        let x = r.vec(c.batch * c.side * c.side * c.ldi);
        let y0 = vec![-7.5f32; c.batch * so * so * c.ldo];
        let want = conv_ref(c, &x, &y0);
        for t in tilings {
            let name = format!(
                "{}×{}×{}² {} tiles target {}",
                c.conv.shape[0],
                c.conv.shape[1],
                c.conv.shape[3],
                t.set.name(),
                t.target_workgroups
            );
            let got = ops::conv_tiled(&ctx, c, &x, &y0, t).unwrap();
            eprintln!("{name}");
            assert_close(&name, &got, &want);
        }
    }
    // The 3×3 case really splits (72 steps, 2 tiles): 15 slices and a reduction.
    let c = &cases[0];
    let geom_ops = conv_maths(
        GemmDims {
            k: 1152,
            k_pad: 1152,
            n: 32,
            n_pad: 128,
        },
        &rsnet::gpu::kernels::ConvGeom {
            batch: 2,
            hi: 9,
            wi: 9,
            ldi: 128,
            seg0_len: 128,
            seg0_off: 0,
            seg1_off: 0,
            cin_pad: 128,
            kw: 3,
            stride: 1,
            pad: 1,
            ho: 9,
            wo: 9,
            ldo: c.ldo,
            co0: c.co0,
            out_img_stride: 81 * c.ldo,
            out_base: 0,
            mode: rsnet::gpu::kernels::MODE_PRE,
            act: Act::Relu,
        },
        tilings[1],
    );
    assert_eq!(geom_ops.len(), 2, "the 3×3 case is split");
    for (rows, inp, out, a, path) in [
        (2, 1550, 130, Act::Gelu, FcPath::Gemv),
        (17, 130, 129, Act::Gelu, FcPath::Gemm),
        (5, 600, 70, Act::Relu, FcPath::Gemm),
    ] {
        let l = Linear {
            weight: r.vec(out * inp),
            out,
            inp,
            bias: r.vec(out),
        };
        let x = r.vec(rows * inp);
        let want = linear_ref(&l, &x, rows, a);
        for t in tilings {
            let got = ops::linear_tiled(&ctx, &l, &x, rows, a, path, t).unwrap();
            assert_close(
                &format!(
                    "fc {rows}×{inp}→{out} {path:?} {} tiles target {}",
                    t.set.name(),
                    t.target_workgroups
                ),
                &got,
                &want,
            );
        }
    }
}
