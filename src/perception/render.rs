//! Pictures of [`TerrainMaps`]: per-pixel class colours, friction and OOD maps, and an
//! overview with the input image, titles and a legend.

use super::TerrainMaps;
use crate::error::{Error, Result};
use crate::preprocess::Rgb8;
use plotters::prelude::*;
use std::path::Path;

/// Colour of pixels in no classified segment.
pub const UNCLASSIFIED: [u8; 3] = [60, 60, 60];

/// A stable colour per class name (common terrains fixed, others from a palette).
pub fn class_colour(name: &str, index: usize) -> [u8; 3] {
    match name {
        "asphalt" => [70, 70, 80],
        "concrete" => [170, 170, 160],
        "tile" => [190, 90, 60],
        "brick" => [150, 50, 40],
        "gravel" => [140, 130, 110],
        "grass" | "turf" => [60, 160, 60],
        "soil" => [120, 80, 40],
        "mulch" => [90, 50, 30],
        "sand" => [230, 200, 120],
        "ice" => [170, 220, 250],
        "carpet" => [150, 60, 150],
        _ => {
            let c = Palette99::pick(index).to_rgba();
            [c.0, c.1, c.2]
        }
    }
}

/// Viridis-like ramp for t ∈ [0, 1] (5 stops, linear between them).
pub fn ramp(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 5] = [
        [68.0, 1.0, 84.0],
        [59.0, 82.0, 139.0],
        [33.0, 145.0, 140.0],
        [94.0, 201.0, 98.0],
        [253.0, 231.0, 37.0],
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    } * 4.0;
    let i = (t.floor() as usize).min(3);
    let f = t - i as f32;
    let mut o = [0u8; 3];
    for c in 0..3 {
        o[c] = (STOPS[i][c] + f * (STOPS[i + 1][c] - STOPS[i][c])).round() as u8;
    }
    o
}

fn per_pixel(maps: &TerrainMaps, f: impl Fn(usize, usize) -> [u8; 3]) -> Vec<u8> {
    let (w, h) = (maps.segmentation.width(), maps.segmentation.height());
    let mut out = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        for x in 0..w {
            out.extend_from_slice(&f(x, y));
        }
    }
    out
}

/// Class colour per pixel; OOD outliers get magenta diagonal stripes over their class colour.
pub fn labels_rgb(maps: &TerrainMaps) -> Vec<u8> {
    let names = maps.labels.clone().unwrap_or_default();
    per_pixel(maps, |x, y| match maps.at(x, y) {
        None => UNCLASSIFIED,
        Some(s) if s.outlier && (x + y) % 8 < 2 => [255, 0, 255],
        Some(s) => s.label.map_or(UNCLASSIFIED, |l| {
            class_colour(names.get(l).map_or("", String::as_str), l)
        }),
    })
}

/// μ per pixel on the ramp (0 → dark, 1 → yellow).
pub fn friction_rgb(maps: &TerrainMaps) -> Vec<u8> {
    per_pixel(maps, |x, y| {
        maps.at(x, y)
            .and_then(|s| s.friction)
            .map_or(UNCLASSIFIED, ramp)
    })
}

/// OOD score per pixel on the ramp, 0 … 2 × `p99` (the outlier threshold is mid-ramp; a
/// non-positive `p99`, possible for a relative distance, ramps over 0 … 1 instead).
pub fn ood_rgb(maps: &TerrainMaps, p99: f64) -> Vec<u8> {
    let scale = if p99 > 0.0 { 0.5 / p99 as f32 } else { 1.0 };
    per_pixel(maps, |x, y| {
        maps.at(x, y)
            .and_then(|s| s.ood)
            .map_or(UNCLASSIFIED, |o| ramp(o * scale))
    })
}

