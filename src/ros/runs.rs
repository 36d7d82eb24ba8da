//! Whole-bag runs as the library owns them: [`BagInfer`] (`rsnet infer --bag`: one result
//! per frame) and [`BagMapper`] (`rsnet map --bag`: each frame through
//! [`MapSession`](crate::perception::session::MapSession) into its own folder, optionally
//! into a results bag). Each opens and checks its bag before any weights load, then runs on
//! an injected [`Engine`], telling a [`BagReport`] what happens; the CLI's report prints.

use super::bag::{Bag, BagEvent, TimeRange};
use super::drive_map::{DriveMap, DriveOptions};
use super::image_msg::{decode_camera_info, CameraIntrinsics};
use super::mapping::frame_dir_name;
use super::write::BagWriter;
use super::{run_frames, FrameEvent, FrameOptions, FrameSource};
use crate::engine::Engine;
use crate::error::{Error, Result};
use crate::perception::camera::FrameIntrinsics;
use crate::perception::outputs::map_frame;
use crate::perception::session::{FieldNames, MapPlan, MapRequest, MapSession};
use crate::planner::MapFormat;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Which messages of a bag are frames: the bag, its image topic, every N-th, a time range.
#[derive(Clone, Debug)]
pub struct BagSelection {
    /// The bag (.mcap, .db3, or a bag directory holding one).
    pub bag: PathBuf,
    /// The image topic (sensor_msgs/msg/Image or CompressedImage).
    pub topic: String,
    /// Use every N-th message (≥ 1).
    pub every: u64,
    /// Skip messages logged less than this many seconds after the bag's first.
    pub start_s: Option<f64>,
    /// Stop at messages logged this many seconds after the bag's first.
    pub end_s: Option<f64>,
}

impl BagSelection {
    fn open(&self, batch: usize) -> Result<(FrameSource, FrameOptions)> {
        if self.every == 0 {
            return Err(Error::Input("every must be at least 1".into()));
        }
        let opts = FrameOptions {
            every: self.every,
            start_s: self.start_s,
            end_s: self.end_s,
            batch,
            queue: 2,
        };
        Ok((
            FrameSource::new(Bag::open(&self.bag)?, &self.topic, &opts)?,
            opts,
        ))
    }
}

/// Where a bag run reports: progress, skipped messages, warnings and result lines.
pub trait BagReport {
    /// `read` of the topic's `total` messages (0: unknown) have been read.
    fn progress(&mut self, read: u64, total: u64);
    /// A message (or part of the bag) that could not be used, and why; it was skipped.
    fn skipped(&mut self, message: &str);
    /// A frame's warning.
    fn warning(&mut self, message: &str);
    /// One frame's result (a JSON object: `topic`, `stamp`, `frame_id`, `index` name it).
    fn result(&mut self, line: &Value) -> Result<()>;
}

/// What a bag run did, and where its time went.
#[derive(Clone, Debug)]
pub struct BagStats {
    /// Frames processed.
    pub frames: usize,
    /// Messages skipped.
    pub bad: usize,
    /// Wall time of the run.
    pub total: Duration,
    /// Time in the work (network, or segmentation + network + mapping).
    pub work: Duration,
    /// Time waiting for decoded frames.
    pub waiting: Duration,
    /// With a drive map: its summary (what `drive/drive.json` holds).
    pub drive: Option<Value>,
}

impl BagStats {
    fn new() -> Self {
        BagStats {
            frames: 0,
            bad: 0,
            total: Duration::ZERO,
            work: Duration::ZERO,
            waiting: Duration::ZERO,
            drive: None,
        }
    }

    /// One line for a person: frames, rate, skipped messages and the share of each part;
    /// `work` names the work.
    pub fn summary(&self, work: &str) -> String {
        let total = self.total.as_secs_f64();
        format!(
            "{} frames in {total:.2} s ({:.2} frames/s), {} messages skipped; {work} {:.2} s ({:.0}%), waiting for decoded frames {:.2} s ({:.0}%)",
            self.frames,
            self.frames as f64 / total.max(1e-9),
            self.bad,
            self.work.as_secs_f64(),
            100.0 * self.work.as_secs_f64() / total.max(1e-9),
            self.waiting.as_secs_f64(),
            100.0 * self.waiting.as_secs_f64() / total.max(1e-9),
        )
    }

    /// An error when messages were skipped: a run that lost frames does not pass as clean.
    pub fn check(&self) -> Result<()> {
        if self.bad > 0 {
            return Err(Error::Other(format!(
                "{} messages could not be used (reported above)",
                self.bad
            )));
        }
        Ok(())
    }
}

