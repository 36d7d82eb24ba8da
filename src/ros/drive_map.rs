//! The fused map of a whole drive, what `rsnet map --bag … --odom-topic /odom` (or `--tf`)
//! writes besides the per-frame maps: every frame's ground evidence fused into one
//! [`TerrainMap`] in the odometry frame at the robot's pose when the frame was taken.
//!
//! Poses: `odom_frame → base_frame` from the bag's `/tf` (when asked and present), else from
//! the odometry topic (`nav_msgs/msg/Odometry`, its pose as the transform `header.frame_id →
//! child_frame_id`), interpolated to each image's header stamp. The camera's pose on the
//! robot: `base_frame → <the image's frame_id>` from `/tf` + `/tf_static` when they have it
//! (an `…optical…` frame is taken as ROS's optical convention, z forward, x right, y down),
//! else `--camera`'s. `--camera` (or `camera_info`) keeps the intrinsics and distortion. The
//! robot frame is taken to have the ground at z = 0 (REP 105's `base_footprint`) and only
//! its planar pose (x, y, yaw) is used. A frame whose transform is missing or outside the
//! history is skipped and counted ([`DriveMap::skipped`]).
//!
//! Outputs ([`DriveMap::write`], into a folder): `costmap.yaml` + its image in the run's map
//! format, `layers.yaml` + `layer_*.npy` (`points` holds the observation count;
//! `layer_age.npy`, seconds since each cell was last seen, beside them), `labels.png` (the
//! fused classes in metres, with the path), and `drive.json` (what was fused and skipped).

use super::bag::{Bag, BagEvent, TimeRange};
use super::image_msg::Header;
use super::tf::{
    decode_odometry, decode_tf_message, stamp_ns, StampedTransform, TfBuffer, TfError, Transform,
};
use crate::error::{Error, Result};
use crate::perception::camera::Camera;
use crate::perception::ground::Projection;
use crate::perception::pipeline::FrameResult;
use crate::perception::terrain_map::{FrameEvidence, Pose2, TerrainMap, TerrainMapOptions};
use crate::perception::CostRules;
use crate::planner::MapFormat;
use std::path::Path;

/// Where a drive's poses come from, and the map's options.
#[derive(Clone, Debug)]
pub struct DriveOptions {
    /// `nav_msgs/msg/Odometry` topic.
    pub odom_topic: Option<String>,
    /// Read `/tf` and `/tf_static`.
    pub tf: bool,
    /// The fixed frame the map is in.
    pub odom_frame: String,
    /// The robot frame (ground at z = 0).
    pub base_frame: String,
    /// A stamp this close outside the pose history takes its nearest pose (s).
    pub tolerance_s: f64,
    /// The map.
    pub map: TerrainMapOptions,
}

impl Default for DriveOptions {
    fn default() -> Self {
        DriveOptions {
            odom_topic: None,
            tf: false,
            odom_frame: "odom".into(),
            base_frame: "base_link".into(),
            tolerance_s: 0.05,
            map: TerrainMapOptions::default(),
        }
    }
}

/// The poses of a bag: its TF tree and its odometry, whole.
pub struct Poses {
    tf: TfBuffer,
    odom: TfBuffer,
    /// Messages that could not be decoded, named.
    pub bad: Vec<String>,
    /// Transforms read from `/tf` + `/tf_static`, and odometry messages.
    pub counts: [usize; 2],
}

impl Poses {
    /// No poses yet, keeping `cache_s` seconds (at most `max_per_edge` transforms) of each
    /// edge's history: what the live node fills as messages arrive.
    pub fn new(cache_s: f64, max_per_edge: usize, tolerance_s: f64) -> Poses {
        Poses {
            tf: TfBuffer::new(cache_s, max_per_edge, tolerance_s),
            odom: TfBuffer::new(cache_s, max_per_edge, tolerance_s),
            bad: Vec::new(),
            counts: [0, 0],
        }
    }

    /// Adds a decoded `TFMessage` (`is_static`: from `/tf_static`).
    pub fn add_tf(&mut self, ts: Vec<StampedTransform>, is_static: bool) {
        self.counts[0] += ts.len();
        self.tf.insert_all(ts, is_static);
    }

