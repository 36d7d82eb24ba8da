//! PNG plots of a cost map with rollouts and paths (paper Fig. 10 style): green free space,
//! brown for costly terrain (darker is costlier), black lethal, grey unknown, thin black
//! sampled rollouts, thick coloured paths. No text, so no font is needed at run time.

use super::costmap::{CostMap, INSCRIBED, MAX_NON_OBSTACLE, UNKNOWN};
use super::dynamics::State;
use crate::{Error, Result};
use plotters::prelude::*;
use std::path::Path;

/// A path to draw: poses and an RGB colour.
pub struct PathSpec<'a> {
    /// The poses, in order.
    pub poses: &'a [State],
    /// Line colour.
    pub rgb: [u8; 3],
}

fn cell_rgb(c: u8) -> [u8; 3] {
    if (INSCRIBED..UNKNOWN).contains(&c) {
        [20, 20, 20]
    } else if c == UNKNOWN {
        [150, 150, 150]
    } else {
        // Green (free) to brown (252).
        let t = c as f32 / MAX_NON_OBSTACLE as f32;
        let lerp = |a: f32, b: f32| (a + (b - a) * t) as u8;
        [lerp(170.0, 120.0), lerp(220.0, 72.0), lerp(150.0, 30.0)]
    }
}

/// Renders `map` with `rollouts` (thin black) and `paths` on top, plus start (white dot) and
/// goal (yellow dot), to a PNG of at most `max_px` pixels on its long side, written atomically.
pub fn render(
    map: &CostMap,
    rollouts: &[Vec<State>],
    paths: &[PathSpec],
    start: Option<State>,
    goal: Option<[f32; 2]>,
    max_px: u32,
    out: &Path,
) -> Result<()> {
    let (mw, mh) = (map.width() as f32, map.height() as f32);
    let scale = (max_px as f32 / mw.max(mh)).max(1.0);
    let (w, h) = ((mw * scale).round() as u32, (mh * scale).round() as u32);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    // Background: one pixel at a time from the cell it shows (image top row = highest y).
    for py in 0..h {
        let iy = ((h - 1 - py) as f32 / scale) as usize;
        for px in 0..w {
            let ix = (px as f32 / scale) as usize;
            let rgb = cell_rgb(map.get(ix.min(map.width() - 1), iy.min(map.height() - 1)));
            let o = ((py * w + px) * 3) as usize;
            buf[o..o + 3].copy_from_slice(&rgb);
        }
    }
    let res = map.resolution();
    let [ox, oy] = map.origin();
    let to_px = |s: &State| -> (i32, i32) {
        let px = (s.x - ox) / res * scale;
        let py = h as f32 - (s.y - oy) / res * scale;
        (px as i32, py as i32)
    };
    let perr = |e: String| Error::Other(format!("plot {}: {e}", out.display()));
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        for r in rollouts {
            let pts: Vec<_> = r.iter().map(to_px).collect();
            root.draw(&PathElement::new(pts, BLACK.mix(0.25).stroke_width(1)))
                .map_err(|e| perr(e.to_string()))?;
        }
        for p in paths {
            let pts: Vec<_> = p.poses.iter().map(to_px).collect();
            let col = RGBColor(p.rgb[0], p.rgb[1], p.rgb[2]);
            root.draw(&PathElement::new(pts, col.stroke_width(3)))
                .map_err(|e| perr(e.to_string()))?;
        }
        if let Some(s) = start {
            root.draw(&Circle::new(to_px(&s), 6, WHITE.filled()))
                .map_err(|e| perr(e.to_string()))?;
        }
        if let Some(g) = goal {
            let gs = State {
                x: g[0],
                y: g[1],
                theta: 0.0,
            };
            root.draw(&Circle::new(to_px(&gs), 6, YELLOW.filled()))
                .map_err(|e| perr(e.to_string()))?;
        }
        root.present().map_err(|e| perr(e.to_string()))?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| perr("bad buffer".into()))?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| perr(e.to_string()))?;
    crate::io::write_atomic(out, &png)
}
