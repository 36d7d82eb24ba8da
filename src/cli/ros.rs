//! The bag inputs of `rsnet infer --bag` and `rsnet map --bag` (see [`crate::ros`]).

use super::common::EngineArgs;
use crate::error::{Error, Result};
use crate::perception::terrain_map::TerrainMapOptions;
use crate::planner::MapFormat;
use crate::ros::drive_map::DriveOptions;
use crate::ros::runs::{BagInfer, BagReport, BagSelection, BagStats};
use std::io::Write;
use std::path::{Path, PathBuf};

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
    pub(crate) fn selection(&self) -> Result<BagSelection> {
        Ok(BagSelection {
            bag: self
                .bag
                .clone()
                .ok_or_else(|| Error::Input("--bag is missing".into()))?,
            topic: self
                .topic
                .clone()
                .ok_or_else(|| Error::Input("--topic is missing".into()))?,
            every: self.every,
            start_s: self.start,
            end_s: self.end,
        })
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
    /// The drive map's options, when poses are asked for.
    pub(crate) fn options(&self) -> Result<Option<DriveOptions>> {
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
        Ok(Some(opts))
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

/// A bag run's report on the terminal: a progress bar over the topic's messages, skipped
/// messages and warnings on stderr, result lines on stdout.
pub(crate) struct Terminal {
    bar: indicatif::ProgressBar,
}

impl Terminal {
    pub(crate) fn new() -> Terminal {
        Terminal {
            bar: super::common::progress_bar(0, "", "messages"),
        }
    }

    /// Clears the bar, prints the run's timings, fails when messages were skipped.
    pub(crate) fn finish(self, stats: &BagStats, work: &str) -> Result<()> {
        self.bar.finish_and_clear();
        if let Some(s) = &stats.drive {
            eprintln!("rsnet: drive map: {s}");
        }
        eprintln!("rsnet: {}", stats.summary(work));
        stats.check()
    }
}

impl BagReport for Terminal {
    fn progress(&mut self, read: u64, total: u64) {
        if total > 0 {
            self.bar.set_length(total);
        }
        self.bar.set_position(read);
    }
    fn skipped(&mut self, message: &str) {
        self.bar.suspend(|| eprintln!("rsnet: error: {message}"));
    }
    fn warning(&mut self, message: &str) {
        self.bar.suspend(|| eprintln!("rsnet: warning: {message}"));
    }
    fn result(&mut self, line: &serde_json::Value) -> Result<()> {
        self.bar
            .suspend(|| writeln!(std::io::stdout().lock(), "{line}"))
            .map_err(|e| Error::Other(format!("writing stdout: {e}")))
    }
}

/// `rsnet infer --bag`: one JSON line per frame, `topic`, `stamp`, `frame_id` and `index` in
/// place of `image`.
pub fn infer_bag(engine: &EngineArgs, batch: u32, plot: Option<&Path>, b: &BagArgs) -> Result<()> {
    let run = BagInfer::open(&b.selection()?, batch as usize)?;
    let mut engine = engine.open()?;
    let mut term = Terminal::new();
    let stats = run.run(&mut engine, plot, &mut term)?;
    term.finish(&stats, "network")
}
