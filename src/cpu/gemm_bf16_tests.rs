//! Unit tests of the bf16 GEMM kernels (AMX tiles, AVX-512 BF16) against an f64 reference on odd shapes:
//! rows, columns and depths that fill no tile, several segments, both row sources.
//!
//! Tolerances: with A and B rounded to bf16 first, the kernels' products are exact and only
//! their f32 sums differ from the f64 reference, so `|got − ref_bf16| ≤ 1e-5 · Σ|a·b|`.
//! Against the unrounded f32 inputs, each rounding is ≤ 2⁻⁹ relative, so
//! `|got − ref_f32| ≤ 2⁻⁸ · Σ|a·b|` (plus the same summation slack).
//! A kernel the CPU lacks is reported as not run (stderr), never silently passed.

use crate::cpu::gemm::{gemm, ASource, PackedB, Seg, SendPtr, ROW_SLACK};
use crate::cpu::gemm_bf16::{from_bf16, to_bf16};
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
fn detect_prefers_amx_and_rounding_is_nearest_even() {
    if Bf16Kernel::Amx.available() && std::env::var_os("RSNET_BF16_KERNEL").is_none() {
        assert_eq!(Bf16Kernel::detect(), Some(Bf16Kernel::Amx));
    }
    // 1 + 2⁻⁸ is halfway between two bf16 values: ties go to the even mantissa (1.0).
    assert_eq!(round(1.0 + 1.0 / 256.0), 1.0);
    assert_eq!(round(1.0 + 3.0 / 256.0), 1.0 + 4.0 / 256.0);
    assert_eq!(round(-2.5), -2.5);
}
