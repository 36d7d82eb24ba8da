//! The ROS 2 messages the node ([`super::node`]) speaks, as serde structs: `ros2-client`
//! serialises them to CDR field by field in declaration order, so each struct lists its
//! message's fields exactly as the `.msg` file does (`tests/ros_node.rs` checks the bytes
//! against the bag writer's hand-written CDR). Fixed-size arrays (`float64[9] k`) are CDR arrays
//! without a length; `uint8[]` / `int8[]` are sequences (a `u32` count, then the bytes).

use super::cdr::CdrError;
use super::image_msg::{self, CameraIntrinsics};
use crate::planner::CostMap;
use crate::preprocess::Rgb8;
use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds.
    pub nanosec: u32,
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Header {
    /// Acquisition time.
    pub stamp: Time,
    /// Coordinate frame.
    pub frame_id: String,
}

impl From<Header> for image_msg::Header {
    fn from(h: Header) -> Self {
        image_msg::Header {
            stamp: image_msg::Stamp {
                sec: h.stamp.sec,
                nanosec: h.stamp.nanosec,
            },
            frame_id: h.frame_id,
        }
    }
}

impl From<&image_msg::Header> for Header {
    fn from(h: &image_msg::Header) -> Self {
        Header {
            stamp: Time {
                sec: h.stamp.sec,
                nanosec: h.stamp.nanosec,
            },
            frame_id: h.frame_id.clone(),
        }
    }
}

/// `sensor_msgs/msg/Image`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Image {
    /// Stamp and camera frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding (`rgb8`, `bgr8`, …).
    pub encoding: String,
    /// Byte order of multi-byte pixels.
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    /// The rows.
    #[serde(with = "byte_seq")]
    pub data: Vec<u8>,
}

impl Image {
    /// The pixels as RGB ([`image_msg::raw_to_rgb`]: the bag reader's conversion).
    pub fn to_rgb(&self) -> Result<Rgb8, CdrError> {
        image_msg::raw_to_rgb(
            self.width,
            self.height,
            &self.encoding,
            self.step,
            &self.data,
        )
    }

    /// An `rgb8` image of `width × height` pixels.
    pub fn rgb8(header: Header, width: usize, height: usize, rgb: Vec<u8>) -> Image {
        debug_assert_eq!(rgb.len(), width * height * 3);
        Image {
            header,
            height: height as u32,
            width: width as u32,
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: width as u32 * 3,
            data: rgb,
        }
    }
}

/// `sensor_msgs/msg/CompressedImage`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    /// Stamp and camera frame.
    pub header: Header,
    /// `jpeg`, `png`, or image_transport's `rgb8; jpeg compressed bgr8`.
    pub format: String,
    /// The encoded image.
    #[serde(with = "byte_seq")]
    pub data: Vec<u8>,
}

impl CompressedImage {
    /// The pixels as RGB ([`image_msg::compressed_to_rgb`]: the bag reader's conversion).
    pub fn to_rgb(&self) -> Result<Rgb8, CdrError> {
        image_msg::compressed_to_rgb(&self.format, &self.data)
    }
}

/// `sensor_msgs/msg/RegionOfInterest`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RegionOfInterest {
    /// Left column.
    pub x_offset: u32,
    /// Top row.
    pub y_offset: u32,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Whether to rectify the region.
    pub do_rectify: bool,
}

/// `sensor_msgs/msg/CameraInfo`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    /// Stamp and camera frame.
    pub header: Header,
    /// Calibrated image rows.
    pub height: u32,
    /// Calibrated image columns.
    pub width: u32,
    /// `plumb_bob`, `rational_polynomial`, …
    pub distortion_model: String,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// Camera matrix (row-major 3×3).
    pub k: [f64; 9],
    /// Rectification rotation (row-major 3×3).
    pub r: [f64; 9],
    /// Projection matrix (row-major 3×4).
    pub p: [f64; 12],
    /// Horizontal binning.
    pub binning_x: u32,
    /// Vertical binning.
    pub binning_y: u32,
    /// Region of interest.
    pub roi: RegionOfInterest,
}

impl CameraInfo {
    /// fx, fy, cx, cy and the image size, checked ([`image_msg::intrinsics`]: what the bag
    /// reader's `camera_info` gives).
    pub fn intrinsics(&self) -> Result<CameraIntrinsics, CdrError> {
        image_msg::intrinsics(self.header.clone().into(), self.width, self.height, &self.k)
    }
}

/// `geometry_msgs/msg/Point`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// z (m).
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