    /// Adds an odometry pose, as the edge `odom_frame → base_frame` of `opts`.
    pub fn add_odometry(&mut self, mut t: StampedTransform, opts: &DriveOptions) {
        self.counts[1] += 1;
        // the map's frames, whatever the message names them
        t.parent = opts.odom_frame.clone();
        t.child = opts.base_frame.clone();
        self.odom.insert(t, false);
    }

    /// Reads `/tf`, `/tf_static` (when `opts.tf` and the bag has them) and the odometry
    /// topic (which must exist when named).
    pub fn read(bag: &Bag, opts: &DriveOptions) -> Result<Poses> {
        // a whole drive: 10⁷ transforms an edge (~0.6 GB at most), no time limit
        let mut p = Poses::new(f64::INFINITY, 10_000_000, opts.tolerance_s);
        if opts.tf {
            let topics = bag.topics()?;
            for (topic, is_static) in [("/tf_static", true), ("/tf", false)] {
                if !topics.iter().any(|t| t.name == topic) {
                    continue;
                }
                bag.read(topic, TimeRange::default(), |ev| {
                    match ev {
                        BagEvent::Message(m) => match decode_tf_message(&m.data) {
                            Ok(ts) => p.add_tf(ts, is_static),
                            Err(e) => p.bad.push(format!("{topic} message {}: {e}", m.index)),
                        },
                        BagEvent::Skipped(e) => p.bad.push(format!("{topic}: {e}")),
                    }
                    true
                })?;
            }
        }
        if let Some(topic) = &opts.odom_topic {
            bag.topic(topic)?;
            bag.read(topic, TimeRange::default(), |ev| {
                match ev {
                    BagEvent::Message(m) => match decode_odometry(&m.data) {
                        Ok(t) => p.add_odometry(t, opts),
                        Err(e) => p.bad.push(format!("{topic} message {}: {e}", m.index)),
                    },
                    BagEvent::Skipped(e) => p.bad.push(format!("{topic}: {e}")),
                }
                true
            })?;
        }
        Ok(p)
    }

    /// The robot's planar pose in the odometry frame at `stamp` (ns): TF first (when it has
    /// the robot frame), else odometry.
    pub fn robot(&self, opts: &DriveOptions, stamp: i64) -> std::result::Result<Pose2, TfError> {
        let t = if self.tf.has_frame(&opts.base_frame) {
            self.tf.lookup(&opts.odom_frame, &opts.base_frame, stamp)
        } else {
            self.odom.lookup(&opts.odom_frame, &opts.base_frame, stamp)
        }?;
        Ok(Pose2 {
            x: t.translation[0],
            y: t.translation[1],
            yaw: t.yaw(),
        })
    }

    /// The pose of `camera_frame` on the robot at `stamp`, when TF has the frame.
    pub fn camera(
        &self,
        opts: &DriveOptions,
        camera_frame: &str,
        stamp: i64,
    ) -> Option<std::result::Result<Transform, TfError>> {
        (!camera_frame.is_empty() && self.tf.has_frame(camera_frame))
            .then(|| self.tf.lookup(&opts.base_frame, camera_frame, stamp))
    }
}

impl Poses {
    /// `projection` with the camera placed by TF at the frame's stamp when TF has the
    /// image's frame (an [`Error::Input`], for the frame to be skipped, when TF has the frame
    /// but not at that stamp).
    pub fn place_camera(
        &self,
        opts: &DriveOptions,
        projection: Projection,
        header: &Header,
    ) -> Result<Projection> {
        let Projection::Camera { camera, grid } = projection else {
            return Ok(projection);
        };
        let stamp = stamp_ns(header.stamp.sec, header.stamp.nanosec);
        match self.camera(opts, &header.frame_id, stamp) {
            None => Ok(Projection::Camera { camera, grid }),
            Some(Ok(t)) => Ok(Projection::Camera {
                camera: Box::new(camera_at(&camera, &t, is_optical(&header.frame_id))?),
                grid,
            }),
            Some(Err(e)) => Err(Error::Input(format!("camera pose: {e}"))),
        }
    }
}

