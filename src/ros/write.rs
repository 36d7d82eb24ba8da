//! Results as a ROS 2 MCAP bag (profile `ros2`, CDR messages, `ros2msg` schemas carrying the
//! full message definitions so Foxglove and `ros2 bag play` read it without rsnet):
//!
//! | topic              | type                       | content                                   |
//! |--------------------|----------------------------|-------------------------------------------|
//! | `/rsnet/costmap`   | `nav_msgs/msg/OccupancyGrid` | the ground cost map, values by [`cost_to_occupancy`] |
//! | `/rsnet/labels`    | `sensor_msgs/msg/Image`      | `rgb8` label overlay, same size as the frame |
//! | `/rsnet/segments`  | `std_msgs/msg/String`        | the per-frame JSON summary                |
//!
//! Every message carries the input frame's header stamp (and its log time as the bag's log
//! and publish time). The file is written beside the target and renamed into place on
//! [`BagWriter::finish`], so a reader never sees a half-written bag.

use super::cdr::CdrWriter;
use super::image_msg::{Header, Stamp};
use crate::planner::map_image::cost_to_occupancy;
use crate::planner::CostMap;
use crate::{Error, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Topic of the cost maps.
pub const COSTMAP_TOPIC: &str = "/rsnet/costmap";
/// Topic of the label overlays.
pub const LABELS_TOPIC: &str = "/rsnet/labels";
/// Topic of the JSON summaries.
pub const SEGMENTS_TOPIC: &str = "/rsnet/segments";
/// The fused terrain map of a run (nav_msgs/msg/OccupancyGrid in the odometry frame): the
/// node publishes it latched, `map --bag --write-bag` writes the drive's once at its end.
pub const TERRAIN_MAP_TOPIC: &str = "/rsnet/terrain_map";

const SEP: &str =
    "================================================================================\n";
const HEADER_DEFS: &str = "MSG: std_msgs/Header\n\
builtin_interfaces/Time stamp\n\
string frame_id\n";
const TIME_DEFS: &str = "MSG: builtin_interfaces/Time\n\
int32 sec\n\
uint32 nanosec\n";

/// The `ros2msg` text of `nav_msgs/msg/OccupancyGrid` with its dependencies.
pub fn occupancy_grid_schema() -> String {
    format!(
        "std_msgs/Header header\nMapMetaData info\nint8[] data\n\
         {SEP}{HEADER_DEFS}{SEP}{TIME_DEFS}{SEP}MSG: nav_msgs/MapMetaData\n\
         builtin_interfaces/Time map_load_time\nfloat32 resolution\nuint32 width\nuint32 height\n\
         geometry_msgs/Pose origin\n\
         {SEP}MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n\
         {SEP}MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n\
         {SEP}MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
    )
}

/// The `ros2msg` text of `sensor_msgs/msg/Image` with its dependencies.
pub fn image_schema() -> String {
    format!(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n\
         uint8 is_bigendian\nuint32 step\nuint8[] data\n{SEP}{HEADER_DEFS}{SEP}{TIME_DEFS}"
    )
}

/// The `ros2msg` text of `std_msgs/msg/String`.
pub fn string_schema() -> String {
    "string data\n".into()
}

fn header(w: &mut CdrWriter, h: &Header) {
    w.i32(h.stamp.sec);
    w.u32(h.stamp.nanosec);
    w.string(&h.frame_id);
}

/// CDR of a `nav_msgs/msg/OccupancyGrid` of `map` (cells row-major from the origin cell, as
/// the message wants; values by [`cost_to_occupancy`]).
pub fn encode_occupancy_grid(h: &Header, map_load_time: Stamp, map: &CostMap) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, h);
    w.i32(map_load_time.sec);
    w.u32(map_load_time.nanosec);
    w.f32(map.resolution());
    w.u32(map.width() as u32);
    w.u32(map.height() as u32);
    let [x, y] = map.origin();
    for v in [x as f64, y as f64, 0.0, 0.0, 0.0, 0.0, 1.0] {
        w.f64(v);
    }
    let cells: Vec<u8> = occupancy_cells(map).into_iter().map(|c| c as u8).collect();
    w.bytes(&cells);
    w.finish()
}

/// The `data` of the `nav_msgs/msg/OccupancyGrid` of `map`: its cells row-major from the
/// origin cell (the message's order and the map's), each by [`cost_to_occupancy`]. What the
/// written bag and the ROS 2 node both publish.
pub fn occupancy_cells(map: &CostMap) -> Vec<i8> {
    map.data().iter().map(|&c| cost_to_occupancy(c)).collect()
}

/// CDR of an `rgb8` `sensor_msgs/msg/Image`.
pub fn encode_rgb8_image(h: &Header, width: usize, height: usize, rgb: &[u8]) -> Vec<u8> {
    debug_assert_eq!(rgb.len(), width * height * 3);
    let mut w = CdrWriter::new();
    header(&mut w, h);
    w.u32(height as u32);
    w.u32(width as u32);
    w.string("rgb8");
    w.u8(0);
    w.u32(width as u32 * 3);
    w.bytes(rgb);
    w.finish()
}

