//! Map images as ROS `map_server` (Nav2's `nav2_map_server`) reads and writes them, and the
//! value conventions between ROS's `nav_msgs/OccupancyGrid` (int8: −1 unknown, 0–100) and
//! `costmap_2d`'s u8 costs.
//!
//! **Reading** ([`read_map_image`], [`occupancy`]). Every pixel becomes a "shade" in \[0, 1\]:
//! the mean of its red, green and blue samples (grey images: the grey value), over the
//! sample's full scale. In `trinary` mode an image with an alpha channel averages the alpha in
//! as a fourth channel (opaque = 1). Then `p = 1 − shade` (or `shade` when `negate` is set) and
//!
//! | mode      | cell                                                                    |
//! |-----------|-------------------------------------------------------------------------|
//! | `trinary` | `p > occupied_thresh` → 100; else `p < free_thresh` → 0; else −1         |
//! | `scale`   | alpha not opaque → −1; `p > occupied_thresh` → 100; `p < free_thresh` → 0; else `rint((p − free)/(occ − free) · 100)` |
//! | `raw`     | `v = round(shade · 255)`; `0 ≤ v ≤ 100` → v, else −1 (`negate` is ignored, as in map_server) |
//!
//! Both comparisons are strict: a pixel exactly at a threshold is neither occupied nor free.
//! Samples are taken at 16-bit precision (what a 16-bit-quantum GraphicsMagick build, as
//! Ubuntu ships, gives map_server): 8-bit samples are exact (`v · 257`), 16-bit PGMs keep all
//! their bits and a PNM `maxval` other than 255/65535 is rescaled to 65535 with rounding.
//! Formats: PGM/PPM (P2, P3, P5, P6; 8- or 16-bit), PNG (grey, grey+alpha, RGB, RGBA; 8/16-bit),
//! BMP and JPEG.
//!
//! **OccupancyGrid → cost** ([`occupancy_to_cost`]): as `costmap_2d`'s static layer with
//! `lethal_cost_threshold: 100`, `trinary_costmap: false`: −1 → 255 (unknown), ≥ 100 → 254
//! (lethal), otherwise `⌊v / 100 · 254⌋` (0 → 0, 50 → 127, 99 → 251).
//!
//! **Cost → OccupancyGrid** ([`cost_to_occupancy`]): `costmap_2d`'s own publisher table:
//! 0 → 0, 1..=252 → `1 + 97·(c − 1)/251` (integer division: 1..=98), 253 → 99,
//! 254 → 100, 255 → −1.

use crate::preprocess::{MAX_PIXELS, MAX_SIDE};
use crate::{Error, Result};
use std::path::Path;

/// How `map_server` turns shades into occupancy (the YAML's `mode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MapMode {
    /// Occupied, free or unknown by the two thresholds.
    Trinary,
    /// Between the thresholds, linearly 0..100; transparent pixels unknown.
    Scale,
    /// The pixel value is the occupancy (0..=100; anything else unknown).
    Raw,
}

/// `occupied_thresh` and `free_thresh`: occupancy probabilities in \[0, 1\].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Thresholds {
    /// `p > occupied` is occupied.
    pub occupied: f64,
    /// `p < free` is free.
    pub free: f64,
}

/// A decoded map image: `channels` samples a pixel (1 grey, 2 grey+alpha, 3 RGB, 4 RGBA),
/// rows from the top of the image, every sample on the 0..=65535 scale.
#[derive(Clone, Debug)]
pub struct MapPixels {
    /// Pixels a row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Samples a pixel (1..=4).
    pub channels: usize,
    /// `width × height × channels` samples.
    pub samples: Vec<u16>,
}

impl MapPixels {
    fn has_alpha(&self) -> bool {
        self.channels == 2 || self.channels == 4
    }

    /// (mean of R, G, B, and alpha too when `with_alpha`) / 65535, and whether it is opaque.
    fn shade(&self, i: usize, with_alpha: bool) -> (f64, bool) {
        let s = &self.samples[i * self.channels..(i + 1) * self.channels];
        let (rgb_sum, alpha) = match self.channels {
            1 => (3.0 * s[0] as f64, u16::MAX),
            2 => (3.0 * s[0] as f64, s[1]),
            3 => (s[0] as f64 + s[1] as f64 + s[2] as f64, u16::MAX),
            _ => (s[0] as f64 + s[1] as f64 + s[2] as f64, s[3]),
        };
        let shade = if with_alpha && self.has_alpha() {
            (rgb_sum + alpha as f64) / 4.0
        } else {
            rgb_sum / 3.0
        };
        (shade / 65535.0, alpha == u16::MAX)
    }
}

