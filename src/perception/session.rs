//! A mapping run as the library owns it: a [`MapRequest`] (every option of `rsnet map`, with
//! its default and its bounds, serde-able), checked and read into a [`MapPlan`] (camera file,
//! masks, point cloud) before any weights load, then a [`MapSession`] that derives the class
//! costs and crop options from the weights and maps frames with an injected [`Engine`].
//!
//! `rsnet map`, `rsnet navigate`, `map --bag`, the ROS 2 node and Python's `map_image` all
//! parse into a [`MapRequest`] and call these; none of them holds its own copy of the rules.

use super::camera::{Camera, FrameIntrinsics};
use super::felzenszwalb::FelzenszwalbParams;
use super::ground::{GroundRect, Projection};
use super::pipeline::{self, FrameOptions, FrameResult, Segments};
use super::points::GroundParams;
use super::segmenter::{Method, SegmenterOptions};
use super::segments::Segmentation;
use super::slic::SlicParams;
use super::{CostRules, MapOptions};
use crate::engine::Engine;
use crate::error::{Error, Result};
use crate::preprocess::Rgb8;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::path::PathBuf;

/// Most crops per segment.
pub const MAX_CROPS: u32 = 64;
/// Most patches per network batch.
pub const MAX_BATCH: u32 = 4096;
/// Largest crop side (pixels).
pub const MAX_PATCH_PX: u32 = 4096;
/// Most segments a frame (segment ids are 16-bit, 65535 meaning none).
pub const MAX_SEGMENTS: u32 = 65534;

/// How a frame is segmented.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SegmenterChoice {
    /// SLIC superpixels, then neighbours of similar colour merged.
    Slic,
    /// Felzenszwalb–Huttenlocher graph segmentation, then the same merging.
    Felzenszwalb,
    /// A regular grid of `cell` pixels.
    Grid,
    /// Given masks (`segments`).
    Mask,
}

/// What OOD outlier segments cost.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OutlierCost {
    /// 255: the planner charges its unknown-cell cost.
    #[default]
    Unknown,
    /// The predicted class's cost.
    Class,
}

/// The camera: a calibrated camera file, or a forward pinhole pitched down whose image size
/// is each frame's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraSpec {
    /// A YAML file (ROS camera_info plus a `pose:`).
    File(PathBuf),
    /// `fx, fy, cx, cy, height_m, pitch_deg`.
    Pinhole([f64; 6]),
}

/// Segment masks: a file (a folder of binary PNGs or one index image), or given in memory.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MaskSource {
    /// A folder of binary PNGs or one index image.
    File(PathBuf),
    /// Masks already read (from an array); not serialised.
    #[serde(skip)]
    Given(Segmentation),
}

/// A point cloud (robot frame): a .pcd/.ply file, or points given in memory.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PointSource {
    /// A .pcd or .ply file.
    File(PathBuf),
    /// Points already read (finite ones only); not serialised.
    #[serde(skip)]
    Given(Vec<[f32; 3]>),
}

/// Every option of a mapping run, with `rsnet map`'s defaults ([`Default`]).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapRequest {
    /// How to segment; `None`: `mask` when `segments` is given, else `slic`.
    pub segmenter: Option<SegmenterChoice>,
    /// Segment masks.
    pub segments: Option<MaskSource>,
    /// Index-image value that belongs to no segment.
    pub background: Option<u32>,
    /// Grid segmenter: cell side (pixels).
    pub cell: u32,
    /// SLIC: superpixels on the working image before merging.
    pub slic_segments: usize,
    /// SLIC: compactness.
    pub compactness: f32,
    /// SLIC: k-means iterations.
    pub slic_iters: usize,
    /// Felzenszwalb: scale k.
    pub fh_scale: f32,
    /// Felzenszwalb: Gaussian sigma (working pixels).
    pub fh_sigma: f32,
    /// Felzenszwalb: smallest component (working pixels).
    pub fh_min_size: usize,
    /// Adjacent segments closer than this ΔE merge (0: no colour merging).
    pub merge_delta_e: f32,
    /// Most segments a frame (the network's budget), 1..=[`MAX_SEGMENTS`].
    pub max_segments: u32,
    /// Long side of the segmenter's working image (0: full size).
    pub work_side: usize,
    /// Crops per segment, 1..=[`MAX_CROPS`].
    pub crops: u32,
    /// Crop side (pixels), 1..=[`MAX_PATCH_PX`]; `None`: the weights' `patch_px`.
    pub patch_px: Option<u32>,
    /// Patches per network batch, 1..=[`MAX_BATCH`].
    pub batch: u32,
    /// Traversal cost overrides per class name.
    pub costs: Vec<(String, u8)>,
    /// What OOD outliers cost.
    pub outliers: OutlierCost,
    /// Top-down projection without a camera: metres per image pixel.
    pub resolution: f32,
    /// The camera; `None`: top-down.
    pub camera: Option<CameraSpec>,
    /// The ground grid a camera projects onto.
    pub ground: GroundRect,
    /// A point cloud painted onto the grid (needs a camera).
    pub points: Option<PointSource>,
    /// Points closer than this to the fitted ground plane are ground (m).
    pub ground_distance: f32,
    /// Points higher than this above the ground plane are ignored (m).
    pub max_height: f32,
}