fn skipped(report: &mut dyn BagReport, bag: &Path, m: &str) {
    report.skipped(&format!("bag {}: {m}; skipped", bag.display()));
}

/// `infer --bag`: one result line per frame, with `topic`, `stamp`, `frame_id` and `index`
/// in place of `image`, optionally a spectrum plot per frame.
pub struct BagInfer {
    src: FrameSource,
    opts: FrameOptions,
}

impl BagInfer {
    /// Opens the bag and checks the topic holds images; `batch` frames per network pass.
    pub fn open(sel: &BagSelection, batch: usize) -> Result<BagInfer> {
        let (src, opts) = sel.open(batch.max(1))?;
        Ok(BagInfer { src, opts })
    }

    /// Runs every frame through `engine`; with `plot`, writes `<index>_<stamp>.spectrum.png`
    /// there.
    pub fn run(
        self,
        engine: &mut Engine,
        plot: Option<&Path>,
        report: &mut dyn BagReport,
    ) -> Result<BagStats> {
        let BagInfer { src, opts } = self;
        let bag_path = src.bag().path().to_path_buf();
        let topic = src.topic().name.clone();
        let total = src.topic().count.unwrap_or(0);
        if let Some(d) = plot {
            std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
        }
        let labels = engine.weights().meta.labels.clone();
        let trained = engine.weights().meta.trained;
        let ood = crate::ood::OodStats::from_meta(&engine.weights().meta)?;
        let start = Instant::now();
        let mut t = BagStats::new();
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
                        skipped(report, &bag_path, &m);
                        t.bad += 1;
                    }
                }
            }
            if !imgs.is_empty() {
                let t0 = Instant::now();
                let out = engine.run_images(&imgs)?;
                t.work += t0.elapsed();
                for (i, (index, header)) in meta.iter().enumerate() {
                    let mut obj = crate::record::result_json(&out, i, &labels, trained, &ood)?;
                    obj["topic"] = json!(topic);
                    obj["stamp"] = json!(header.stamp);
                    obj["frame_id"] = json!(header.frame_id);
                    obj["index"] = json!(index);
                    report.result(&obj)?;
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
            report.progress(read, total);
            last = Instant::now();
            Ok(())
        })?;
        t.total = start.elapsed();
        Ok(t)
    }
}

