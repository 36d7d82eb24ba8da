//! Perception (the RS-Net paper, §III-C) on whole camera frames: segments (built-in SLIC or
//! Felzenszwalb–Huttenlocher with colour merging, or SAM's masks) → crops at the training
//! patch scale inside each segment's largest square → one batched network pass → outputs
//! fused per segment and painted back into maps aligned with the image → traversal cost per
//! class → the planner's ground grid (top-down, or a calibrated camera over flat ground, with
//! an optional point cloud) and its layers.
//!
//! [`segmenter`] ([`slic`], [`felzenszwalb`]) and [`segments`] make and hold segmentations,
//! [`crops`] places and fuses crops, [`map_image`] runs the engine, [`camera`] and [`ground`]
//! project onto the ground, [`points`] reads and separates clouds, [`layers`] holds the grid's
//! layers, [`pipeline`] runs a frame end to end with per-stage timings, [`outputs`] writes the
//! files, [`render`] draws the pictures. `rsnet map` and `rsnet navigate` are its command-line
//! faces; `docs/perception.md` says why each stage is as it is.

pub mod camera;
pub(crate) mod colour;
pub mod crops;
pub mod felzenszwalb;
pub mod ground;
pub mod layers;
#[cfg(feature = "cli")]
pub mod outputs;
pub mod pipeline;
pub mod points;
#[cfg(feature = "cli")]
pub mod render;
pub mod segmenter;
pub mod segments;
pub mod session;
pub mod slic;
pub mod terrain_map;

use crate::engine::Engine;
use crate::error::{Error, Result};
use crate::friction_bound::FrictionBound;
use crate::ood::OodStats;
use crate::planner::costmap::UNKNOWN;
use crate::preprocess::Rgb8;
use crops::crop_squares;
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
    /// Side of the crops (pixels of the frame): the patch scale the weights were trained at
    /// ([`patch_px`]).
    pub patch_px: usize,
    /// Crops per segment (at most; see [`crops`]).
    pub crops: usize,
    /// At most this many segments are classified; the rest (smallest largest squares first)
    /// are reported and stay unknown.
    pub max_segments: usize,
    /// Patches per engine batch.
    pub batch: usize,
}

impl Default for MapOptions {
    fn default() -> Self {
        MapOptions {
            patch_px: DEFAULT_PATCH_PX,
            crops: crops::DEFAULT_CROPS,
            max_segments: 32,
            batch: 64,
        }
    }
}

/// Checks the id images can hold the frame's segments and classes.
pub fn check_id_limits(segments: usize, classes: usize) -> Result<()> {
    if segments >= u16::MAX as usize {
        return Err(Error::Input(format!(
            "{segments} segments: at most {} (segment_ids.png is 16-bit)",
            u16::MAX - 1
        )));
    }
    if classes > 254 {
        return Err(Error::Input(format!(
            "{classes} terrain classes: label_ids.png holds at most 254 (255 = none)"
        )));
    }
    Ok(())
}

/// Patch side the bundled stand-in was trained on (64-px patches enlarged to the input).
pub const DEFAULT_PATCH_PX: usize = 64;

/// Metadata key of a weights file giving the patch side (pixels) it was trained on.
pub const PATCH_PX_KEY: &str = "patch_px";

/// The training patch side of `weights`: their `patch_px` metadata, else
/// [`DEFAULT_PATCH_PX`]. A value that is not a positive integer is an error naming the key.
pub fn patch_px(weights: &crate::weights::Weights) -> Result<usize> {
    match weights.meta.extra.get(PATCH_PX_KEY) {
        None => Ok(DEFAULT_PATCH_PX),
        Some(v) => v
            .trim()
            .parse::<usize>()
            .ok()
            .filter(|&p| p > 0)
            .ok_or_else(|| {
                Error::weights(
                    &weights.origin,
                    format!("metadata {PATCH_PX_KEY} = {v:?} is not a positive integer"),
                )
            }),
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
    /// The largest square inside the segment.
    pub square: Option<Square>,
    /// The crops that were classified (empty: segment not classified).
    pub crops: Vec<Square>,
    /// Why the segment was not classified, if it was not.
    pub skipped: Option<String>,
    /// Row of [`TerrainMaps::spectra`] holding its (fused) spectrum.
    pub spectrum_index: Option<usize>,
    /// Terrain class index (into the weights' labels): the most probable class of the
    /// fused probabilities.
    pub label: Option<usize>,
    /// Terrain class probabilities (mean over crops).
    pub probabilities: Option<Vec<f32>>,
    /// Predicted friction coefficient (mean over crops).
    pub friction: Option<f32>,
    /// Its conservative bound μ_lo ([`crate::friction_bound`]), when the weights carry one.
    pub friction_lo: Option<f32>,
    /// OOD score (mean over crops) of the crops' x_f texture statistics (see [`crate::ood`]).
    pub ood: Option<f32>,
    /// Whether the OOD score is above the training split's 99th percentile.
    pub outlier: bool,
    /// Spread across crops: standard deviations and the crops' agreement with the label.
    pub spread: Option<Spread>,
}

/// How much a segment's crops disagreed.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Spread {
    /// Standard deviation of each class probability across crops.
    pub probabilities_std: Option<Vec<f32>>,
    /// Standard deviation of μ.
    pub friction_std: Option<f32>,
    /// Standard deviation of the OOD score.
    pub ood_std: Option<f32>,
    /// Fraction of crops whose own most probable class is the segment's label.
    pub agreement: Option<f32>,
}