impl Default for MapRequest {
    fn default() -> Self {
        let seg = SegmenterOptions::default();
        let slic = SlicParams::default();
        let fh = FelzenszwalbParams::default();
        let map = MapOptions::default();
        let ground = GroundParams::default();
        MapRequest {
            segmenter: None,
            segments: None,
            background: None,
            cell: 64,
            slic_segments: slic.n_segments,
            compactness: slic.compactness,
            slic_iters: slic.iterations,
            fh_scale: fh.scale,
            fh_sigma: fh.sigma,
            fh_min_size: fh.min_size,
            merge_delta_e: seg.merge_delta_e,
            max_segments: map.max_segments as u32,
            work_side: seg.work_side,
            crops: map.crops as u32,
            patch_px: None,
            batch: map.batch as u32,
            costs: Vec::new(),
            outliers: OutlierCost::Unknown,
            resolution: 0.05,
            camera: None,
            ground: DEFAULT_GROUND,
            points: None,
            ground_distance: ground.distance,
            max_height: ground.max_height,
        }
    }
}

/// The ground grid a camera projects onto by default: 8 m ahead, 4 m to each side, 5 cm cells.
pub const DEFAULT_GROUND: GroundRect = GroundRect {
    x_min: 0.0,
    x_max: 8.0,
    y_min: -4.0,
    y_max: 4.0,
    resolution: 0.05,
};

/// `numbers` as a ground rectangle: `range, half_width, res` ahead of the robot, or
/// `x_min, x_max, y_min, y_max, res` (metres).
pub fn ground_rect(numbers: &[f32]) -> Result<GroundRect> {
    match *numbers {
        [range, half_width, res] => Ok(GroundRect::ahead(range, half_width, res)),
        [x_min, x_max, y_min, y_max, resolution] => Ok(GroundRect {
            x_min,
            x_max,
            y_min,
            y_max,
            resolution,
        }),
        _ => Err(Error::Input(format!(
            "ground must be (range, half_width, res) or (x_min, x_max, y_min, y_max, res), got {} numbers",
            numbers.len()
        ))),
    }
}

/// How a front end names a request's fields in its messages: the CLI as its flags
/// (`--max-segments`), Python as its keyword arguments (`max_segments`).
pub type FieldNames<'a> = &'a dyn Fn(&str) -> String;

/// Fields named as they are in the request (and in Python's keyword arguments).
pub fn field_names(field: &str) -> String {
    field.to_string()
}

/// Fields named as the CLI's flags: `--` and dashes for underscores.
pub fn flag_names(field: &str) -> String {
    format!("--{}", field.replace('_', "-"))
}

fn in_range(name: FieldNames, field: &str, v: u32, max: u32) -> Result<()> {
    if v == 0 || v > max {
        return Err(Error::Input(format!(
            "{} must be at least 1 and at most {max} (got {v})",
            name(field)
        )));
    }
    Ok(())
}

impl MapRequest {
    /// The segmenter this request uses, its defaulting rule applied, or why the choice
    /// contradicts the masks.
    pub fn segmenter_choice(&self) -> Result<SegmenterChoice> {
        self.segmenter_choice_with(&field_names)
    }