/// `camera` (its intrinsics and distortion) placed on the robot at `pose` (`base → camera
/// frame`); `optical`: the frame is ROS's optical frame (z forward, x right, y down) rather
/// than the camera body (x forward, y left, z up) [`Camera`] holds.
pub fn camera_at(camera: &Camera, pose: &Transform, optical: bool) -> Result<Camera> {
    let m = pose.matrix();
    let rotation = if optical {
        // body x = optical z, body y = −optical x, body z = −optical y (columns)
        std::array::from_fn(|i| [m[i][2], -m[i][0], -m[i][1]])
    } else {
        m
    };
    Camera::new(
        camera.intrinsics,
        camera.distortion,
        pose.translation,
        rotation,
    )
}

/// Whether a frame id names an optical frame (REP 103's `_optical` suffix convention).
pub fn is_optical(frame_id: &str) -> bool {
    frame_id.contains("optical")
}

/// A drive being fused.
pub struct DriveMap {
    /// The fused map.
    pub map: TerrainMap,
    /// The poses.
    pub poses: Poses,
    opts: DriveOptions,
    /// Frames skipped, with why (missing or too old transforms).
    pub skipped: Vec<String>,
    /// The robot's pose at each fused frame.
    pub path: Vec<Pose2>,
    last_stamp: i64,
}

impl DriveMap {
    /// Reads the bag's poses and starts an empty map of `classes` classes.
    pub fn open(bag: &Bag, opts: DriveOptions, classes: usize) -> Result<DriveMap> {
        if !opts.tf && opts.odom_topic.is_none() {
            return Err(Error::Input(
                "a drive map needs poses: --odom-topic TOPIC or --tf".into(),
            ));
        }
        let poses = Poses::read(bag, &opts)?;
        Ok(DriveMap {
            map: TerrainMap::new(opts.map, classes)?,
            poses,
            opts,
            skipped: Vec::new(),
            path: Vec::new(),
            last_stamp: i64::MIN,
        })
    }

    /// `projection` with the camera placed by TF ([`Poses::place_camera`]).
    pub fn projection(&self, projection: Projection, header: &Header) -> Result<Projection> {
        self.poses.place_camera(&self.opts, projection, header)
    }

    /// [`DriveMap::projection`] of `drive`, when there is one; `projection` otherwise.
    pub fn place_camera(
        drive: Option<&DriveMap>,
        projection: Projection,
        header: &Header,
    ) -> Result<Projection> {
        match drive {
            Some(d) => d.projection(projection, header),
            None => Ok(projection),
        }
    }

    /// Fuses a processed frame at the robot's pose at its stamp; `Ok(false)` (and a line in
    /// [`DriveMap::skipped`]) when the pose is missing or outside the history.
    pub fn add(&mut self, frame: &FrameResult, header: &Header, what: &str) -> Result<bool> {
        let stamp = stamp_ns(header.stamp.sec, header.stamp.nanosec);
        let pose = match self.poses.robot(&self.opts, stamp) {
            Ok(p) => p,
            Err(e) => {
                self.skipped.push(format!("{what}: {e}"));
                return Ok(false);
            }
        };
        let ev = FrameEvidence::from_frame(frame)?;
        self.map.update(&ev, pose, stamp)?;
        self.path.push(pose);
        self.last_stamp = self.last_stamp.max(stamp);
        Ok(true)
    }

