//! Perception (SPEC §3, paper §III-C): image segments → the largest square in each → batched
//! inference → per-segment terrain class, friction, spectrum and OOD score painted back into
//! maps aligned with the image → traversal cost per class → the planner's ground grid.
//!
//! [`segments`] finds the squares, [`map_image`] runs the engine and keeps the per-segment
//! results, [`ground`] projects pixel costs onto the ground, [`render`] draws the pictures.
//! `rsnet map` is the command-line face of this module.

pub mod ground;
pub mod render;
pub mod segments;

use crate::engine::Engine;
use crate::error::{Error, Result};
use crate::ood::OodStats;
use crate::planner::costmap::UNKNOWN;
use crate::preprocess::Rgb8;
use segments::{Segmentation, Square, NONE};

/// Default traversal cost per terrain class name (ROS costmap_2d scale, 0 free … 252): paved
/// ground is cheapest, loose and soft ground dearer (what a wheeled or legged robot
/// pays in slip and effort). Used when `--costs` does not name the class.
pub const DEFAULT_CLASS_COSTS: &[(&str, u8)] = &[
    ("asphalt", 0),
    ("concrete", 0),
    ("tile", 10),
    ("brick", 20),
    ("gravel", 60),
    ("turf", 60),
    ("grass", 80),
    ("carpet", 80),
    ("soil", 100),
    ("mulch", 100),
    ("sand", 150),
    ("ice", 220),
    // the stand-in dataset's low-friction class (an oiled or wet plate): as slippery as ice
    ("slick_plate", 220),
];

/// Options of [`map_image`].
#[derive(Clone, Debug)]
pub struct MapOptions {
    /// Segments whose largest square is smaller than this (pixels) are not classified.
    pub min_side: usize,
    /// Patches per engine batch.
    pub batch: usize,
}

impl Default for MapOptions {
    fn default() -> Self {
        MapOptions {
            min_side: 16,
            batch: 16,
        }
    }
}

/// What the network said about one segment.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SegmentResult {
    /// Segment id (index into [`TerrainMaps::segments`]).
    pub id: usize,
    /// The mask value the segment came from.
    pub mask_value: u32,
    /// Pixels in the segment.
    pub area: usize,
    /// The square that was classified (`None`: segment skipped).
    pub square: Option<Square>,
    /// Why the segment was skipped, if it was.
    pub skipped: Option<String>,
    /// Row of [`TerrainMaps::spectra`] holding its spectrum.
    pub spectrum_index: Option<usize>,
    /// Terrain class index (into the weights' labels).
    pub label: Option<usize>,
    /// Terrain class probabilities.
    pub probabilities: Option<Vec<f32>>,
    /// Predicted friction coefficient.
    pub friction: Option<f32>,
    /// OOD score of the patch's x_f texture statistics (see [`crate::ood`]).
    pub ood: Option<f32>,
    /// Whether the OOD score is above the training split's 99th percentile.
    pub outlier: bool,
}

/// Per-segment results of one image, and the segmentation that places them.
#[derive(Clone, Debug)]
pub struct TerrainMaps {
    /// The segments of the image.
    pub segmentation: Segmentation,
    /// One result per segment.
    pub segments: Vec<SegmentResult>,
    /// Spectra of the classified segments, `BANDS` values each, in `spectrum_index` order.
    pub spectra: Vec<f32>,
    /// Terrain class names, when the weights have a terrain head.
    pub labels: Option<Vec<String>>,
}

impl TerrainMaps {
    /// The result covering pixel (x, y), if the pixel is in a classified segment.
    pub fn at(&self, x: usize, y: usize) -> Option<&SegmentResult> {
        let id = self.segmentation.id(x, y);
        (id != NONE)
            .then(|| &self.segments[id as usize])
            .filter(|s| s.square.is_some())
    }

    /// The spectrum of a classified segment.
    pub fn spectrum(&self, s: &SegmentResult) -> Option<&[f32]> {
        let b = crate::model::config::BANDS;
        s.spectrum_index.map(|i| &self.spectra[i * b..(i + 1) * b])
    }
}

/// Copies the `square` out of `image`.
pub fn crop(image: &Rgb8, sq: Square) -> Result<Rgb8> {
    if sq.side == 0 || sq.x + sq.side > image.width || sq.y + sq.side > image.height {
        return Err(Error::Input(format!(
            "square {sq:?} is outside the {}×{} image",
            image.width, image.height
        )));
    }
    let mut data = Vec::with_capacity(sq.side * sq.side * 3);
    for y in sq.y..sq.y + sq.side {
        let row = (y * image.width + sq.x) * 3;
        data.extend_from_slice(&image.data[row..row + sq.side * 3]);
    }
    Rgb8::new(sq.side, sq.side, data)
}

