//! ROS 2 messages and bags built for the tests: the CDR of a header and an image, and an
//! MCAP bag of given messages (the `mcap` crate's writer, ros2 profile).

use rsnet::ros::cdr::CdrWriter;
use std::collections::BTreeMap;
use std::path::Path;

/// `std_msgs/msg/Header`: stamp and frame id.
pub fn header(c: &mut CdrWriter, sec: i32, nanosec: u32, frame: &str) {
    c.i32(sec);
    c.u32(nanosec);
    c.string(frame);
}

/// `sensor_msgs/msg/Image` of `data` (`height` rows of `step` bytes in `encoding`).
pub fn image_msg(
    (sec, nanosec): (i32, u32),
    frame: &str,
    (width, height): (usize, usize),
    encoding: &str,
    step: usize,
    data: &[u8],
) -> Vec<u8> {
    let mut c = CdrWriter::new();
    header(&mut c, sec, nanosec, frame);
    c.u32(height as u32);
    c.u32(width as u32);
    c.string(encoding);
    c.u8(0);
    c.u32(step as u32);
    c.bytes(data);
    c.finish()
}

/// An MCAP bag (ros2 profile, `cdr` channels with `ros2msg` schemas) of `msgs` — topic,
/// type, log time (ns), CDR bytes — in order; `chunk_size` and zstd as the writer takes them.
pub fn write_mcap<T: AsRef<str>>(
    path: &Path,
    msgs: &[(T, &str, u64, Vec<u8>)],
    chunk_size: Option<u64>,
    zstd: bool,
) {
    let f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .chunk_size(chunk_size)
        .compression(zstd.then_some(mcap::Compression::Zstd))
        .create(f)
        .unwrap();
    let mut chans: BTreeMap<String, u16> = BTreeMap::new();
    for (i, (topic, ty, t, data)) in msgs.iter().enumerate() {
        let topic = topic.as_ref();
        let id = match chans.get(topic) {
            Some(&id) => id,
            None => {
                let s = w.add_schema(ty, "ros2msg", b"").unwrap();
                let id = w.add_channel(s, topic, "cdr", &BTreeMap::new()).unwrap();
                chans.insert(topic.to_string(), id);
                id
            }
        };
        let h = mcap::records::MessageHeader {
            channel_id: id,
            sequence: i as u32,
            log_time: *t,
            publish_time: *t,
        };
        w.write_to_known_channel(&h, data).unwrap();
    }
    w.finish().unwrap();
}