/// Reads a map image (PGM/PPM by their magic, otherwise PNG/BMP/JPEG through the `image`
/// crate), refusing sizes over [`MAX_PIXELS`] / [`MAX_SIDE`] before allocating pixels.
pub fn read_map_image(path: &Path) -> Result<MapPixels> {
    let err = |m: String| Error::Image {
        path: path.to_path_buf(),
        msg: m,
    };
    // One bounded read (regular files only, the map-image size limit) serves both readers.
    let bytes = crate::io::read_limited(path, &crate::io::MAP_IMAGE)?;
    if bytes.len() < 2 {
        return Err(err("file is empty or truncated".into()));
    }
    if bytes[0] == b'P' && matches!(bytes[1], b'2' | b'3' | b'5' | b'6') {
        return parse_pnm(&bytes).map_err(err);
    }
    let img = crate::preprocess::decode_bytes_checked(path, &bytes)?;
    let (width, height) = (img.width() as usize, img.height() as usize);
    let color = img.color();
    let (channels, samples) = match (color.has_color(), color.has_alpha()) {
        (false, false) => (1, img.into_luma16().into_raw()),
        (false, true) => (2, img.into_luma_alpha16().into_raw()),
        (true, false) => (3, img.into_rgb16().into_raw()),
        (true, true) => (4, img.into_rgba16().into_raw()),
    };
    Ok(MapPixels {
        width,
        height,
        channels,
        samples,
    })
}

/// A PNM header and its samples (P2/P5 grey, P3/P6 RGB), scaled to 0..=65535.
fn parse_pnm(b: &[u8]) -> std::result::Result<MapPixels, String> {
    let mut pos = 2usize;
    let token = |pos: &mut usize| -> std::result::Result<u32, String> {
        // Whitespace and `#` comments to the end of the line separate header fields.
        loop {
            match b.get(*pos) {
                Some(c) if c.is_ascii_whitespace() => *pos += 1,
                Some(b'#') => {
                    while b.get(*pos).is_some_and(|&c| c != b'\n') {
                        *pos += 1;
                    }
                }
                _ => break,
            }
        }
        let start = *pos;
        while b.get(*pos).is_some_and(|c| c.is_ascii_digit()) {
            *pos += 1;
        }
        std::str::from_utf8(&b[start..*pos])
            .ok()
            .filter(|s| !s.is_empty() && s.len() <= 9)
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| format!("PNM header: expected a number at byte {start}"))
    };
    let magic = b[1];
    let width = token(&mut pos)?;
    let height = token(&mut pos)?;
    let maxval = token(&mut pos)?;
    if width == 0 || height == 0 {
        return Err(format!("PNM image is {width}×{height}"));
    }
    if width > MAX_SIDE || height > MAX_SIDE || width as u64 * height as u64 > MAX_PIXELS {
        return Err(format!(
            "declared size {width}×{height} is over the limit ({MAX_PIXELS} pixels, {MAX_SIDE} a side): refusing to decode"
        ));
    }
    if !(1..=65535).contains(&maxval) {
        return Err(format!("PNM maxval {maxval} is not in 1..=65535"));
    }
    let channels = if matches!(magic, b'3' | b'6') { 3 } else { 1 };
    let n = width as usize * height as usize * channels;
    // ScaleAnyToQuantum: v · 65535 / maxval, rounded.
    let scale = |v: u32| -> std::result::Result<u16, String> {
        if v > maxval {
            return Err(format!("PNM sample {v} is above maxval {maxval}"));
        }
        Ok(((v as u64 * 65535 + maxval as u64 / 2) / maxval as u64) as u16)
    };
    let mut samples = Vec::with_capacity(n);
    if matches!(magic, b'5' | b'6') {
        // Exactly one whitespace byte ends the header of a binary PNM.
        if !b.get(pos).is_some_and(|c| c.is_ascii_whitespace()) {
            return Err("PNM header: no whitespace before the pixel data".into());
        }
        pos += 1;
        let wide = maxval > 255;
        let need = n * if wide { 2 } else { 1 };
        let data = b.get(pos..pos + need).ok_or_else(|| {
            format!(
                "PNM pixel data is truncated: {} of {need} bytes",
                b.len().saturating_sub(pos)
            )
        })?;
        if wide {
            for c in data.chunks_exact(2) {
                samples.push(scale(u16::from_be_bytes([c[0], c[1]]) as u32)?);
            }
        } else {
            for &v in data {
                samples.push(scale(v as u32)?);
            }
        }
    } else {
        for i in 0..n {
            let v = token(&mut pos).map_err(|_| format!("PNM sample {i} of {n} is missing"))?;
            samples.push(scale(v)?);
        }
    }
    Ok(MapPixels {
        width: width as usize,
        height: height as usize,
        channels,
        samples,
    })
}

