//! The files a processed frame leaves in its output folder, and its JSON summary.
//!
//! Machine-readable: `segment_ids.png` (16-bit, segment id per pixel, 65535 none),
//! `label_ids.png` (class index per pixel, 255 none), `spectra.f32` (little-endian f32, one
//! 1550-band row per classified segment), `costmap.yaml` + `costmap.png` (rsnet's lossless
//! `mode: costmap_2d`: the grey byte is the cost), `layers.yaml` + `layer_*.npy`
//! ([`super::layers`]), `points_labelled.ply` (when a cloud was given) and `segments.json`
//! (the summary plus every segment's result).
//! Pictures: `labels.png`, `friction.png`, `ood.png`, `overview.png`, `costmap_view.png`
//! (the cost map in metres with its colour bar) ([`super::render`]).
//! Every file is written atomically.

use super::pipeline::{self, FrameOptions, FrameResult};
use super::render::{self, MapPicture};
use super::{CostRules, TerrainMaps};
use crate::engine::Engine;
use crate::error::{Error, Result};
use crate::planner::MapFormat;
use crate::preprocess::Rgb8;
use serde_json::{json, Value};
use std::path::Path;

/// What the summary says about the run besides the frame's own results.
#[derive(Clone, Debug)]
pub struct RunInfo {
    /// The image file, as the user named it.
    pub image: String,
    /// The backend that ran the network (`"cpu"`, `"gpu"`).
    pub backend: String,
    /// Whether the weights are trained.
    pub trained: bool,
    /// The weights' class names.
    pub labels: Vec<String>,
    /// How the frame was segmented (name and parameters).
    pub segmenter: Value,
    /// Crop side (pixels) and crops per segment.
    pub patch_px: usize,
    /// Crops per segment asked for.
    pub crops: usize,
}

pub use super::check_id_limits;

/// Writes every output of `frame` into `dir` (created) and returns the summary.
pub fn write_outputs(
    dir: &Path,
    image: &Rgb8,
    frame: &FrameResult,
    rules: &CostRules,
    info: &RunInfo,
) -> Result<Value> {
    let maps = &frame.maps;
    check_id_limits(maps.segments.len(), info.labels.len())?;
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let (w, h) = (image.width, image.height);
    let seg_ids = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(
        w as u32,
        h as u32,
        maps.segment_ids()?,
    )
    .expect("one id per pixel");
    crate::io::write_png_atomic(&dir.join("segment_ids.png"), &seg_ids.into())?;
    let label_ids = maps.label_ids()?;
    let label_ids =
        image::GrayImage::from_raw(w as u32, h as u32, label_ids).expect("one label per pixel");
    crate::io::write_png_atomic(&dir.join("label_ids.png"), &label_ids.into())?;
    let spectra: Vec<u8> = maps.spectra.iter().flat_map(|v| v.to_le_bytes()).collect();
    crate::io::write_atomic(&dir.join("spectra.f32"), &spectra)?;
    let cost = &frame.layers.cost;
    cost.save(dir.join("costmap.yaml"))?;
    frame.layers.save(dir, &info.labels)?;
    let ply = dir.join("points_labelled.ply");
    match &frame.cloud {
        Some(c) => super::points::write_labelled_ply(&ply, &c.points, &info.labels)?,
        None => remove_stale(&ply)?,
    }
    render::map_png(&dir.join("labels.png"), maps, MapPicture::Labels)?;
    render::map_png(&dir.join("friction.png"), maps, MapPicture::Friction)?;
    match maps.ood_threshold {
        Some(t) => render::map_png(&dir.join("ood.png"), maps, MapPicture::Ood(t))?,
        None => remove_stale(&dir.join("ood.png"))?,
    }
    render::overview_png(&dir.join("overview.png"), image, maps, maps.ood_threshold)?;
    render::costmap_png(&dir.join("costmap_view.png"), cost)?;

    let mut per_class = vec![0usize; info.labels.len()];
    for y in 0..h {
        for x in 0..w {
            if let Some(l) = maps.at(x, y).and_then(|s| s.label) {
                per_class[l] += 1;
            }
        }
    }
    let too_small = maps
        .segments
        .iter()
        .filter(|s| {
            s.crops.is_empty()
                && s.skipped
                    .as_deref()
                    .is_some_and(|r| r.contains("smaller than"))
        })
        .count();
    let crops_run: usize = maps.segments.iter().map(|s| s.crops.len()).sum();
    let cloud = frame.cloud.as_ref().map(|c| {
        let count = |k| c.points.iter().filter(|p| p.kind == k).count();
        json!({
            "points": c.points.len(),
            "ground": count(super::points::PointKind::Ground),
            "obstacle": count(super::points::PointKind::Obstacle),
            "overhead": count(super::points::PointKind::Overhead),
            "behind_camera": c.behind_camera,
            "outside_image": c.outside_image,
            "outside_grid": c.outside_grid,
            "ground_plane": {"normal": c.plane.normal, "d": c.plane.d},
            "ply": ply.display().to_string(),
        })
    });
    let summary = json!({
        "image": info.image,
        "width": w, "height": h,
        "backend": info.backend,
        "trained": info.trained,
        "labels": info.labels,
        "class_costs": rules.class_costs,
        "segmenter": info.segmenter,
        "patch_px": info.patch_px,
        "crops_per_segment": info.crops,
        "segments": maps.segments.len(),
        "classified": maps.classified(),
        "too_small": too_small,
        "crops": crops_run,
        "ood_outliers": maps.outliers(),
        "ood_threshold": maps.ood_threshold,
        "ood_fraction": frame.ood_fraction,
        "warnings": frame.warnings,
        "pixels_per_class": info.labels.iter().cloned().zip(per_class)
            .map(|(k, v)| (k, json!(v))).collect::<serde_json::Map<_, _>>(),
        "costmap": {"yaml": dir.join("costmap.yaml").display().to_string(),
                    "width": cost.width(), "height": cost.height(),
                    "resolution": (cost.resolution() as f64 * 1e6).round() / 1e6,
                    "origin": cost.origin()},
        "layers": dir.join("layers.yaml").display().to_string(),
        "cloud": cloud,
        "ms": frame.ms,
        "out": dir.display().to_string(),
    });
    let mut doc = summary.clone();
    doc["segment_results"] = json!(maps.segments);
    crate::io::write_atomic(
        &dir.join("segments.json"),
        serde_json::to_string_pretty(&doc)
            .expect("serialisable")
            .as_bytes(),
    )?;
    Ok(summary)
}

