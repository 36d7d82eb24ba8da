//! ROS interop without a ROS installation: frames from ROS 2 bags ([`bag`]: MCAP and sqlite3),
//! CDR ([`cdr`]) and the image messages ([`image_msg`]), results written back as an MCAP bag
//! ([`write`]), the per-frame mapping `rsnet map --bag` runs ([`mapping`]), and (feature
//! `ros2`) a ROS 2 node publishing the maps and velocity commands live (`node`, with its
//! messages in `ros2_msgs`).
//!
//! [`run_frames`] is the pipeline `rsnet infer --bag` and `rsnet map --bag` share: a reader
//! thread streams the topic's messages, keeps every N-th, decodes each batch in parallel
//! (rayon) and hands it over through a bounded queue while the caller runs the network on the
//! previous one, so memory holds at most `queue + 2` batches whatever the bag's length.

pub mod bag;
pub mod cdr;
pub mod drive_map;
pub mod drive_sim;
pub mod image_msg;
pub mod mapping;
mod mcap_check;
#[cfg(feature = "ros2")]
pub mod node;
#[cfg(feature = "ros2")]
pub mod ros2_msgs;
#[cfg(feature = "cli")]
pub mod runs;
pub mod tf;
pub mod write;

use crate::preprocess::Rgb8;
use crate::{Error, Result};
use bag::{Bag, BagEvent, TimeRange, TopicInfo};
use image_msg::{Header, ImageKind};
use rayon::prelude::*;

/// Which messages of the topic become frames.
#[derive(Clone, Debug)]
pub struct FrameOptions {
    /// Keep one message in `every` (1 = all), counted from the first in the time range.
    pub every: u64,
    /// Skip messages logged earlier than this many seconds after the bag's first message.
    pub start_s: Option<f64>,
    /// Stop at messages logged this many seconds after the bag's first message.
    pub end_s: Option<f64>,
    /// Frames decoded together and handed over at once.
    pub batch: usize,
    /// Decoded batches that may wait in the queue.
    pub queue: usize,
}

impl Default for FrameOptions {
    fn default() -> Self {
        FrameOptions {
            every: 1,
            start_s: None,
            end_s: None,
            batch: 16,
            queue: 2,
        }
    }
}

/// A decoded frame.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Position among the topic's messages from the range start (see [`bag::RawMessage`]).
    pub index: u64,
    /// Receive time, ns since the epoch.
    pub log_time: u64,
    /// The image message's header (stamp, frame id).
    pub header: Header,
    /// The pixels.
    pub image: Rgb8,
}

/// One item of a batch: a frame, or a message (or part of the bag) that could not be used.
#[derive(Clone, Debug)]
pub enum FrameEvent {
    /// A decoded frame.
    Frame(Frame),
    /// What went wrong, naming the message index; the message was skipped.
    Bad(String),
}

/// A bag topic checked to hold images, ready for [`run_frames`].
pub struct FrameSource {
    bag: Bag,
    topic: TopicInfo,
    kind: ImageKind,
    range: TimeRange,
}

impl FrameSource {
    /// Opens `topic` of `bag`: it must exist (the error lists the bag's topics), be an image
    /// type and be CDR.
    pub fn new(bag: Bag, topic: &str, opts: &FrameOptions) -> Result<FrameSource> {
        let info = bag.topic(topic)?;
        let err =
            |m: String| Error::Other(format!("bag {}: topic {topic}: {m}", bag.path().display()));
        let kind = ImageKind::of_type(&info.type_name).ok_or_else(|| {
            err(format!(
                "type {:?} is not sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage",
                info.type_name
            ))
        })?;
        if !info.encoding.eq_ignore_ascii_case("cdr") {
            return Err(err(format!(
                "messages are encoded as {:?}, not cdr",
                info.encoding
            )));
        }
        let range = time_range(&bag, opts)?;
        Ok(FrameSource {
            bag,
            topic: info,
            kind,
            range,
        })
    }

