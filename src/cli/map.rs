//! `rsnet map`: an image (and optionally its segment masks, camera and point cloud) →
//! terrain, friction and OOD maps aligned with the image, a ground cost map `rsnet plan`
//! reads, and its layers. The work is `perception::pipeline`; this file parses and prints.

use super::common::{parse_floats, EngineArgs};
use crate::error::{Error, Result};
use crate::perception::camera::Camera;
use crate::perception::felzenszwalb::FelzenszwalbParams;
use crate::perception::ground::{GroundRect, Projection};
use crate::perception::outputs::write_frame_outputs;
use crate::perception::pipeline::{self, FrameOptions, FrameResult, Segments};
use crate::perception::points::GroundParams;
use crate::perception::segmenter::{Method, SegmenterOptions};
use crate::perception::session::{
    self, CameraSpec, MapPlan, MapRequest, MapSession, MaskSource, PointSource, SegmenterChoice,
};
use crate::perception::slic::SlicParams;
use crate::perception::{self, CostRules, MapOptions};
use crate::planner::MapFormat;
use crate::preprocess::{load_image, Rgb8};
use serde_json::{json, Value};
use std::path::PathBuf;

/// `--segmenter` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum SegmenterArg {
    /// SLIC superpixels, then neighbours of similar colour merged (the default without
    /// --segments).
    Slic,
    /// Felzenszwalb–Huttenlocher graph segmentation, then the same merging.
    Felzenszwalb,
    /// A regular grid of --cell pixels.
    Grid,
    /// Masks given with --segments (the default with --segments).
    Mask,
}

/// Everything from the frame to the ground grid: shared by `map` and `navigate`.
#[derive(clap::Args, Debug)]
pub struct PerceptionArgs {
    #[command(flatten)]
    pub(crate) engine: EngineArgs,
    /// How to segment the frame. Default: mask when --segments is given, else slic.
    #[arg(long, value_enum)]
    segmenter: Option<SegmenterArg>,
    /// Segment masks: a folder of binary PNGs (SAM's automatic mask generator output, one
    /// segment per file) or one index image (each distinct value a segment: 8/16-bit grey,
    /// or RGB(A) read as `r<<16 | g<<8 | b`). Same size as the image.
    #[arg(long, value_name = "MASKS")]
    segments: Option<PathBuf>,
    /// Index-image value that belongs to no segment.
    #[arg(long, value_name = "VALUE", requires = "segments")]
    background: Option<u32>,
    /// Side of the grid cells (pixels) for --segmenter grid.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u32).range(1..))]
    cell: u32,
    /// SLIC: superpixels on the working image before merging.
    #[arg(long, default_value_t = 200)]
    slic_segments: usize,
    /// SLIC: compactness (space against colour; larger is squarer).
    #[arg(long, default_value_t = 10.0)]
    compactness: f32,
    /// SLIC: k-means iterations.
    #[arg(long, default_value_t = 10)]
    slic_iters: usize,
    /// Felzenszwalb: scale k (larger gives larger components; 0–255 intensities).
    #[arg(long, default_value_t = 300.0)]
    fh_scale: f32,
    /// Felzenszwalb: Gaussian smoothing sigma (working pixels).
    #[arg(long, default_value_t = 0.8)]
    fh_sigma: f32,
    /// Felzenszwalb: smallest component (working pixels).
    #[arg(long, default_value_t = 100)]
    fh_min_size: usize,
    /// Adjacent segments whose mean colours differ by less than this ΔE (CIE Lab) merge
    /// (0: no colour merging).
    #[arg(long, default_value_t = 4.0)]
    merge_delta_e: f32,
    /// Most segments a frame: slic/felzenszwalb merge down to it; with grid or masks, the
    /// segments with the smallest squares beyond it stay unknown. The network's budget.
    #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u32).range(1..=session::MAX_SEGMENTS as i64))]
    max_segments: u32,
    /// Long side of the image the segmenter works on (pixels; 0: full size).
    #[arg(long, default_value_t = 640)]
    work_side: usize,
    /// Crops per segment, each --patch-px square inside the segment; outputs are fused.
    #[arg(long, default_value_t = perception::crops::DEFAULT_CROPS as u32, value_parser = clap::value_parser!(u32).range(1..=session::MAX_CROPS as i64))]
    crops: u32,
    /// Crop side in image pixels: the patch scale the weights were trained at. Default: the
    /// weights' `patch_px` metadata, else 64 (the bundled stand-in's patches).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=session::MAX_PATCH_PX as i64))]
    patch_px: Option<u32>,
    /// Patches per network batch.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u32).range(1..=session::MAX_BATCH as i64))]
    batch: u32,
    /// Traversal cost overrides `class=cost` (costmap_2d 0..=252, 253/254 lethal, 255
    /// unknown); other classes use the built-in table (see the README).
    #[arg(long, value_name = "CLASS=N,...", value_delimiter = ',')]
    costs: Vec<String>,
    /// What OOD outlier segments cost: `unknown` (255, the planner's unknown-cell cost) or
    /// `class` (their predicted class's cost).
    #[arg(long, value_enum, default_value_t = OutlierCost::Unknown)]
    outliers: OutlierCost,
    /// Top-down projection: metres per image pixel (the default projection).
    #[arg(long, default_value_t = 0.05, conflicts_with = "camera")]
    resolution: f32,
    /// Camera: a YAML file (ROS camera_info plus a `pose:`; see the README), or
    /// `fx,fy,cx,cy,height_m,pitch_deg` for a forward pinhole pitched down.
    #[arg(
        long,
        value_name = "CAM.yaml|FX,FY,CX,CY,H,PITCH",
        allow_hyphen_values = true
    )]
    pub(crate) camera: Option<String>,
    /// Ground grid with --camera: `range,half_width,res` (x ∈ [0, range], y ∈ ±half_width) or
    /// `x_min,x_max,y_min,y_max,res`, metres.
    #[arg(
        long,
        default_value = "8,4,0.05",
        value_name = "RANGE,HALF_WIDTH,RES",
        requires = "camera",
        allow_hyphen_values = true,
        value_parser = super::common::ground_numbers
    )]
    ground: String,
    /// Point cloud (.pcd or .ply, robot frame) whose points take the label of the pixel they
    /// land on; ground points paint terrain cost, obstacle points lethal. Needs --camera.
    #[arg(long, value_name = "CLOUD", requires = "camera")]
    pub(crate) points: Option<PathBuf>,
    /// Points closer than this to the fitted ground plane are ground (m).
    #[arg(long, default_value_t = 0.1)]
    ground_distance: f32,
    /// Points higher than this above the ground plane are ignored (m).
    #[arg(long, default_value_t = 2.0)]
    max_height: f32,
    /// Output directory (created).
    #[arg(short, long = "output", visible_alias = "out", value_name = "DIR")]
    pub(crate) out: PathBuf,
}