/// CDR of a `std_msgs/msg/String`.
pub fn encode_string(s: &str) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.string(s);
    w.finish()
}

/// Writes the result topics of a run into one MCAP file.
pub struct BagWriter {
    writer: Option<mcap::Writer<std::io::BufWriter<std::fs::File>>>,
    path: PathBuf,
    tmp: PathBuf,
    channels: [u16; 3],
    /// The terrain map's channel, added with its first message.
    terrain: Option<u16>,
    sequence: u32,
}

fn werr(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Other(format!("writing bag {}: {e}", path.display()))
}

impl BagWriter {
    /// Starts `path` (written to a temporary file beside it until [`BagWriter::finish`]).
    pub fn create(path: impl AsRef<Path>) -> Result<BagWriter> {
        let path = path.as_ref().to_path_buf();
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
        let f = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        let opts = mcap::WriteOptions::new().profile("ros2").library("rsnet");
        let mut writer = opts
            .create(std::io::BufWriter::new(f))
            .map_err(|e| werr(&path, e))?;
        let mut channels = [0u16; 3];
        for (i, (topic, ty, def)) in [
            (
                COSTMAP_TOPIC,
                "nav_msgs/msg/OccupancyGrid",
                occupancy_grid_schema(),
            ),
            (LABELS_TOPIC, "sensor_msgs/msg/Image", image_schema()),
            (SEGMENTS_TOPIC, "std_msgs/msg/String", string_schema()),
        ]
        .into_iter()
        .enumerate()
        {
            let schema = writer
                .add_schema(ty, "ros2msg", def.as_bytes())
                .map_err(|e| werr(&path, e))?;
            channels[i] = writer
                .add_channel(schema, topic, "cdr", &BTreeMap::new())
                .map_err(|e| werr(&path, e))?;
        }
        Ok(BagWriter {
            writer: Some(writer),
            path,
            tmp,
            channels,
            terrain: None,
            sequence: 0,
        })
    }

    fn put(&mut self, which: usize, log_time: u64, data: &[u8]) -> Result<()> {
        self.put_on(self.channels[which], log_time, data)
    }

    fn put_on(&mut self, channel_id: u16, log_time: u64, data: &[u8]) -> Result<()> {
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time,
            publish_time: log_time,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.writer
            .as_mut()
            .expect("open until finish")
            .write_to_known_channel(&header, data)
            .map_err(|e| werr(&self.path, e))
    }

    /// Writes one frame's results: its cost map, label overlay (`rgb8`, `width × height`) and
    /// JSON summary, stamped with the frame's header.
    pub fn write_frame(
        &mut self,
        h: &Header,
        log_time: u64,
        cost: &CostMap,
        labels: (usize, usize, &[u8]),
        summary_json: &str,
    ) -> Result<()> {
        self.put(0, log_time, &encode_occupancy_grid(h, h.stamp, cost))?;
        self.put(
            1,
            log_time,
            &encode_rgb8_image(h, labels.0, labels.1, labels.2),
        )?;
        self.put(2, log_time, &encode_string(summary_json))
    }

    /// Writes a fused terrain map on [`TERRAIN_MAP_TOPIC`] (its channel is added with the
    /// first one, so a run without a fused map writes the three frame topics only).
    pub fn write_terrain_map(&mut self, h: &Header, log_time: u64, map: &CostMap) -> Result<()> {
        let id = match self.terrain {
            Some(id) => id,
            None => {
                let w = self.writer.as_mut().expect("open until finish");
                let schema = w
                    .add_schema(
                        "nav_msgs/msg/OccupancyGrid",
                        "ros2msg",
                        occupancy_grid_schema().as_bytes(),
                    )
                    .map_err(|e| werr(&self.path, e))?;
                let id = w
                    .add_channel(schema, TERRAIN_MAP_TOPIC, "cdr", &BTreeMap::new())
                    .map_err(|e| werr(&self.path, e))?;
                self.terrain = Some(id);
                id
            }
        };
        self.put_on(id, log_time, &encode_occupancy_grid(h, h.stamp, map))
    }

    /// Writes the summary and moves the file into place.
    pub fn finish(mut self) -> Result<()> {
        let mut w = self.writer.take().expect("open until finish");
        w.finish().map_err(|e| werr(&self.path, e))?;
        let f = w
            .into_inner()
            .into_inner()
            .map_err(|e| werr(&self.path, e.error()))?;
        f.sync_all().map_err(|e| Error::io(&self.tmp, e))?;
        std::fs::rename(&self.tmp, &self.path).map_err(|e| Error::io(&self.path, e))
    }
}

impl Drop for BagWriter {
    fn drop(&mut self) {
        if self.writer.is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}
