//! `sensor_msgs/msg/Image`, `sensor_msgs/msg/CompressedImage` and `sensor_msgs/msg/CameraInfo`
//! from CDR, and images to the engine's [`Rgb8`].
//!
//! Raw encodings: `rgb8`, `bgr8`, `rgba8`, `bgra8` (alpha dropped), `mono8` (grey copied to
//! R, G, B). Each row is `step` bytes (≥ width × bytes a pixel; the padding is skipped).
//! Compressed formats: JPEG and PNG (`format` as `image_transport` writes it, e.g. `jpeg`,
//! `rgb8; jpeg compressed bgr8`, `png`); the bytes' own magic decides, so a misnamed format
//! still decodes. Sizes over [`MAX_PIXELS`] / [`MAX_SIDE`] are refused before any pixel
//! buffer is allocated.

use super::cdr::{CdrError, CdrReader};
use crate::preprocess::{Rgb8, MAX_PIXELS, MAX_SIDE};

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
pub struct Stamp {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds (0..1e9).
    pub nanosec: u32,
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Header {
    /// Acquisition time.
    pub stamp: Stamp,
    /// Coordinate frame.
    pub frame_id: String,
}

/// An image message, decoded to RGB.
#[derive(Clone, Debug)]
pub struct ImageFrame {
    /// The message's header.
    pub header: Header,
    /// The pixels.
    pub image: Rgb8,
}

/// Pinhole intrinsics from `sensor_msgs/msg/CameraInfo`.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraIntrinsics {
    /// The message's header.
    pub header: Header,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// fx, fy, cx, cy from `k` (row-major 3×3).
    pub fx: f64,
    /// Focal length along y (pixels).
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
}

impl CameraIntrinsics {
    /// What perception takes of the message.
    pub fn frame_intrinsics(&self) -> crate::perception::camera::FrameIntrinsics {
        crate::perception::camera::FrameIntrinsics {
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            width: self.width,
            height: self.height,
        }
    }
}

type R<T> = std::result::Result<T, CdrError>;

fn header(r: &mut CdrReader) -> R<Header> {
    let sec = r.i32("header.stamp.sec")?;
    let nanosec = r.u32("header.stamp.nanosec")?;
    let frame_id = r.string("header.frame_id")?;
    Ok(Header {
        stamp: Stamp { sec, nanosec },
        frame_id,
    })
}

fn check_size(w: u64, h: u64) -> R<()> {
    if w == 0 || h == 0 || w > MAX_SIDE as u64 || h > MAX_SIDE as u64 || w * h > MAX_PIXELS {
        return Err(CdrError(format!(
            "image is {w}×{h}: must be non-empty and within {MAX_PIXELS} pixels, {MAX_SIDE} a side"
        )));
    }
    Ok(())
}

/// Decodes a `sensor_msgs/msg/Image`.
pub fn decode_image(msg: &[u8]) -> R<ImageFrame> {
    let mut r = CdrReader::new(msg)?;
    let header = header(&mut r)?;
    let height = r.u32("height")?;
    let width = r.u32("width")?;
    let encoding = r.string("encoding")?;
    let _is_bigendian = r.u8("is_bigendian")?; // 8-bit encodings only: byte order is moot
    let step = r.u32("step")?;
    let data = r.bytes("data")?;
    let image = raw_to_rgb(width, height, &encoding, step, data)?;
    Ok(ImageFrame { header, image })
}

/// The pixels of a `sensor_msgs/msg/Image` (its `width`, `height`, `encoding`, `step` and
/// `data` fields) as RGB: what [`decode_image`] and the ROS 2 node both use.
pub fn raw_to_rgb(width: u32, height: u32, encoding: &str, step: u32, data: &[u8]) -> R<Rgb8> {
    let step = step as u64;
    check_size(width as u64, height as u64)?;
    let (bpp, order): (u64, [usize; 3]) = match encoding {
        "rgb8" => (3, [0, 1, 2]),
        "bgr8" => (3, [2, 1, 0]),
        "rgba8" => (4, [0, 1, 2]),
        "bgra8" => (4, [2, 1, 0]),
        "mono8" | "8UC1" => (1, [0, 0, 0]),
        other => {
            return Err(CdrError(format!(
                "unsupported encoding {other:?} (rgb8, bgr8, rgba8, bgra8, mono8)"
            )))
        }
    };
    let row = width as u64 * bpp;
    if step < row {
        return Err(CdrError(format!(
            "step {step} is less than width {width} × {bpp} bytes"
        )));
    }
    // The last row needs only its pixels, not its padding.
    let need = step * (height as u64 - 1) + row;
    if (data.len() as u64) < need {
        return Err(CdrError(format!(
            "truncated: data has {} bytes, {height} rows of step {step} need {need}",
            data.len()
        )));
    }
    let (w, h, bpp) = (width as usize, height as usize, bpp as usize);
    let mut rgb = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        let line = &data[y * step as usize..y * step as usize + w * bpp];
        for px in line.chunks_exact(bpp) {
            rgb.extend_from_slice(&[px[order[0]], px[order[1]], px[order[2]]]);
        }
    }
    Rgb8::new(w, h, rgb).map_err(|e| CdrError(e.to_string()))
}

