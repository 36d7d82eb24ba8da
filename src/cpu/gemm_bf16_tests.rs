//! Unit tests of the bf16 GEMM kernels (AMX tiles, AVX-512 BF16) against an f64 reference on odd shapes:
//! rows, columns and depths that fill no tile, several segments, both row sources.
//!
//! Tolerances: with A and B rounded to bf16 first, the kernels' products are exact and only
//! their f32 sums differ from the f64 reference, so `|got − ref_bf16| ≤ 1e-5 · Σ|a·b|`.
//! Against the unrounded f32 inputs, each rounding is ≤ 2⁻⁹ relative, so
//! `|got − ref_f32| ≤ 2⁻⁸ · Σ|a·b|` (plus the same summation slack).
//! A kernel the CPU lacks is reported as not run (stderr), never silently passed.

use crate::cpu::gemm::{gemm, ASource, PackedB, Seg, SendPtr, ROW_SLACK};
use crate::cpu::gemm_bf16::{from_bf16, to_bf16, Split};
use crate::cpu::Bf16Kernel;

fn lcg(seed: &mut u32) -> f32 {
    *seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
    (*seed >> 8) as f32 / 16_777_216.0 - 0.5
}

fn round(x: f32) -> f32 {
    from_bf16(to_bf16(x))
}

fn check_kernel(kernel: Bf16Kernel) {
    let mut s = 7u32;
    // (m, n, lda, segments (off, len), relu, fill)
    let cases: &[(usize, usize, usize, &[(usize, usize)], bool, bool)] = &[
        (1, 1, 64, &[(0, 7)], false, false),
        (13, 9, 64, &[(0, 40), (40, 24)], true, false),
        (29, 33, 128, &[(0, 100), (100, 28)], true, true),
        (45, 70, 77, &[(0, 50), (57, 20)], false, false),
        (16, 1550, 160, &[(0, 147)], true, false),
        (
            71,
            32,
            128,
            &[(0, 128), (384, 128), (1152, 128)],
            false,
            false,
        ),
        (200, 64, 512, &[(0, 128), (480, 32)], true, true),
        (33, 17, 31, &[(0, 31)], true, false),
    ];
    for &(m, n, lda, segs, relu, fill) in cases {
        let segs: Vec<Seg> = segs.iter().map(|&(off, len)| Seg { off, len }).collect();
        let k: usize = segs.iter().map(|g| g.len).sum();
        let span = segs.iter().map(|g| g.off + g.len).max().unwrap();
        let rows = m + ROW_SLACK + span / lda + 1;
        let a: Vec<f32> = (0..rows * lda).map(|_| lcg(&mut s)).collect();
        let w: Vec<f32> = (0..k * n).map(|_| lcg(&mut s)).collect();
        let bias: Vec<f32> = (0..n).map(|_| lcg(&mut s)).collect();
        let mut pb = PackedB::new(k, n, &bias, |kk, j| w[kk * n + j]);
        pb.use_bf16(kernel);
        let mut c = vec![f32::NAN; m * n];
        let cp = SendPtr(c.as_mut_ptr());
        let out = move |r: usize| {
            let _ = &cp;
            unsafe { cp.0.add(r * n) }
        };
        let src = &a;
        let filler = move |row0: usize, rr: usize, dst: &mut [f32]| {
            dst[..rr * lda].copy_from_slice(&src[row0 * lda..(row0 + rr) * lda]);
        };
        // A fill source only serves rows within its own stride.
        let fill = fill && span <= lda;
        unsafe {
            let source = if fill {
                ASource::Fill { lda, fill: &filler }
            } else {
                ASource::InPlace { data: &a, lda }
            };
            gemm(m, &segs, source, &pb, relu, &out);
        }
        for r in 0..m {
            for j in 0..n {
                let (mut rb, mut rf, mut mag) = (bias[j] as f64, bias[j] as f64, 0.0f64);
                let mut kk = 0;
                for g in &segs {
                    for t in 0..g.len {
                        let (x, y) = (a[r * lda + g.off + t], w[kk * n + j]);
                        rb += round(x) as f64 * round(y) as f64;
                        rf += x as f64 * y as f64;
                        mag += (x as f64 * y as f64).abs();
                        kk += 1;
                    }
                }
                if relu {
                    rb = rb.max(0.0);
                    rf = rf.max(0.0);
                }
                let got = c[r * n + j] as f64;
                let slack = 1e-5 * mag + 1e-6;
                assert!(
                    (got - rb).abs() <= slack,
                    "{kernel:?} m{m} n{n} k{k} r{r} j{j}: {got} vs bf16 reference {rb}"
                );
                assert!(
                    (got - rf).abs() <= mag / 256.0 + slack,
                    "{kernel:?} m{m} n{n} k{k} r{r} j{j}: {got} vs f32 reference {rf}"
                );
            }
        }
    }
}

