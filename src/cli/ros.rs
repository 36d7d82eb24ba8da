//! The bag inputs of `rsnet infer --bag` and `rsnet map --bag` (see [`crate::ros`]).

use super::common::EngineArgs;
use super::map::{PerceptionArgs, Plan, Session};
use crate::error::{Error, Result};
use crate::perception::terrain_map::TerrainMapOptions;
use crate::planner::MapFormat;
use crate::ros::bag::{Bag, BagEvent, TimeRange};
use crate::ros::drive_map::{DriveMap, DriveOptions};
use crate::ros::image_msg::{decode_camera_info, CameraIntrinsics};
use crate::ros::mapping::{frame_dir_name, map_frame};
use crate::ros::write::BagWriter;
use crate::ros::{run_frames, FrameEvent, FrameOptions, FrameSource};
use serde_json::json;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// `--bag`, `--topic`, `--every`, `--start`, `--end`.
#[derive(clap::Args, Debug, Clone)]
pub struct BagArgs {
    /// Read frames from this ROS 2 bag (.mcap, .db3, or a bag directory holding one) instead
    /// of image files.
    #[arg(long, value_name = "BAG", requires = "topic")]
    pub bag: Option<PathBuf>,
    /// The image topic (sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage).
    #[arg(long, value_name = "TOPIC", requires = "bag")]
    pub topic: Option<String>,
    /// Use every N-th message of the topic.
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub every: u64,
    /// Skip messages logged less than S seconds after the bag's first message.
    #[arg(long, value_name = "S", requires = "bag")]
    pub start: Option<f64>,
    /// Stop at messages logged S seconds after the bag's first message.
    #[arg(long, value_name = "S", requires = "bag")]
    pub end: Option<f64>,
}

impl BagArgs {
    fn options(&self, batch: usize) -> FrameOptions {
        FrameOptions {
            every: self.every,
            start_s: self.start,
            end_s: self.end,
            batch,
            queue: 2,
        }
    }

    fn open(&self, batch: usize) -> Result<(FrameSource, FrameOptions)> {
        let path = self
            .bag
            .as_ref()
            .ok_or_else(|| Error::Input("--bag is missing".into()))?;
        let topic = self
            .topic
            .as_deref()
            .ok_or_else(|| Error::Input("--topic is missing".into()))?;
        let opts = self.options(batch);
        Ok((FrameSource::new(Bag::open(path)?, topic, &opts)?, opts))
    }
}

/// `rsnet map`'s bag arguments.
#[derive(clap::Args, Debug, Clone)]
pub struct BagMapArgs {
    #[command(flatten)]
    /// The frames.
    pub frames: BagArgs,
    /// sensor_msgs/msg/CameraInfo topic: its first message's intrinsics (fx, fy, cx, cy and
    /// image size) replace --camera's, which still gives the pose (and a camera file's
    /// distortion).
    #[arg(long, value_name = "TOPIC", requires = "bag", requires = "camera")]
    pub camera_info_topic: Option<String>,
    /// Also write the results as an MCAP bag (/rsnet/costmap, /rsnet/labels, /rsnet/segments).
    #[arg(long, value_name = "OUT.mcap", requires = "bag")]
    pub write_bag: Option<PathBuf>,
    #[command(flatten)]
    /// The fused map of the whole drive.
    pub drive: DriveArgs,
}

/// `rsnet map --bag`'s fused map of the drive (`crate::ros::drive_map`): written into
/// `-o DIR/drive` when poses are given.
#[derive(clap::Args, Debug, Clone)]
pub struct DriveArgs {
    /// nav_msgs/msg/Odometry topic: the robot's pose for a fused map of the whole drive.
    #[arg(long, value_name = "TOPIC", requires = "bag")]
    pub odom_topic: Option<String>,
    /// Poses from the bag's /tf and /tf_static (odom-frame → base-frame, and the camera on
    /// the robot by the images' frame_id) for a fused map of the whole drive.
    #[arg(long, requires = "bag")]
    pub tf: bool,
    /// The fused map's fixed frame.
    #[arg(long, value_name = "FRAME", default_value = "odom")]
    pub odom_frame: String,
    /// The robot frame (ground at z = 0).
    #[arg(long, value_name = "FRAME", default_value = "base_link")]
    pub base_frame: String,
    /// Fused map: side (m) and resolution (m a cell).
    #[arg(long, value_name = "SIZE,RES", default_value = "40,0.1")]
    pub drive_map: String,
    /// Fused map: weight old evidence keeps at each new observation of a cell (0 < d ≤ 1).
    #[arg(long, value_name = "D", default_value_t = 0.9)]
    pub decay: f32,
}

