//! A predicted spectrum read for people: its mean reflectance over the visible and the
//! near-infrared ranges, and the shape those two give. The one-line summaries and the
//! spectrum plots say this instead of the peak's wavelength, which on most terrain is just
//! the last band (reflectance keeps rising into the near infrared) and so says nothing.

use crate::model::config::{wavelength_nm, BANDS};

/// Visible range (nm): blue to the end of red.
pub const VISIBLE_NM: (f32, f32) = (430.0, 700.0);
/// Red absorption band of chlorophyll (nm), the low side of vegetation's red edge.
pub const RED_NM: (f32, f32) = (620.0, 690.0);
/// Near-infrared range covered by the bands (nm).
pub const NIR_NM: (f32, f32) = (750.0, 1060.0);
/// NIR / visible ratio within which a spectrum counts as flat (±15 %).
pub const FLAT_RATIO: f32 = 1.15;
/// NIR / red ratio from which a spectrum has a red edge (NDVI ≥ 0.33, vegetation).
pub const RED_EDGE_RATIO: f32 = 2.0;

/// The shape of a spectrum, from its band means.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShapeKind {
    /// Near-infrared within ±15 % of the visible: grey materials (asphalt, concrete, tile).
    Flat,
    /// Brighter in the near infrared than in the visible (soils, sand, bark).
    RisingToNir,
    /// Darker in the near infrared than in the visible (water films, some paints).
    FallingToNir,
    /// A jump from the red to the near infrared at least 2× (green vegetation).
    RedEdge,
}

impl ShapeKind {
    /// A few words for people.
    pub fn describe(self) -> &'static str {
        match self {
            ShapeKind::Flat => "flat",
            ShapeKind::RisingToNir => "rising into the NIR",
            ShapeKind::FallingToNir => "falling into the NIR",
            ShapeKind::RedEdge => "red edge (vegetation-like)",
        }
    }
}

/// Band means of a spectrum and its shape.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shape {
    /// Mean over [`VISIBLE_NM`].
    pub visible: f32,
    /// Mean over [`RED_NM`].
    pub red: f32,
    /// Mean over [`NIR_NM`].
    pub nir: f32,
    /// What the means say.
    pub kind: ShapeKind,
}

/// Mean of the bands whose wavelength lies in `range` (inclusive).
fn band_mean(spectrum: &[f32], range: (f32, f32)) -> f32 {
    let (sum, n) = spectrum
        .iter()
        .enumerate()
        .filter(|(b, _)| (range.0..=range.1).contains(&wavelength_nm(*b)))
        .fold((0f64, 0usize), |(s, n), (_, v)| (s + *v as f64, n + 1));
    (sum / n.max(1) as f64) as f32
}

impl Shape {
    /// Reads a 1550-band spectrum (`BANDS` values on the calibrated grid).
    pub fn of(spectrum: &[f32]) -> Shape {
        debug_assert_eq!(spectrum.len(), BANDS);
        let visible = band_mean(spectrum, VISIBLE_NM);
        let red = band_mean(spectrum, RED_NM);
        let nir = band_mean(spectrum, NIR_NM);
        // Ratios on a floor, so that a black or negative spectrum reads as flat, not as an
        // infinite jump.
        let floor = 1e-3;
        let kind = if nir.max(floor) >= RED_EDGE_RATIO * red.max(floor) && nir > floor {
            ShapeKind::RedEdge
        } else if nir.max(floor) > FLAT_RATIO * visible.max(floor) {
            ShapeKind::RisingToNir
        } else if nir.max(floor) * FLAT_RATIO < visible.max(floor) {
            ShapeKind::FallingToNir
        } else {
            ShapeKind::Flat
        };
        Shape {
            visible,
            red,
            nir,
            kind,
        }
    }

    /// `VIS 0.21, NIR 0.33: rising into the NIR`.
    pub fn summary(&self) -> String {
        format!(
            "VIS {:.3}, NIR {:.3}: {}",
            self.visible,
            self.nir,
            self.kind.describe()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A spectrum that is `lo` below `edge_nm` and `hi` from there on.
    fn step(lo: f32, hi: f32, edge_nm: f32) -> Vec<f32> {
        (0..BANDS)
            .map(|b| if wavelength_nm(b) < edge_nm { lo } else { hi })
            .collect()
    }

    #[test]
    fn band_means_cover_their_ranges() {
        let s: Vec<f32> = (0..BANDS).map(wavelength_nm).collect();
        let vis = band_mean(&s, VISIBLE_NM);
        assert!((vis - 565.0).abs() < 1.0, "{vis}");
        let nir = band_mean(&s, NIR_NM);
        assert!((nir - 905.0).abs() < 1.0, "{nir}");
    }

    #[test]
    fn shapes_are_told_apart() {
        assert_eq!(Shape::of(&vec![0.2; BANDS]).kind, ShapeKind::Flat);
        assert_eq!(Shape::of(&step(0.2, 0.22, 720.0)).kind, ShapeKind::Flat);
        assert_eq!(
            Shape::of(&step(0.2, 0.3, 720.0)).kind,
            ShapeKind::RisingToNir
        );
        assert_eq!(
            Shape::of(&step(0.3, 0.2, 720.0)).kind,
            ShapeKind::FallingToNir
        );
        // Vegetation: dark red, bright NIR.
        assert_eq!(Shape::of(&step(0.05, 0.4, 710.0)).kind, ShapeKind::RedEdge);
        // A black spectrum is flat, not a division by zero.
        assert_eq!(Shape::of(&vec![0.0; BANDS]).kind, ShapeKind::Flat);
    }

    #[test]
    fn the_summary_gives_the_means_and_the_shape() {
        let s = Shape::of(&step(0.2, 0.3, 720.0));
        assert_eq!(s.summary(), "VIS 0.200, NIR 0.300: rising into the NIR");
    }
}