#[test]
fn amx_gemm_matches_reference_on_odd_shapes() {
    if !Bf16Kernel::Amx.available() {
        eprintln!("NOT RUN: this CPU has no usable AMX (CPUID amx-tile/amx-bf16 or the OS tile permission)");
        return;
    }
    check_kernel(Bf16Kernel::Amx);
}

#[test]
fn avx512_bf16_gemm_matches_reference_on_odd_shapes() {
    if !Bf16Kernel::Avx512Bf16.available() {
        eprintln!("NOT RUN: this CPU has no AVX-512 BF16");
        return;
    }
    check_kernel(Bf16Kernel::Avx512Bf16);
}

#[test]
fn detect_picks_a_kernel_that_runs_and_rounding_is_nearest_even() {
    // Which one is measured; that it is one this CPU runs, and none where none runs, is not.
    let runs = [Bf16Kernel::Amx, Bf16Kernel::Avx512Bf16].map(|k| k.available());
    match Bf16Kernel::detect() {
        Some(k) => assert!(k.available(), "{k:?}"),
        None => assert_eq!(runs, [false, false]),
    }
    if runs == [true, true] && std::env::var_os("RSNET_BF16_KERNEL").is_none() {
        let (_, how) = Bf16Kernel::choice().unwrap();
        assert_eq!(how.times.len(), 2, "{}", how.summary());
    }
    // 1 + 2⁻⁸ is halfway between two bf16 values: ties go to the even mantissa (1.0).
    assert_eq!(round(1.0 + 1.0 / 256.0), 1.0);
    assert_eq!(round(1.0 + 3.0 / 256.0), 1.0 + 4.0 / 256.0);
    assert_eq!(round(-2.5), -2.5);
}

/// The in-place bf16 row source (a 3×3 conv's taps as shifted windows of one zero-bordered
/// bf16 buffer, as the dense layers read their bottleneck) and the bf16 output rows, against
/// an f64 reference of the same bf16 inputs; junk columns of the flattened rows dropped.
fn check_in_place(kernel: Bf16Kernel) {
    use crate::cpu::gemm_bf16::{gemm16, Out16, Rows16, K_STEP};
    let mut s = 11u32;
    let (w, ch, n) = (9usize, 64usize, 40usize);
    let wp = w + 2;
    // Padded image plus the rows the last row tile reads past it.
    let len = (wp * wp + 33) * ch;
    let mut img = vec![0u16; len];
    for y in 0..w {
        for x in 0..w {
            for c in 0..ch {
                img[((y + 1) * wp + x + 1) * ch + c] = to_bf16(lcg(&mut s));
            }
        }
    }
    let k = 9 * ch;
    let wt: Vec<f32> = (0..k * n).map(|_| lcg(&mut s)).collect();
    let bias: Vec<f32> = (0..n).map(|_| lcg(&mut s)).collect();
    let mut pb = PackedB::new(k, n, &bias, |kk, j| wt[kk * n + j]);
    pb.use_bf16(kernel);
    let koffs: Vec<usize> = (0..9)
        .flat_map(|t| {
            let tap = ((t / 3) * wp + t % 3) * ch;
            (0..ch / K_STEP).map(move |c| tap + c * K_STEP)
        })
        .collect();
    let m = w * wp;
    let mut c = vec![u16::MAX; w * w * n];
    let cp = SendPtr(c.as_mut_ptr());
    unsafe {
        gemm16(
            m,
            Rows16::InPlace {
                data: &img,
                lda: ch,
                koffs: &koffs,
            },
            pb.bf16().unwrap(),
            true,
            Out16::Bf16(&|q| {
                let _ = &cp;
                let (y, x) = (q / wp, q % wp);
                if x < w {
                    cp.0.add((y * w + x) * n)
                } else {
                    std::ptr::null_mut()
                }
            }),
        );
    }
    for y in 0..w {
        for x in 0..w {
            for j in 0..n {
                let (mut want, mut mag) = (bias[j] as f64, 0.0f64);
                for t in 0..9 {
                    let p = (y + t / 3) * wp + x + t % 3;
                    for ci in 0..ch {
                        let prod = from_bf16(img[p * ch + ci]) as f64
                            * round(wt[(t * ch + ci) * n + j]) as f64;
                        want += prod;
                        mag += prod.abs();
                    }
                }
                let want = want.max(0.0);
                let got = from_bf16(c[(y * w + x) * n + j]) as f64;
                // The output is rounded to bf16: half an ulp (2⁻⁹ relative) plus the sums.
                assert!(
                    (got - want).abs() <= want.abs() / 256.0 + 1e-5 * mag + 1e-6,
                    "{kernel:?} y{y} x{x} j{j}: {got} vs {want}"
                );
            }
        }
    }
}