impl DriveArgs {
    /// The drive map of `bag`, when poses are asked for.
    fn open(&self, bag: &Path, classes: usize) -> Result<Option<DriveMap>> {
        if self.odom_topic.is_none() && !self.tf {
            return Ok(None);
        }
        let v: Vec<f32> = self
            .drive_map
            .split(',')
            .map(|x| x.trim().parse::<f32>())
            .collect::<std::result::Result<_, _>>()
            .ok()
            .filter(|v: &Vec<f32>| v.len() == 2)
            .ok_or_else(|| {
                Error::Input(format!(
                    "--drive-map {:?}: expected SIZE,RES",
                    self.drive_map
                ))
            })?;
        let opts = DriveOptions {
            odom_topic: self.odom_topic.clone(),
            tf: self.tf,
            odom_frame: self.odom_frame.clone(),
            base_frame: self.base_frame.clone(),
            map: TerrainMapOptions {
                size_m: v[0],
                resolution: v[1],
                decay: self.decay,
                ..TerrainMapOptions::default()
            },
            ..DriveOptions::default()
        };
        DriveMap::open(&Bag::open(bag)?, opts, classes).map(Some)
    }
}

/// `--map-format` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum MapFileFormat {
    /// rsnet's lossless format (`mode: costmap_2d`, PNG of cost bytes).
    #[default]
    Png,
    /// ROS map_server's `mode: raw` PGM (OccupancyGrid values): loads in Nav2's map_server.
    Pgm,
}

impl From<MapFileFormat> for MapFormat {
    fn from(f: MapFileFormat) -> Self {
        match f {
            MapFileFormat::Png => MapFormat::Costmap2dPng,
            MapFileFormat::Pgm => MapFormat::MapServerPgm,
        }
    }
}

/// Timings of a bag run, printed to stderr at the end.
struct Timing {
    start: Instant,
    network: Duration,
    waiting: Duration,
    frames: usize,
    bad: usize,
}

impl Timing {
    fn new() -> Self {
        Timing {
            start: Instant::now(),
            network: Duration::ZERO,
            waiting: Duration::ZERO,
            frames: 0,
            bad: 0,
        }
    }
    fn report(&self, what: &str) {
        let total = self.start.elapsed().as_secs_f64();
        eprintln!(
            "rsnet: {} frames in {total:.2} s ({:.2} frames/s), {} messages skipped; {what} {:.2} s ({:.0}%), waiting for decoded frames {:.2} s ({:.0}%)",
            self.frames,
            self.frames as f64 / total.max(1e-9),
            self.bad,
            self.network.as_secs_f64(),
            100.0 * self.network.as_secs_f64() / total.max(1e-9),
            self.waiting.as_secs_f64(),
            100.0 * self.waiting.as_secs_f64() / total.max(1e-9),
        );
    }
    fn finish(&self, what: &str) -> Result<()> {
        self.report(what);
        if self.bad > 0 {
            return Err(Error::Other(format!(
                "{} messages could not be used (reported above)",
                self.bad
            )));
        }
        Ok(())
    }
}

fn report_bad(bar: &indicatif::ProgressBar, bag: &Path, m: &str) {
    bar.suspend(|| eprintln!("rsnet: error: bag {}: {m}; skipped", bag.display()));
}

