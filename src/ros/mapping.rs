//! What a bag run needs besides the frame path of `rsnet map IMAGE`
//! ([`crate::perception::session`]): folder names from header stamps.

use super::image_msg::Stamp;
use std::collections::HashSet;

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
