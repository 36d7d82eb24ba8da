//! Fixed-width lane vectors for the CPU rollout: `[f32; LANES]` / `[u32; LANES]` with
//! element-wise operations that LLVM turns into SIMD (8 lanes: one AVX2 register).
//!
//! The functions here are the lane-wise twins of [`super::noise`] and [`super::dynamics`]
//! — same operations in the same order, so results are bit-identical to the scalar
//! reference (a unit test checks that); the scalar versions remain the documented formula.
// The polynomial coefficients are written as the WGSL writes them.
#![allow(clippy::excessive_precision, clippy::should_implement_trait)]

use super::dynamics::{HALF_PI, PI, TAU};
use std::ops::{Add, BitXor, Div, Mul, Neg, Sub};

/// Lanes per vector.
pub const LANES: usize = 8;

/// f32 lanes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct F(pub [f32; LANES]);
/// u32 lanes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct U(pub [u32; LANES]);
/// Lane mask (all ones = true).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct M(pub [u32; LANES]);

macro_rules! map2 {
    ($a:expr, $b:expr, |$x:ident, $y:ident| $e:expr) => {{
        let mut r = [Default::default(); LANES];
        for i in 0..LANES {
            let ($x, $y) = ($a[i], $b[i]);
            r[i] = $e;
        }
        r
    }};
}
macro_rules! map1 {
    ($a:expr, |$x:ident| $e:expr) => {{
        let mut r = [Default::default(); LANES];
        for i in 0..LANES {
            let $x = $a[i];
            r[i] = $e;
        }
        r
    }};
}

macro_rules! binop {
    ($tr:ident, $f:ident, $op:tt) => {
        impl $tr for F {
            type Output = F;
            #[inline(always)]
            fn $f(self, o: F) -> F {
                F(map2!(self.0, o.0, |a, b| a $op b))
            }
        }
    };
}
binop!(Add, add, +);
binop!(Sub, sub, -);
binop!(Mul, mul, *);
binop!(Div, div, /);

impl Neg for F {
    type Output = F;
    #[inline(always)]
    fn neg(self) -> F {
        F(map1!(self.0, |a| -a))
    }
}

impl F {
    /// All lanes `v`.
    #[inline(always)]
    pub fn splat(v: f32) -> F {
        F([v; LANES])
    }
    /// Lane-wise floor.
    #[inline(always)]
    pub fn floor(self) -> F {
        F(map1!(self.0, |a| a.floor()))
    }
    /// Lane-wise square root.
    #[inline(always)]
    pub fn sqrt(self) -> F {
        F(map1!(self.0, |a| a.sqrt()))
    }
    /// Lane-wise |a|.
    #[inline(always)]
    pub fn abs(self) -> F {
        F(map1!(self.0, |a| a.abs()))
    }
    /// Lane-wise clamp(a, lo, hi) = min(max(a, lo), hi) (as WGSL's clamp).
    #[inline(always)]
    pub fn clamp(self, lo: f32, hi: f32) -> F {
        F(map1!(self.0, |a| a.max(lo).min(hi)))
    }
    /// a > b.
    #[inline(always)]
    pub fn gt(self, o: F) -> M {
        M(map2!(self.0, o.0, |a, b| if a > b { !0u32 } else { 0 }))
    }
    /// a < b.
    #[inline(always)]
    pub fn lt(self, o: F) -> M {
        M(map2!(self.0, o.0, |a, b| if a < b { !0u32 } else { 0 }))
    }
    /// The bits.
    #[inline(always)]
    pub fn to_bits(self) -> U {
        U(map1!(self.0, |a| a.to_bits()))
    }
    /// From bits.
    #[inline(always)]
    pub fn from_bits(u: U) -> F {
        F(map1!(u.0, |a| f32::from_bits(a)))
    }
    /// Truncation to u32 of values first clamped to [0, hi] (hi < 2³¹). The clamp makes
    /// the unchecked conversion sound (f32::max maps NaN to 0) and lets it compile to one
    /// SIMD convert instead of Rust's saturating, NaN-checking scalar casts.
    #[inline(always)]
    pub fn clamp_to_u32(self, hi: f32) -> U {
        debug_assert!(hi < 2_147_483_520.0);
        // SAFETY: every value is finite and in [0, hi] ⊂ i32's range after the clamp.
        U(map1!(
            self.0,
            |a| unsafe { a.max(0.0).min(hi).to_int_unchecked::<i32>() } as u32
        ))
    }
}