#[test]
fn amx_in_place_taps_and_bf16_output_match_reference() {
    if !Bf16Kernel::Amx.available() {
        eprintln!("NOT RUN: this CPU has no usable AMX (CPUID amx-tile/amx-bf16 or the OS tile permission)");
        return;
    }
    check_in_place(Bf16Kernel::Amx);
}

#[test]
fn avx512_bf16_in_place_taps_and_bf16_output_match_reference() {
    if !Bf16Kernel::Avx512Bf16.available() {
        eprintln!("NOT RUN: this CPU has no AVX-512 BF16");
        return;
    }
    check_in_place(Bf16Kernel::Avx512Bf16);
}

/// The bf16 pre-activation and the high/low split against their scalar definitions.
#[test]
fn affine_relu_and_split_round_like_the_scalar_definition() {
    if !Bf16Kernel::Avx512Bf16.available() {
        eprintln!("NOT RUN: this CPU has no AVX-512 BF16");
        return;
    }
    use crate::cpu::gemm_bf16::{affine_relu_bf16, split_bf16};
    let mut s = 5u32;
    for n in [1usize, 15, 16, 17, 32, 47, 64, 100] {
        let x: Vec<f32> = (0..n).map(|_| 8.0 * lcg(&mut s)).collect();
        let sc: Vec<f32> = (0..n).map(|_| lcg(&mut s)).collect();
        let sh: Vec<f32> = (0..n).map(|_| lcg(&mut s)).collect();
        let mut d = vec![u16::MAX; n + 7];
        affine_relu_bf16(&x, &sc, &sh, &mut d);
        for i in 0..n {
            assert_eq!(d[i], to_bf16((x[i] * sc[i] + sh[i]).max(0.0)), "n{n} i{i}");
        }
        assert!(d[n..].iter().all(|&v| v == 0), "k padding must be zero");
        let (mut hi, mut lo) = (vec![0u16; n], vec![0u16; n]);
        split_bf16(&x, &mut hi, &mut lo);
        for i in 0..n {
            assert_eq!(hi[i], to_bf16(x[i]));
            assert_eq!(lo[i], to_bf16(x[i] - from_bf16(hi[i])));
            let back = from_bf16(hi[i]) as f64 + from_bf16(lo[i]) as f64;
            assert!((back - x[i] as f64).abs() <= x[i].abs() as f64 / 65536.0);
        }
    }
}