/// The first `sensor_msgs/msg/CameraInfo` on `topic` of the bag at `bag_path`.
pub fn first_camera_info(bag_path: &Path, topic: &str) -> Result<CameraIntrinsics> {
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

/// Where a [`BagMapper`] writes.
#[derive(Clone, Debug)]
pub struct BagMapOutputs {
    /// One result folder per frame goes in here (named by stamp).
    pub dir: PathBuf,
    /// The cost map's file format.
    pub format: MapFormat,
    /// Also write the results as an MCAP bag (/rsnet/costmap, /rsnet/labels, /rsnet/segments).
    pub write_bag: Option<PathBuf>,
    /// Also fuse every frame into one map of the whole drive in the odometry frame (poses
    /// from the bag's TF or odometry), written into `dir/drive` ([`super::drive_map`]).
    pub drive: Option<DriveOptions>,
}

/// `map --bag`: each frame through the same path as `rsnet map IMAGE`, into one result
/// folder per frame, one result line each, optionally the results as a bag.
pub struct BagMapper {
    plan: MapPlan,
    src: FrameSource,
    opts: FrameOptions,
    intrinsics: Option<FrameIntrinsics>,
    outputs: BagMapOutputs,
}

impl BagMapper {
    /// Checks what is cheap: one mask or cloud cannot belong to every frame of a bag; the
    /// request [prepares](MapRequest::prepare); the bag opens, its topic holds images, `camera_info_topic`'s first message reads.
    pub fn open(
        request: &MapRequest,
        names: FieldNames,
        sel: &BagSelection,
        camera_info_topic: Option<&str>,
        outputs: BagMapOutputs,
    ) -> Result<BagMapper> {
        let r = request;
        for (given, what) in [
            (r.segments.is_some(), "segments"),
            (r.points.is_some(), "points"),
        ] {
            if given {
                return Err(Error::Input(format!(
                    "{} belongs to one picture; it cannot be used with {}",
                    names(what),
                    names("bag")
                )));
            }
        }
        let plan = request.prepare_with(names)?;
        if camera_info_topic.is_some() && !plan.has_camera() {
            return Err(Error::Input(
                "a camera_info topic replaces a camera's intrinsics: it needs a camera (--camera)"
                    .into(),
            ));
        }
        let (src, opts) = sel.open(MAP_FRAMES_PER_BATCH)?;
        let intrinsics = match camera_info_topic {
            Some(t) => Some(first_camera_info(src.bag().path(), t)?.frame_intrinsics()),
            None => None,
        };
        Ok(BagMapper {
            plan,
            src,
            opts,
            intrinsics,
            outputs,
        })
    }

    /// Maps every frame with `engine`. A frame the camera or camera_info does not fit, or
    /// with no usable segment, is skipped like an undecodable message; other failures (the
    /// engine, the disk) end the run.
    pub fn run(self, engine: &mut Engine, report: &mut dyn BagReport) -> Result<BagStats> {
        let BagMapper {
            plan,
            src,
            opts,
            intrinsics,
            outputs,
        } = self;
        let session = MapSession::new(plan, engine.weights())?;
        let mut drive = match &outputs.drive {
            Some(o) => Some(DriveMap::open(
                src.bag(),
                o.clone(),
                session.labels().len(),
            )?),
            None => None,
        };
        let out = &outputs.dir;
        std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
        let mut writer = match &outputs.write_bag {
            Some(p) => Some(BagWriter::create(p)?),
            None => None,
        };
        let bag_path = src.bag().path().to_path_buf();
        let topic = src.topic().name.clone();
        let total = src.topic().count.unwrap_or(0);
        let backend = engine.backend().name();
        let mut names = std::collections::HashSet::new();
        // The last frame fused into the drive map: the written map's stamp and log time.
        let mut last_fused: Option<(super::image_msg::Header, u64)> = None;
        let start = Instant::now();
        let mut t = BagStats::new();
        let mut last = Instant::now();
        run_frames(src, &opts, |events, read| {
            t.waiting += last.elapsed();
            for ev in events {
                let f = match ev {
                    FrameEvent::Frame(f) => f,
                    FrameEvent::Bad(msg) => {
                        skipped(report, &bag_path, &msg);
                        t.bad += 1;
                        continue;
                    }
                };
                let what = format!("{topic} message {}", f.index);
                let t0 = Instant::now();
                let mapped = match session
                    .plan()
                    .projection(&f.image, &what, intrinsics.as_ref())
                    .and_then(|p| DriveMap::place_camera(drive.as_ref(), p, &f.header))
                {
                    Ok(proj) => {
                        let frame_opts = session.frame_options(proj);
                        let info =
                            session.run_info(&format!("{}:{what}", bag_path.display()), backend);
                        let dir = out.join(frame_dir_name(f.header.stamp, f.index, &mut names));
                        map_frame(engine, &f.image, &frame_opts, &info, &dir, outputs.format)
                    }
                    Err(e) => Err(e),
                };
                t.work += t0.elapsed();
                let fm = match mapped {
                    Ok(fm) => fm,
                    Err(Error::Input(m)) => {
                        skipped(report, &bag_path, &format!("{what}: {m}"));
                        t.bad += 1;
                        continue;
                    }
                    Err(e) => return Err(e),
                };
                for w in &fm.frame.warnings {
                    report.warning(&format!("{what}: {w}"));
                }
                if let Some(d) = drive.as_mut() {
                    if d.add(&fm.frame, &f.header, &what)? {
                        last_fused = Some((f.header.clone(), f.log_time));
                    } else {
                        let why = d.skipped.last().map_or("", String::as_str);
                        report.warning(&format!("not in the drive map: {why}"));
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
                report.result(&summary)?;
                t.frames += 1;
            }
            report.progress(read, total);
            last = Instant::now();
            Ok(())
        })?;
        if let (Some(w), Some(d), Some((h, log_time))) = (writer.as_mut(), &drive, &last_fused) {
            // The whole drive's map, once, in the odometry frame, stamped with its last frame.
            let frame_id = outputs
                .drive
                .as_ref()
                .map_or("odom".to_string(), |o| o.odom_frame.clone());
            let header = super::image_msg::Header {
                stamp: h.stamp,
                frame_id,
            };
            w.write_terrain_map(&header, *log_time, &d.map.layers(session.rules())?.cost)?;
        }
        if let Some(w) = writer {
            w.finish()?;
        }
        if let Some(d) = &drive {
            t.drive = Some(d.write(
                &out.join("drive"),
                session.rules(),
                session.labels(),
                outputs.format,
            )?);
        }
        t.total = start.elapsed();
        Ok(t)
    }
}