/// `rsnet infer --bag`: one JSON line per frame, `topic`, `stamp`, `frame_id` and `index` in
/// place of `image`.
pub fn infer_bag(engine: &EngineArgs, batch: u32, plot: Option<&Path>, b: &BagArgs) -> Result<()> {
    let (src, opts) = b.open(batch as usize)?;
    let bag_path = src.bag().path().to_path_buf();
    let topic = src.topic().name.clone();
    let bar = super::common::progress_bar(src.topic().count.unwrap_or(0), "", "messages");
    let mut engine = engine.open()?;
    if let Some(d) = plot {
        std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
    }
    let labels = engine.weights().meta.labels.clone();
    let trained = engine.weights().meta.trained;
    let ood = crate::ood::OodStats::from_meta(&engine.weights().meta)?;
    let stdout = std::io::stdout();
    let mut t = Timing::new();
    let mut last = Instant::now();
    run_frames(src, &opts, |events, read| {
        t.waiting += last.elapsed();
        let mut imgs = Vec::new();
        let mut meta = Vec::new();
        for ev in events {
            match ev {
                FrameEvent::Frame(f) => {
                    meta.push((f.index, f.header));
                    imgs.push(f.image);
                }
                FrameEvent::Bad(m) => {
                    report_bad(&bar, &bag_path, &m);
                    t.bad += 1;
                }
            }
        }
        if !imgs.is_empty() {
            let t0 = Instant::now();
            let out = engine.run_images(&imgs)?;
            t.network += t0.elapsed();
            let mut lock = stdout.lock();
            for (i, (index, header)) in meta.iter().enumerate() {
                let mut obj = super::infer::result_json(&out, i, &labels, trained, &ood)?;
                obj["topic"] = json!(topic);
                obj["stamp"] = json!(header.stamp);
                obj["frame_id"] = json!(header.frame_id);
                obj["index"] = json!(index);
                writeln!(lock, "{obj}")
                    .map_err(|e| Error::Other(format!("writing stdout: {e}")))?;
                if let Some(d) = plot {
                    let file = d.join(format!(
                        "{index:06}_{}.{:09}.spectrum.png",
                        header.stamp.sec, header.stamp.nanosec
                    ));
                    let title = format!(
                        "{topic} #{index} — predicted spectrum{}",
                        if trained { "" } else { " (untrained weights)" }
                    );
                    crate::plot::spectra_png(&file, &title, &[("", out.spectrum(i))])?;
                }
            }
            t.frames += imgs.len();
        }
        bar.set_position(read);
        last = Instant::now();
        Ok(())
    })?;
    bar.finish_and_clear();
    t.finish("network")
}

/// The first `sensor_msgs/msg/CameraInfo` on `topic`.
fn first_camera_info(bag_path: &Path, topic: &str) -> Result<CameraIntrinsics> {
    let bag = Bag::open(bag_path)?;
    let info = bag.topic(topic)?;
    if !matches!(
        info.type_name.as_str(),
        "sensor_msgs/msg/CameraInfo" | "sensor_msgs/CameraInfo"
    ) {
        return Err(Error::Other(format!(
            "bag {}: topic {topic} is {:?}, not sensor_msgs/msg/CameraInfo",
            bag_path.display(),
            info.type_name
        )));
    }
    let mut found = None;
    let mut problems = Vec::new();
    bag.read(topic, TimeRange::default(), |ev| match ev {
        BagEvent::Message(m) => match decode_camera_info(&m.data) {
            Ok(k) => {
                found = Some(k);
                false
            }
            Err(e) => {
                problems.push(format!("message {}: {e}", m.index));
                true
            }
        },
        BagEvent::Skipped(e) => {
            problems.push(e);
            true
        }
    })?;
    found.ok_or_else(|| {
        Error::Other(format!(
            "bag {}: topic {topic} has no usable CameraInfo ({})",
            bag_path.display(),
            if problems.is_empty() {
                "no messages".into()
            } else {
                problems.join("; ")
            }
        ))
    })
}

/// Frames decoded in parallel per batch of a `map --bag` run (two batches are queued).
const MAP_FRAMES_PER_BATCH: usize = 4;