impl U {
    /// All lanes `v`.
    #[inline(always)]
    pub fn splat(v: u32) -> U {
        U([v; LANES])
    }
    /// Lane-wise wrapping multiply.
    #[inline(always)]
    pub fn wmul(self, c: u32) -> U {
        U(map1!(self.0, |a| a.wrapping_mul(c)))
    }
    /// Lane-wise wrapping add.
    #[inline(always)]
    pub fn wadd(self, o: U) -> U {
        U(map2!(self.0, o.0, |a, b| a.wrapping_add(b)))
    }
    /// Lane-wise logical shift right.
    #[inline(always)]
    pub fn shr(self, s: u32) -> U {
        U(map1!(self.0, |a| a >> s))
    }
    /// Lane-wise and.
    #[inline(always)]
    pub fn and(self, c: u32) -> U {
        U(map1!(self.0, |a| a & c))
    }
    /// Lane-wise or.
    #[inline(always)]
    pub fn or(self, c: u32) -> U {
        U(map1!(self.0, |a| a | c))
    }
    /// Values below 2²⁴ to f32 (exact; via i32).
    #[inline(always)]
    pub fn small_to_f32(self) -> F {
        F(map1!(self.0, |a| (a as i32) as f32))
    }
    /// Signed reinterpretation to f32 (`e as f32` of an i32).
    #[inline(always)]
    pub fn signed_to_f32(self) -> F {
        F(map1!(self.0, |a| (a as i32) as f32))
    }
}

impl BitXor for U {
    type Output = U;
    #[inline(always)]
    fn bitxor(self, o: U) -> U {
        U(map2!(self.0, o.0, |a, b| a ^ b))
    }
}

impl M {
    /// select(m, a, b): a where the mask is set.
    #[inline(always)]
    pub fn select(self, a: F, b: F) -> F {
        let (a, b) = (a.to_bits(), b.to_bits());
        F::from_bits(U(map2!(self.0, map2!(a.0, b.0, |x, y| x ^ y), |m, d| m & d)) ^ b)
    }
    /// select on u32 lanes.
    #[inline(always)]
    pub fn select_u(self, a: U, b: U) -> U {
        U(map2!(self.0, map2!(a.0, b.0, |x, y| x ^ y), |m, d| m & d)) ^ b
    }
    /// Lane-wise or.
    #[inline(always)]
    pub fn or(self, o: M) -> M {
        M(map2!(self.0, o.0, |a, b| a | b))
    }
}

/// Lane-wise [`crate::rng::mix32`].
#[inline(always)]
pub fn mix32(x: U) -> U {
    let x = x ^ x.shr(16);
    let x = x.wmul(0x7feb_352d);
    let x = x ^ x.shr(15);
    let x = x.wmul(0x846c_a68b);
    x ^ x.shr(16)
}

/// Lane-wise [`super::dynamics::sincos`] (the rollout reduces θ₀ once, in scalar; this
/// twin is kept to test the lane arithmetic against the scalar reference).
#[cfg(test)]
#[inline(always)]
pub fn sincos(x: F) -> (F, F) {
    let k = (x * F::splat(super::dynamics::INV_TAU) + F::splat(0.5)).floor();
    sincos_pi(x - k * F::splat(TAU))
}

/// Lane-wise [`super::dynamics::sincos_small`].
#[inline(always)]
pub fn sincos_small(d: F) -> (F, F) {
    let c = |v: f32| F::splat(v);
    let d2 = d * d;
    let s =
        d * (c(1.0) + d2 * (c(-1.666_666_7e-1) + d2 * (c(8.333_333_3e-3) + d2 * c(-1.984_127e-4))));
    let co = c(1.0)
        + d2 * (c(-0.5)
            + d2 * (c(4.166_666_8e-2) + d2 * (c(-1.388_888_9e-3) + d2 * c(2.480_158_7e-5))));
    (s, co)
}