    /// Writes the fused map into `dir` (see the module docs) and returns the summary.
    pub fn write(
        &self,
        dir: &Path,
        rules: &CostRules,
        labels: &[String],
        format: MapFormat,
    ) -> Result<serde_json::Value> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let layers = self.map.layers(rules)?;
        layers.cost.save_as(dir.join("costmap.yaml"), format)?;
        layers.save(dir, labels)?;
        // The layers' header says the robot frame; this map is in the odometry frame.
        let yaml_path = dir.join("layers.yaml");
        let yaml = std::fs::read_to_string(&yaml_path).map_err(|e| Error::io(&yaml_path, e))?;
        let yaml = yaml
            .replacen(
                "frame: robot  # x forward, y left, metres",
                &format!(
                    "frame: {}  # the odometry frame, metres; layer points = observations",
                    self.opts.odom_frame
                ),
                1,
            )
            .replace(
                "  points: {file: layer_points.npy, dtype: uint32, none: 0, meaning: \"point-cloud points in the cell\"}",
                "  points: {file: layer_points.npy, dtype: uint32, none: 0, meaning: \"observations of the cell\"}\n  \
                 age: {file: layer_age.npy, dtype: float32, none: .nan, meaning: \"seconds since the cell was last seen, at the last frame\"}",
            );
        crate::io::write_atomic(&yaml_path, yaml.as_bytes())?;
        let age = self.map.age_s(self.last_stamp);
        crate::io::write_atomic(
            &dir.join("layer_age.npy"),
            &npy_f32(self.map.height(), self.map.width(), &age),
        )?;
        #[cfg(feature = "cli")]
        labels_png(
            &dir.join("labels.png"),
            &self.map,
            labels,
            &self.path,
            &format!(
                "fused terrain map of the drive ({} frames, {} frame)",
                self.path.len(),
                self.opts.odom_frame
            ),
        )?;
        let mut per_class = vec![0usize; labels.len()];
        for iy in 0..self.map.height() {
            for ix in 0..self.map.width() {
                if let Some(l) = self.map.label(ix, iy) {
                    per_class[l] += 1;
                }
            }
        }
        let summary = serde_json::json!({
            "frame": self.opts.odom_frame,
            "frames_fused": self.path.len(),
            "frames_skipped": self.skipped.len(),
            "skipped": self.skipped,
            "bad_pose_messages": self.poses.bad,
            "transforms_read": self.poses.counts[0],
            "odometry_read": self.poses.counts[1],
            "labelled_cells": self.map.labelled_cells(),
            "cells_per_class": labels.iter().cloned().zip(per_class)
                .map(|(k, v)| (k, serde_json::json!(v))).collect::<serde_json::Map<_, _>>(),
            "width": self.map.width(), "height": self.map.height(),
            "resolution": self.map.resolution(),
            "origin": self.map.origin(),
            "decay": self.opts.map.decay,
            "costmap": dir.join("costmap.yaml").display().to_string(),
            "layers": dir.join("layers.yaml").display().to_string(),
        });
        crate::io::write_atomic(
            &dir.join("drive.json"),
            serde_json::to_string_pretty(&summary)
                .expect("serialisable")
                .as_bytes(),
        )?;
        Ok(summary)
    }
}

/// A numpy `.npy` (format 1.0) of a C-order `rows × cols` float32 array.
fn npy_f32(rows: usize, cols: usize, v: &[f32]) -> Vec<u8> {
    let mut dict =
        format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({rows}, {cols}), }}");
    let total = 10 + dict.len() + 1;
    dict.push_str(&" ".repeat(total.next_multiple_of(64) - total));
    dict.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out.extend(v.iter().flat_map(|x| x.to_le_bytes()));
    out
}

