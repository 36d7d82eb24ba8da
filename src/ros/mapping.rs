//! The per-frame work of `rsnet map --bag`: a frame → grid segments → [`perception::map_image`]
//! → the ground cost map, a label overlay and a JSON summary; and one result folder per frame.

use crate::engine::Engine;
use crate::perception::ground::{ground_grid, Projection};
use crate::perception::segments::Segmentation;
use crate::perception::{self, render, CostRules, MapOptions, TerrainMaps};
use crate::planner::{CostMap, MapFormat};
use crate::preprocess::Rgb8;
use crate::Result;
use serde_json::json;
use std::path::Path;

/// What every frame is mapped with.
#[derive(Clone, Debug)]
pub struct FrameMapConfig {
    /// Side of the grid segments (pixels).
    pub cell: usize,
    /// Square size limit and batch.
    pub options: MapOptions,
    /// Class, unclassified and outlier costs.
    pub rules: CostRules,
    /// Pixels → ground.
    pub projection: Projection,
    /// Format of each folder's cost map.
    pub map_format: MapFormat,
}

/// The results for one frame.
pub struct FrameMap {
    /// Per-segment results.
    pub maps: TerrainMaps,
    /// The ground cost map.
    pub cost: CostMap,
    /// The frame with each classified segment's class colour blended in (rgb8).
    pub overlay: Vec<u8>,
    /// Counts and the cost-map placement.
    pub summary: serde_json::Value,
}

/// Replaces a camera projection's intrinsics by `camera_info`'s (mount height and pitch
/// stay); a top-down projection is returned as it is.
pub fn with_intrinsics(p: Projection, k: &super::image_msg::CameraIntrinsics) -> Projection {
    match p {
        Projection::Camera { mut camera, grid } => {
            camera.intrinsics.fx = k.fx;
            camera.intrinsics.fy = k.fy;
            camera.intrinsics.cx = k.cx;
            camera.intrinsics.cy = k.cy;
            Projection::Camera { camera, grid }
        }
        other => other,
    }
}

/// Maps one frame.
pub fn map_frame(engine: &mut Engine, image: &Rgb8, cfg: &FrameMapConfig) -> Result<FrameMap> {
    let seg = Segmentation::grid(image.width, image.height, cfg.cell)?;
    let maps = perception::map_image(engine, image, seg, &cfg.options, |_, _| {})?;
    let (w, h) = (image.width, image.height);
    let cost = ground_grid(&cfg.projection, w, h, |x, y| cfg.rules.cost(&maps, x, y))?;
    let colours = render::labels_rgb(&maps);
    let mut overlay = image.data.clone();
    for y in 0..h {
        for x in 0..w {
            if maps.at(x, y).is_some() {
                let i = (y * w + x) * 3;
                for c in 0..3 {
                    overlay[i + c] = ((image.data[i + c] as u16 + colours[i + c] as u16) / 2) as u8;
                }
            }
        }
    }
    let labels = maps.labels.clone().unwrap_or_default();
    let mut per_class = vec![0usize; labels.len()];
    for y in 0..h {
        for x in 0..w {
            if let Some(l) = maps.at(x, y).and_then(|s| s.label) {
                if l < per_class.len() {
                    per_class[l] += 1;
                }
            }
        }
    }
    let summary = json!({
        "width": w, "height": h,
        "segments": maps.segments.len(),
        "classified": maps.segments.iter().filter(|s| s.square.is_some()).count(),
        "ood_outliers": maps.segments.iter().filter(|s| s.outlier).count(),
        "pixels_per_class": labels.iter().cloned().zip(per_class)
            .map(|(k, v)| (k, json!(v))).collect::<serde_json::Map<_, _>>(),
        "costmap": {"width": cost.width(), "height": cost.height(),
                    "resolution": cost.resolution(), "origin": cost.origin()},
    });
    Ok(FrameMap {
        maps,
        cost,
        overlay,
        summary,
    })
}

/// Writes `dir/` (created): `costmap.yaml` + image, `labels.png` (the overlay),
/// `label_ids.png` (class id per pixel, 255 none) and `segments.json` (the summary plus every
/// segment's result).
pub fn write_frame_dir(
    dir: &Path,
    image: &Rgb8,
    fm: &FrameMap,
    summary: &serde_json::Value,
    fmt: MapFormat,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| crate::Error::io(dir, e))?;
    let (w, h) = (image.width, image.height);
    fm.cost.save_as(dir.join("costmap.yaml"), fmt)?;
    crate::io::write_atomic(
        &dir.join("labels.png"),
        &crate::plot::png_bytes(w as u32, h as u32, &fm.overlay)?,
    )?;
    let mut ids = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            ids.push(
                fm.maps
                    .at(x, y)
                    .and_then(|s| s.label)
                    .map_or(255u8, |l| l as u8),
            );
        }
    }
    let ids = image::GrayImage::from_raw(w as u32, h as u32, ids).expect("one id per pixel");
    crate::io::write_png_atomic(&dir.join("label_ids.png"), &ids.into())?;
    let mut doc = summary.clone();
    doc["segment_results"] = json!(fm.maps.segments);
    crate::io::write_atomic(
        &dir.join("segments.json"),
        serde_json::to_string_pretty(&doc)
            .expect("serialisable")
            .as_bytes(),
    )
}