/// Classifies every segment of `image`: its largest square is cropped, resized to the
/// network input and run through `engine` in batches; `progress(done, total)` is called
/// before the first batch and after each one, with patches done and patches to do.
pub fn map_image(
    engine: &mut Engine,
    image: &Rgb8,
    seg: Segmentation,
    opts: &MapOptions,
    mut progress: impl FnMut(usize, usize),
) -> Result<TerrainMaps> {
    if (seg.width(), seg.height()) != (image.width, image.height) {
        return Err(Error::Input(format!(
            "segment mask is {}×{} but the image is {}×{}",
            seg.width(),
            seg.height(),
            image.width,
            image.height
        )));
    }
    let ood = OodStats::from_meta(&engine.weights().meta)?;
    let labels = engine.weights().meta.labels.clone();
    let areas = seg.areas();
    let mut segments: Vec<SegmentResult> = seg
        .largest_squares()
        .into_iter()
        .enumerate()
        .map(|(id, sq)| {
            let small = sq.is_none_or(|s| s.side < opts.min_side.max(1));
            SegmentResult {
                id,
                mask_value: seg.value(id),
                area: areas[id],
                square: if small { None } else { sq },
                skipped: small.then(|| {
                    format!(
                        "largest square {} px < --min-side {}",
                        sq.map_or(0, |s| s.side),
                        opts.min_side
                    )
                }),
                spectrum_index: None,
                label: None,
                probabilities: None,
                friction: None,
                ood: None,
                outlier: false,
            }
        })
        .collect();
    let todo: Vec<usize> = segments
        .iter()
        .filter(|s| s.square.is_some())
        .map(|s| s.id)
        .collect();
    let b = crate::model::config::BANDS;
    let mut spectra = Vec::with_capacity(todo.len() * b);
    progress(0, todo.len());
    for chunk in todo.chunks(opts.batch.max(1)) {
        let crops = chunk
            .iter()
            .map(|&id| crop(image, segments[id].square.expect("classified")))
            .collect::<Result<Vec<_>>>()?;
        let out = engine.run_images(&crops)?;
        for (i, &id) in chunk.iter().enumerate() {
            let s = &mut segments[id];
            let spec = out.spectrum(i);
            if spec.iter().any(|v| !v.is_finite()) {
                return Err(Error::Other(format!(
                    "segment {id}: the network produced a non-finite spectrum"
                )));
            }
            s.spectrum_index = Some(spectra.len() / b);
            spectra.extend_from_slice(spec);
            s.label = out.terrain_class(i);
            s.probabilities = out.terrain_probs(i).map(<[f32]>::to_vec);
            s.friction = out.friction(i);
            if let Some(st) = &ood {
                let score = st.score(out.xf_stats(i))?;
                s.ood = Some(score);
                s.outlier = f64::from(score) > st.train_p99;
            }
        }
        progress(spectra.len() / b, todo.len());
    }
    Ok(TerrainMaps {
        segmentation: seg,
        segments,
        spectra,
        labels,
    })
}

/// Traversal cost of each terrain class, plus what unclassified pixels and OOD outliers cost.
#[derive(Clone, Debug, PartialEq)]
pub struct CostRules {
    /// Cost per class index.
    pub class_costs: Vec<u8>,
    /// Cost of pixels in no classified segment.
    pub unclassified: u8,
    /// Cost of segments flagged as OOD outliers (`None`: use their class cost).
    pub outlier: Option<u8>,
}

impl CostRules {
    /// Costs for `labels` from `overrides` (`name=cost`), then [`DEFAULT_CLASS_COSTS`]; a
    /// class in neither is an error naming it.
    pub fn for_labels(labels: &[String], overrides: &[(String, u8)]) -> Result<CostRules> {
        let mut class_costs = Vec::with_capacity(labels.len());
        for l in labels {
            let c = overrides
                .iter()
                .find(|(n, _)| n == l)
                .map(|(_, c)| *c)
                .or_else(|| {
                    DEFAULT_CLASS_COSTS
                        .iter()
                        .find(|(n, _)| n == l)
                        .map(|(_, c)| *c)
                })
                .ok_or_else(|| {
                    Error::Input(format!(
                        "no traversal cost for terrain class \"{l}\": give one with --costs {l}=N (0..=252, or 253/254/255)"
                    ))
                })?;
            class_costs.push(c);
        }
        for (n, _) in overrides {
            if !labels.contains(n) {
                return Err(Error::Input(format!(
                    "--costs names \"{n}\", which is not a class of these weights ({})",
                    labels.join(", ")
                )));
            }
        }
        Ok(CostRules {
            class_costs,
            unclassified: UNKNOWN,
            outlier: Some(UNKNOWN),
        })
    }

    /// The cost of pixel (x, y) of `maps`.
    pub fn cost(&self, maps: &TerrainMaps, x: usize, y: usize) -> u8 {
        match maps.at(x, y) {
            None => self.unclassified,
            Some(s) if s.outlier && self.outlier.is_some() => self.outlier.expect("checked"),
            Some(s) => s
                .label
                .and_then(|l| self.class_costs.get(l).copied())
                .unwrap_or(self.unclassified),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crop_copies_the_square() {
        let img = Rgb8::new(4, 3, (0..36).collect()).unwrap();
        let c = crop(
            &img,
            Square {
                x: 1,
                y: 1,
                side: 2,
            },
        )
        .unwrap();
        assert_eq!(c.data, vec![15, 16, 17, 18, 19, 20, 27, 28, 29, 30, 31, 32]);
        assert!(crop(
            &img,
            Square {
                x: 3,
                y: 0,
                side: 2
            }
        )
        .is_err());
    }

    #[test]
    fn cost_rules_take_overrides_then_defaults_and_name_what_is_missing() {
        let labels: Vec<String> = ["asphalt", "sand"].map(String::from).to_vec();
        let r = CostRules::for_labels(&labels, &[("sand".into(), 200)]).unwrap();
        assert_eq!(r.class_costs, vec![0, 200]);
        let e = CostRules::for_labels(&["lava".to_string()], &[]).unwrap_err();
        assert!(e.to_string().contains("\"lava\""), "{e}");
        let e = CostRules::for_labels(&labels, &[("ice".into(), 9)]).unwrap_err();
        assert!(e.to_string().contains("not a class"), "{e}");
    }
}
