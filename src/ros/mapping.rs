//! The per-frame work of `rsnet map --bag`: each frame goes through the same path as
//! `rsnet map IMAGE` ([`pipeline::process_frame`], then the output folder), and gets a label
//! overlay for the `/rsnet/labels` topic. Also the pieces a bag run needs besides: intrinsics
//! from `camera_info`, and folder names from header stamps.

use super::image_msg::{CameraIntrinsics, Stamp};
use crate::error::Result;
use crate::perception::camera::{Camera, Intrinsics};
#[cfg(feature = "cli")]
use crate::{
    engine::Engine,
    perception::{
        outputs::{self, RunInfo},
        pipeline::{self, FrameOptions, FrameResult},
        render, CostRules, TerrainMaps,
    },
    planner::MapFormat,
    preprocess::Rgb8,
};
use std::collections::HashSet;
#[cfg(feature = "cli")]
use std::path::Path;

/// `camera` with its intrinsics replaced by `camera_info`'s fx, fy, cx, cy and image size
/// (a size of 0 in the message, which some drivers leave unset, keeps `frame_size`); the pose
/// and distortion stay (`camera_info` has no extrinsics, and rsnet reads only its `k`).
pub fn with_intrinsics(
    camera: &Camera,
    k: &CameraIntrinsics,
    frame_size: (usize, usize),
) -> Result<Camera> {
    let (width, height) = if k.width == 0 || k.height == 0 {
        frame_size
    } else {
        (k.width as usize, k.height as usize)
    };
    // Through `Camera::new`: it checks the values and recomputes what depends on them.
    Camera::new(
        Intrinsics {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            width,
            height,
        },
        camera.distortion,
        camera.translation,
        camera.rotation,
    )
}

/// The result folder name of a frame: its header stamp `<sec>.<nanosec>`, with `_<index>`
/// appended when an earlier frame of the run had the same stamp (`used` remembers them).
pub fn frame_dir_name(stamp: Stamp, index: u64, used: &mut HashSet<String>) -> String {
    let mut name = format!("{}.{:09}", stamp.sec, stamp.nanosec);
    if !used.insert(name.clone()) {
        name = format!("{name}_{index}");
        used.insert(name.clone());
    }
    name
}

/// Writes every output of a processed frame into `dir` (see [`outputs`]) with the cost map in
/// `format`, and returns the summary. What `rsnet map IMAGE` and each bag frame write.
#[cfg(feature = "cli")]
pub fn write_frame_outputs(
    dir: &Path,
    image: &Rgb8,
    frame: &FrameResult,
    rules: &CostRules,
    info: &RunInfo,
    format: MapFormat,
) -> Result<serde_json::Value> {
    let summary = outputs::write_outputs(dir, image, frame, rules, info)?;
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
#[cfg(feature = "cli")]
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
#[cfg(feature = "cli")]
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
#[cfg(feature = "cli")]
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
