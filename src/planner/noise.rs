//! The MPPI noise: standard normal pairs from the counter hash of [`crate::rng`].
//!
//! **The formula (mirrored in `shaders/mppi_rollout.wgsl`, keep both in step):**
//! for sample `k`, step `t` of planning cycle `c` with seed `s`,
//! `h1 = hash4(s, c, k, 2t)`, `h2 = hash4(s, c, k, 2t+1)`,
//! `u1 = ((h1 >> 8) + 1) · 2⁻²⁴ ∈ (0, 1]`, `u2 = (h2 >> 8) · 2⁻²⁴ ∈ [0, 1)`,
//! `r = sqrt(−2 · ln_poly(u1))`, `φ = 2π·u2 − π`, `(z_v, z_ω) = (r · cos φ, r · sin φ)` with
//! the polynomial [`sincos_pi`] and [`ln_poly`]. Both members of the
//! Box–Muller pair are used (one per control channel), so a step costs two hashes.
//!
//! `hash4`'s first three words are the same for all steps of a sample, so they are hashed
//! once per sample ([`sample_prefix`]) and each step only runs the last mixing round.

use super::dynamics::{sincos_pi, PI, TAU};
use crate::rng::mix32;

/// ln 2 in f32.
const LN2: f32 = std::f32::consts::LN_2;
/// √2 in f32.
const SQRT2: f32 = std::f32::consts::SQRT_2;

/// Natural logarithm of a positive normal f32, to about 1e-7 relative: exponent from the
/// bits, mantissa folded to [√½, √2), then the atanh series 2(s + s³/3 + s⁵/5 + s⁷/7).
#[inline(always)]
pub fn ln_poly(x: f32) -> f32 {
    let bits = x.to_bits();
    let mut e = ((bits >> 23) & 0xff) as i32 - 127;
    let mut m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    let big = m > SQRT2;
    m = if big { m * 0.5 } else { m };
    e = if big { e + 1 } else { e };
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let lm = 2.0 * s * (1.0 + s2 * (0.333_333_34 + s2 * (0.2 + s2 * 0.142_857_15)));
    e as f32 * LN2 + lm
}

/// The first three rounds of `hash4(seed, cycle, sample, ·)`.
#[inline(always)]
pub fn sample_prefix(seed: u32, cycle: u32, sample: u32) -> u32 {
    let mut h = mix32(seed ^ 0x9e37_79b9);
    h = mix32(h ^ cycle);
    mix32(h ^ sample)
}

/// The standard normal pair (z_v, z_ω) for step `t` of the sample whose prefix is `prefix`.
#[inline(always)]
pub fn normal_pair(prefix: u32, t: u32) -> (f32, f32) {
    let h1 = mix32(prefix ^ (2 * t));
    let h2 = mix32(prefix ^ (2 * t + 1));
    let u1 = ((h1 >> 8) as f32 + 1.0) * (1.0 / 16_777_216.0);
    let u2 = (h2 >> 8) as f32 * (1.0 / 16_777_216.0);
    let r = (-2.0 * ln_poly(u1)).sqrt();
    // The angle 2π·u2 − π is uniform on [−π, π) like 2π·u2, and needs no range reduction.
    let (s, c) = sincos_pi(TAU * u2 - PI);
    (r * c, r * s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::hash4;

    #[test]
    fn prefix_equals_hash4() {
        for k in [0u32, 1, 77, 1023] {
            for t in [0u32, 5, 99] {
                let p = sample_prefix(42, 7, k);
                assert_eq!(mix32(p ^ (2 * t + 1)), hash4(42, 7, k, 2 * t + 1));
            }
        }
    }

    #[test]
    fn ln_poly_matches_libm() {
        let mut worst = 0.0f32;
        for i in 1..=100_000u32 {
            let x = i as f32 / 100_000.0;
            worst = worst.max((ln_poly(x) - x.ln()).abs());
        }
        let tiny = 1.0 / 16_777_216.0f32;
        worst = worst.max((ln_poly(tiny) - tiny.ln()).abs());
        assert!(worst < 2e-6, "worst {worst}");
    }

    #[test]
    fn pairs_are_standard_normal_and_uncorrelated() {
        let n = 200_000u32;
        let (mut s0, mut s1, mut q0, mut q1, mut c01) = (0f64, 0f64, 0f64, 0f64, 0f64);
        for i in 0..n {
            let (a, b) = normal_pair(sample_prefix(1, 2, i / 100), i % 100);
            let (a, b) = (a as f64, b as f64);
            s0 += a;
            s1 += b;
            q0 += a * a;
            q1 += b * b;
            c01 += a * b;
        }
        let n = n as f64;
        for (m, v) in [(s0 / n, q0 / n), (s1 / n, q1 / n)] {
            assert!(
                m.abs() < 0.01 && (v - 1.0).abs() < 0.015,
                "mean {m} var {v}"
            );
        }
        assert!((c01 / n).abs() < 0.01, "corr {}", c01 / n);
    }
}
