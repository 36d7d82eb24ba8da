//! The image-aligned layers of a [`TerrainMaps`] as plain row-major arrays (one value per
//! pixel, top row first), and the checks `rsnet map` makes before running the network.
//! `rsnet map` writes these layers as `segment_ids.png` and `label_ids.png`; the Python
//! package returns them as arrays. One place builds them, so both say the same thing.

use super::segments::{Segmentation, NONE};
use super::TerrainMaps;
use crate::error::{Error, Result};
use crate::weights::Weights;

/// Segment id of pixels in no segment (`segment_ids.png` is 16-bit).
pub const NO_SEGMENT: u16 = u16::MAX;
/// Class index of pixels in no classified segment (`label_ids.png` is 8-bit).
pub const NO_LABEL: u8 = 255;

/// Checks that `seg` has segments and that their ids fit [`segment_ids`]'s 16 bits.
pub fn check_segmentation(seg: &Segmentation) -> Result<()> {
    if seg.count() == 0 {
        return Err(Error::Input(
            "the mask has no segments (all background)".into(),
        ));
    }
    if seg.count() >= NO_SEGMENT as usize {
        return Err(Error::Input(format!(
            "{} segments: at most {} (segment ids are 16-bit); use a larger cell",
            seg.count(),
            NO_SEGMENT - 1
        )));
    }
    Ok(())
}

/// The terrain class names of `weights`, which a terrain map needs: an error when they have
/// no terrain head, or more classes than [`label_ids`]'s 8 bits hold.
pub fn terrain_labels(weights: &Weights) -> Result<Vec<String>> {
    let labels = weights.meta.labels.clone().ok_or_else(|| {
        Error::Input(format!(
            "weights {} have no terrain head (labels): a terrain map needs one",
            weights.origin
        ))
    })?;
    if labels.len() >= NO_LABEL as usize {
        return Err(Error::Input(format!(
            "{} terrain classes: label ids hold at most {} ({NO_LABEL} = none)",
            labels.len(),
            NO_LABEL - 1
        )));
    }
    Ok(labels)
}

/// Segment id per pixel, [`NO_SEGMENT`] outside every segment.
pub fn segment_ids(maps: &TerrainMaps) -> Vec<u16> {
    maps.segmentation
        .ids()
        .iter()
        .map(|&i| if i == NONE { NO_SEGMENT } else { i as u16 })
        .collect()
}

/// Per pixel, `value` of the classified segment covering it, or `none`.
fn per_pixel<T: Copy>(
    maps: &TerrainMaps,
    none: T,
    value: impl Fn(&super::SegmentResult) -> Option<T>,
) -> Vec<T> {
    let (w, h) = (maps.segmentation.width(), maps.segmentation.height());
    let mut out = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            out.push(maps.at(x, y).and_then(&value).unwrap_or(none));
        }
    }
    out
}

/// Terrain class index per pixel, [`NO_LABEL`] where no classified segment is.
pub fn label_ids(maps: &TerrainMaps) -> Vec<u8> {
    per_pixel(maps, NO_LABEL, |s| s.label.map(|l| l as u8))
}

/// Friction coefficient per pixel, NaN where no classified segment (or no friction head) is.
pub fn friction(maps: &TerrainMaps) -> Vec<f32> {
    per_pixel(maps, f32::NAN, |s| s.friction)
}

/// OOD score per pixel, NaN where no classified segment (or no OOD statistics) is.
pub fn ood(maps: &TerrainMaps) -> Vec<f32> {
    per_pixel(maps, f32::NAN, |s| s.ood)
}

/// Whether each pixel's segment is an OOD outlier (false where none is classified).
pub fn outlier(maps: &TerrainMaps) -> Vec<bool> {
    per_pixel(maps, false, |s| Some(s.outlier))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::SegmentResult;

    #[test]
    fn layers_follow_the_segments_and_mark_unclassified_pixels() {
        // 4×2 image, two 2×2 cells: cell 0 classified (label 3, friction 0.5), cell 1 skipped.
        let seg = Segmentation::grid(4, 2, 2).unwrap();
        let result = |id: usize, classified: bool| SegmentResult {
            id,
            mask_value: id as u32,
            area: 4,
            square: classified.then_some(crate::perception::segments::Square {
                x: 0,
                y: 0,
                side: 2,
            }),
            skipped: None,
            spectrum_index: None,
            label: classified.then_some(3),
            probabilities: None,
            friction: classified.then_some(0.5),
            ood: classified.then_some(1.25),
            outlier: classified,
            crops: Vec::new(),
            spread: None,
        };
        let maps = TerrainMaps {
            segmentation: seg,
            segments: vec![result(0, true), result(1, false)],
            spectra: Vec::new(),
            labels: None,
            ood_threshold: None,
        };
        assert_eq!(segment_ids(&maps), vec![0, 0, 1, 1, 0, 0, 1, 1]);
        assert_eq!(label_ids(&maps), vec![3, 3, 255, 255, 3, 3, 255, 255]);
        let f = friction(&maps);
        assert_eq!(f[0], 0.5);
        assert!(f[2].is_nan());
        assert_eq!(ood(&maps)[4], 1.25);
        assert_eq!(
            outlier(&maps),
            vec![true, true, false, false, true, true, false, false]
        );
        let empty = Segmentation::from_values(2, 1, &[7, 7], Some(7)).unwrap();
        assert!(check_segmentation(&empty)
            .unwrap_err()
            .to_string()
            .contains("no segments"));
    }
}
