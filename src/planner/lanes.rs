//! Fixed-width lane vectors for the CPU rollout: `[f32; N]` / `[u32; N]` with element-wise
//! operations that LLVM turns into SIMD (8 lanes: one AVX2 register; 16: one AVX-512
//! register).
//!
//! The functions here are the lane-wise twins of [`super::noise`] and [`super::dynamics`]
//! — same operations in the same order, so results are bit-identical to the scalar
//! reference (a unit test checks that); the scalar versions remain the documented formula.
// The polynomial coefficients are written as the WGSL writes them.
#![allow(clippy::excessive_precision, clippy::should_implement_trait)]

use super::dynamics::{HALF_PI, PI, TAU};
use std::ops::{Add, BitXor, Div, Mul, Neg, Sub};

/// Lanes per vector of the AVX2 and portable kernels.
pub const LANES: usize = 8;
/// Lanes per vector of the AVX-512 kernel.
pub const WIDE: usize = 16;

/// f32 lanes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct F<const N: usize = LANES>(pub [f32; N]);
/// u32 lanes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct U<const N: usize = LANES>(pub [u32; N]);
/// Lane mask (all ones = true).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct M<const N: usize = LANES>(pub [u32; N]);

macro_rules! map2 {
    ($a:expr, $b:expr, |$x:ident, $y:ident| $e:expr) => {{
        let mut r = [Default::default(); N];
        for i in 0..N {
            let ($x, $y) = ($a[i], $b[i]);
            r[i] = $e;
        }
        r
    }};
}
macro_rules! map1 {
    ($a:expr, |$x:ident| $e:expr) => {{
        let mut r = [Default::default(); N];
        for i in 0..N {
            let $x = $a[i];
            r[i] = $e;
        }
        r
    }};
}

macro_rules! binop {
    ($tr:ident, $f:ident, $op:tt) => {
        impl<const N: usize> $tr for F<N> {
            type Output = F<N>;
            #[inline(always)]
            fn $f(self, o: F<N>) -> F<N> {
                F(map2!(self.0, o.0, |a, b| a $op b))
            }
        }
    };
}
binop!(Add, add, +);
binop!(Sub, sub, -);
binop!(Mul, mul, *);
binop!(Div, div, /);

impl<const N: usize> Neg for F<N> {
    type Output = F<N>;
    #[inline(always)]
    fn neg(self) -> F<N> {
        F(map1!(self.0, |a| -a))
    }
}

impl<const N: usize> F<N> {
    /// All lanes `v`.
    #[inline(always)]
    pub fn splat(v: f32) -> F<N> {
        F([v; N])
    }
    /// Lane-wise floor.
    #[inline(always)]
    pub fn floor(self) -> F<N> {
        F(map1!(self.0, |a| a.floor()))
    }
    /// Lane-wise square root.
    #[inline(always)]
    pub fn sqrt(self) -> F<N> {
        F(map1!(self.0, |a| a.sqrt()))
    }
    /// Lane-wise |a|.
    #[inline(always)]
    pub fn abs(self) -> F<N> {
        F(map1!(self.0, |a| a.abs()))
    }
    /// Lane-wise clamp(a, lo, hi) = min(max(a, lo), hi) (as WGSL's clamp).
    #[inline(always)]
    pub fn clamp(self, lo: f32, hi: f32) -> F<N> {
        F(map1!(self.0, |a| a.max(lo).min(hi)))
    }
    /// Lane-wise max(a, b) (f32::max).
    #[inline(always)]
    pub fn max(self, o: F<N>) -> F<N> {
        F(map2!(self.0, o.0, |a, b| a.max(b)))
    }
    /// Lane-wise clamp between lane bounds, min(max(a, lo), hi) (as WGSL's clamp).
    #[inline(always)]
    pub fn clamp_lanes(self, lo: F<N>, hi: F<N>) -> F<N> {
        let above: [f32; N] = map2!(self.0, lo.0, |a, l| a.max(l));
        F(map2!(above, hi.0, |a, h| a.min(h)))
    }
    /// a > b.
    #[inline(always)]
    pub fn gt(self, o: F<N>) -> M<N> {
        M(map2!(self.0, o.0, |a, b| if a > b { !0u32 } else { 0 }))
    }
    /// a < b.
    #[inline(always)]
    pub fn lt(self, o: F<N>) -> M<N> {
        M(map2!(self.0, o.0, |a, b| if a < b { !0u32 } else { 0 }))
    }
    /// The bits.
    #[inline(always)]
    pub fn to_bits(self) -> U<N> {
        U(map1!(self.0, |a| a.to_bits()))
    }
    /// From bits.
    #[inline(always)]
    pub fn from_bits(u: U<N>) -> F<N> {
        F(map1!(u.0, |a| f32::from_bits(a)))
    }
    /// Truncation to u32 of values first clamped to [0, hi] (hi < 2³¹). The clamp makes
    /// the unchecked conversion sound (f32::max maps NaN to 0) and lets it compile to one
    /// SIMD convert instead of Rust's saturating, NaN-checking scalar casts.
    #[inline(always)]
    pub fn clamp_to_u32(self, hi: f32) -> U<N> {
        debug_assert!(hi < 2_147_483_520.0);
        // SAFETY: every value is finite and in [0, hi] ⊂ i32's range after the clamp.
        U(map1!(
            self.0,
            |a| unsafe { a.max(0.0).min(hi).to_int_unchecked::<i32>() } as u32
        ))
    }
}

