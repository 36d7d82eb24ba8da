//! Pictures people look at: spectra, alone or as a card beside their patch (and the shared
//! font setup every plot uses).

use crate::error::{Error, Result};
use crate::model::config::{wavelength_nm, BANDS};
use plotters::prelude::*;
use std::path::Path;

/// Registers the embedded DejaVu Sans as plotters' "sans-serif" (once), so text renders on
/// machines without system fonts. Every plot calls this first.
pub fn ensure_fonts() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let font: &'static [u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");
        for style in [
            FontStyle::Normal,
            FontStyle::Bold,
            FontStyle::Italic,
            FontStyle::Oblique,
        ] {
            let _ = plotters::style::register_font("sans-serif", style, font);
        }
    });
}

/// Encodes an RGB8 buffer as PNG bytes.
pub fn png_bytes(w: u32, h: u32, rgb: &[u8]) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(rgb, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|e| Error::Other(format!("PNG encoding failed: {e}")))?;
    Ok(out)
}
use image::ImageEncoder;

/// The axes every spectrum plot draws on: wavelength (nm) against reflectance 0..`ymax`,
/// captioned `title`, inside `area`.
fn spectrum_axes<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    ymax: f32,
) -> std::result::Result<
    ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf32, plotters::coord::types::RangedCoordf32>,
    >,
    String,
> {
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(48)
        .y_label_area_size(70)
        .build_cartesian_2d(wavelength_nm(0)..wavelength_nm(BANDS - 1), 0f32..ymax)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("wavelength (nm)")
        .y_desc("predicted reflectance (normalised counts, 0–1)")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.2}"))
        .axis_desc_style(("sans-serif", 15))
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(chart)
}

/// Plots one or more spectra (label, 1550 values) against wavelength and writes a PNG
/// atomically.
pub fn spectra_png(path: &Path, title: &str, series: &[(&str, &[f32])]) -> Result<()> {
    ensure_fonts();
    let (w, h) = (900u32, 500u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let ymax = series
        .iter()
        .flat_map(|(_, s)| s.iter())
        .fold(0f32, |m, v| m.max(*v))
        .max(1e-6)
        * 1.05;
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let draw = |e: String| Error::Other(format!("plot {}: {e}", path.display()));
        root.fill(&WHITE).map_err(|e| draw(e.to_string()))?;
        let mut chart = spectrum_axes(&root, title, ymax).map_err(draw)?;
        for (i, (name, s)) in series.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(
                    s.iter().enumerate().map(|(b, v)| (wavelength_nm(b), *v)),
                    color.stroke_width(1),
                ))
                .map_err(|e| draw(e.to_string()))?
                .label(*name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
        if series.len() > 1 || !series[0].0.is_empty() {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| draw(e.to_string()))?;
        }
        root.present().map_err(|e| draw(e.to_string()))?;
    }
    crate::io::write_atomic(path, &png_bytes(w, h, &buf)?)
}

/// Width of the side panel of [`spectrum_card_png`] (px).
const CARD_PANEL: u32 = 250;
/// Side of the patch's thumbnail on the card (px).
const CARD_THUMB: u32 = 160;

/// One spectrum as a card: the curve against wavelength on the left, and on the right the
/// patch it was predicted from (`thumbnail`, scaled to 160 px, nearest neighbour so its
/// texture stays as the network saw it) above `lines` of text (class, μ, the OOD verdict,
/// ...). Written atomically.
pub fn spectrum_card_png(
    path: &Path,
    title: &str,
    spectrum: &[f32],
    thumbnail: Option<&crate::preprocess::Rgb8>,
    lines: &[String],
) -> Result<()> {
    ensure_fonts();
    let (cw, h) = (900u32, 500u32);
    let w = cw + CARD_PANEL;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let ymax = spectrum.iter().fold(0f32, |m, v| m.max(*v)).max(1e-6) * 1.05;
    let (tx, ty) = (cw + (CARD_PANEL - CARD_THUMB) / 2, 48u32);
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let draw = |e: String| Error::Other(format!("plot {}: {e}", path.display()));
        root.fill(&WHITE).map_err(|e| draw(e.to_string()))?;
        let (left, right) = root.split_horizontally(cw);
        let mut chart = spectrum_axes(&left, title, ymax).map_err(draw)?;
        chart
            .draw_series(LineSeries::new(
                spectrum
                    .iter()
                    .enumerate()
                    .map(|(b, v)| (wavelength_nm(b), *v)),
                BLUE.stroke_width(1),
            ))
            .map_err(|e| draw(e.to_string()))?;
        let text = ("sans-serif", 15).into_font();
        let x0 = (CARD_PANEL - CARD_THUMB) as i32 / 2;
        if thumbnail.is_some() {
            right
                .draw(&Text::new("input patch", (x0, 28), text.clone()))
                .map_err(|e| draw(e.to_string()))?;
        }
        let mut y = (ty + CARD_THUMB) as i32 + 20;
        for line in lines {
            let colour = if line.starts_with("OUT OF") || line.starts_with("UNTRAINED") {
                RED
            } else {
                BLACK
            };
            right
                .draw(&Text::new(
                    line.as_str(),
                    (12, y),
                    text.clone().color(&colour),
                ))
                .map_err(|e| draw(e.to_string()))?;
            y += 22;
        }
        root.present().map_err(|e| draw(e.to_string()))?;
    }
    if let Some(t) = thumbnail.filter(|t| t.width > 0 && t.height > 0) {
        // Fitted into the square keeping its aspect (a frame is not squeezed into a patch's
        // shape), centred in it.
        let (sw, sh) = thumb_size(t.width, t.height);
        let (ox, oy) = (tx + (CARD_THUMB - sw) / 2, ty + (CARD_THUMB - sh) / 2);
        for y in 0..sh {
            for x in 0..sw {
                let sx = (x as usize * t.width) / sw as usize;
                let sy = (y as usize * t.height) / sh as usize;
                let s = (sy * t.width + sx) * 3;
                let d = (((oy + y) * w + ox + x) * 3) as usize;
                buf[d..d + 3].copy_from_slice(&t.data[s..s + 3]);
            }
        }
        // A one-pixel frame, so a pale patch does not melt into the white page.
        for i in 0..sw + 2 {
            for y in [oy - 1, oy + sh] {
                let d = ((y * w + ox - 1 + i) * 3) as usize;
                buf[d..d + 3].copy_from_slice(&[0, 0, 0]);
            }
        }
        for i in 0..sh + 2 {
            for x in [ox - 1, ox + sw] {
                let d = (((oy - 1 + i) * w + x) * 3) as usize;
                buf[d..d + 3].copy_from_slice(&[0, 0, 0]);
            }
        }
    }
    crate::io::write_atomic(path, &png_bytes(w, h, &buf)?)
}

/// The thumbnail's size on the card: `width × height` scaled so its longer side is
/// [`CARD_THUMB`], the shorter at least 1 px.
fn thumb_size(width: usize, height: usize) -> (u32, u32) {
    let t = CARD_THUMB as usize;
    if width >= height {
        (
            CARD_THUMB,
            ((height * t + width / 2) / width).clamp(1, t) as u32,
        )
    } else {
        (
            ((width * t + height / 2) / height).clamp(1, t) as u32,
            CARD_THUMB,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::thumb_size;

    #[test]
    fn thumbnails_keep_their_aspect() {
        assert_eq!(thumb_size(64, 64), (160, 160));
        assert_eq!(thumb_size(1280, 720), (160, 90));
        assert_eq!(thumb_size(100, 400), (40, 160));
        assert_eq!(thumb_size(10_000, 1), (160, 1));
    }
}