    fn segmenter_choice_with(&self, name: FieldNames) -> Result<SegmenterChoice> {
        match (self.segmenter, self.segments.is_some()) {
            (None | Some(SegmenterChoice::Mask), true) => Ok(SegmenterChoice::Mask),
            (Some(SegmenterChoice::Mask), false) => Err(Error::Input(format!(
                "{} mask needs {} (the masks)",
                name("segmenter"),
                name("segments")
            ))),
            (Some(m), true) => Err(Error::Input(format!(
                "{} gives masks, but {} is {}; drop one of them",
                name("segments"),
                name("segmenter"),
                format!("{m:?}").to_lowercase()
            ))),
            (None, false) => Ok(SegmenterChoice::Slic),
            (Some(m), false) => Ok(m),
        }
    }

    /// Checks every bound and combination without reading a file; messages name the
    /// fields as the request does.
    pub fn validate(&self) -> Result<()> {
        self.validate_with(&field_names)
    }

    /// [`validate`](Self::validate), messages naming the fields with `name`.
    pub fn validate_with(&self, name: FieldNames) -> Result<()> {
        in_range(name, "cell", self.cell, u32::MAX)?;
        in_range(name, "max_segments", self.max_segments, MAX_SEGMENTS)?;
        in_range(name, "crops", self.crops, MAX_CROPS)?;
        in_range(name, "batch", self.batch, MAX_BATCH)?;
        if let Some(p) = self.patch_px {
            in_range(name, "patch_px", p, MAX_PATCH_PX)?;
        }
        if self.camera.is_none() && !(self.resolution.is_finite() && self.resolution > 0.0) {
            return Err(Error::Input(format!(
                "{} must be finite and > 0 (got {})",
                name("resolution"),
                self.resolution
            )));
        }
        if self.points.is_some() && self.camera.is_none() {
            return Err(Error::Input(format!(
                "{} need a camera ({}: its pose places them in the image)",
                name("points"),
                name("camera")
            )));
        }
        if let Some(CameraSpec::Pinhole(v)) = &self.camera {
            // checked here, before any frame: the image size does not matter to it
            pinhole(v, (1, 1)).map_err(|e| Error::Input(format!("{}: {e}", name("camera"))))?;
        }
        self.segmenter_choice_with(name)?;
        Ok(())
    }

    /// [`validate`](Self::validate)s, then reads the camera file, the masks and the point
    /// cloud: everything a run checks before its weights load.
    pub fn prepare(&self) -> Result<MapPlan> {
        self.prepare_with(&field_names)
    }

