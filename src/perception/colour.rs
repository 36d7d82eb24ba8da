//! The working image the segmenters see: the frame box-averaged down to a bounded size, as
//! planar float RGB (0–255) and CIELAB (D65, 2° observer — what scikit-image's `rgb2lab`
//! computes).
//!
//! Segmenting at a bounded working size keeps the cost of a frame independent of the camera:
//! a 1280×720 frame is segmented at 640×360, and the labels are scaled back up. Boundaries
//! then sit to within the downsampling factor (2 px), far below the 64-px crops the network
//! sees.

use crate::preprocess::Rgb8;

/// A planar float image: `c[k][y * w + x]`.
#[derive(Clone, Debug)]
pub(crate) struct Planes {
    pub w: usize,
    pub h: usize,
    pub c: [Vec<f32>; 3],
}

/// The frame at working size: RGB and Lab planes, and the integer factor it was shrunk by.
#[derive(Clone, Debug)]
pub(crate) struct WorkImage {
    pub rgb: Planes,
    pub lab: Planes,
    pub factor: usize,
}

/// The integer shrink factor that brings the long side of `w × h` to at most `max_side`
/// (`0`: no limit).
pub(crate) fn shrink_factor(w: usize, h: usize, max_side: usize) -> usize {
    if max_side == 0 {
        1
    } else {
        w.max(h).div_ceil(max_side).max(1)
    }
}

/// Box-averages `img` by `factor` (partial blocks at the right and bottom average what they
/// hold) and converts to Lab.
pub(crate) fn work_image(img: &Rgb8, factor: usize) -> WorkImage {
    let f = factor.max(1);
    let (w, h) = (img.width.div_ceil(f), img.height.div_ceil(f));
    let mut c = [vec![0f32; w * h], vec![0f32; w * h], vec![0f32; w * h]];
    if f == 1 {
        for (i, px) in img.data.chunks_exact(3).enumerate() {
            for k in 0..3 {
                c[k][i] = px[k] as f32;
            }
        }
    } else {
        let mut acc = vec![[0u32; 4]; w];
        for by in 0..h {
            acc.iter_mut().for_each(|a| *a = [0; 4]);
            for y in by * f..((by + 1) * f).min(img.height) {
                let row = &img.data[y * img.width * 3..(y + 1) * img.width * 3];
                for (x, px) in row.chunks_exact(3).enumerate() {
                    let a = &mut acc[x / f];
                    a[0] += px[0] as u32;
                    a[1] += px[1] as u32;
                    a[2] += px[2] as u32;
                    a[3] += 1;
                }
            }
            for (bx, a) in acc.iter().enumerate() {
                let n = a[3].max(1) as f32;
                for k in 0..3 {
                    c[k][by * w + bx] = a[k] as f32 / n;
                }
            }
        }
    }
    let rgb = Planes { w, h, c };
    let lab = rgb_to_lab(&rgb);
    WorkImage {
        rgb,
        lab,
        factor: f,
    }
}

/// sRGB (0–255) → linear, for one channel value.
fn linear(v: f32) -> f32 {
    let c = v / 255.0;
    if c > 0.04045 {
        ((c + 0.055) / 1.055).powf(2.4)
    } else {
        c / 12.92
    }
}

/// Cube root to ~1e-7 relative: a bit-level first guess and two Newton steps (std's `cbrt`
/// costs several times more and Lab needs three a pixel).
fn cbrt_fast(t: f32) -> f32 {
    if t <= 0.0 {
        return 0.0;
    }
    let mut y = f32::from_bits(t.to_bits() / 3 + 709_921_077);
    y = (2.0 * y + t / (y * y)) * (1.0 / 3.0);
    y = (2.0 * y + t / (y * y)) * (1.0 / 3.0);
    y
}

/// CIELAB's companding function.
fn lab_f(t: f32) -> f32 {
    if t > 0.008856 {
        cbrt_fast(t)
    } else {
        7.787 * t + 16.0 / 116.0
    }
}

/// Lab of one sRGB colour given as 0–255 floats.
pub(crate) fn lab_of(r: f32, g: f32, b: f32) -> [f32; 3] {
    let (r, g, b) = (linear(r), linear(g), linear(b));
    // sRGB → XYZ (D65), divided by the D65 white point.
    let x = (0.412453 * r + 0.357580 * g + 0.180423 * b) / 0.95047;
    let y = 0.212671 * r + 0.715160 * g + 0.072169 * b;
    let z = (0.019334 * r + 0.119193 * g + 0.950227 * b) / 1.08883;
    let (fx, fy, fz) = (lab_f(x), lab_f(y), lab_f(z));
    [116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz)]
}

fn rgb_to_lab(rgb: &Planes) -> Planes {
    let n = rgb.w * rgb.h;
    let mut c = [vec![0f32; n], vec![0f32; n], vec![0f32; n]];
    for i in 0..n {
        let l = lab_of(rgb.c[0][i], rgb.c[1][i], rgb.c[2][i]);
        for k in 0..3 {
            c[k][i] = l[k];
        }
    }
    Planes {
        w: rgb.w,
        h: rgb.h,
        c,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lab_matches_the_cie_formulae() {
        // white, black and sRGB red (CIE values as scikit-image's rgb2lab gives them)
        let w = lab_of(255.0, 255.0, 255.0);
        assert!((w[0] - 100.0).abs() < 1e-3 && w[1].abs() < 1e-2 && w[2].abs() < 1e-2);
        assert!(lab_of(0.0, 0.0, 0.0)[0].abs() < 1e-4);
        let r = lab_of(255.0, 0.0, 0.0);
        assert!((r[0] - 53.24).abs() < 0.02, "{r:?}");
        assert!((r[1] - 80.09).abs() < 0.05, "{r:?}");
        assert!((r[2] - 67.20).abs() < 0.05, "{r:?}");
        for t in [1e-3f32, 0.01, 0.5, 1.0, 3.0] {
            assert!((cbrt_fast(t) - t.cbrt()).abs() < 1e-6 * t.cbrt().max(1.0));
        }
    }

    #[test]
    fn box_average_shrinks_by_the_factor() {
        let img = Rgb8::new(5, 3, (0..45).map(|v| v as u8).collect()).unwrap();
        assert_eq!(shrink_factor(1280, 720, 640), 2);
        assert_eq!(shrink_factor(1281, 720, 640), 3);
        assert_eq!(shrink_factor(100, 50, 0), 1);
        let wi = work_image(&img, 2);
        assert_eq!((wi.rgb.w, wi.rgb.h), (3, 2));
        // top-left block: pixels (0,0),(1,0),(0,1),(1,1) red values 0,3,15,18
        assert_eq!(wi.rgb.c[0][0], 9.0);
        // bottom-right block is the single pixel (4,2): red 42
        assert_eq!(wi.rgb.c[0][5], 42.0);
    }
}