impl SegmentResult {
    /// Whether the network classified this segment.
    pub fn classified(&self) -> bool {
        self.spectrum_index.is_some()
    }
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
    /// The outlier threshold of the OOD score (training p99), when the weights carry one.
    pub ood_threshold: Option<f64>,
}

impl TerrainMaps {
    /// The result covering pixel (x, y), if the pixel is in a classified segment.
    pub fn at(&self, x: usize, y: usize) -> Option<&SegmentResult> {
        let id = self.segmentation.id(x, y);
        (id != NONE)
            .then(|| &self.segments[id as usize])
            .filter(|s| s.classified())
    }

    /// The spectrum of a classified segment.
    pub fn spectrum(&self, s: &SegmentResult) -> Option<&[f32]> {
        let b = crate::model::config::BANDS;
        s.spectrum_index.map(|i| &self.spectra[i * b..(i + 1) * b])
    }

    /// The segment id of every pixel, row-major (`u16::MAX`: in no segment), as
    /// `segment_ids.png` holds it; an error when the ids do not fit 16 bits.
    pub fn segment_ids(&self) -> Result<Vec<u16>> {
        if self.segments.len() >= u16::MAX as usize {
            return Err(Error::Input(format!(
                "{} segments: at most {} (segment ids are 16-bit)",
                self.segments.len(),
                u16::MAX - 1
            )));
        }
        Ok(self
            .segmentation
            .ids()
            .iter()
            .map(|&i| if i == NONE { u16::MAX } else { i as u16 })
            .collect())
    }