/// Arguments of `rsnet map`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    p: PerceptionArgs,
    /// Cost map format: png (rsnet's lossless costmap_2d bytes) or pgm (loads in map_server).
    #[arg(long, value_enum, default_value_t = super::ros::MapFileFormat::Png)]
    map_format: super::ros::MapFileFormat,
    #[command(flatten)]
    bag: super::ros::BagMapArgs,
    /// The image (PNG or JPEG); not with --bag.
    #[arg(
        value_name = "IMAGE",
        required_unless_present = "bag",
        conflicts_with = "bag"
    )]
    image: Option<PathBuf>,
}

/// `--outliers` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutlierCost {
    /// 255: the planner charges its unknown-cell cost.
    Unknown,
    /// The predicted class's cost.
    Class,
}

/// `--costs CLASS=N,...` as (class, cost) pairs.
fn parse_costs(items: &[String]) -> Result<Vec<(String, u8)>> {
    items
        .iter()
        .filter(|s| !s.trim().is_empty())
        .map(|s| {
            let (n, c) = s
                .split_once('=')
                .ok_or_else(|| Error::Input(format!("--costs: \"{s}\" is not CLASS=N")))?;
            let c: u8 = c.trim().parse().map_err(|_| {
                Error::Input(format!(
                    "--costs: cost in \"{s}\" must be an integer 0..=255"
                ))
            })?;
            Ok((n.trim().to_string(), c))
        })
        .collect()
}

impl PerceptionArgs {
    /// The library's request these arguments make: parsing only, every rule is the
    /// request's ([`MapRequest::validate`]).
    pub(crate) fn request(&self) -> Result<MapRequest> {
        let camera = match &self.camera {
            None => None,
            Some(c) => {
                let path = std::path::Path::new(c);
                Some(
                    if path.is_file() || c.ends_with(".yaml") || c.ends_with(".yml") {
                        CameraSpec::File(path.to_path_buf())
                    } else {
                        let v = parse_floats(c, 6, "camera")?;
                        CameraSpec::Pinhole(std::array::from_fn(|i| v[i] as f64))
                    },
                )
            }
        };
        let n = self.ground.split(',').count();
        let ground = session::ground_rect(&parse_floats(&self.ground, n, "ground")?)?;
        Ok(MapRequest {
            segmenter: self.segmenter.map(|s| match s {
                SegmenterArg::Slic => SegmenterChoice::Slic,
                SegmenterArg::Felzenszwalb => SegmenterChoice::Felzenszwalb,
                SegmenterArg::Grid => SegmenterChoice::Grid,
                SegmenterArg::Mask => SegmenterChoice::Mask,
            }),
            segments: self.segments.clone().map(MaskSource::File),
            background: self.background,
            cell: self.cell,
            slic_segments: self.slic_segments,
            compactness: self.compactness,
            slic_iters: self.slic_iters,
            fh_scale: self.fh_scale,
            fh_sigma: self.fh_sigma,
            fh_min_size: self.fh_min_size,
            merge_delta_e: self.merge_delta_e,
            max_segments: self.max_segments,
            work_side: self.work_side,
            crops: self.crops,
            patch_px: self.patch_px,
            batch: self.batch,
            costs: parse_costs(&self.costs)?,
            outliers: match self.outliers {
                OutlierCost::Unknown => session::OutlierCost::Unknown,
                OutlierCost::Class => session::OutlierCost::Class,
            },
            resolution: self.resolution,
            camera,
            ground,
            points: self.points.clone().map(PointSource::File),
            ground_distance: self.ground_distance,
            max_height: self.max_height,
        })
    }