impl Quaternion {
    /// The rotation about +z by `yaw` (rad).
    pub fn from_yaw(yaw: f64) -> Quaternion {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: (yaw / 2.0).sin(),
            w: (yaw / 2.0).cos(),
        }
    }

    /// The heading (rotation about +z, rad) of the rotation: the yaw of its ZYX Euler angles.
    pub fn yaw(&self) -> f64 {
        let Quaternion { x, y, z, w } = *self;
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Stamp and frame of the pose.
    pub header: Header,
    /// The pose.
    pub pose: Pose,
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// Row-major 6×6 covariance.
    #[serde(with = "fixed")]
    pub covariance: [f64; 36],
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Twist`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    /// Linear velocity (m/s) in the robot frame.
    pub linear: Vector3,
    /// Angular velocity (rad/s).
    pub angular: Vector3,
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    /// The twist.
    pub twist: Twist,
    /// Row-major 6×6 covariance.
    #[serde(with = "fixed")]
    pub covariance: [f64; 36],
}

/// `geometry_msgs/msg/Transform`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// Translation (m).
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Stamp and the parent frame.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// The child's pose in the parent.
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TFMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}

impl TFMessage {
    /// The transforms as [`super::tf::StampedTransform`]s; one with an unnamed or self frame,
    /// a non-finite value or a zero quaternion is an error naming it.
    pub fn stamped(&self) -> Result<Vec<super::tf::StampedTransform>, CdrError> {
        self.transforms
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let (v, q) = (t.transform.translation, t.transform.rotation);
                let transform = super::tf::Transform::new([v.x, v.y, v.z], [q.x, q.y, q.z, q.w])
                    .ok_or_else(|| {
                        CdrError(format!("transforms[{i}]: not finite, or a zero quaternion"))
                    })?;
                let (parent, child) = (t.header.frame_id.clone(), t.child_frame_id.clone());
                if parent.is_empty() || child.is_empty() || parent == child {
                    return Err(CdrError(format!(
                        "transforms[{i}]: frames {parent:?} → {child:?}: both must be named and differ"
                    )));
                }
                Ok(super::tf::StampedTransform {
                    parent,
                    child,
                    stamp: super::tf::stamp_ns(t.header.stamp.sec, t.header.stamp.nanosec),
                    transform,
                })
            })
            .collect()
    }
}

/// `nav_msgs/msg/Odometry`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    /// Stamp and the frame of the pose (`odom`).
    pub header: Header,
    /// Frame of the twist (`base_link`).
    pub child_frame_id: String,
    /// The robot's pose in `header.frame_id`.
    pub pose: PoseWithCovariance,
    /// The robot's velocity in `child_frame_id`.
    pub twist: TwistWithCovariance,
}

/// `nav_msgs/msg/MapMetaData`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MapMetaData {
    /// When the map was made.
    pub map_load_time: Time,
    /// Metres per cell.
    pub resolution: f32,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Pose of cell (0, 0)'s corner in the header's frame.
    pub origin: Pose,
}

/// `nav_msgs/msg/OccupancyGrid`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OccupancyGrid {
    /// Stamp and the frame of the grid.
    pub header: Header,
    /// Size, resolution, origin.
    pub info: MapMetaData,
    /// Cells row-major from cell (0, 0): −1 unknown, 0–100.
    pub data: Vec<i8>,
}

impl OccupancyGrid {
    /// `map` as an OccupancyGrid with the values the written bag carries
    /// ([`super::write::occupancy_cells`]).
    pub fn of_costmap(header: Header, map: &CostMap) -> OccupancyGrid {
        let [x, y] = map.origin();
        OccupancyGrid {
            info: MapMetaData {
                map_load_time: header.stamp,
                resolution: map.resolution(),
                width: map.width() as u32,
                height: map.height() as u32,
                origin: Pose {
                    position: Point {
                        x: x as f64,
                        y: y as f64,
                        z: 0.0,
                    },
                    orientation: Quaternion::default(),
                },
            },
            header,
            data: super::write::occupancy_cells(map),
        }
    }
}

/// serde for `uint8[]` as one block of bytes (a `u32` count, then the bytes, as a sequence of
/// `u8` is on the wire), rather than element by element: a 1280×720 frame is 2.7 MB.
mod byte_seq {
    use serde::de::{SeqAccess, Visitor};
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &[u8], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(v)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Vec<u8>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "a byte sequence")
            }
            fn visit_bytes<E>(self, v: &[u8]) -> Result<Vec<u8>, E> {
                Ok(v.to_vec())
            }
            fn visit_byte_buf<E>(self, v: Vec<u8>) -> Result<Vec<u8>, E> {
                Ok(v)
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<u8>, A::Error> {
                // Only as long as the elements that are there: no allocation from a count.
                let mut out = Vec::new();
                while let Some(b) = seq.next_element()? {
                    out.push(b);
                }
                Ok(out)
            }
        }
        d.deserialize_byte_buf(V)
    }
}

/// serde for fixed-size `f64` arrays longer than serde's built-in 32: a CDR array (the
/// elements, no length), as `float64[36]` is on the wire.
mod fixed {
    use serde::de::{Error, SeqAccess, Visitor};
    use serde::ser::SerializeTuple;
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer, const N: usize>(a: &[f64; N], s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(N)?;
        for v in a {
            t.serialize_element(v)?;
        }
        t.end()
    }

    pub fn deserialize<'de, D: Deserializer<'de>, const N: usize>(
        d: D,
    ) -> Result<[f64; N], D::Error> {
        struct V<const N: usize>;
        impl<'de, const N: usize> Visitor<'de> for V<N> {
            type Value = [f64; N];
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "{N} float64 values")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<[f64; N], A::Error> {
                let mut out = [0.0; N];
                for (i, v) in out.iter_mut().enumerate() {
                    *v = seq
                        .next_element()?
                        .ok_or_else(|| A::Error::invalid_length(i, &self))?;
                }
                Ok(out)
            }
        }
        d.deserialize_tuple(N, V::<N>)
    }
}
