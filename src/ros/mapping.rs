//! The pieces a bag run needs besides the frame path of `rsnet map IMAGE`
//! ([`crate::perception::session`]): intrinsics from `camera_info`, and folder names from
//! header stamps.

use super::image_msg::{CameraIntrinsics, Stamp};
use crate::error::Result;
use crate::perception::camera::{Camera, Intrinsics};
use std::collections::HashSet;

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