    /// [`request`](Self::request), checked and its files read.
    pub(crate) fn plan(&self) -> Result<MapPlan> {
        self.request()?.prepare_with(&session::flag_names)
    }
}

/// A frame through perception, as the arguments ask; what `map` and `navigate` share.
pub(crate) struct Perceived {
    pub image: Rgb8,
    pub frame: FrameResult,
    pub projection: Projection,
    pub summary: Value,
}

/// Checks everything cheap, loads the weights, runs the image and writes the outputs into
/// `-o` with the cost map in `format`.
pub(crate) fn perceive(
    a: &PerceptionArgs,
    image_path: &std::path::Path,
    format: MapFormat,
) -> Result<Perceived> {
    let plan = a.plan()?;
    let image = load_image(image_path)?;
    let name = image_path.display().to_string();
    let projection = plan.projection(&image, &name, None)?;
    let mut engine = a.engine.open()?;
    let s = MapSession::new(plan, engine.weights())?;
    let bar = super::common::progress_bar(0, "", "crops");
    let frame = s.process(&mut engine, &image, &name, None, |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    });
    bar.finish_and_clear();
    let (frame, _) = frame?;
    for w in &frame.warnings {
        eprintln!("rsnet: warning: {w}");
    }
    if let Some(note) = s.unknown_segments_note(&frame) {
        eprintln!("rsnet: {note}");
    }
    let info = s.run_info(&name, engine.backend().name());
    let summary = write_frame_outputs(&a.out, &image, &frame, s.rules(), &info, format)?;
    Ok(Perceived {
        image,
        frame,
        projection,
        summary,
    })
}

/// Runs `rsnet map`.
pub fn run(a: Args) -> Result<()> {
    let format = a.map_format.into();
    if a.bag.frames.bag.is_some() {
        return map_bag(&a.p, &a.bag, format);
    }
    let image = a
        .image
        .as_deref()
        .ok_or_else(|| Error::Input("give an IMAGE or --bag".into()))?;
    let p = perceive(&a.p, image, format)?;
    println!("{}", p.summary);
    Ok(())
}

/// `rsnet map --bag`: each frame through the same path as `rsnet map IMAGE`, into one result
/// folder per frame (named by stamp), one JSON line each on stdout, and optionally the
/// results as a bag.
fn map_bag(a: &PerceptionArgs, b: &super::ros::BagMapArgs, format: MapFormat) -> Result<()> {
    let run = crate::ros::runs::BagMapper::open(
        &a.request()?,
        &crate::perception::session::flag_names,
        &b.frames.selection()?,
        b.camera_info_topic.as_deref(),
        crate::ros::runs::BagMapOutputs {
            dir: a.out.clone(),
            format,
            write_bag: b.write_bag.clone(),
            drive: b.drive.options()?,
        },
    )?;
    let mut engine = a.engine.open()?;
    let mut term = super::ros::Terminal::new();
    let stats = run.run(&mut engine, &mut term)?;
    term.finish(&stats, "segmentation, inference and mapping")
}

/// Arguments of `rsnet bench map`.
#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    #[command(flatten)]
    engine: EngineArgs,
    /// Frame width (pixels).
    #[arg(long, default_value_t = 1280)]
    width: usize,
    /// Frame height (pixels).
    #[arg(long, default_value_t = 720)]
    height: usize,
    /// Segment budget (--max-segments).
    #[arg(long, default_value_t = 32)]
    segments: usize,
    /// Crops per segment.
    #[arg(long, default_value_t = perception::crops::DEFAULT_CROPS)]
    crops: usize,
    /// Segmenter.
    #[arg(long, value_enum, default_value_t = SegmenterArg::Slic)]
    segmenter: SegmenterArg,
    /// Timed frames (after one warm-up frame).
    #[arg(long, default_value_t = 3)]
    iters: usize,
}