    /// The terrain class index of every pixel, row-major (255: no class), as
    /// `label_ids.png` holds it; an error when there are more than 254 classes.
    pub fn label_ids(&self) -> Result<Vec<u8>> {
        let classes = self.labels.as_ref().map_or(0, Vec::len);
        if classes > 254 {
            return Err(Error::Input(format!(
                "{classes} terrain classes: label ids hold at most 254 (255 = none)"
            )));
        }
        let (w, h) = (self.segmentation.width(), self.segmentation.height());
        let mut ids = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                ids.push(
                    self.at(x, y)
                        .and_then(|s| s.label)
                        .map_or(255u8, |l| l as u8),
                );
            }
        }
        Ok(ids)
    }

    /// Classified segments.
    pub fn classified(&self) -> usize {
        self.segments.iter().filter(|s| s.classified()).count()
    }

    /// Classified segments flagged as OOD outliers.
    pub fn outliers(&self) -> usize {
        self.segments.iter().filter(|s| s.outlier).count()
    }

    /// Fraction of the frame's pixels in classified segments flagged as OOD outliers,
    /// among the pixels of classified segments (0 when none is classified).
    pub fn outlier_pixel_fraction(&self) -> f64 {
        let (mut all, mut out) = (0usize, 0usize);
        for s in self.segments.iter().filter(|s| s.classified()) {
            all += s.area;
            if s.outlier {
                out += s.area;
            }
        }
        if all == 0 {
            0.0
        } else {
            out as f64 / all as f64
        }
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

/// Classifies the segments of `image`: each segment's largest square is found, up to
/// `opts.crops` crops of `opts.patch_px` are laid inside it ([`crops::crop_squares`]), all
/// crops run through `engine` (in batches of `opts.batch`), and each segment's crop outputs
/// are fused ([`crops::fuse`]). A segment too small for one crop, or over the
/// `max_segments` budget, stays unclassified with the reason in `skipped`.
/// `progress(done, total)` is called before the first batch and after each one, in crops.
pub fn map_image(
    engine: &mut Engine,
    image: &Rgb8,
    seg: Segmentation,
    opts: &MapOptions,
    progress: impl FnMut(usize, usize),
) -> Result<TerrainMaps> {
    map_image_timed(engine, image, seg, opts, progress).map(|r| r.0)
}

/// [`map_image`], also returning the milliseconds spent on inference (crops, preprocessing,
/// network) and on fusion.
pub(crate) fn map_image_timed(
    engine: &mut Engine,
    image: &Rgb8,
    seg: Segmentation,
    opts: &MapOptions,
    mut progress: impl FnMut(usize, usize),
) -> Result<(TerrainMaps, f64, f64)> {
    let t_infer = std::time::Instant::now();
    check_map_inputs(image, &seg, opts)?;
    let ood = OodStats::from_meta(&engine.weights().meta)?;
    let labels = engine.weights().meta.labels.clone();
    let mut segments = plan_crops(&seg, opts);
    let todo = crop_list(&segments);
    let mut outs = CropOutputs::default();
    progress(0, todo.len());
    for chunk in todo.chunks(opts.batch.max(1)) {
        let imgs = chunk
            .iter()
            .map(|&(_, sq)| crop(image, sq))
            .collect::<Result<Vec<_>>>()?;
        let out = engine.run_images(&imgs)?;
        outs.push(&out.raw, chunk, ood.as_ref())?;
        progress(outs.friction.len(), todo.len());
    }
    let infer_ms = t_infer.elapsed().as_secs_f64() * 1e3;
    let t_fuse = std::time::Instant::now();
    let spectra = fuse_segments(&mut segments, &outs, ood.as_ref(), engine.friction_bound());
    let maps = TerrainMaps {
        segmentation: seg,
        segments,
        spectra,
        labels,
        ood_threshold: ood.as_ref().map(|s| s.train_p99),
    };
    Ok((maps, infer_ms, t_fuse.elapsed().as_secs_f64() * 1e3))
}

/// The checks [`map_image`] makes before any work: mask and image agree, options ≥ 1.
pub(crate) fn check_map_inputs(image: &Rgb8, seg: &Segmentation, opts: &MapOptions) -> Result<()> {
    if (seg.width(), seg.height()) != (image.width, image.height) {
        return Err(Error::Input(format!(
            "segment mask is {}×{} but the image is {}×{}",
            seg.width(),
            seg.height(),
            image.width,
            image.height
        )));
    }
    if opts.patch_px == 0 || opts.crops == 0 || opts.max_segments == 0 {
        return Err(Error::Input(format!(
            "patch size, crops and max segments must be ≥ 1 (got {}, {}, {})",
            opts.patch_px, opts.crops, opts.max_segments
        )));
    }
    Ok(())
}

/// Every segment with its largest square and the crops it is to be classified with: up to
/// `opts.crops` inside its square, none (and the reason in `skipped`) when the square is
/// smaller than one crop or the segment is over the `max_segments` budget (smallest squares,
/// then areas, go first). Nothing is classified yet.
pub(crate) fn plan_crops(seg: &Segmentation, opts: &MapOptions) -> Vec<SegmentResult> {
    let areas = seg.areas();
    let mut segments: Vec<SegmentResult> = seg
        .largest_squares()
        .into_iter()
        .enumerate()
        .map(|(id, sq)| {
            let crops = sq.map_or(Vec::new(), |s| crop_squares(s, opts.patch_px, opts.crops));
            SegmentResult {
                id,
                mask_value: seg.value(id),
                area: areas[id],
                square: sq,
                skipped: crops.is_empty().then(|| {
                    format!(
                        "largest square {} px is smaller than one {} px crop",
                        sq.map_or(0, |s| s.side),
                        opts.patch_px
                    )
                }),
                crops,
                spectrum_index: None,
                label: None,
                probabilities: None,
                friction: None,
                friction_lo: None,
                ood: None,
                outlier: false,
                spread: None,
            }
        })
        .collect();
    // The budget: the segments with the largest squares (then areas) are classified.
    let mut order: Vec<usize> = (0..segments.len())
        .filter(|&i| !segments[i].crops.is_empty())
        .collect();
    order.sort_by_key(|&i| {
        (
            std::cmp::Reverse(segments[i].square.map_or(0, |s| s.side)),
            std::cmp::Reverse(segments[i].area),
            i,
        )
    });
    for &i in order.iter().skip(opts.max_segments) {
        segments[i].crops.clear();
        segments[i].skipped = Some(format!(
            "over the budget of {} segments a frame",
            opts.max_segments
        ));
    }
    segments
}

/// The crops in the order the network runs them: segment by segment (ascending id), each
/// segment's crops in order, with the segment's id.
pub(crate) fn crop_list(segments: &[SegmentResult]) -> Vec<(usize, Square)> {
    segments
        .iter()
        .flat_map(|s| s.crops.iter().map(move |&c| (s.id, c)))
        .collect()
}

/// The network's outputs per crop, in [`crop_list`] order, as fusion reads them.
#[derive(Clone, Debug, Default)]
pub(crate) struct CropOutputs {
    /// `BANDS` values per crop.
    pub spectrum: Vec<f32>,
    /// Class probabilities per crop (with a terrain head).
    pub probabilities: Vec<Option<Vec<f32>>>,
    /// μ per crop (with a friction head).
    pub friction: Vec<Option<f32>>,
    /// OOD score per crop (with OOD statistics).
    pub ood: Vec<Option<f32>>,
}

impl CropOutputs {
    /// Appends the outputs of one batch of `chunk` crops (a non-finite spectrum is an error
    /// naming the segment; so are non-finite x_f statistics when scoring them).
    pub fn push(
        &mut self,
        out: &crate::backend::Outputs,
        chunk: &[(usize, Square)],
        ood: Option<&OodStats>,
    ) -> Result<()> {
        let b = crate::model::config::BANDS;
        let x = crate::model::config::XF_STATS;
        let k = out
            .terrain_probs
            .as_ref()
            .map_or(0, |p| p.len() / out.batch.max(1));
        for (i, &(id, _)) in chunk.iter().enumerate() {
            let s = &out.spectrum[i * b..(i + 1) * b];
            if s.iter().any(|v| !v.is_finite()) {
                return Err(Error::Other(format!(
                    "segment {id}: the network produced a non-finite spectrum"
                )));
            }
            self.spectrum.extend_from_slice(s);
            self.probabilities.push(
                out.terrain_probs
                    .as_ref()
                    .map(|p| p[i * k..(i + 1) * k].to_vec()),
            );
            self.friction.push(out.friction.as_ref().map(|f| f[i]));
            self.ood.push(match ood {
                Some(st) => Some(st.score(&out.xf_stats[i * x..(i + 1) * x])?),
                None => None,
            });
        }
        Ok(())
    }
}

/// Fuses each classified segment's crop outputs ([`crops::fuse`]) into its result, flags OOD
/// outliers (fused score above the training p99), bounds the fused μ (μ_lo, with `bound`),
/// and returns the fused spectra in `spectrum_index` order.
pub(crate) fn fuse_segments(
    segments: &mut [SegmentResult],
    outs: &CropOutputs,
    ood: Option<&OodStats>,
    bound: Option<&FrictionBound>,
) -> Vec<f32> {
    let b = crate::model::config::BANDS;
    let mut spectra = Vec::new();
    let mut at = 0usize;
    for s in segments.iter_mut() {
        let n = s.crops.len();
        if n == 0 {
            continue;
        }
        let crop_outs: Vec<crops::CropOutput> = (at..at + n)
            .map(|j| crops::CropOutput {
                spectrum: &outs.spectrum[j * b..(j + 1) * b],
                probabilities: outs.probabilities[j].as_deref(),
                friction: outs.friction[j],
                ood: outs.ood[j],
            })
            .collect();
        let f = crops::fuse(&crop_outs);
        at += n;
        s.spectrum_index = Some(spectra.len() / b);
        spectra.extend_from_slice(&f.spectrum);
        s.label = f.label;
        s.probabilities = f.probabilities;
        s.friction = f.friction;
        s.friction_lo = bound.zip(f.friction).map(|(b, mu)| b.lower(mu, f.label));
        s.ood = f.ood;
        s.outlier = match (ood, f.ood) {
            (Some(st), Some(score)) => f64::from(score) > st.train_p99,
            _ => false,
        };
        s.spread = Some(Spread {
            probabilities_std: f.probabilities_std,
            friction_std: f.friction_std,
            ood_std: f.ood_std,
            agreement: f.agreement,
        });
    }
    spectra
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
            Some(s) => self.cost_of(s.label, s.outlier),
        }
    }

    /// What ground of class `label` (None: unclassified) costs, an OOD outlier or not: the
    /// one rule a frame's pixels and a fused map's cells share.
    pub fn cost_of(&self, label: Option<usize>, outlier: bool) -> u8 {
        match (self.outlier, label) {
            (Some(c), _) if outlier => c,
            (_, Some(l)) => self
                .class_costs
                .get(l)
                .copied()
                .unwrap_or(self.unclassified),
            (_, None) => self.unclassified,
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
    fn patch_px_comes_from_the_metadata_or_defaults_to_64() {
        let mut w = crate::weights::seeded(0, 64).unwrap();
        assert_eq!(patch_px(&w).unwrap(), DEFAULT_PATCH_PX);
        w.meta.extra.insert(PATCH_PX_KEY.into(), "96".into());
        assert_eq!(patch_px(&w).unwrap(), 96);
        w.meta.extra.insert(PATCH_PX_KEY.into(), "-3".into());
        assert!(patch_px(&w).unwrap_err().to_string().contains(PATCH_PX_KEY));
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