/// `rsnet map --bag`: each frame through the same path as `rsnet map IMAGE`, into one result
/// folder per frame (named by stamp), one JSON line each on stdout, and optionally the
/// results as a bag.
pub(crate) fn map_bag(a: &PerceptionArgs, b: &BagMapArgs, format: MapFormat) -> Result<()> {
    // Check everything cheap before loading weights or running the network.
    let plan = Plan::new(a)?;
    let (src, opts) = b.frames.open(MAP_FRAMES_PER_BATCH)?;
    let bag_path = src.bag().path().to_path_buf();
    let topic = src.topic().name.clone();
    let intrinsics = match &b.camera_info_topic {
        Some(t) => Some(first_camera_info(&bag_path, t)?),
        None => None,
    };
    let mut session = Session::open(a, plan)?;
    let mut drive = b.drive.open(&bag_path, session.labels.len())?;
    let out = &a.out;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let mut writer = match &b.write_bag {
        Some(p) => Some(BagWriter::create(p)?),
        None => None,
    };
    let bar = super::common::progress_bar(src.topic().count.unwrap_or(0), "", "messages");
    let mut names = std::collections::HashSet::new();
    let mut t = Timing::new();
    let mut last = Instant::now();
    run_frames(src, &opts, |events, read| {
        t.waiting += last.elapsed();
        for ev in events {
            let f = match ev {
                FrameEvent::Frame(f) => f,
                FrameEvent::Bad(msg) => {
                    report_bad(&bar, &bag_path, &msg);
                    t.bad += 1;
                    continue;
                }
            };
            let what = format!("{topic} message {}", f.index);
            // A frame the camera or camera_info does not fit, or with no usable segment, is
            // skipped like an undecodable message; other failures (the engine) end the run.
            let t0 = Instant::now();
            let mapped = match session
                .plan
                .projection(&f.image, &what, intrinsics.as_ref())
                .and_then(|p| DriveMap::place_camera(drive.as_ref(), p, &f.header))
            {
                Ok(proj) => {
                    let frame_opts = session.frame_options(proj);
                    let info = session.run_info(&format!("{}:{what}", bag_path.display()));
                    let dir = out.join(frame_dir_name(f.header.stamp, f.index, &mut names));
                    map_frame(
                        &mut session.engine,
                        &f.image,
                        &frame_opts,
                        &info,
                        &dir,
                        format,
                    )
                }
                Err(e) => Err(e),
            };
            t.network += t0.elapsed();
            let fm = match mapped {
                Ok(fm) => fm,
                Err(Error::Input(m)) => {
                    report_bad(&bar, &bag_path, &format!("{what}: {m}"));
                    t.bad += 1;
                    continue;
                }
                Err(e) => return Err(e),
            };
            for w in &fm.frame.warnings {
                bar.suspend(|| eprintln!("rsnet: warning: {what}: {w}"));
            }
            if let Some(d) = drive.as_mut() {
                if !d.add(&fm.frame, &f.header, &what)? {
                    let why = d.skipped.last().map_or("", String::as_str);
                    bar.suspend(|| eprintln!("rsnet: warning: not in the drive map: {why}"));
                }
            }
            let mut summary = fm.summary;
            summary["topic"] = json!(topic);
            summary["stamp"] = json!(f.header.stamp);
            summary["frame_id"] = json!(f.header.frame_id);
            summary["index"] = json!(f.index);
            if let Some(w) = writer.as_mut() {
                w.write_frame(
                    &f.header,
                    f.log_time,
                    &fm.frame.layers.cost,
                    (f.image.width, f.image.height, &fm.overlay),
                    &summary.to_string(),
                )?;
            }
            bar.suspend(|| println!("{summary}"));
            t.frames += 1;
        }
        bar.set_position(read);
        last = Instant::now();
        Ok(())
    })?;
    bar.finish_and_clear();
    if let Some(w) = writer {
        w.finish()?;
    }
    if let Some(d) = &drive {
        let s = d.write(&out.join("drive"), &session.rules, &session.labels, format)?;
        eprintln!("rsnet: drive map: {s}");
    }
    t.finish("segmentation, inference and mapping")
}
