//! Counter-based random numbers shared by every path that must draw the *same* numbers:
//! the seeded weight initialisation (Rust and `python/rsnet_ref.py` compute it identically),
//! and the MPPI noise (the CPU planner and `shaders/mppi_rollout.wgsl` compute it identically).
//!
//! Everything is 32-bit integer arithmetic so that WGSL (no u64) and numpy (uint32 wrapping)
//! reproduce it bit for bit. The mixer is Chris Wellons' `lowbias32`.

/// One round of the `lowbias32` integer hash. Bijective on u32.
#[inline]
pub fn mix32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

/// Hash of a 4-word counter. `hash4(seed, a, b, c)` is the value every consumer agrees on.
#[inline]
pub fn hash4(k0: u32, k1: u32, k2: u32, k3: u32) -> u32 {
    let mut h = mix32(k0 ^ 0x9e37_79b9);
    h = mix32(h ^ k1);
    h = mix32(h ^ k2);
    mix32(h ^ k3)
}

/// A uniform number in [0, 1) with 24 bits of resolution (exact in f32).
#[inline]
pub fn unit_f32(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// A standard normal number from two hashes (Box–Muller, cosine branch).
/// `u1` is moved into (0, 1] so that the logarithm is finite.
#[inline]
pub fn normal_f32(h1: u32, h2: u32) -> f32 {
    let u1 = ((h1 >> 8) as f32 + 1.0) * (1.0 / 16_777_216.0);
    let u2 = unit_f32(h2);
    (-2.0 * u1.ln()).sqrt() * (core::f32::consts::TAU * u2).cos()
}

/// FNV-1a (32-bit) of a string: a stable id for a tensor name, used to key its seeded values.
pub fn fnv1a32(s: &str) -> u32 {
    let mut h: u32 = 0x811c_9dc5;
    for b in s.bytes() {
        h ^= b as u32;
        h = h.wrapping_mul(0x0100_0193);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values_are_stable() {
        // These pin the generator: python/rsnet_ref.py asserts the same numbers.
        assert_eq!(fnv1a32(""), 0x811c_9dc5);
        assert_eq!(fnv1a32("a"), 0xe40c_292c);
        assert_eq!(mix32(1), 0x6889_90c0);
        assert_ne!(hash4(0, 0, 0, 0), 0);
    }

    #[test]
    fn uniform_is_in_range_and_roughly_flat() {
        let n = 100_000u32;
        let mut sum = 0.0f64;
        for i in 0..n {
            let u = unit_f32(hash4(7, 1, i, 0));
            assert!((0.0..1.0).contains(&u));
            sum += u as f64;
        }
        let mean = sum / n as f64;
        assert!((mean - 0.5).abs() < 0.01, "mean {mean}");
    }

    #[test]
    fn normal_has_unit_variance() {
        let n = 100_000u32;
        let (mut s, mut s2) = (0.0f64, 0.0f64);
        for i in 0..n {
            let z = normal_f32(hash4(3, 9, i, 0), hash4(3, 9, i, 1)) as f64;
            assert!(z.is_finite());
            s += z;
            s2 += z * z;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!(
            mean.abs() < 0.02 && (var - 1.0).abs() < 0.03,
            "{mean} {var}"
        );
    }
}
