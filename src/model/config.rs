//! The one source of truth for RS-Net's shapes and constants (SPEC §1).
//!
//! Every size the CPU and GPU paths use is derived here from the input size.

use crate::error::{Error, Result};

/// Output spectrum bands.
pub const BANDS: usize = 1550;
/// Stem (conv0) output channels.
pub const STEM_CH: usize = 64;
/// Dense-layer growth rate (channels each layer appends).
pub const GROWTH: usize = 32;
/// Dense-layer bottleneck width (bn_size 4 × growth 32).
pub const BOTTLENECK: usize = 128;
/// Dense layers in block 1.
pub const BLOCK1_LAYERS: usize = 6;
/// Dense layers of block 2 that RS-Net uses (denselayer1..12).
pub const BLOCK2_LAYERS: usize = 12;
/// Channels after block 1 (64 + 6·32).
pub const BLOCK1_CH: usize = STEM_CH + BLOCK1_LAYERS * GROWTH;
/// Transition-1 output channels (x_8).
pub const TRANS1_CH: usize = 128;
/// Channels of the block-2 buffer (x_8 plus all 12 layers' growth).
pub const BLOCK2_CH: usize = TRANS1_CH + BLOCK2_LAYERS * GROWTH;
/// Channels of the fused tensor x_f = x_8 ⊕ denselayer12's 32 outputs.
pub const FUSE_CH: usize = TRANS1_CH + GROWTH;
/// Texture statistics of x_f each pass also returns: every channel's mean over its pixels,
/// then every channel's standard deviation (population), for the OOD score (`crate::ood`).
pub const XF_STATS: usize = 2 * FUSE_CH;
/// reduce1 output channels.
pub const REDUCE1_CH: usize = 64;
/// reduce2 output channels.
pub const REDUCE2_CH: usize = 9;
/// Hidden widths of the task heads (1550 → 512 → 128 → K).
pub const HEAD_HIDDEN: [usize; 2] = [512, 128];
/// Input side length the paper uses.
pub const DEFAULT_INPUT: usize = 224;
/// BatchNorm epsilon (PyTorch default).
pub const BN_EPS: f32 = 1e-5;
/// Smallest input side for which reduce2 still has one output pixel.
pub const MIN_INPUT: usize = 37;
/// Largest input side accepted (keeps buffers within reason).
pub const MAX_INPUT: usize = 1024;

/// Wavelength of the first band (nm): StellarNet BlueWave pixel 250 on the VAST unit's
/// calibration (SPEC §1).
pub const WAVELENGTH_FIRST_NM: f32 = 427.6;
/// Wavelength of the last band (nm), pixel 1799.
pub const WAVELENGTH_LAST_NM: f32 = 1061.6;

/// Wavelength of band `i` (0-based), linear between the calibrated ends.
pub fn wavelength_nm(i: usize) -> f32 {
    WAVELENGTH_FIRST_NM + (WAVELENGTH_LAST_NM - WAVELENGTH_FIRST_NM) * i as f32 / (BANDS - 1) as f32
}

/// Input channels of dense layer `l` (0-based) of a block whose input has `c0` channels.
pub const fn dense_in_ch(c0: usize, l: usize) -> usize {
    c0 + l * GROWTH
}

/// Spatial sizes of every stage for one square input side.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shapes {
    /// Input side (pixels).
    pub input: usize,
    /// conv0 output side (7×7 s2 p3).
    pub conv0: usize,
    /// Stem output side (after the 3×3 s2 p1 max pool) = block 1 side.
    pub stem: usize,
    /// x_8 side (after the 2×2 average pool) = block 2 side.
    pub x8: usize,
    /// reduce1 output side (3×3, no padding).
    pub reduce1: usize,
    /// reduce2 output side (3×3, no padding).
    pub reduce2: usize,
}

impl Shapes {
    /// Shapes for a square input of side `input`.
    pub fn for_input(input: usize) -> Result<Shapes> {
        if !(MIN_INPUT..=MAX_INPUT).contains(&input) {
            return Err(Error::Input(format!(
                "network input size {input} is outside {MIN_INPUT}..={MAX_INPUT}"
            )));
        }
        let conv0 = (input - 1) / 2 + 1;
        let stem = (conv0 - 1) / 2 + 1;
        let x8 = stem / 2;
        let reduce1 = x8 - 2;
        let reduce2 = reduce1 - 2;
        Ok(Shapes {
            input,
            conv0,
            stem,
            x8,
            reduce1,
            reduce2,
        })
    }