/// The overview PNG: input (with the classified squares outlined), terrain classes over the
/// input, friction and OOD score, with titles and a class legend. Written atomically.
pub fn overview_png(
    path: &Path,
    image: &Rgb8,
    maps: &TerrainMaps,
    ood_p99: Option<f64>,
) -> Result<()> {
    crate::plot::ensure_fonts();
    let (iw, ih) = (image.width, image.height);
    // each panel is the image scaled to fit 480 px
    let scale = (480.0 / iw.max(ih) as f32).min(4.0);
    let (pw, ph) = (
        ((iw as f32 * scale).round() as u32).max(1),
        ((ih as f32 * scale).round() as u32).max(1),
    );
    let (pad, title, legend_w) = (10u32, 26u32, 170u32);
    let w = 2 * pw + 3 * pad + legend_w;
    let h = 2 * (ph + title) + 3 * pad;
    let mut buf = vec![255u8; (w * h * 3) as usize];

    let input = image.data.clone();
    let mut overlay = labels_rgb(maps);
    for (o, i) in overlay.iter_mut().zip(&input) {
        *o = ((*o as u16 * 3 + *i as u16 * 2) / 5) as u8;
    }
    let friction = friction_rgb(maps);
    let ood = ood_p99.map(|p| ood_rgb(maps, p));
    let mut framed = input;
    for s in &maps.segments {
        if let Some(q) = s.square {
            for k in 0..q.side {
                for (x, y) in [
                    (q.x + k, q.y),
                    (q.x + k, q.y + q.side - 1),
                    (q.x, q.y + k),
                    (q.x + q.side - 1, q.y + k),
                ] {
                    framed[(y * iw + x) * 3..(y * iw + x) * 3 + 3].copy_from_slice(&[255, 255, 0]);
                }
            }
        }
    }
    let panels: [(&str, Option<&Vec<u8>>); 4] = [
        ("input, classified squares", Some(&framed)),
        ("terrain class", Some(&overlay)),
        ("friction μ (0 … 1)", Some(&friction)),
        ("OOD score (threshold mid-ramp)", ood.as_ref()),
    ];
    for (k, (_, px)) in panels.iter().enumerate() {
        let Some(px) = px else { continue };
        let (ox, oy) = (
            pad + (k as u32 % 2) * (pw + pad),
            pad + title + (k as u32 / 2) * (ph + title + pad),
        );
        for y in 0..ph {
            let sy = ((y as f32 / scale) as usize).min(ih - 1);
            for x in 0..pw {
                let sx = ((x as f32 / scale) as usize).min(iw - 1);
                let d = (((oy + y) * w + ox + x) * 3) as usize;
                buf[d..d + 3].copy_from_slice(&px[(sy * iw + sx) * 3..(sy * iw + sx) * 3 + 3]);
            }
        }
    }
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let draw = |e: String| Error::Other(format!("plot {}: {e}", path.display()));
        let font = ("sans-serif", 16).into_font();
        for (k, (t, px)) in panels.iter().enumerate() {
            let (ox, oy) = (
                pad + (k as u32 % 2) * (pw + pad),
                pad + (k as u32 / 2) * (ph + title + pad),
            );
            let t = if px.is_some() {
                t.to_string()
            } else {
                "OOD score: none stored with the weights".into()
            };
            root.draw(&Text::new(t, (ox as i32, oy as i32 + 4), font.clone()))
                .map_err(|e| draw(e.to_string()))?;
        }
        let lx = (2 * pw + 3 * pad) as i32;
        let names = maps.labels.clone().unwrap_or_default();
        let mut entries: Vec<(String, [u8; 3])> = names
            .iter()
            .enumerate()
            .map(|(i, n)| (n.clone(), class_colour(n, i)))
            .collect();
        entries.push(("OOD outlier".into(), [255, 0, 255]));
        entries.push(("unclassified".into(), UNCLASSIFIED));
        for (i, (n, c)) in entries.iter().enumerate() {
            let y = (pad + title + 24 * i as u32) as i32;
            root.draw(&Rectangle::new(
                [(lx, y), (lx + 18, y + 18)],
                RGBColor(c[0], c[1], c[2]).filled(),
            ))
            .map_err(|e| draw(e.to_string()))?;
            root.draw(&Text::new(n.clone(), (lx + 26, y + 1), font.clone()))
                .map_err(|e| draw(e.to_string()))?;
        }
        root.present().map_err(|e| draw(e.to_string()))?;
    }
    crate::io::write_atomic(path, &crate::plot::png_bytes(w, h, &buf)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_ends_and_clamps() {
        assert_eq!(ramp(0.0), [68, 1, 84]);
        assert_eq!(ramp(1.0), [253, 231, 37]);
        assert_eq!(ramp(7.0), ramp(1.0));
        assert_eq!(ramp(f32::NAN), ramp(0.0));
    }
}
