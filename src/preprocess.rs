//! Image → network input (SPEC §1): RGB8, bilinear resize to the input size, \[0,1\],
//! `(x − 0.5)/0.5`, CHW.
//!
//! The resize reproduces PIL's antialiased bilinear filter (what torchvision's `Resize`
//! does to PIL images, so what the reference was trained with) in its 8-bit fixed-point
//! arithmetic: a horizontal pass, rounding to u8, then a vertical pass.

use crate::error::{Error, Result};
use std::path::Path;

/// Largest image accepted, in pixels (larger declared sizes are refused before decoding).
pub const MAX_PIXELS: u64 = 100_000_000;
/// Largest side accepted.
pub const MAX_SIDE: u32 = 40_000;

/// Most input values one batch may hold (`batch × 3 × s × s`; 512 MiB of f32): 892 patches
/// at 224², 10 922 at 64².
pub const MAX_BATCH_VALUES: usize = 1 << 27;

/// Checks a batch of `batch` patches at input side `size` before its input is built: at
/// least one patch, and `batch × 3 × size²` within [`MAX_BATCH_VALUES`].
pub fn check_batch(batch: usize, size: usize) -> Result<()> {
    if batch == 0 {
        return Err(Error::Input("batch of 0 patches".into()));
    }
    let values = batch
        .checked_mul(3)
        .and_then(|v| v.checked_mul(size))
        .and_then(|v| v.checked_mul(size));
    match values {
        Some(v) if v <= MAX_BATCH_VALUES => Ok(()),
        _ => Err(Error::Input(format!(
            "a batch of {batch} patches at {size}×{size} is over the limit of {MAX_BATCH_VALUES} input values (batch × 3 × {size} × {size}); use a batch of at most {}",
            MAX_BATCH_VALUES / (3 * size * size).max(1)
        ))),
    }
}