/// map_server's occupancy of every pixel (row-major, row 0 = the image's top row).
pub fn occupancy(
    px: &MapPixels,
    mode: MapMode,
    negate: bool,
    th: Option<Thresholds>,
) -> Result<Vec<i8>> {
    let th = match (mode, th) {
        (MapMode::Raw, t) => t.unwrap_or(Thresholds {
            occupied: 1.0,
            free: 0.0,
        }),
        (_, Some(t)) => t,
        (_, None) => {
            return Err(Error::Planner(
                "trinary and scale maps need occupied_thresh and free_thresh".into(),
            ))
        }
    };
    let cells = px.width * px.height;
    let mut out = Vec::with_capacity(cells);
    for i in 0..cells {
        let (shade, opaque) = px.shade(i, mode == MapMode::Trinary);
        let p = if negate { shade } else { 1.0 - shade };
        out.push(match mode {
            MapMode::Raw => {
                let v = (shade * 255.0).round();
                if (0.0..=100.0).contains(&v) {
                    v as i8
                } else {
                    -1
                }
            }
            MapMode::Scale if !opaque => -1,
            _ if th.occupied < p => 100,
            _ if p < th.free => 0,
            MapMode::Trinary => -1,
            // C's rint: round half to even.
            MapMode::Scale => {
                ((p - th.free) / (th.occupied - th.free) * 100.0).round_ties_even() as i8
            }
        });
    }
    Ok(out)
}

/// An OccupancyGrid value as `costmap_2d`'s static layer reads it (graded, `trinary_costmap:
/// false`, lethal threshold 100): −1 (or any negative) → 255, ≥ 100 → 254, else ⌊v·254/100⌋.
pub fn occupancy_to_cost(v: i8) -> u8 {
    if v < 0 {
        super::cost_scale::UNKNOWN
    } else if v >= 100 {
        super::cost_scale::LETHAL
    } else {
        (v as f64 / 100.0 * 254.0) as u8
    }
}

/// A `costmap_2d` cost as `costmap_2d` publishes it in an OccupancyGrid.
pub fn cost_to_occupancy(c: u8) -> i8 {
    match c {
        0 => 0,
        1..=252 => (1 + 97 * (c as i32 - 1) / 251) as i8,
        253 => 99,
        254 => 100,
        255 => -1,
    }
}

/// Encodes 8-bit grey rows (top row first) as a binary PGM (P5, maxval 255).
pub fn encode_pgm(width: usize, height: usize, grey: &[u8]) -> Vec<u8> {
    debug_assert_eq!(grey.len(), width * height);
    let mut out = format!("P5\n# rsnet\n{width} {height}\n255\n").into_bytes();
    out.extend_from_slice(grey);
    out
}

/// The 8-bit grey value of every pixel (for `labels` and `costmap_2d` maps, whose pixels are
/// ids and costs, not shades): the image must be 8-bit grey (an alpha channel is ignored).
pub(crate) fn grey_u8(px: &MapPixels) -> std::result::Result<Vec<u8>, String> {
    if px.channels > 2 {
        return Err("must be a grey image (its pixels are class ids or costs)".into());
    }
    px.samples
        .iter()
        .step_by(px.channels)
        .map(|&v| {
            (v % 257 == 0)
                .then_some((v / 257) as u8)
                .ok_or_else(|| "must be an 8-bit image (its pixels are class ids or costs)".into())
        })
        .collect()
}

/// How a cost map is written (`CostMap::save_as`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum MapFormat {
    /// rsnet's lossless format: `mode: costmap_2d`, a PNG whose grey pixel is the cost byte.
    /// map_server refuses the mode (it is rsnet's own).
    #[default]
    Costmap2dPng,
    /// What map_server loads: `mode: raw`, a binary PGM whose pixel is the OccupancyGrid value
    /// ([`cost_to_occupancy`]: 0..=100, 255 unknown). Lossy: the 252 graded costs become 98
    /// levels; with Nav2's static layer set `trinary_costmap: false` to keep them graded.
    MapServerPgm,
}