/// Leaves no file from an earlier run behind where this run has none.
fn remove_stale(p: &Path) -> Result<()> {
    match std::fs::remove_file(p) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(Error::io(p, e)),
        _ => Ok(()),
    }
}

/// Writes every output of a processed frame into `dir` (see [`outputs`]) with the cost map in
/// `format`, and returns the summary. What `rsnet map IMAGE` and each bag frame write.
pub fn write_frame_outputs(
    dir: &Path,
    image: &Rgb8,
    frame: &FrameResult,
    rules: &CostRules,
    info: &RunInfo,
    format: MapFormat,
) -> Result<serde_json::Value> {
    let summary = write_outputs(dir, image, frame, rules, info)?;
    if format != MapFormat::Costmap2dPng {
        // The outputs hold the lossless map; rewrite it in `format` and drop its image, so
        // the folder holds one map, the one costmap.yaml names.
        frame
            .layers
            .cost
            .save_as(dir.join("costmap.yaml"), format)?;
        let png = dir.join("costmap.png");
        match std::fs::remove_file(&png) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(crate::Error::io(&png, e))
            }
            _ => {}
        }
    }
    Ok(summary)
}

/// The frame with each classified segment's class colour blended in half and half (rgb8,
/// the frame's size); unclassified pixels keep the frame's colour.
pub fn label_overlay(image: &Rgb8, maps: &TerrainMaps) -> Vec<u8> {
    let colours = render::labels_rgb(maps);
    let mut overlay = image.data.clone();
    for y in 0..image.height {
        for x in 0..image.width {
            if maps.at(x, y).is_some_and(|s| s.label.is_some()) {
                let i = (y * image.width + x) * 3;
                for c in i..i + 3 {
                    overlay[c] = ((image.data[c] as u16 + colours[c] as u16) / 2) as u8;
                }
            }
        }
    }
    overlay
}

/// File of the label overlay in a bag frame's folder.
pub const OVERLAY_FILE: &str = "labels_overlay.png";

/// The results for one frame.
pub struct FrameMap {
    /// Segments, maps, ground layers.
    pub frame: FrameResult,
    /// [`label_overlay`] of the frame (also in the folder as [`OVERLAY_FILE`]).
    pub overlay: Vec<u8>,
    /// The summary [`write_frame_outputs`] returned.
    pub summary: serde_json::Value,
}

/// Maps one frame into `dir`: [`pipeline::process_frame`], [`write_frame_outputs`] and the
/// label overlay.
pub fn map_frame(
    engine: &mut Engine,
    image: &Rgb8,
    opts: &FrameOptions,
    info: &RunInfo,
    dir: &Path,
    format: MapFormat,
) -> Result<FrameMap> {
    let frame = pipeline::process_frame(engine, image, opts, |_, _| {})?;
    let mut summary = write_frame_outputs(dir, image, &frame, &opts.rules, info, format)?;
    let overlay = label_overlay(image, &frame.maps);
    let file = dir.join(OVERLAY_FILE);
    crate::io::write_atomic(
        &file,
        &crate::plot::png_bytes(image.width as u32, image.height as u32, &overlay)?,
    )?;
    summary["labels_overlay"] = serde_json::json!(file.display().to_string());
    Ok(FrameMap {
        frame,
        overlay,
        summary,
    })
}