/// An 8-bit RGB image, row-major, 3 bytes a pixel.
#[derive(Clone, Debug)]
pub struct Rgb8 {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width × height × 3` bytes.
    pub data: Vec<u8>,
}

impl Rgb8 {
    /// Wraps raw RGB bytes, checking the size.
    pub fn new(width: usize, height: usize, data: Vec<u8>) -> Result<Rgb8> {
        let want = width.checked_mul(height).and_then(|n| n.checked_mul(3));
        if width == 0 || height == 0 || want != Some(data.len()) {
            return Err(Error::Input(format!(
                "RGB buffer of {} bytes does not match {width}×{height}×3",
                data.len()
            )));
        }
        Ok(Rgb8 {
            width,
            height,
            data,
        })
    }
}

/// Reads a PNG or JPEG (any colour type, converted to RGB8). Declared sizes above
/// [`MAX_PIXELS`] or [`MAX_SIDE`] are refused before the pixels are decoded.
pub fn load_image(path: &Path) -> Result<Rgb8> {
    let img = decode_checked(path)?.into_rgb8();
    let (w, h) = img.dimensions();
    Rgb8::new(w as usize, h as usize, img.into_raw())
}

/// Decodes a PNG or JPEG as it is stored (any colour type), refusing declared sizes above
/// [`MAX_PIXELS`] or [`MAX_SIDE`] before the pixels are decoded. The file is read through
/// [`crate::io::read_limited`] with the [`crate::io::IMAGE`] limit (a regular file, at most
/// that many bytes). Every image the crate reads (patches, segment masks) comes through here.
pub fn decode_checked(path: &Path) -> Result<image::DynamicImage> {
    decode_checked_limited(path, &crate::io::IMAGE)
}

/// [`decode_checked`] with the file-size limit of what the image is (a patch, a mask, a
/// map).
pub fn decode_checked_limited(
    path: &Path,
    limit: &crate::io::Limit,
) -> Result<image::DynamicImage> {
    let bytes = crate::io::read_limited(path, limit)?;
    decode_bytes_checked(path, &bytes)
}

/// Decodes image `bytes` (read from `path`, which messages name) with the pixel limits of
/// [`decode_checked`].
pub fn decode_bytes_checked(path: &Path, bytes: &[u8]) -> Result<image::DynamicImage> {
    let err = |m: String| Error::Image {
        path: path.to_path_buf(),
        msg: m,
    };
    // The content decides the format; the file name only when the content says nothing.
    let reader = || {
        let mut r = image::ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|e| err(format!("cannot read: {e}")))?;
        if r.format().is_none() {
            if let Ok(f) = image::ImageFormat::from_path(path) {
                r.set_format(f);
            }
        }
        Ok::<_, Error>(r)
    };
    let first = reader()?;
    if first.format().is_none() {
        return Err(err(
            "not an image in a format this build reads (unrecognised content)".into(),
        ));
    }
    let (w, h) = first
        .into_dimensions()
        .map_err(|e| err(format!("cannot read its header: {e}")))?;
    if w == 0 || h == 0 {
        return Err(err(format!("image is {w}×{h}")));
    }
    if w > MAX_SIDE || h > MAX_SIDE || w as u64 * h as u64 > MAX_PIXELS {
        return Err(err(format!(
            "declared size {w}×{h} is over the limit ({MAX_PIXELS} pixels, {MAX_SIDE} a side): refusing to decode"
        )));
    }
    let mut reader = reader()?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_SIDE);
    limits.max_image_height = Some(MAX_SIDE);
    limits.max_alloc = Some(MAX_PIXELS * 8);
    reader.limits(limits);
    reader
        .decode()
        .map_err(|e| err(format!("cannot decode: {e}")))
}

const PRECISION_BITS: u32 = 32 - 8 - 2;

/// PIL's `precompute_coeffs` for the bilinear (triangle) filter: per output index, the
/// first input index and fixed-point weights.
fn coeffs(in_size: usize, out_size: usize) -> Vec<(usize, Vec<i32>)> {
    let scale = in_size as f64 / out_size as f64;
    let filterscale = scale.max(1.0);
    let support = filterscale; // bilinear support 1.0
    let ss = 1.0 / filterscale;
    (0..out_size)
        .map(|xx| {
            let center = (xx as f64 + 0.5) * scale;
            let xmin = ((center - support + 0.5) as i64).max(0) as usize;
            let xmax = ((center + support + 0.5) as i64).min(in_size as i64) as usize;
            let mut k: Vec<f64> = (xmin..xmax)
                .map(|x| {
                    let t = ((x as f64 - center + 0.5) * ss).abs();
                    if t < 1.0 {
                        1.0 - t
                    } else {
                        0.0
                    }
                })
                .collect();
            let ww: f64 = k.iter().sum();
            if ww != 0.0 {
                k.iter_mut().for_each(|v| *v /= ww);
            }
            let fixed = k
                .iter()
                .map(|&v| {
                    let f = v * (1u32 << PRECISION_BITS) as f64;
                    if v < 0.0 {
                        (f - 0.5) as i32
                    } else {
                        (f + 0.5) as i32
                    }
                })
                .collect();
            (xmin, fixed)
        })
        .collect()
}

#[inline]
fn clip8(ss: i64) -> u8 {
    (ss >> PRECISION_BITS).clamp(0, 255) as u8
}

/// Resizes to `ow × oh` exactly as PIL's `Image.resize(..., BILINEAR)` does for RGB8.
pub fn resize_bilinear(img: &Rgb8, ow: usize, oh: usize) -> Rgb8 {
    let (w, h) = (img.width, img.height);
    let horiz = if ow != w {
        let cs = coeffs(w, ow);
        let mut out = vec![0u8; ow * h * 3];
        for y in 0..h {
            for (x, (x0, k)) in cs.iter().enumerate() {
                for c in 0..3 {
                    let mut ss: i64 = 1 << (PRECISION_BITS - 1);
                    for (i, kk) in k.iter().enumerate() {
                        ss += img.data[(y * w + x0 + i) * 3 + c] as i64 * *kk as i64;
                    }
                    out[(y * ow + x) * 3 + c] = clip8(ss);
                }
            }
        }
        out
    } else {
        img.data.clone()
    };
    if oh == h {
        return Rgb8 {
            width: ow,
            height: h,
            data: horiz,
        };
    }
    let cs = coeffs(h, oh);
    let mut out = vec![0u8; ow * oh * 3];
    for (y, (y0, k)) in cs.iter().enumerate() {
        for x in 0..ow {
            for c in 0..3 {
                let mut ss: i64 = 1 << (PRECISION_BITS - 1);
                for (i, kk) in k.iter().enumerate() {
                    ss += horiz[((y0 + i) * ow + x) * 3 + c] as i64 * *kk as i64;
                }
                out[(y * ow + x) * 3 + c] = clip8(ss);
            }
        }
    }
    Rgb8 {
        width: ow,
        height: oh,
        data: out,
    }
}

/// The network input for one image: resized to `size²`, CHW, normalised to [−1, 1].
/// Appends `3·size²` values to `out` (so a batch is built without copies).
pub fn to_input(img: &Rgb8, size: usize, out: &mut Vec<f32>) {
    let r = if img.width == size && img.height == size {
        img.clone()
    } else {
        resize_bilinear(img, size, size)
    };
    let hw = size * size;
    let base = out.len();
    out.resize(base + 3 * hw, 0.0);
    for p in 0..hw {
        for c in 0..3 {
            out[base + c * hw + p] = (r.data[p * 3 + c] as f32 / 255.0 - 0.5) / 0.5;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resize_keeps_constant_images_constant_and_handles_1x1() {
        let img = Rgb8::new(7, 5, [10u8, 200, 99].repeat(35)).unwrap();
        for (w, h) in [(3, 2), (64, 64), (1, 1), (7, 9)] {
            let r = resize_bilinear(&img, w, h);
            assert!(r.data.chunks(3).all(|p| p == [10, 200, 99]), "{w}x{h}");
        }
        let one = Rgb8::new(1, 1, vec![0, 128, 255]).unwrap();
        let mut v = Vec::new();
        to_input(&one, 4, &mut v);
        assert_eq!(v.len(), 48);
        assert_eq!(v[0], -1.0);
        assert_eq!(v[47], 1.0);
    }

    #[test]
    fn bad_buffers_are_errors() {
        assert!(Rgb8::new(2, 2, vec![0; 11]).is_err());
        assert!(Rgb8::new(0, 2, vec![]).is_err());
    }
}