/// Writes a map (`cells`, `width × height` row-major from the origin row, `resolution` m per
/// cell, cell (0, 0)'s lower-left corner at `origin`) as `yaml_path` and an image with the
/// same stem beside it, both atomically.
pub(crate) fn save_map(
    (cells, w, h): (&[u8], usize, usize),
    resolution: f32,
    origin: [f32; 2],
    yaml_path: &Path,
    format: MapFormat,
) -> Result<()> {
    let stem = yaml_path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "map".into());
    // Image rows from the top (the map's highest y).
    let mut rows = Vec::with_capacity(w * h);
    for iy in (0..h).rev() {
        rows.extend_from_slice(&cells[iy * w..(iy + 1) * w]);
    }
    let (ext, mode, thresh) = match format {
        MapFormat::Costmap2dPng => ("png", "costmap_2d", (0.65, 0.196)),
        MapFormat::MapServerPgm => {
            for v in rows.iter_mut() {
                *v = match cost_to_occupancy(*v) {
                    o if o < 0 => 255,
                    o => o as u8,
                };
            }
            // map_saver's defaults; raw mode does not use them but map_server requires them.
            ("pgm", "raw", (0.65, 0.25))
        }
    };
    let image_name = format!("{stem}.{ext}");
    let image_path = yaml_path
        .parent()
        .unwrap_or(Path::new(""))
        .join(&image_name);
    match format {
        MapFormat::Costmap2dPng => {
            let img = image::GrayImage::from_raw(w as u32, h as u32, rows).expect("w × h cells");
            crate::io::write_png_atomic(&image_path, &img.into())?;
        }
        MapFormat::MapServerPgm => {
            crate::io::write_atomic(&image_path, &encode_pgm(w, h, &rows))?;
        }
    }
    let [x, y] = origin;
    let yaml = format!(
        "image: {image_name}\nmode: {mode}\nresolution: {}\norigin: [{x}, {y}, 0.0]\nnegate: 0\n\
         occupied_thresh: {}\nfree_thresh: {}\nwidth: {w}\nheight: {h}\n",
        resolution, thresh.0, thresh.1
    );
    crate::io::write_atomic(yaml_path, yaml.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grey(v: &[u16]) -> MapPixels {
        MapPixels {
            width: v.len(),
            height: 1,
            channels: 1,
            samples: v.to_vec(),
        }
    }

    #[test]
    fn publisher_table_and_static_layer() {
        assert_eq!(cost_to_occupancy(0), 0);
        assert_eq!(cost_to_occupancy(1), 1);
        assert_eq!(cost_to_occupancy(252), 98);
        assert_eq!(cost_to_occupancy(126), 49); // 1 + 97·125/251 = 1 + 48
        assert_eq!(cost_to_occupancy(253), 99);
        assert_eq!(cost_to_occupancy(254), 100);
        assert_eq!(cost_to_occupancy(255), -1);
        assert_eq!(occupancy_to_cost(-1), 255);
        assert_eq!(occupancy_to_cost(0), 0);
        assert_eq!(occupancy_to_cost(50), 127);
        assert_eq!(occupancy_to_cost(99), 251);
        assert_eq!(occupancy_to_cost(100), 254);
    }

    #[test]
    fn pnm_header_comments_ascii_and_16_bit() {
        let p = parse_pnm(b"P2\n# c\n2 1 # x\n100\n0 100\n").unwrap();
        assert_eq!(p.samples, vec![0, 65535]);
        let p = parse_pnm(b"P5 1 1 1000\n\x01\xf4").unwrap(); // 500 of 1000
        assert_eq!(p.samples, vec![32768]);
        assert!(parse_pnm(b"P5 2 1 255\n\x00")
            .unwrap_err()
            .contains("truncated"));
        assert!(parse_pnm(b"P2 1 1 10\n11\n")
            .unwrap_err()
            .contains("above maxval"));
        assert!(parse_pnm(b"P5 0 1 255\n").is_err());
        assert!(parse_pnm(b"P5 40001 1 255\n")
            .unwrap_err()
            .contains("limit"));
    }

    #[test]
    fn scale_is_linear_between_the_thresholds() {
        let th = Some(Thresholds {
            occupied: 0.75,
            free: 0.25,
        });
        // shade 32768/65535: p = 0.499992 → (0.249992 / 0.5)·100 = 49.998 → 50.
        let o = occupancy(&grey(&[32768, 0, 65535]), MapMode::Scale, false, th).unwrap();
        assert_eq!(o, vec![50, 100, 0]);
        // negate flips p; raw ignores negate and keeps round(shade·255) when ≤ 100.
        let o = occupancy(&grey(&[32768, 0]), MapMode::Scale, true, th).unwrap();
        assert_eq!(o, vec![50, 0]);
        let o = occupancy(&grey(&[100 * 257, 101 * 257]), MapMode::Raw, true, None).unwrap();
        assert_eq!(o, vec![100, -1]);
    }
}