/// Runs `rsnet bench map`: a synthetic frame through segmentation, crops and the network,
/// fusion and the ground projection; median milliseconds per stage.
pub fn bench(a: BenchArgs) -> Result<()> {
    if a.iters == 0 || a.segments == 0 || a.crops == 0 {
        return Err(Error::Input(
            "--iters, --segments and --crops must be ≥ 1".into(),
        ));
    }
    let image = pipeline::synthetic_frame(a.width, a.height)?;
    let mut engine = a.engine.open()?;
    let labels = engine.weights().meta.labels.clone().unwrap_or_default();
    let rules = CostRules::for_labels(&labels, &[])?;
    let patch_px = perception::patch_px(engine.weights())?;
    let method = match a.segmenter {
        SegmenterArg::Felzenszwalb => Method::Felzenszwalb(FelzenszwalbParams::default()),
        SegmenterArg::Slic => Method::Slic(SlicParams::default()),
        other => {
            return Err(Error::Input(format!(
                "bench map segments with slic or felzenszwalb, not {other:?}"
            )))
        }
    };
    let camera = bench_camera(a.width, a.height)?;
    let opts = FrameOptions {
        segments: Segments::Builtin(SegmenterOptions {
            method,
            max_segments: a.segments,
            ..SegmenterOptions::default()
        }),
        map: MapOptions {
            patch_px,
            crops: a.crops,
            max_segments: a.segments,
            ..MapOptions::default()
        },
        rules,
        projection: Projection::Camera {
            camera: Box::new(camera),
            grid: GroundRect::ahead(8.0, 4.0, 0.05),
        },
        points: None,
        ground: GroundParams::default(),
    };
    eprintln!(
        "rsnet bench map: {}×{} synthetic frame, {:?}, ≤ {} segments × ≤ {} crops of {} px, backend {}",
        a.width,
        a.height,
        a.segmenter,
        a.segments,
        a.crops,
        patch_px,
        engine.backend().name()
    );
    let mut runs = Vec::with_capacity(a.iters);
    let mut patches = 0;
    for i in 0..=a.iters {
        let f = pipeline::process_frame(&mut engine, &image, &opts, |_, _| {})?;
        patches = f.maps.segments.iter().map(|s| s.crops.len()).sum::<usize>();
        if i > 0 {
            runs.push(f.ms);
        }
    }
    // The segmenter alone, timed by the thread's on-CPU time as well as by the wall clock:
    // on a loaded machine the CPU time is what one core of its own would take.
    let seg_opts = match &opts.segments {
        Segments::Builtin(o) => o.clone(),
        _ => unreachable!("bench segments with the built-in segmenter"),
    };
    let (mut seg_wall, mut seg_cpu) = (Vec::new(), Vec::new());
    for _ in 0..10 {
        let (c0, t0) = (thread_cpu_ns(), std::time::Instant::now());
        std::hint::black_box(crate::perception::segmenter::segment(&image, &seg_opts)?);
        seg_wall.push(t0.elapsed().as_secs_f64() * 1e3);
        if let (Some(a), Some(b)) = (c0, thread_cpu_ns()) {
            seg_cpu.push((b - a) as f64 / 1e6);
        }
    }
    let med = |mut v: Vec<f64>| -> Option<f64> {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied()
    };
    let median = |g: &dyn Fn(&pipeline::StageMs) -> f64| {
        let mut v: Vec<f64> = runs.iter().map(g).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let total = median(&|m| m.total);
    let out = json!({
        "what": "map",
        "backend": engine.backend().name(),
        "width": a.width, "height": a.height,
        "segmenter": format!("{:?}", a.segmenter).to_lowercase(),
        "max_segments": a.segments,
        "crops_per_segment": a.crops,
        "frames": a.iters,
        "frames_per_s": 1e3 / total,
        "ms": {"segment": median(&|m| m.segment), "infer": median(&|m| m.infer), "fuse": median(&|m| m.fuse),
               "project": median(&|m| m.project), "total": total},
        "patches": patches,
        "segmenter_alone": {"runs": 10, "wall_ms": med(seg_wall), "cpu_ms": med(seg_cpu)},
    });
    println!("{out}");
    Ok(())
}

/// On-CPU time of the calling thread in nanoseconds (Linux `/proc/thread-self/schedstat`).
fn thread_cpu_ns() -> Option<u64> {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// The camera of the synthetic benchmark frames (`bench map`, `bench navigate`): a pinhole
/// with f = 0.7 · width, 1.2 m up, pitched 25° down.
pub(crate) fn bench_camera(width: usize, height: usize) -> Result<Camera> {
    Camera::pinhole(
        0.7 * width as f64,
        0.7 * width as f64,
        width as f64 / 2.0,
        height as f64 / 2.0,
        (width, height),
        1.2,
        25f64.to_radians(),
    )
}