    /// fc1's input width: reduce2's output flattened (9 · side²).
    pub fn flatten(&self) -> usize {
        REDUCE2_CH * self.reduce2 * self.reduce2
    }

    /// The input side whose flatten size is `fc1_in`, for checkpoints trained at other sizes.
    /// Several sides give the same size; this returns `8·(r+4)`, the one without cropping
    /// (224 for 5184). An impossible size is an error saying why.
    pub fn input_for_flatten(fc1_in: usize) -> Result<usize> {
        let why = |m: String| Error::Input(m);
        if fc1_in == 0 || !fc1_in.is_multiple_of(REDUCE2_CH) {
            return Err(why(format!(
                "fc1 takes {fc1_in} inputs, which is not 9·s² for any side s (reduce2 has 9 channels)"
            )));
        }
        let sq = fc1_in / REDUCE2_CH;
        let r = (sq as f64).sqrt().round() as usize;
        if r * r != sq {
            return Err(why(format!(
                "fc1 takes {fc1_in} = 9·{sq} inputs, and {sq} is not a square side², so no square input fits \
                 (the paper's 1944 is such a case; 224² input gives 5184)"
            )));
        }
        let input = 8 * (r + 4);
        let s = Shapes::for_input(input)?;
        debug_assert_eq!(s.flatten(), fc1_in);
        Ok(input)
    }

    /// Floating-point operations of one patch through the spectral network (2 per MAC).
    pub fn flops_per_patch(&self) -> f64 {
        let mut macs = 0f64;
        let hw = |s: usize| (s * s) as f64;
        macs += hw(self.conv0) * (STEM_CH * 3 * 49) as f64;
        for l in 0..BLOCK1_LAYERS {
            macs += hw(self.stem)
                * (dense_in_ch(STEM_CH, l) * BOTTLENECK + BOTTLENECK * 9 * GROWTH) as f64;
        }
        macs += hw(self.stem) * (BLOCK1_CH * TRANS1_CH) as f64;
        for l in 0..BLOCK2_LAYERS {
            macs += hw(self.x8)
                * (dense_in_ch(TRANS1_CH, l) * BOTTLENECK + BOTTLENECK * 9 * GROWTH) as f64;
        }
        macs += hw(self.reduce1) * (FUSE_CH * 9 * REDUCE1_CH) as f64;
        macs += hw(self.reduce2) * (REDUCE1_CH * 9 * REDUCE2_CH) as f64;
        macs += (self.flatten() * BANDS + BANDS * BANDS) as f64;
        2.0 * macs
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_at_224_match_the_spec_table() {
        let s = Shapes::for_input(224).unwrap();
        assert_eq!(
            (s.conv0, s.stem, s.x8, s.reduce1, s.reduce2),
            (112, 56, 28, 26, 24)
        );
        assert_eq!(s.flatten(), 5184);
        assert_eq!(BLOCK1_CH, 256);
        assert_eq!(FUSE_CH, 160);
        // SPEC §5: about 4.1 GFLOP a patch.
        assert!(
            (s.flops_per_patch() / 1e9 - 4.1).abs() < 0.05,
            "{}",
            s.flops_per_patch()
        );
    }

    #[test]
    fn flatten_size_maps_back_to_an_input_size() {
        assert_eq!(Shapes::input_for_flatten(5184).unwrap(), 224);
        assert_eq!(Shapes::input_for_flatten(144).unwrap(), 64);
        let e = Shapes::input_for_flatten(1944).unwrap_err().to_string();
        assert!(e.contains("1944") && e.contains("not a square"), "{e}");
        assert!(Shapes::input_for_flatten(5185).is_err());
        assert!(Shapes::input_for_flatten(0).is_err());
        assert!(Shapes::for_input(36).is_err());
        assert_eq!(Shapes::for_input(37).unwrap().reduce2, 1);
    }
}