    /// [`prepare`](Self::prepare), messages naming the fields with `name`.
    pub fn prepare_with(&self, name: FieldNames) -> Result<MapPlan> {
        self.validate_with(name)?;
        let camera = match &self.camera {
            None => None,
            Some(CameraSpec::File(p)) => Some((
                p.display().to_string(),
                CameraArg::File(Box::new(Camera::load(p)?)),
            )),
            Some(CameraSpec::Pinhole(v)) => Some((
                v.iter()
                    .map(|x| x.to_string())
                    .collect::<Vec<_>>()
                    .join(","),
                CameraArg::Pinhole(*v),
            )),
        };
        let method = self.segmenter_choice()?;
        let (segments, segmenter, mask) = match method {
            SegmenterChoice::Mask => {
                let (s, name) = match self.segments.as_ref().expect("checked") {
                    MaskSource::File(m) => (
                        Segmentation::load_masks(m, self.background)?,
                        Some(m.clone()),
                    ),
                    MaskSource::Given(s) => (s.clone(), None),
                };
                if s.count() == 0 {
                    return Err(Error::Input(match &name {
                        Some(m) => {
                            format!("segment mask {}: no segments (all background)", m.display())
                        }
                        None => "segments: no segments (every pixel is background)".into(),
                    }));
                }
                let shown = name
                    .as_ref()
                    .map_or("(array)".to_string(), |m| m.display().to_string());
                (
                    Segments::Given(s),
                    json!({"name": "mask", "masks": shown}),
                    Some(name),
                )
            }
            SegmenterChoice::Grid => (
                Segments::Grid(self.cell as usize),
                json!({"name": "grid", "cell": self.cell}),
                None,
            ),
            SegmenterChoice::Slic | SegmenterChoice::Felzenszwalb => {
                let m = if method == SegmenterChoice::Slic {
                    Method::Slic(SlicParams {
                        n_segments: self.slic_segments,
                        compactness: self.compactness,
                        iterations: self.slic_iters,
                        ..SlicParams::default()
                    })
                } else {
                    Method::Felzenszwalb(FelzenszwalbParams {
                        scale: self.fh_scale,
                        sigma: self.fh_sigma,
                        min_size: self.fh_min_size,
                    })
                };
                let mut desc = match &m {
                    Method::Slic(p) => {
                        json!({"name": "slic", "n_segments": p.n_segments, "compactness": p.compactness, "iterations": p.iterations})
                    }
                    Method::Felzenszwalb(p) => {
                        json!({"name": "felzenszwalb", "scale": p.scale, "sigma": p.sigma, "min_size": p.min_size})
                    }
                };
                desc["merge_delta_e"] = json!(self.merge_delta_e);
                desc["max_segments"] = json!(self.max_segments);
                desc["work_side"] = json!(self.work_side);
                let o = SegmenterOptions {
                    method: m,
                    merge_delta_e: self.merge_delta_e,
                    max_segments: self.max_segments as usize,
                    work_side: self.work_side,
                };
                (Segments::Builtin(o), desc, None)
            }
        };
        let points = match &self.points {
            None => None,
            Some(src) => {
                let (pts, name) = match src {
                    PointSource::File(p) => (
                        super::points::load(p)?,
                        format!("point cloud {}", p.display()),
                    ),
                    PointSource::Given(v) => (v.clone(), "points".to_string()),
                };
                if pts.is_empty() {
                    return Err(Error::Input(format!("{name}: no finite points")));
                }
                Some(pts)
            }
        };
        Ok(MapPlan {
            request: self.clone(),
            segments,
            mask,
            segmenter,
            camera,
            points,
            ground: GroundParams {
                distance: self.ground_distance,
                max_height: self.max_height,
                ..GroundParams::default()
            },
        })
    }
}

/// The camera as the request gives it, read.
#[derive(Clone, Debug)]
enum CameraArg {
    File(Box<Camera>),
    Pinhole([f64; 6]),
}

fn pinhole(v: &[f64; 6], size: (usize, usize)) -> Result<Camera> {
    // its errors name the camera
    Camera::pinhole(v[0], v[1], v[2], v[3], size, v[4], v[5].to_radians())
}

/// A [`MapRequest`] checked, its files read: what a run fixes before its weights load.
#[derive(Clone, Debug)]
pub struct MapPlan {
    request: MapRequest,
    segments: Segments,
    /// With masks: their file (`None` for masks given in memory).
    mask: Option<Option<PathBuf>>,
    segmenter: Value,
    /// The camera as named in messages, and what it holds.
    camera: Option<(String, CameraArg)>,
    points: Option<Vec<[f32; 3]>>,
    ground: GroundParams,
}

impl MapPlan {
    /// The request this plan was prepared from.
    pub fn request(&self) -> &MapRequest {
        &self.request
    }

    /// Whether the request has a camera.
    pub fn has_camera(&self) -> bool {
        self.camera.is_some()
    }

    /// The projection for `image` (named `name` in errors), with the camera's intrinsics
    /// replaced by `intrinsics` when given; checks the masks and the camera fit the image.
    pub fn projection(
        &self,
        image: &Rgb8,
        name: &str,
        intrinsics: Option<&FrameIntrinsics>,
    ) -> Result<Projection> {
        self.projection_for((image.width, image.height), name, intrinsics)
    }