impl<const N: usize> U<N> {
    /// All lanes `v`.
    #[inline(always)]
    pub fn splat(v: u32) -> U<N> {
        U([v; N])
    }
    /// Lane-wise wrapping multiply.
    #[inline(always)]
    pub fn wmul(self, c: u32) -> U<N> {
        U(map1!(self.0, |a| a.wrapping_mul(c)))
    }
    /// Lane-wise wrapping add.
    #[inline(always)]
    pub fn wadd(self, o: U<N>) -> U<N> {
        U(map2!(self.0, o.0, |a, b| a.wrapping_add(b)))
    }
    /// Lane-wise logical shift right.
    #[inline(always)]
    pub fn shr(self, s: u32) -> U<N> {
        U(map1!(self.0, |a| a >> s))
    }
    /// Lane-wise and.
    #[inline(always)]
    pub fn and(self, c: u32) -> U<N> {
        U(map1!(self.0, |a| a & c))
    }
    /// Lane-wise or.
    #[inline(always)]
    pub fn or(self, c: u32) -> U<N> {
        U(map1!(self.0, |a| a | c))
    }
    /// Values below 2²⁴ to f32 (exact; via i32).
    #[inline(always)]
    pub fn small_to_f32(self) -> F<N> {
        F(map1!(self.0, |a| (a as i32) as f32))
    }
    /// Signed reinterpretation to f32 (`e as f32` of an i32).
    #[inline(always)]
    pub fn signed_to_f32(self) -> F<N> {
        F(map1!(self.0, |a| (a as i32) as f32))
    }
}

impl<const N: usize> BitXor for U<N> {
    type Output = U<N>;
    #[inline(always)]
    fn bitxor(self, o: U<N>) -> U<N> {
        U(map2!(self.0, o.0, |a, b| a ^ b))
    }
}

impl<const N: usize> M<N> {
    /// select(m, a, b): a where the mask is set.
    #[inline(always)]
    pub fn select(self, a: F<N>, b: F<N>) -> F<N> {
        F::from_bits(self.select_u(a.to_bits(), b.to_bits()))
    }
    /// select on u32 lanes. One pass per lane: at 16 lanes LLVM scalarises the
    /// three-pass form (xor, and, xor as separate lane loops).
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // the lane-index form is what vectorises
    pub fn select_u(self, a: U<N>, b: U<N>) -> U<N> {
        let mut r = [0u32; N];
        for i in 0..N {
            r[i] = ((a.0[i] ^ b.0[i]) & self.0[i]) ^ b.0[i];
        }
        U(r)
    }
    /// Lane-wise or.
    #[inline(always)]
    pub fn or(self, o: M<N>) -> M<N> {
        M(map2!(self.0, o.0, |a, b| a | b))
    }
}

