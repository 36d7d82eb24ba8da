//! Pictures people look at: spectra (and the shared font setup every plot uses).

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
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(48)
            .y_label_area_size(70)
            .build_cartesian_2d(wavelength_nm(0)..wavelength_nm(BANDS - 1), 0f32..ymax)
            .map_err(|e| draw(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("wavelength (nm)")
            .y_desc("predicted reflectance (normalised counts, 0–1)")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| format!("{v:.2}"))
            .axis_desc_style(("sans-serif", 15))
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(|e| draw(e.to_string()))?;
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