/// The fused classes of `map` in metres (odometry frame), cells never seen left white, the
/// robot's path in black, with a legend of the classes.
#[cfg(feature = "cli")]
pub fn labels_png(
    path: &Path,
    map: &TerrainMap,
    labels: &[String],
    robot: &[Pose2],
    title: &str,
) -> Result<()> {
    use crate::perception::render::class_colour;
    use plotters::prelude::*;
    crate::plot::ensure_fonts();
    // the observed part of the window, with a margin
    let (mut lo, mut hi) = ([usize::MAX; 2], [0usize; 2]);
    for iy in 0..map.height() {
        for ix in 0..map.width() {
            if map.count(ix, iy) > 0 {
                lo = [lo[0].min(ix), lo[1].min(iy)];
                hi = [hi[0].max(ix), hi[1].max(iy)];
            }
        }
    }
    if lo[0] > hi[0] {
        (lo, hi) = ([0, 0], [map.width() - 1, map.height() - 1]);
    }
    let r = map.resolution() as f64;
    let o = map.origin();
    let (x0, x1) = (
        o[0] + lo[0] as f64 * r - 0.5,
        o[0] + (hi[0] + 1) as f64 * r + 0.5,
    );
    let (y0, y1) = (
        o[1] + lo[1] as f64 * r - 0.5,
        o[1] + (hi[1] + 1) as f64 * r + 0.5,
    );
    let side = 640f64;
    let s = side / (x1 - x0).max(y1 - y0);
    let (pw, ph) = (((x1 - x0) * s) as u32 + 80, ((y1 - y0) * s) as u32 + 90);
    let (w, h) = (pw + 170, ph);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let e = |m: String| Error::Other(format!("drawing {}: {m}", path.display()));
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let (left, right) = root.split_horizontally(pw);
        let mut chart = ChartBuilder::on(&left)
            .caption(title, ("sans-serif", 17))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|x| e(x.to_string()))?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x (m, odom)")
            .y_desc("y (m, odom)")
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(|x| e(x.to_string()))?;
        let mut cells = Vec::new();
        for iy in lo[1]..=hi[1] {
            for ix in lo[0]..=hi[0] {
                if let Some(l) = map.label(ix, iy) {
                    let c = class_colour(labels.get(l).map_or("", String::as_str), l);
                    let [cx, cy] = map.cell_center(ix, iy);
                    cells.push(Rectangle::new(
                        [(cx - r / 2.0, cy - r / 2.0), (cx + r / 2.0, cy + r / 2.0)],
                        RGBColor(c[0], c[1], c[2]).filled(),
                    ));
                }
            }
        }
        chart.draw_series(cells).map_err(|x| e(x.to_string()))?;
        if robot.len() > 1 {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    robot.iter().map(|p| (p.x, p.y)).collect::<Vec<_>>(),
                    BLACK.stroke_width(2),
                )))
                .map_err(|x| e(x.to_string()))?;
        }
        chart
            .draw_series(
                robot
                    .iter()
                    .map(|p| Circle::new((p.x, p.y), 3, BLACK.filled())),
            )
            .map_err(|x| e(x.to_string()))?;
        right
            .draw(&Text::new(
                "classes",
                (8, 30),
                ("sans-serif", 15).into_font(),
            ))
            .map_err(|x| e(x.to_string()))?;
        let mut entries: Vec<(String, [u8; 3])> = labels
            .iter()
            .enumerate()
            .map(|(i, n)| (n.clone(), class_colour(n, i)))
            .collect();
        entries.push(("never seen".into(), [255, 255, 255]));
        entries.push(("robot path".into(), [0, 0, 0]));
        for (i, (name, c)) in entries.iter().enumerate() {
            let y = 50 + 24 * i as i32;
            right
                .draw(&Rectangle::new(
                    [(8, y), (26, y + 18)],
                    RGBColor(c[0], c[1], c[2]).filled(),
                ))
                .map_err(|x| e(x.to_string()))?;
            right
                .draw(&Rectangle::new(
                    [(8, y), (26, y + 18)],
                    BLACK.stroke_width(1),
                ))
                .map_err(|x| e(x.to_string()))?;
            right
                .draw(&Text::new(
                    name.clone(),
                    (34, y + 2),
                    ("sans-serif", 14).into_font(),
                ))
                .map_err(|x| e(x.to_string()))?;
        }
        root.present().map_err(|x| e(x.to_string()))?;
    }
    crate::io::write_atomic(path, &crate::plot::png_bytes(w, h, &buf)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_optical_frame_turns_into_the_camera_body() {
        let cam = Camera::pinhole(500.0, 500.0, 320.0, 240.0, (640, 480), 1.0, 0.0).unwrap();
        // the optical frame of a camera looking along base +x, 1 m up: its z is base x, its
        // x is base −y, its y is base −z
        let m = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]];
        let q = super::super::drive_sim::matrix_to_quaternion(&m);
        let t = Transform::new([0.2, 0.0, 1.0], q).unwrap();
        let c = camera_at(&cam, &t, true).unwrap();
        for i in 0..3 {
            for j in 0..3 {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((c.rotation[i][j] - want).abs() < 1e-12, "{:?}", c.rotation);
            }
        }
        assert_eq!(c.translation, [0.2, 0.0, 1.0]);
        // a point 2 m ahead on the ground lands where the same pinhole puts it
        let p = c.project([2.2, 0.0, 0.0]).unwrap();
        let want = Camera::pinhole(500.0, 500.0, 320.0, 240.0, (640, 480), 1.0, 0.0)
            .unwrap()
            .project([2.0, 0.0, 0.0])
            .unwrap();
        assert!((p.0 - want.0).abs() < 1e-9 && (p.1 - want.1).abs() < 1e-9);
        assert!(is_optical("camera_color_optical_frame") && !is_optical("camera_link"));
    }
}