/// Lane-wise [`super::dynamics::sincos_pi`].
#[inline(always)]
pub fn sincos_pi(r: F) -> (F, F) {
    let hi = r.gt(F::splat(HALF_PI));
    let lo = r.lt(F::splat(-HALF_PI));
    let rf = hi.select(F::splat(PI) - r, lo.select(F::splat(-PI) - r, r));
    let sgn = hi.or(lo).select(F::splat(-1.0), F::splat(1.0));
    let r2 = rf * rf;
    let c = |v: f32| F::splat(v);
    let s = rf
        * (c(1.0)
            + r2 * (c(-1.666_666_7e-1)
                + r2 * (c(8.333_333_3e-3)
                    + r2 * (c(-1.984_127e-4) + r2 * (c(2.755_732e-6) + r2 * c(-2.505_210_8e-8))))));
    let co = c(1.0)
        + r2 * (c(-0.5)
            + r2 * (c(4.166_666_8e-2)
                + r2 * (c(-1.388_888_9e-3)
                    + r2 * (c(2.480_158_7e-5)
                        + r2 * (c(-2.755_732e-7) + r2 * c(2.087_675_7e-9))))));
    (s, sgn * co)
}

/// Lane-wise [`super::noise::ln_poly`].
#[inline(always)]
pub fn ln_poly(x: F) -> F {
    let bits = x.to_bits();
    let e = bits.shr(23).and(0xff).wadd(U::splat((-127i32) as u32));
    let m = F::from_bits(bits.and(0x007f_ffff).or(0x3f80_0000));
    let big = m.gt(F::splat(std::f32::consts::SQRT_2));
    let m = big.select(m * F::splat(0.5), m);
    let e = big.select_u(e.wadd(U::splat(1)), e);
    let s = (m - F::splat(1.0)) / (m + F::splat(1.0));
    let s2 = s * s;
    let lm = F::splat(2.0)
        * s
        * (F::splat(1.0)
            + s2 * (F::splat(0.333_333_34) + s2 * (F::splat(0.2) + s2 * F::splat(0.142_857_15))));
    e.signed_to_f32() * F::splat(std::f32::consts::LN_2) + lm
}

/// Lane-wise [`super::noise::normal_pair`].
#[inline(always)]
pub fn normal_pair(prefix: U, t: u32) -> (F, F) {
    let h1 = mix32(prefix ^ U::splat(2 * t));
    let h2 = mix32(prefix ^ U::splat(2 * t + 1));
    let u1 = (h1.shr(8).small_to_f32() + F::splat(1.0)) * F::splat(1.0 / 16_777_216.0);
    let u2 = h2.shr(8).small_to_f32() * F::splat(1.0 / 16_777_216.0);
    let r = (F::splat(-2.0) * ln_poly(u1)).sqrt();
    let (s, c) = sincos_pi(F::splat(TAU) * u2 - F::splat(PI));
    (r * c, r * s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::{dynamics, noise};

    #[test]
    fn lanes_equal_scalar_reference_bitwise() {
        for blk in 0..200u32 {
            let mut xs = [0.0f32; LANES];
            let mut pre = [0u32; LANES];
            for l in 0..LANES {
                let i = blk * LANES as u32 + l as u32;
                xs[l] = (i as f32 - 1600.0) * 0.013;
                pre[l] = noise::sample_prefix(5, blk, l as u32);
            }
            let (s, c) = sincos(F(xs));
            let (ss, cs) = sincos_small(F(xs.map(|x| x * 0.01)));
            let ln = ln_poly(F(xs.map(|x| x.abs() * 0.05 + 1e-7)));
            let (z0, z1) = normal_pair(U(pre), blk);
            for l in 0..LANES {
                let (rs, rc) = dynamics::sincos(xs[l]);
                assert_eq!(
                    (s.0[l].to_bits(), c.0[l].to_bits()),
                    (rs.to_bits(), rc.to_bits())
                );
                let (rss, rcs) = dynamics::sincos_small(xs[l] * 0.01);
                assert_eq!(
                    (ss.0[l].to_bits(), cs.0[l].to_bits()),
                    (rss.to_bits(), rcs.to_bits())
                );
                let rl = noise::ln_poly(xs[l].abs() * 0.05 + 1e-7);
                assert_eq!(ln.0[l].to_bits(), rl.to_bits());
                let (r0, r1) = noise::normal_pair(pre[l], blk);
                assert_eq!(
                    (z0.0[l].to_bits(), z1.0[l].to_bits()),
                    (r0.to_bits(), r1.to_bits())
                );
            }
        }
    }
}