    /// The topic.
    pub fn topic(&self) -> &TopicInfo {
        &self.topic
    }

    /// The bag.
    pub fn bag(&self) -> &Bag {
        &self.bag
    }
}

/// `--start`/`--end` (seconds from the bag's first message) as absolute log times.
pub fn time_range(bag: &Bag, opts: &FrameOptions) -> Result<TimeRange> {
    for (name, v) in [("start", opts.start_s), ("end", opts.end_s)] {
        if v.is_some_and(|s| !(s.is_finite() && s >= 0.0)) {
            return Err(Error::Input(format!(
                "--{name} must be a finite number of seconds ≥ 0"
            )));
        }
    }
    if let (Some(s), Some(e)) = (opts.start_s, opts.end_s) {
        if e <= s {
            return Err(Error::Input(format!("--end {e} must be after --start {s}")));
        }
    }
    if opts.start_s.is_none() && opts.end_s.is_none() {
        return Ok(TimeRange::default());
    }
    let t0 = bag.start_time()?.unwrap_or(0);
    let at = |s: f64| t0.saturating_add((s * 1e9).round() as u64);
    Ok(TimeRange {
        start: opts.start_s.map(at),
        end: opts.end_s.map(at),
    })
}

/// Streams the frames of `src` to `on_batch(batch, messages_read)`, in log-time order, while
/// the next batch is read and decoded on another thread. A message that cannot be decoded is
/// a [`FrameEvent::Bad`] naming its index; an error returned by `on_batch` stops reading.
pub fn run_frames(
    src: FrameSource,
    opts: &FrameOptions,
    mut on_batch: impl FnMut(Vec<FrameEvent>, u64) -> Result<()>,
) -> Result<()> {
    let every = opts.every.max(1);
    let batch = opts.batch.max(1);
    let (tx, rx) = std::sync::mpsc::sync_channel::<(Vec<FrameEvent>, u64)>(opts.queue.max(1));
    let FrameSource {
        bag,
        topic,
        kind,
        range,
    } = src;
    std::thread::scope(|s| {
        let reader = s.spawn(move || -> Result<()> {
            let topic_name = topic.name.clone();
            let mut pending: Vec<std::result::Result<bag::RawMessage, String>> = Vec::new();
            let mut read = 0u64;
            let flush = |pending: &mut Vec<_>, read: u64| -> bool {
                let events: Vec<FrameEvent> = std::mem::take(pending)
                    .into_par_iter()
                    .map(|m: std::result::Result<bag::RawMessage, String>| match m {
                        Ok(m) => match kind.decode(&m.data) {
                            Ok(f) => FrameEvent::Frame(Frame {
                                index: m.index,
                                log_time: m.log_time,
                                header: f.header,
                                image: f.image,
                            }),
                            Err(e) => FrameEvent::Bad(format!(
                                "{topic_name} message {} (log time {} ns): {e}",
                                m.index, m.log_time
                            )),
                        },
                        Err(e) => FrameEvent::Bad(format!("{topic_name}: {e}")),
                    })
                    .collect();
                tx.send((events, read)).is_ok()
            };
            bag.read(&topic.name, range, |ev| {
                match ev {
                    BagEvent::Message(m) => {
                        read += 1;
                        if m.index % every == 0 {
                            pending.push(Ok(m));
                        }
                    }
                    BagEvent::Skipped(e) => pending.push(Err(e)),
                }
                pending.len() < batch || flush(&mut pending, read)
            })?;
            if !pending.is_empty() {
                flush(&mut pending, read);
            }
            Ok(())
        });
        let mut result = Ok(());
        for (events, read) in rx.iter() {
            if let Err(e) = on_batch(events, read) {
                result = Err(e);
                break;
            }
        }
        // Dropping the receiver makes the reader's next send fail, so it stops.
        drop(rx);
        let r = reader
            .join()
            .unwrap_or_else(|_| Err(Error::Other("the bag reader thread panicked".into())));
        result.and(r)
    })
}