/// Lane-wise [`crate::rng::mix32`].
#[inline(always)]
pub fn mix32<const N: usize>(x: U<N>) -> U<N> {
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
pub fn sincos<const N: usize>(x: F<N>) -> (F<N>, F<N>) {
    let k = (x * F::<N>::splat(super::dynamics::INV_TAU) + F::<N>::splat(0.5)).floor();
    sincos_pi(x - k * F::<N>::splat(TAU))
}

/// Lane-wise [`super::dynamics::sincos_small`].
#[inline(always)]
pub fn sincos_small<const N: usize>(d: F<N>) -> (F<N>, F<N>) {
    let c = |v: f32| F::<N>::splat(v);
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
pub fn sincos_pi<const N: usize>(r: F<N>) -> (F<N>, F<N>) {
    let hi = r.gt(F::<N>::splat(HALF_PI));
    let lo = r.lt(F::<N>::splat(-HALF_PI));
    let rf = hi.select(F::<N>::splat(PI) - r, lo.select(F::<N>::splat(-PI) - r, r));
    let sgn = hi.or(lo).select(F::<N>::splat(-1.0), F::<N>::splat(1.0));
    let r2 = rf * rf;
    let c = |v: f32| F::<N>::splat(v);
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
pub fn ln_poly<const N: usize>(x: F<N>) -> F<N> {
    let bits = x.to_bits();
    let e = bits.shr(23).and(0xff).wadd(U::<N>::splat((-127i32) as u32));
    let m = F::from_bits(bits.and(0x007f_ffff).or(0x3f80_0000));
    let big = m.gt(F::<N>::splat(std::f32::consts::SQRT_2));
    let m = big.select(m * F::<N>::splat(0.5), m);
    let e = big.select_u(e.wadd(U::<N>::splat(1)), e);
    let s = (m - F::<N>::splat(1.0)) / (m + F::<N>::splat(1.0));
    let s2 = s * s;
    let lm = F::<N>::splat(2.0)
        * s
        * (F::<N>::splat(1.0)
            + s2 * (F::<N>::splat(0.333_333_34)
                + s2 * (F::<N>::splat(0.2) + s2 * F::<N>::splat(0.142_857_15))));
    e.signed_to_f32() * F::<N>::splat(std::f32::consts::LN_2) + lm
}

/// Lane-wise [`super::noise::normal_pair`].
#[inline(always)]
pub fn normal_pair<const N: usize>(prefix: U<N>, t: u32) -> (F<N>, F<N>) {
    let h1 = mix32(prefix ^ U::<N>::splat(2 * t));
    let h2 = mix32(prefix ^ U::<N>::splat(2 * t + 1));
    let u1 = (h1.shr(8).small_to_f32() + F::<N>::splat(1.0)) * F::<N>::splat(1.0 / 16_777_216.0);
    let u2 = h2.shr(8).small_to_f32() * F::<N>::splat(1.0 / 16_777_216.0);
    let r = (F::<N>::splat(-2.0) * ln_poly(u1)).sqrt();
    let (s, c) = sincos_pi(F::<N>::splat(TAU) * u2 - F::<N>::splat(PI));
    (r * c, r * s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::{dynamics, noise};

    #[test]
    fn lanes_equal_scalar_reference_bitwise() {
        check::<LANES>();
        check::<WIDE>();
    }

    /// Every lane function of width N against its scalar twin, bit for bit.
    fn check<const N: usize>() {
        for blk in 0..200u32 {
            let mut xs = [0.0f32; N];
            let mut pre = [0u32; N];
            for l in 0..N {
                let i = blk * N as u32 + l as u32;
                xs[l] = (i as f32 - 1600.0) * 0.013;
                pre[l] = noise::sample_prefix(5, blk, l as u32);
            }
            let (s, c) = sincos(F(xs));
            let (ss, cs) = sincos_small(F(xs.map(|x| x * 0.01)));
            let ln = ln_poly(F(xs.map(|x| x.abs() * 0.05 + 1e-7)));
            let (z0, z1) = normal_pair(U(pre), blk);
            for l in 0..N {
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