/// The split layers ([`Split`]) through [`gemm`], against f64 references of what each split
/// keeps exact: Full the f32 operands, Act the f32 activations with bf16 weights, Weights
/// the bf16 activations with f32 weights, each within 2⁻¹⁵ of the products' magnitude (the
/// dropped low·low products and the low parts' rounding) plus the f32 sums' slack. Plain
/// bf16 sits at up to 2⁻⁸ from those references, so the bounds tell the splits apart.
fn check_split(kernel: Bf16Kernel) {
    let mut s = 11u32;
    // (m, n, lda, segments (off, len))
    let cases: &[(usize, usize, usize, &[(usize, usize)])] = &[
        (29, 33, 128, &[(0, 100), (100, 28)]),
        (57, 128, 256, &[(0, 256)]),
        (5, 9, 31, &[(0, 31)]),
    ];
    for split in [Split::Full, Split::Act, Split::Weights] {
        for &(m, n, lda, segs) in cases {
            let segs: Vec<Seg> = segs.iter().map(|&(off, len)| Seg { off, len }).collect();
            let k: usize = segs.iter().map(|g| g.len).sum();
            let a: Vec<f32> = (0..(m + ROW_SLACK + 1) * lda)
                .map(|_| lcg(&mut s))
                .collect();
            let w: Vec<f32> = (0..k * n).map(|_| lcg(&mut s)).collect();
            let bias: Vec<f32> = (0..n).map(|_| lcg(&mut s)).collect();
            let mut pb = PackedB::new(k, n, &bias, |kk, j| w[kk * n + j]);
            pb.use_bf16_split(kernel, split);
            let mut c = vec![f32::NAN; m * n];
            let cp = SendPtr(c.as_mut_ptr());
            let out = move |r: usize| {
                let _ = &cp;
                unsafe { cp.0.add(r * n) }
            };
            // SAFETY: `out` gives row r of `c` (m × n), rows disjoint.
            unsafe {
                gemm(
                    m,
                    &segs,
                    ASource::InPlace { data: &a, lda },
                    &pb,
                    false,
                    &out,
                )
            };
            let (ra, rw) = match split {
                Split::Full => (false, false),
                Split::Act => (false, true),
                Split::Weights => (true, false),
                Split::Plain => unreachable!(),
            };
            let (mut worst, mut plain_worst) = (0.0f64, 0.0f64);
            for r in 0..m {
                for j in 0..n {
                    let (mut want, mut plain, mut mag) = (bias[j] as f64, bias[j] as f64, 0.0);
                    let mut kk = 0;
                    for g in &segs {
                        for t in 0..g.len {
                            let (x, y) = (a[r * lda + g.off + t], w[kk * n + j]);
                            let xs = if ra { round(x) } else { x };
                            let ys = if rw { round(y) } else { y };
                            want += xs as f64 * ys as f64;
                            plain += round(x) as f64 * round(y) as f64;
                            mag += (x as f64 * y as f64).abs();
                            kk += 1;
                        }
                    }
                    let got = c[r * n + j] as f64;
                    let bound = mag / 32768.0 + 1e-5 * mag + 1e-6;
                    assert!(
                        (got - want).abs() <= bound,
                        "{kernel:?} {split:?} m{m} n{n} k{k} r{r} j{j}: {got} vs {want}"
                    );
                    worst = worst.max((got - want).abs() / mag);
                    plain_worst = plain_worst.max((plain - want).abs() / mag);
                }
            }
            // The split really ran: plain bf16 is far further from the reference.
            assert!(
                plain_worst > 8.0 * worst,
                "{kernel:?} {split:?} m{m} n{n}: split {worst:.2e}, plain {plain_worst:.2e}"
            );
        }
    }
}

#[test]
fn amx_split_gemm_keeps_what_it_splits() {
    if !Bf16Kernel::Amx.available() {
        eprintln!("NOT RUN: this CPU has no usable AMX (CPUID amx-tile/amx-bf16 or the OS tile permission)");
        return;
    }
    check_split(Bf16Kernel::Amx);
}

#[test]
fn avx512_bf16_split_gemm_keeps_what_it_splits() {
    if !Bf16Kernel::Avx512Bf16.available() {
        eprintln!("NOT RUN: this CPU has no AVX-512 BF16");
        return;
    }
    check_split(Bf16Kernel::Avx512Bf16);
}