    /// [`projection`](Self::projection) for frames of `size` (width, height) pixels, before
    /// the first frame is at hand (a robot loop is built for its camera's frame size).
    pub fn projection_for(
        &self,
        size: (usize, usize),
        name: &str,
        intrinsics: Option<&FrameIntrinsics>,
    ) -> Result<Projection> {
        if let (Segments::Given(s), Some(m)) = (&self.segments, &self.mask) {
            if (s.width(), s.height()) != size {
                let which = match m {
                    Some(p) => format!("segment mask {}", p.display()),
                    None => "the segment mask".to_string(),
                };
                return Err(Error::Input(format!(
                    "{which} is {}×{} but the image {name} is {}×{}",
                    s.width(),
                    s.height(),
                    size.0,
                    size.1
                )));
            }
        }
        let Some((arg, cam)) = &self.camera else {
            return Ok(Projection::TopDown {
                resolution: self.request.resolution,
            });
        };
        let mut camera = match cam {
            CameraArg::File(c) => (**c).clone(),
            CameraArg::Pinhole(v) => pinhole(v, size)?,
        };
        let mut source = format!("camera {arg}");
        if let Some(k) = intrinsics {
            camera = camera
                .with_intrinsics(k, size)
                .map_err(|e| Error::Input(format!("camera_info: {e}")))?;
            source = "the camera_info".into();
        }
        let i = &camera.intrinsics;
        if (i.width, i.height) != size {
            return Err(Error::Input(format!(
                "{source} is calibrated for {}×{} images but {name} is {}×{}",
                i.width, i.height, size.0, size.1
            )));
        }
        Ok(Projection::Camera {
            camera: Box::new(camera),
            grid: self.request.ground,
        })
    }
}

/// What a run's weights decide (class costs, labels, crop options) for a [`MapPlan`]: maps
/// frames with the engine it is given.
#[derive(Clone, Debug)]
pub struct MapSession {
    plan: MapPlan,
    rules: CostRules,
    labels: Vec<String>,
    map: MapOptions,
    trained: bool,
}

impl MapSession {
    /// Derives the costs and crop options of `plan` from `weights`.
    pub fn new(plan: MapPlan, weights: &crate::weights::Weights) -> Result<MapSession> {
        let labels = weights.meta.labels.clone().ok_or_else(|| {
            Error::Input(format!(
                "weights {} have no terrain head (labels): a terrain map needs one",
                weights.origin
            ))
        })?;
        super::check_id_limits(0, labels.len())?;
        let r = &plan.request;
        let mut rules = CostRules::for_labels(&labels, &r.costs)?;
        if r.outliers == OutlierCost::Class {
            rules.outlier = None;
        }
        let patch_px = match r.patch_px {
            Some(p) => p as usize,
            None => super::patch_px(weights)?,
        };
        let map = MapOptions {
            patch_px,
            crops: r.crops as usize,
            max_segments: r.max_segments as usize,
            batch: r.batch as usize,
        };
        Ok(MapSession {
            rules,
            labels,
            map,
            trained: weights.meta.trained,
            plan,
        })
    }

    /// The plan it maps with.
    pub fn plan(&self) -> &MapPlan {
        &self.plan
    }

    /// The class costs.
    pub fn rules(&self) -> &CostRules {
        &self.rules
    }

    /// The weights' class names.
    pub fn labels(&self) -> &[String] {
        &self.labels
    }

    /// Crop side, crops, segment budget and batch.
    pub fn map_options(&self) -> &MapOptions {
        &self.map
    }

    /// Whether the weights are trained.
    pub fn trained(&self) -> bool {
        self.trained
    }

    /// How the frames are segmented (name and parameters), as the summary records it.
    pub fn segmenter(&self) -> &Value {
        &self.plan.segmenter
    }

    /// The options of one frame seen through `projection`.
    pub fn frame_options(&self, projection: Projection) -> FrameOptions {
        FrameOptions {
            segments: self.plan.segments.clone(),
            map: self.map.clone(),
            rules: self.rules.clone(),
            projection,
            points: self.plan.points.clone(),
            ground: self.plan.ground,
        }
    }

    /// `image` (named `name` in errors) through the pipeline on `engine`, with `camera_info`'s
    /// intrinsics when given; `progress(done, total)` after each batch of crops.
    pub fn process(
        &self,
        engine: &mut Engine,
        image: &Rgb8,
        name: &str,
        camera_info: Option<&FrameIntrinsics>,
        progress: impl FnMut(usize, usize),
    ) -> Result<(FrameResult, FrameOptions)> {
        let projection = self.plan.projection(image, name, camera_info)?;
        let opts = self.frame_options(projection);
        let frame = pipeline::process_frame(engine, image, &opts, progress)?;
        Ok((frame, opts))
    }