/// Decodes a `sensor_msgs/msg/CompressedImage` (JPEG or PNG).
pub fn decode_compressed(msg: &[u8]) -> R<ImageFrame> {
    let mut r = CdrReader::new(msg)?;
    let header = header(&mut r)?;
    let format = r.string("format")?;
    let data = r.bytes("data")?;
    let image = compressed_to_rgb(&format, data)?;
    Ok(ImageFrame { header, image })
}

/// The pixels of a `sensor_msgs/msg/CompressedImage` (its `format` and `data` fields) as
/// RGB: what [`decode_compressed`] and the ROS 2 node both use.
pub fn compressed_to_rgb(format: &str, data: &[u8]) -> R<Rgb8> {
    let fmt = image::guess_format(data).ok();
    let fmt = match fmt {
        Some(f @ (image::ImageFormat::Jpeg | image::ImageFormat::Png)) => f,
        _ => {
            return Err(CdrError(format!(
                "unsupported compressed format {format:?}: the data is not JPEG or PNG"
            )))
        }
    };
    let mut reader = image::ImageReader::with_format(std::io::Cursor::new(data), fmt);
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_SIDE);
    limits.max_image_height = Some(MAX_SIDE);
    limits.max_alloc = Some(MAX_PIXELS * 8);
    reader.limits(limits);
    let img = reader
        .decode()
        .map_err(|e| CdrError(format!("compressed {format:?} image: {e}")))?
        .into_rgb8();
    let (w, h) = img.dimensions();
    check_size(w as u64, h as u64)?;
    Rgb8::new(w as usize, h as usize, img.into_raw()).map_err(|e| CdrError(e.to_string()))
}

/// Decodes the intrinsics of a `sensor_msgs/msg/CameraInfo`.
pub fn decode_camera_info(msg: &[u8]) -> R<CameraIntrinsics> {
    let mut r = CdrReader::new(msg)?;
    let header = header(&mut r)?;
    let height = r.u32("height")?;
    let width = r.u32("width")?;
    let _model = r.string("distortion_model")?;
    let _d = r.f64_seq("d", 64)?;
    let mut k = [0f64; 9];
    for (i, v) in k.iter_mut().enumerate() {
        *v = r.f64(&format!("k[{i}]"))?;
    }
    intrinsics(header, width, height, &k)
}

/// The intrinsics of a `sensor_msgs/msg/CameraInfo` from its `width`, `height` and camera
/// matrix `k` (row-major 3×3), checked: what [`decode_camera_info`] and the ROS 2 node use.
pub fn intrinsics(header: Header, width: u32, height: u32, k: &[f64; 9]) -> R<CameraIntrinsics> {
    if !(k[0] > 0.0 && k[4] > 0.0 && k.iter().all(|v| v.is_finite())) {
        return Err(CdrError(format!(
            "camera matrix k has no positive finite focal lengths: {k:?}"
        )));
    }
    Ok(CameraIntrinsics {
        header,
        width,
        height,
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
    })
}

/// The message types rsnet reads frames from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageKind {
    /// `sensor_msgs/msg/Image`.
    Raw,
    /// `sensor_msgs/msg/CompressedImage`.
    Compressed,
}

impl ImageKind {
    /// The kind of a ROS 2 type name (`sensor_msgs/msg/Image`, also the ROS 1 style
    /// `sensor_msgs/Image`), if it is an image type.
    pub fn of_type(type_name: &str) -> Option<ImageKind> {
        match type_name {
            "sensor_msgs/msg/Image" | "sensor_msgs/Image" => Some(ImageKind::Raw),
            "sensor_msgs/msg/CompressedImage" | "sensor_msgs/CompressedImage" => {
                Some(ImageKind::Compressed)
            }
            _ => None,
        }
    }

    /// Decodes one message of this kind.
    pub fn decode(self, msg: &[u8]) -> R<ImageFrame> {
        match self {
            ImageKind::Raw => decode_image(msg),
            ImageKind::Compressed => decode_compressed(msg),
        }
    }
}