    /// What the summary says about the run on `backend`, for the frame `image`.
    #[cfg(feature = "cli")]
    pub fn run_info(&self, image: &str, backend: &str) -> super::outputs::RunInfo {
        super::outputs::RunInfo {
            image: image.to_string(),
            backend: backend.to_string(),
            trained: self.trained,
            labels: self.labels.clone(),
            segmenter: self.plan.segmenter.clone(),
            patch_px: self.map.patch_px,
            crops: self.map.crops,
        }
    }

    /// How many segments of `frame` stay unknown, and the sentence saying so (`None` when
    /// every segment was classified).
    pub fn unknown_segments_note(&self, frame: &FrameResult) -> Option<String> {
        let unknown = frame
            .maps
            .segments
            .iter()
            .filter(|s| !s.classified())
            .count();
        (unknown > 0).then(|| {
            format!(
                "{unknown} of {} segments stay unknown (too small for one {} px crop, or over --max-segments); segments.json says which and why",
                frame.maps.segments.len(),
                self.map.patch_px
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_equal_the_library_defaults() {
        let r = MapRequest::default();
        r.validate().unwrap();
        assert_eq!(r.segmenter_choice().unwrap(), SegmenterChoice::Slic);
        assert_eq!(r.max_segments as usize, MapOptions::default().max_segments);
        assert_eq!(r.crops as usize, super::super::crops::DEFAULT_CROPS);
    }

    #[test]
    fn bounds_are_the_request_s() {
        for (r, what) in [
            (
                MapRequest {
                    crops: 0,
                    ..Default::default()
                },
                "crops must be at least 1",
            ),
            (
                MapRequest {
                    crops: MAX_CROPS + 1,
                    ..Default::default()
                },
                "at most 64",
            ),
            (
                MapRequest {
                    batch: MAX_BATCH + 1,
                    ..Default::default()
                },
                "batch",
            ),
            (
                MapRequest {
                    max_segments: 65535,
                    ..Default::default()
                },
                "max_segments",
            ),
            (
                MapRequest {
                    resolution: -1.0,
                    ..Default::default()
                },
                "resolution must be",
            ),
            (
                MapRequest {
                    segmenter: Some(SegmenterChoice::Mask),
                    ..Default::default()
                },
                "needs segments",
            ),
            (
                MapRequest {
                    points: Some(PointSource::Given(vec![[1.0, 0.0, 0.0]])),
                    ..Default::default()
                },
                "need a camera",
            ),
            (
                MapRequest {
                    camera: Some(CameraSpec::Pinhole([0.0, 100.0, 1.0, 1.0, 1.0, 10.0])),
                    ..Default::default()
                },
                "focal",
            ),
        ] {
            let e = r.validate().unwrap_err().to_string();
            assert!(e.contains(what), "{what}: {e}");
        }
    }

    #[test]
    fn a_request_round_trips_through_json() {
        let r = MapRequest {
            segmenter: Some(SegmenterChoice::Grid),
            cell: 32,
            costs: vec![("sand".into(), 9)],
            camera: Some(CameraSpec::Pinhole([900.0, 900.0, 640.0, 360.0, 1.2, 25.0])),
            outliers: OutlierCost::Class,
            ..Default::default()
        };
        let text = serde_json::to_string(&r).unwrap();
        let back: MapRequest = serde_json::from_str(&text).unwrap();
        assert_eq!(serde_json::to_string(&back).unwrap(), text);
        // every field defaults: a partial request reads
        let p: MapRequest = serde_json::from_str(r#"{"crops": 3}"#).unwrap();
        assert_eq!((p.crops, p.batch), (3, MapRequest::default().batch));
        assert!(serde_json::from_str::<MapRequest>(r#"{"crop": 3}"#).is_err());
    }

    #[test]
    fn ground_numbers_read_both_forms() {
        assert_eq!(ground_rect(&[8.0, 4.0, 0.05]).unwrap(), DEFAULT_GROUND);
        let g = ground_rect(&[-1.0, 5.0, -2.0, 3.0, 0.1]).unwrap();
        assert_eq!((g.x_min, g.y_max), (-1.0, 3.0));
        assert!(ground_rect(&[1.0, 2.0])
            .unwrap_err()
            .to_string()
            .contains("ground must be"));
    }
}
